"""What every fast reader and writer shares: the raw mesh meshio would give,
the refusal that hands a file to meshio, and the text helpers (numbers of an
ASCII block, by the compiled core's parser where it is built; lines of a buffer).
"""

from __future__ import annotations

import functools
import logging
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import numpy.typing as npt

logger = logging.getLogger(__name__)

Array = npt.NDArray[Any]


class Unsupported(Exception):
    """The fast path does not handle this file (or this mesh); use meshio."""


@dataclass
class RawBlock:
    """One cell block, as ``meshio.CellBlock`` has it (``type``, ``data``)."""

    type: str
    data: Array


@dataclass
class RawMesh:
    """What meshio's ``Mesh`` gives that :mod:`odt_cli.io` uses."""

    points: Array
    cells: list[RawBlock]
    cell_data: dict[str, list[Array]] = field(default_factory=dict)
    point_data: dict[str, Array] = field(default_factory=dict)


# ------------------------------------------------------------------- helpers
def _numbers(
    buf: bytes, dtype: npt.DTypeLike, start: int = 0, stop: int | None = None
) -> Array:
    """Parse the whitespace-separated numbers of ``buf[start:stop]``; raise on
    anything else.

    The compiled parser gives np.fromstring's values, and reads the range in
    place (a section of a large file is not copied); a token it refuses (a hex
    float, ``1.0`` among integers, ...) goes to numpy, which decides.
    """
    stop = len(buf) if stop is None else stop
    kind = np.dtype(dtype)
    parse = _compiled_parser()
    if parse is not None and type(buf) is bytes and kind in _PARSED:
        # all whitespace gives no numbers here, as below
        values = parse(buf, kind == np.int64, start, stop)
        if values is not None:
            return values
    block = buf if (start, stop) == (0, len(buf)) else buf[start:stop]
    if not block or block.isspace():  # np.fromstring makes one bogus number of it
        return np.empty(0, dtype=dtype)
    return np.fromstring(block, dtype=dtype, sep=" ")


_PARSED = (np.dtype(np.float64), np.dtype(np.int64))


@functools.cache
def _compiled_parser() -> Callable[[bytes, bool, int, int], Array | None] | None:
    """``(text, ints, start, stop) -> array | None`` of the compiled core, None if
    it is not built."""
    try:
        from odt_cli.engine import core

        parse = core.load().parse_numbers
    except Exception:  # noqa: BLE001  # any failure to load: numpy parses
        return None
    return lambda text, ints, start, stop: parse(
        text, ints, core.threads(), start, stop
    )


def _newlines(buf: bytes, start: int, stop: int) -> int:
    """``buf[start:stop].count(b"\\n")``, by the core in place where it is built."""
    try:
        from odt_cli.engine import core

        return int(core.load().count_byte(buf, 10, start, stop))
    except Exception:  # noqa: BLE001  # not built, or built without it
        return buf[start:stop].count(b"\n")


def _ints(values: Array) -> Array:
    """Cast parsed floats that must be integers (tags, counts) to int64."""
    if values.size and not (
        np.all(values == np.round(values)) and np.abs(values).max() < 2.0**53
    ):
        raise Unsupported("expected integers")
    return values.astype(np.int64)


class _Lines:
    """A read position in a byte buffer, read line by line like a binary file."""

    def __init__(self, buf: bytes, pos: int = 0) -> None:
        self.buf = buf
        self.pos = pos

    def line(self) -> bytes | None:
        """The next line without its newline (``None`` at the end), like readline."""
        if self.pos >= len(self.buf):
            return None
        end = self.buf.find(b"\n", self.pos)
        end = len(self.buf) if end < 0 else end
        out = self.buf[self.pos : end]
        self.pos = end + 1
        return out

    def text(self) -> str:
        """The next line decoded (meshio's ``f.readline().decode()``)."""
        line = self.line()
        if line is None:
            raise Unsupported("unexpected end of file")
        return line.decode()

    def skip_to_end(self, name: str) -> int:
        """Move past the line ``$End<name>``; return where that line starts."""
        target = b"$End" + name.encode()
        buf, start = self.buf, self.pos
        i = buf.find(target, start)
        while i >= 0:
            line_start = max(buf.rfind(b"\n", start, i) + 1, start)
            line_end = buf.find(b"\n", i)
            line_end = len(buf) if line_end < 0 else line_end
            if buf[line_start:line_end].strip() == target:
                self.pos = line_end + 1
                return line_start
            i = buf.find(target, i + 1)
        raise Unsupported(f"${name} not closed")  # meshio warns and reads on

    def take(self, dtype: npt.DTypeLike, count: int) -> Array:
        """Read ``count`` binary items of ``dtype`` (read-only)."""
        dt = np.dtype(dtype)
        if count < 0 or self.pos + dt.itemsize * count > len(self.buf):
            raise Unsupported("binary data ends early")
        out = np.frombuffer(self.buf, dtype=dt, count=count, offset=self.pos)
        self.pos += dt.itemsize * count
        return out


def _chunks(fmt: str, table: Array, rows: int = 20_000) -> Iterator[bytes]:
    """Format a 2-D table with a %-format per row, many rows per ``%`` call."""
    for i in range(0, len(table), rows):
        part = table[i : i + rows]
        yield ((fmt * len(part)) % tuple(part.ravel().tolist())).encode()


@functools.cache
def core_with(name: str) -> Any | None:
    """The compiled core if it is built and has ``name``, else None: the caller
    then does the work in Python (an older build may lack a newer kernel)."""
    try:
        from odt_cli.engine import core

        module = core.load()
        getattr(module, name)
    except Exception:  # noqa: BLE001  # any failure to load: Python does it
        return None
    return module


def _formatter() -> Any | None:
    """The compiled core's row formatters (``csrc/format.cpp``), None if not built."""
    return core_with("int_rows_text")


def _int_rows(fmt: str, table: Array) -> Iterator[Any]:
    """The text of ``table``'s rows by ``fmt``, a row of ``%d`` between literal
    separators ending in a newline (as :func:`_chunks` gives it, 20x faster)."""
    parts = fmt.split("%d")
    core = _formatter()
    if (
        core is None
        or len(parts) != table.shape[1] + 1
        or parts[0]
        or parts[-1] != "\n"
    ):
        yield from _chunks(fmt, table)
        return
    from odt_cli.engine.core import threads

    table = np.ascontiguousarray(table, dtype=np.int64)
    yield core.int_rows_text(table, parts[1:-1], threads())


def _float_rows(values: Array, *, repr_: bool) -> Iterator[Any]:
    """Rows ``i v...`` (``i`` from 1) of a float table as ``"%d" + " %.16e" * w``
    (or ``" %r"`` with ``repr_``) and a newline, as :func:`_chunks` gives them."""
    w = values.shape[1]
    core = _formatter()
    text = None
    if core is not None:
        from odt_cli.engine.core import threads

        floats = np.ascontiguousarray(values, dtype=np.float64)
        text = core.float_rows_text(1, floats, repr_, threads())
    if text is not None:  # None: a value that is not finite; Python says it
        yield text
        return
    table = np.empty((len(values), 1 + w), dtype=object)
    table[:, 0] = np.arange(1, len(values) + 1).tolist()
    table[:, 1:] = values
    yield from _chunks("%d" + (" %r" if repr_ else " %.16e") * w + "\n", table)
