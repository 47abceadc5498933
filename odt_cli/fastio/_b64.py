"""Base64 for the inline arrays of ``.vtu`` files: the compiled core's
(``csrc/base64.cpp``: encoding and checking on the core's threads, decoding
3-4 times ``binascii``'s speed) where it is built, the standard library's
otherwise.  Each gives exactly what :mod:`base64` gives.

Arrays are encoded and checked in pieces of :data:`PIECE` bytes through one
small buffer: a whole array's text at once (1M tets: 21 MB for the
connectivity) costs fresh memory, whose first touch took as long as the
encoding.
"""

from __future__ import annotations

import base64
from io import BufferedReader
from typing import IO, Any

import numpy as np

from ._text import Array, core_with

# bytes encoded at a time: a multiple of 3, so the pieces' texts join without
# padding into the text of the whole (4 MB of text)
PIECE = 3 << 20


def _core() -> Any | None:
    """The compiled core module, None if it is not built (the stdlib encodes)."""
    return core_with("b64encode_into")


def _threads() -> int:
    from odt_cli.engine import core

    return core.threads()


def _as_bytes(values: Array) -> Array:
    """The bytes of a C-contiguous array, as a 1-D uint8 view (no copy)."""
    return np.ascontiguousarray(values).reshape(-1).view(np.uint8)


def encoded_size(n_bytes: int) -> int:
    """The length of the padded base64 text of ``n_bytes`` bytes."""
    return -(-n_bytes // 3) * 4


def write_b64(fh: IO[bytes], values: Array) -> int:
    """Write ``base64.b64encode(values.tobytes())`` to ``fh``; return its length."""
    data = _as_bytes(values)
    core = _core()
    if core is None:
        return fh.write(base64.b64encode(data.data))
    threads = _threads()
    out = np.empty(encoded_size(min(PIECE, data.size)), dtype=np.uint8)
    written = 0
    for lo in range(0, data.size, PIECE):
        n = core.b64encode_into(data[lo : lo + PIECE], out, threads)
        written += fh.write(out.data[:n])
    return written


def b64decode(text: str | bytes) -> bytes:
    """``base64.b64decode(text)``, raising where it raises."""
    core = _core()
    out = core.b64decode(text) if core is not None else None
    return out if out is not None else base64.b64decode(text)


def matches_b64(fh: BufferedReader, start: int, stop: int, values: Array) -> bool:
    """Whether the file's bytes ``[start, stop)`` are exactly
    ``base64.b64encode`` of ``values``'s bytes (the padded encoding only).

    The core decodes each piece of text and compares; without it each piece is
    compared with a fresh encoding, which is the same test (the padded encoding
    is unique).
    """
    data = _as_bytes(values)
    if stop - start != encoded_size(data.size):
        return False
    core = _core()
    threads = _threads() if core is not None else 1
    fh.seek(start)
    buf = np.empty(encoded_size(min(PIECE, data.size)), dtype=np.uint8)
    for lo in range(0, data.size, PIECE):
        part = data[lo : lo + PIECE]
        n = encoded_size(part.size)
        if fh.readinto(buf.data[:n]) != n:
            return False
        if core is not None:
            if not core.b64_matches(buf[:n], part, threads):
                return False
        elif buf[:n].tobytes() != base64.b64encode(part.data):
            return False
    return True
