"""Base64 for the inline arrays of ``.vtu`` files: the compiled core's
(``csrc/base64.cpp``: encoding and checking on the core's threads, decoding
3-4 times ``binascii``'s speed) where it is built, the standard library's
otherwise.  Each function gives exactly what :mod:`base64` gives.
"""

from __future__ import annotations

import base64
import functools
from typing import Any

import numpy as np

from ._text import Array


@functools.cache
def _core() -> Any | None:
    """The compiled core module, None if it is not built (the stdlib encodes)."""
    try:
        from odt_cli.engine import core

        module = core.load()
        module.b64encode  # noqa: B018  # an older build without base64: stdlib
    except Exception:  # noqa: BLE001  # any failure to load: the stdlib
        return None
    return module


def _threads() -> int:
    from odt_cli.engine import core

    return core.threads()


def _as_bytes(values: Array) -> Array:
    """The bytes of a C-contiguous array, as a 1-D uint8 view (no copy)."""
    return np.ascontiguousarray(values).reshape(-1).view(np.uint8)


def b64encode(values: Array) -> bytes:
    """``base64.b64encode(values.tobytes())`` without the copy."""
    data = _as_bytes(values)
    core = _core()
    if core is None:
        return base64.b64encode(data)
    return core.b64encode(data, _threads())  # type: ignore[no-any-return]


def b64decode(text: str | bytes) -> bytes:
    """``base64.b64decode(text)``, raising where it raises."""
    core = _core()
    out = core.b64decode(text) if core is not None else None
    return out if out is not None else base64.b64decode(text)


def b64_matches(buf: bytes, start: int, stop: int, values: Array) -> bool:
    """Whether ``buf[start:stop]`` is exactly ``base64.b64encode`` of ``values``'s
    bytes (the padded encoding, nothing else).

    The core decodes the text and compares; without it the text is compared with
    a fresh encoding, which is the same test (the padded encoding is unique).
    """
    data = _as_bytes(values)
    core = _core()
    if core is not None:
        return bool(core.b64_matches(buf, start, stop, data, _threads()))
    return buf[start:stop] == base64.b64encode(data)
