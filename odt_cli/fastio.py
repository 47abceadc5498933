"""Fast readers and writers for the common mesh formats, in numpy alone.

meshio parses most formats line by line in Python, and importing it costs more than
reading a small mesh.  The readers here parse whole sections at once with
``np.fromstring``/``np.frombuffer`` and give exactly what meshio 5.3.5 gives (the
same blocks, arrays, dtypes and names), so :mod:`odt_cli.io` can use them in its
place.  They follow meshio's own algorithm step by step, and only as far as they
are sure to agree with it: anything else, including anything malformed, raises
:class:`Unsupported` (or any other exception), and the caller falls back to meshio,
whose error handling then speaks.

Readers: Gmsh MSH 2.2 and 4.1 (ASCII and binary), Medit ``.mesh`` (ASCII) and VTK
XML ``.vtu`` (inline ASCII or base64, zlib-compressed or not).  Writers: Gmsh 2.2
ASCII, byte for byte as meshio writes it, and ``.vtu`` with uncompressed inline
base64 arrays (the layout VTK itself writes).

This module imports neither meshio nor anything of ``odt_cli`` but the compiled
core's number parser (``csrc/parse.cpp``, 5-10 times ``np.fromstring``; numpy's
where the core is not built); it knows nothing of errors shown to users.
"""

from __future__ import annotations

import base64
import functools
import logging
import sys
import warnings
import zlib
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Any, Literal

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


def read(path: str | Path, file_format: str) -> RawMesh:
    """Read ``path`` in meshio reader format ``file_format`` as meshio would.

    Raises
    ------
    Unsupported
        The format, or something in the file, is not handled here.  Other
        exceptions (``ValueError``, ``IndexError``, ...) mean the same.
    """
    reader = READERS.get(file_format)
    if reader is None or (file_format == "medit" and str(path)[-1] == "b"):
        raise Unsupported(f"no fast {file_format} reader")
    buf = Path(path).read_bytes()
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # numpy warns on unparsed text: give up
        return reader(buf)


# ------------------------------------------------------------------- helpers
def _numbers(block: bytes, dtype: npt.DTypeLike) -> Array:
    """Parse whitespace-separated numbers; raise on anything else.

    The compiled parser gives np.fromstring's values; a token it refuses (a hex
    float, ``1.0`` among integers, ...) goes to numpy, which decides.
    """
    if not block or block.isspace():  # np.fromstring makes one bogus number of it
        return np.empty(0, dtype=dtype)
    kind = np.dtype(dtype)
    parse = _compiled_parser()
    if parse is not None and type(block) is bytes and kind in _PARSED:
        values = parse(block, kind == np.int64)
        if values is not None:
            return values
    return np.fromstring(block, dtype=dtype, sep=" ")


_PARSED = (np.dtype(np.float64), np.dtype(np.int64))


@functools.cache
def _compiled_parser() -> Callable[[bytes, bool], Array | None] | None:
    """``(text, ints) -> array | None`` of the compiled core, None if not built."""
    try:
        from odt_cli.engine import core

        parse = core.load().parse_numbers
    except Exception:  # noqa: BLE001  # any failure to load: numpy parses
        return None
    return lambda text, ints: parse(text, ints, core.threads())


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


# ---------------------------------------------------------------------- gmsh
# Gmsh element types whose node order meshio keeps (it reorders tetra10, ...)
GMSH_TYPES: dict[int, tuple[str, int]] = {
    1: ("line", 2),
    2: ("triangle", 3),
    3: ("quad", 4),
    4: ("tetra", 4),
    5: ("hexahedron", 8),
    6: ("wedge", 6),
    7: ("pyramid", 5),
    8: ("line3", 3),
    9: ("triangle6", 6),
    10: ("quad9", 9),
    15: ("vertex", 1),
    16: ("quad8", 8),
}
GMSH_CODES = {name: code for code, (name, _) in GMSH_TYPES.items()}
_GMSH_SECTIONS = {"PhysicalNames", "Nodes", "Elements", "NodeData", "ElementData"}
_GMSH_TAGS = ("gmsh:physical", "gmsh:geometrical")
MAX_ELEMENT_RUNS = 10_000  # runs of one type in an ASCII $Elements; more: meshio


def read_gmsh(buf: bytes) -> RawMesh:
    """Read Gmsh MSH 2.2 or 4.1, ASCII or binary, as ``meshio.gmsh.read``."""
    lines = _Lines(buf)
    first = lines.text().strip()
    while first == "$Comments":
        lines.skip_to_end("Comments")
        first = lines.text().strip()
    if first != "$MeshFormat":
        raise Unsupported("no $MeshFormat")
    words = lines.text().split()
    version = words[0]
    if words[1] not in ("0", "1"):
        raise Unsupported("bad file type")
    is_ascii = words[1] == "0"
    data_size = int(words[2])
    if not is_ascii:
        if lines.take(np.intc, 1)[0] != 1:
            raise Unsupported("other endianness")
    lines.skip_to_end("MeshFormat")
    major = (
        version
        if version in ("2", "2.2", "4", "4.0", "4.1")
        else (version.split(".")[0])
    )
    if major in ("2", "2.2"):
        return _Gmsh(lines, is_ascii, data_size, v4=False).read()
    if major in ("4", "4.1"):
        return _Gmsh(lines, is_ascii, data_size, v4=True).read()
    raise Unsupported(f"Gmsh format {version}")


class _Gmsh:
    """The section loop of meshio's ``_gmsh22.read_buffer``/``_gmsh41.read_buffer``."""

    def __init__(self, lines: _Lines, is_ascii: bool, data_size: int, v4: bool):
        self.lines = lines
        self.is_ascii = is_ascii
        self.size_t = np.dtype(f"u{data_size}")
        self.v4 = v4
        self.points: Array | None = None
        self.point_tags: Array | None = None
        self.dim_tags: Array | None = None
        self.blocks: list[tuple[str, Array]] = []
        self.tags: dict[str, list[Array]] = {}
        self.elements_seen = False
        self.entities: tuple[dict[int, list[int]], ...] | None = None
        self.point_data: dict[str, Array] = {}
        self.cell_data_raw: dict[str, Array] = {}

    def read(self) -> RawMesh:
        lines = self.lines
        seen: set[str] = set()
        while True:
            line = lines.line()
            while line is not None and not line.strip():
                line = lines.line()
            if line is None:
                break
            text = line.decode()
            if text[0] != "$":
                raise Unsupported(f"unexpected line {text!r}")
            name = text[1:].strip()
            if name == "Comments":
                lines.skip_to_end(name)
                continue
            allowed = _GMSH_SECTIONS | ({"Entities"} if self.v4 else set())
            if name not in allowed or (name in seen and "Data" not in name):
                raise Unsupported(f"section ${name}")  # meshio may still read it
            seen.add(name)
            if name == "PhysicalNames":
                self._physical_names()
            elif name == "Entities":
                self._entities()
            elif name == "Nodes":
                if self.elements_seen:
                    raise Unsupported("$Nodes after $Elements")
                if self.v4:
                    self._nodes4()
                else:
                    self._nodes2()
            elif name == "Elements":
                if self.point_tags is None:
                    raise Unsupported("$Elements before $Nodes")
                if self.v4:
                    self._elements4()
                else:
                    self._elements2()
                self.elements_seen = True
            else:
                store = self.point_data if name == "NodeData" else self.cell_data_raw
                self._data(name, store)
        return self._mesh()

    # ------------------------------------------------------------- sections
    def _physical_names(self) -> None:
        import shlex

        lines = self.lines
        for _ in range(int(lines.text())):
            words = shlex.split(lines.text())
            if len(words) < 3:  # meshio takes words[2] as the name
                raise Unsupported("physical name")
            np.array(words[1::-1], dtype=int)  # meshio's check: ValueError
        lines.skip_to_end("PhysicalNames")

    def _block(self, name: str) -> bytes:
        """The ASCII text from here to the ``$End<name>`` line."""
        start = self.lines.pos
        return self.lines.buf[start : self.lines.skip_to_end(name)]

    def _nodes2(self) -> None:
        lines = self.lines
        n = int(lines.text())
        if n <= 0:
            raise Unsupported("no nodes")
        if self.is_ascii:
            values = _numbers(self._block("Nodes"), np.float64)
            if values.size != 4 * n:
                raise Unsupported("node count")
            table = values.reshape(n, 4)
            self.point_tags, self.points = table[:, 0], table[:, 1:]
            return
        data = lines.take(np.dtype([("index", np.intc), ("x", np.float64, (3,))]), n)
        if not (data["index"] == range(1, n + 1)).all():
            raise Unsupported("node tags")
        self.points = np.ascontiguousarray(data["x"])
        self.point_tags = data["index"]
        lines.skip_to_end("Nodes")

    def _elements2(self) -> None:
        lines = self.lines
        total = int(lines.text())
        # runs of one element type: (type, number of tags, tags, nodes)
        runs: list[tuple[int, int, Array, Array]] = []
        if self.is_ascii:
            start = lines.pos
            block = lines.buf[start : lines.skip_to_end("Elements")]
            if block.count(b"\n") != total:  # meshio reads one element per line
                raise Unsupported("one element per line expected")
            for code, ntags, rows in _element_runs(_numbers(block, np.int64), total):
                runs.append((code, ntags, rows[:, 3 : 3 + ntags], rows[:, 3 + ntags :]))
        else:
            done = 0
            while done < total:
                code, count, ntags = (int(v) for v in lines.take(np.intc, 3))
                if code not in GMSH_TYPES or count <= 0 or ntags < 0:
                    raise Unsupported(f"element type {code}")
                width = 1 + ntags + GMSH_TYPES[code][1]
                rows = lines.take(np.intc, count * width).reshape(count, width)
                runs.append((code, ntags, rows[:, 1 : 1 + ntags], rows[:, 1 + ntags :]))
                done += count
            lines.skip_to_end("Elements")
        counts = {ntags for _, ntags, _, _ in runs}
        if len(counts) > 1 or counts - {0, 1, 2}:
            # meshio warns of partition tags, or its tag arrays come out ragged
            raise Unsupported("partition tags or uneven tag counts")
        merged: list[tuple[int, list[Array], list[Array]]] = []
        for code, _, tags, nodes in runs:  # meshio merges runs of one type
            if merged and merged[-1][0] == code:
                merged[-1][1].append(tags)
                merged[-1][2].append(nodes)
            else:
                merged.append((code, [tags], [nodes]))
        assert self.point_tags is not None
        point_tags = np.asarray(self.point_tags, dtype=np.int32) - 1
        remap = -np.ones((np.max(point_tags) + 1,), dtype=np.int32)
        remap[point_tags] = np.arange(point_tags.shape[0])
        for code, tag_parts, node_parts in merged:
            tags = np.vstack(tag_parts) if len(tag_parts) > 1 else tag_parts[0]
            nodes = np.vstack(node_parts) if len(node_parts) > 1 else node_parts[0]
            nodes = _int32(nodes) - 1
            if nodes.size and nodes.max() >= len(remap):
                raise Unsupported("node index past the last node")  # IndexError
            self.blocks.append((GMSH_TYPES[code][0], remap[nodes]))
            for k in range(tags.shape[1]):
                self.tags.setdefault(_GMSH_TAGS[k], []).append(
                    np.array(_int32(tags[:, k]), dtype=np.intc)
                )

    def _entities(self) -> None:
        """Physical tags of each entity (meshio's ``_read_entities``)."""
        read = self._reader("Entities")
        physical: tuple[dict[int, list[int]], ...] = ({}, {}, {}, {})
        for dim, n in enumerate(read(self.size_t, 4)):
            for _ in range(int(n)):
                (tag,) = read(np.intc, 1)
                read(np.float64, 3 if dim == 0 else 6)
                (k,) = read(self.size_t, 1)
                physical[dim][int(tag)] = [int(v) for v in read(np.intc, int(k))]
                if dim > 0:
                    read(np.intc, int(read(self.size_t, 1)[0]))
        read.done()
        self.entities = physical

    def _nodes4(self) -> None:
        read = self._reader("Nodes")
        n_blocks, total, _, _ = (int(v) for v in read(self.size_t, 4))
        points = np.empty((total, 3), dtype=float)
        tags = np.empty(total, dtype=int)
        dim_tags = np.empty((total, 2), dtype=int)
        i = 0
        for _ in range(n_blocks):
            dim, entity, parametric = (int(v) for v in read(np.intc, 3))
            if parametric != 0:
                raise Unsupported("parametric nodes")
            n = int(read(self.size_t, 1)[0])
            if i + n > total:
                raise Unsupported("node count")
            block_tags = read(self.size_t, n)
            if n and block_tags.min() < 1:
                raise Unsupported("node tag 0")
            tags[i : i + n] = block_tags - 1
            points[i : i + n] = read(np.float64, 3 * n).reshape(n, 3)
            dim_tags[i : i + n, 0] = dim
            dim_tags[i : i + n, 1] = entity
            i += n
        if i != total or total == 0:
            raise Unsupported("node count")
        read.done()
        self.points, self.point_tags, self.dim_tags = points, tags, dim_tags

    def _elements4(self) -> None:
        read = self._reader("Elements", ints=True)
        n_blocks = int(read(self.size_t, 4)[0])
        raw: list[tuple[int, int, int, Array]] = []
        for _ in range(n_blocks):
            dim, entity, code = (int(v) for v in read(np.intc, 3))
            n = int(read(self.size_t, 1)[0])
            if code not in GMSH_TYPES:
                raise Unsupported(f"element type {code}")
            width = 1 + GMSH_TYPES[code][1]
            rows = read(self.size_t, n * width).reshape(n, width)
            raw.append((dim, entity, code, rows))
        read.done()
        assert self.point_tags is not None
        point_tags = self.point_tags
        inv_tags = np.full(np.max(point_tags) + 1, -1, dtype=int)
        inv_tags[point_tags] = np.arange(len(point_tags))
        has_physical = []
        for dim, entity, code, rows in raw:
            nodes = rows[:, 1:]
            if nodes.size and (nodes.min() < 1 or nodes.max() > len(inv_tags)):
                raise Unsupported("element node tags out of range")
            values = inv_tags[nodes.astype(np.int64) - 1]
            self.blocks.append((GMSH_TYPES[code][0], values))
            physical = None
            if self.entities is not None:
                if entity not in self.entities[dim]:
                    raise Unsupported("element entity not in $Entities")
                physical = self.entities[dim][entity]
            has_physical.append(bool(physical))
            if physical:
                self.tags.setdefault("gmsh:physical", []).append(
                    np.full(len(values), physical[0], int)
                )
            self.tags.setdefault("gmsh:geometrical", []).append(
                np.full(len(values), entity, int)
            )
        if len(set(has_physical)) > 1:  # meshio's Mesh refuses the ragged tags
            raise Unsupported("physical tags on some entities only")

    def _data(self, name: str, store: dict[str, Array]) -> None:
        """meshio's ``gmsh.common._read_data``."""
        lines = self.lines
        string_tags = [
            lines.text().strip().replace('"', "") for _ in range(int(lines.text()))
        ]
        for _ in range(int(lines.text())):
            lines.text()
        integer_tags = [int(lines.text()) for _ in range(int(lines.text()))]
        n_components, n_items = integer_tags[1], integer_tags[2]
        if self.is_ascii:
            values = _numbers(self._block(name), np.float64)
            if values.size != n_items * (1 + n_components):
                raise Unsupported("data count")
            data = values.reshape(n_items, 1 + n_components)[:, 1:]
        else:
            shape = (n_components,)
            dtype = np.dtype([("index", np.intc), ("values", np.float64, shape)])
            rec = lines.take(dtype, n_items)
            if not (rec["index"] == range(1, n_items + 1)).all():
                raise Unsupported("data index")
            data = np.ascontiguousarray(rec["values"])
            lines.skip_to_end(name)
        if data.shape[1] == 1:
            data = data[:, 0]
        store[string_tags[0]] = data

    # -------------------------------------------------------------- helpers
    def _reader(self, name: str, *, ints: bool = False) -> _Reader:
        """A reader of a v4 section: binary items, or ASCII numbers in order."""
        if not self.is_ascii:
            return _Reader(self.lines, name)
        tokens = _numbers(self._block(name), np.int64 if ints else np.float64)
        return _Reader(None, name, tokens, ints=ints)

    def _mesh(self) -> RawMesh:
        if self.points is None or not self.elements_seen:
            raise Unsupported("no nodes or no elements")
        lengths = [len(data) for _, data in self.blocks]
        if self.cell_data_raw and (
            any(len(d) != sum(lengths) for d in self.cell_data_raw.values())
            or (not self.v4 and len(self.blocks) != 1)  # meshio's 2.2 split fails
            or set(self.cell_data_raw) & set(_GMSH_TAGS)
        ):
            raise Unsupported("element data")
        if any(len(d) != len(self.points) for d in self.point_data.values()):
            raise Unsupported("node data")
        cuts = np.cumsum(lengths)[:-1]
        cell_data = {
            name: list(np.split(values, cuts))
            for name, values in self.cell_data_raw.items()
        }
        for name in _GMSH_TAGS:  # gmsh:physical first, as meshio inserts them
            if name in self.tags:
                cell_data[name] = self.tags[name]
        point_data = dict(self.point_data)
        if self.v4:
            assert self.dim_tags is not None
            point_data["gmsh:dim_tags"] = self.dim_tags
        blocks = [RawBlock(t, d) for t, d in self.blocks]
        return RawMesh(self.points, blocks, cell_data, point_data)


class _Reader:
    """``read(dtype, count)`` as meshio's ``np.fromfile`` calls in a v4 section.

    Binary: items at the file position.  ASCII: the section's numbers, parsed at
    once; integer fields must hold integers.
    """

    def __init__(
        self,
        lines: _Lines | None,
        name: str,
        tokens: Array | None = None,
        *,
        ints: bool = False,
    ) -> None:
        self.lines = lines
        self.name = name
        self.tokens = tokens
        self.ints = ints
        self.at = 0

    def __call__(self, dtype: npt.DTypeLike, count: int) -> Array:
        dt = np.dtype(dtype)
        if self.lines is not None:
            return self.lines.take(dt, count)
        assert self.tokens is not None
        if count < 0 or self.at + count > self.tokens.size:
            raise Unsupported(f"${self.name} ends early")
        chunk = self.tokens[self.at : self.at + count]
        self.at += count
        if dt.kind == "f":
            return chunk.astype(np.float64)
        values = chunk if self.ints else _ints(chunk)
        if dt.kind == "u" and values.size and values.min() < 0:
            raise Unsupported("negative count")
        return values

    def done(self) -> None:
        """Check that the numbers are used up (ASCII), or skip to ``$End`` (binary)."""
        if self.lines is not None:
            self.lines.skip_to_end(self.name)
        elif self.tokens is not None and self.at != self.tokens.size:
            raise Unsupported(f"extra data in ${self.name}")


def _int32(values: Array) -> Array:
    """Cast to int32 as meshio's ``np.array(..., dtype="i")`` (it fails on overflow)."""
    info = np.iinfo(np.int32)
    if values.size and (values.min() < info.min or values.max() > info.max):
        raise Unsupported("integer out of int32 range")
    return values.astype(np.int32)


def _element_runs(values: Array, total: int) -> list[tuple[int, int, Array]]:
    """Split the integers of ASCII MSH 2.2 ``$Elements`` into runs of one type.

    A row is ``id type ntags tag... node...``; Gmsh writes elements grouped by
    entity, so rows come in a few long runs of equal length.  Returns
    ``(type, ntags, rows)`` per run.
    """
    runs: list[tuple[int, int, Array]] = []
    pos = done = 0
    size = values.size
    while done < total:
        if pos + 3 > size:
            raise Unsupported("elements end early")
        code, ntags = int(values[pos + 1]), int(values[pos + 2])
        if code not in GMSH_TYPES or ntags < 0:
            raise Unsupported(f"element type {code}")
        width = 3 + ntags + GMSH_TYPES[code][1]
        avail = min(total - done, (size - pos) // width)
        if avail <= 0:
            raise Unsupported("elements end early")
        count, window = 0, 64
        while count < avail:
            m = min(window, avail - count)
            seg = values[pos + count * width : pos + (count + m) * width]
            seg = seg.reshape(m, width)
            same = (seg[:, 1] == code) & (seg[:, 2] == ntags)
            if not same.all():
                count += int(np.argmin(same))
                break
            count += m
            window *= 4
        rows = values[pos : pos + count * width].reshape(count, width)
        runs.append((code, ntags, rows))
        pos += count * width
        done += count
        if len(runs) > MAX_ELEMENT_RUNS:
            raise Unsupported("too many element runs")
    if pos != size:
        raise Unsupported("extra numbers in $Elements")
    return runs


# --------------------------------------------------------------------- medit
MEDIT_CELLS: dict[str, tuple[str, int]] = {
    "Edges": ("line", 2),
    "Triangles": ("triangle", 3),
    "Quadrilaterals": ("quad", 4),
    "Tetrahedra": ("tetra", 4),
    "Prisms": ("wedge", 6),
    "Pyramids": ("pyramid", 5),
    "Hexahedra": ("hexahedron", 8),
    "Hexaedra": ("hexahedron", 8),
}
# keywords meshio reads and discards: numbers per row (0: the version's float type)
_MEDIT_DISCARD: dict[str, tuple[int | str, type]] = {
    "Corners": (1, float),
    "Normals": ("dim", float),
    "NormalAtVertices": (2, int),
    "SubDomainFromMesh": (4, int),
    "VertexOnGeometricVertex": (2, int),
    "VertexOnGeometricEdge": (3, float),
    "EdgeOnGeometricEdge": (2, int),
}
_MEDIT_SKIP_LINES = ("RequiredVertices", "TangentAtVertices", "Tangents", "Ridges")


def read_medit(buf: bytes) -> RawMesh:
    """Read ASCII Medit ``.mesh`` as ``meshio.medit.read`` (``read_ascii_buffer``)."""
    if not buf.isascii() or buf.count(b"\r") != buf.count(b"\r\n"):
        # meshio reads text: decoded with the locale, and a lone CR ends a line
        raise Unsupported("not ASCII, or CR line ends")
    newlines = np.flatnonzero(np.frombuffer(buf, dtype=np.uint8) == 10)
    lines = _Lines(buf)

    def rows(n: int, width: int, dtype: npt.DTypeLike) -> Array:
        # the next n lines must hold exactly n * width numbers; meshio reads that
        # many numbers whatever the lines, and then goes on at the next line
        start = lines.pos
        first = int(np.searchsorted(newlines, start))
        last = first + n - 1
        if n == 0:
            end = start
        elif last < len(newlines):
            end = int(newlines[last]) + 1
        elif last == len(newlines) and not buf.endswith(b"\n"):
            end = len(buf)
        else:
            raise Unsupported("data ends early")
        values = _numbers(buf[start:end], dtype)
        if values.size != n * width:
            raise Unsupported("data count")
        lines.pos = end
        return values.reshape(n, width)

    dim = 0
    float_type: type | None = None
    points: Array | None = None
    cells: list[RawBlock] = []
    refs: list[Array] = []
    point_data: dict[str, Array] = {}
    while True:
        raw = lines.line()
        if raw is None:
            break
        line = raw.decode().strip()
        if not line or line[0] == "#":
            continue
        items = line.split()
        word = items[0]
        if not word.isalpha():
            raise Unsupported(f"unexpected line {line[:40]!r}")
        if word == "MeshVersionFormatted":
            float_type = {"0": np.float32, "1": np.float32, "2": np.float64}[items[1]]
        elif word == "Dimension":
            dim = int(items[1]) if len(items) >= 2 else int(lines.text())
        elif word == "Vertices":
            if dim <= 0 or float_type is None:
                raise Unsupported("Vertices before Dimension or version")
            out = rows(int(lines.text()), dim + 1, float_type)
            points = out[:, :dim]
            point_data["medit:ref"] = out[:, dim].astype(int)
        elif word in MEDIT_CELLS:
            cell_type, k = MEDIT_CELLS[word]
            out = rows(int(lines.text()), k + 1, int)
            cells.append(RawBlock(cell_type, out[:, :k] - 1))
            refs.append(out[:, -1])
        elif word in _MEDIT_DISCARD:
            width, kind = _MEDIT_DISCARD[word]
            width = dim if width == "dim" else width
            if int(width) <= 0:
                raise Unsupported("Normals before Dimension")
            # meshio's dtype=None (no version yet) is float64
            dtype = (float_type or np.float64) if kind is float else int
            rows(int(lines.text()), int(width), dtype)
        elif word in ("Identifier", "Geometry"):
            lines.line()
        elif word in _MEDIT_SKIP_LINES:
            logger.info("Medit keyword %s is not read; skipped", word)
            for _ in range(int(lines.text())):
                lines.line()
        elif word != "End":
            raise Unsupported(f"unknown keyword {word!r}")
    if points is None:
        raise Unsupported("no Vertices")
    return RawMesh(points, cells, {"medit:ref": refs}, point_data)


# ----------------------------------------------------------------------- vtu
VTU_TYPES: dict[str, np.dtype[Any]] = {
    "Float32": np.dtype(np.float32),
    "Float64": np.dtype(np.float64),
    "Int8": np.dtype(np.int8),
    "Int16": np.dtype(np.int16),
    "Int32": np.dtype(np.int32),
    "Int64": np.dtype(np.int64),
    "UInt8": np.dtype(np.uint8),
    "UInt16": np.dtype(np.uint16),
    "UInt32": np.dtype(np.uint32),
    "UInt64": np.dtype(np.uint64),
}
VTU_NAMES = {dtype: name for name, dtype in VTU_TYPES.items()}
# VTK cell types with a fixed node count (meshio's names); type 13 is reordered
VTK_CELLS: dict[int, tuple[str, int]] = {
    1: ("vertex", 1),
    3: ("line", 2),
    5: ("triangle", 3),
    9: ("quad", 4),
    10: ("tetra", 4),
    12: ("hexahedron", 8),
    13: ("wedge", 6),
    14: ("pyramid", 5),
    21: ("line3", 3),
    22: ("triangle6", 6),
    23: ("quad8", 8),
    24: ("tetra10", 10),
    25: ("hexahedron20", 20),
    26: ("wedge15", 15),
    27: ("pyramid13", 13),
    28: ("quad9", 9),
    29: ("hexahedron27", 27),
}
VTK_CODES = {name: code for code, (name, _) in VTK_CELLS.items()}
_WEDGE = [0, 2, 1, 3, 5, 4]  # meshio (Gmsh) wedge order <-> VTK's; its own inverse


def read_vtu(buf: bytes) -> RawMesh:
    """Read one-piece VTK XML UnstructuredGrid files as ``meshio.vtu.read``.

    Inline arrays only (ASCII, or base64 with or without zlib); appended data,
    several pieces, field data and polyhedra are left to meshio.
    """
    from xml.etree import ElementTree as ET

    root = ET.fromstring(buf)  # raw appended data is not XML: ParseError
    if root.tag != "VTKFile" or root.attrib["type"] != "UnstructuredGrid":
        raise Unsupported("not an UnstructuredGrid")
    if root.attrib.get("version", "0.1") not in ("0.1", "1.0"):
        raise Unsupported("version")
    for da in root.findall(".//DataArray[@NumberOfComponents='']"):
        da.attrib.pop("NumberOfComponents")
    compressor = root.attrib.get("compressor")
    if compressor not in (None, "vtkZLibDataCompressor"):
        raise Unsupported(f"compressor {compressor}")
    header = VTU_TYPES[root.attrib.get("header_type", "UInt32")]
    order = root.attrib.get("byte_order")
    if order not in (None, "LittleEndian", "BigEndian"):
        raise Unsupported("byte order")
    swap: Literal["<", ">"] | None = None
    if order is not None:
        swap = "<" if order == "LittleEndian" else ">"
        header = header.newbyteorder(swap)

    def data_of(da: Any) -> Array:
        dtype = VTU_TYPES[da.attrib["type"]]
        fmt = da.attrib.get("format", "ascii")
        if da.text is None:
            raise Unsupported("an empty DataArray")  # meshio fails on it
        if fmt == "ascii":
            text = da.text
            data = (
                np.empty((0,), dtype=dtype)
                if text.strip() == ""
                else np.fromstring(text, dtype=dtype, sep=" ")
            )
        elif fmt == "binary":
            if swap:
                dtype = dtype.newbyteorder(swap)
            text = da.text.strip()
            data = (_inflate if compressor else _decode)(text, header, dtype)
        else:
            raise Unsupported(f"{fmt} data")
        if "NumberOfComponents" in da.attrib:
            nc = int(da.attrib["NumberOfComponents"])
            if nc <= 0 or data.size % nc:
                raise Unsupported("components")  # meshio warns or fails
            data = data.reshape(-1, nc)
        return data

    grids = list(root)
    if len(grids) != 1 or grids[0].tag != "UnstructuredGrid":
        raise Unsupported("appended data or several grids")
    pieces = list(grids[0])
    if len(pieces) != 1 or pieces[0].tag != "Piece":
        raise Unsupported("several pieces or field data")
    piece = pieces[0]
    n_points = int(piece.attrib["NumberOfPoints"])
    n_cells = int(piece.attrib["NumberOfCells"])
    points = None
    cell_arrays: dict[str, Array] | None = None
    point_data: dict[str, Array] | None = None
    cell_data_raw: dict[str, Array] | None = None
    for child in piece:
        arrays = list(child)
        if any(da.tag != "DataArray" for da in arrays):
            raise Unsupported(f"non-DataArray in {child.tag}")
        if child.tag == "Points":
            if len(arrays) != 1 or points is not None:
                raise Unsupported("points")
            nc = int(arrays[0].attrib["NumberOfComponents"])
            points = data_of(arrays[0]).reshape(n_points, nc)
        elif child.tag == "Cells" and cell_arrays is None:
            cell_arrays = {da.attrib["Name"]: data_of(da) for da in arrays}
            if len(cell_arrays["offsets"]) != n_cells:
                raise Unsupported("offsets")
            if len(cell_arrays["types"]) != n_cells:
                raise Unsupported("types")
        elif child.tag == "PointData" and point_data is None:
            point_data = {da.attrib["Name"]: data_of(da) for da in arrays}
        elif child.tag == "CellData" and cell_data_raw is None:
            cell_data_raw = {da.attrib["Name"]: data_of(da) for da in arrays}
        else:
            raise Unsupported(f"tag {child.tag}")
    if points is None or cell_arrays is None:
        raise Unsupported("no points or no cells")
    points = np.concatenate([points])
    point_data = {k: np.concatenate([v]) for k, v in (point_data or {}).items()}
    cells, cell_data = _vtk_cells(
        cell_arrays["connectivity"].ravel(),
        cell_arrays["offsets"].ravel(),
        cell_arrays["types"].ravel(),
        cell_data_raw or {},
    )
    if any(len(v) != len(points) for v in point_data.values()):
        raise Unsupported("point data length")
    offset = np.cumsum([0])[0]  # meshio adds each piece's point offset, an int64
    blocks = [RawBlock(t, d + offset) for t, d in cells]
    return RawMesh(points, blocks, cell_data, point_data)


def _vtk_cells(
    connectivity: Array, offsets: Array, types: Array, cell_data_raw: dict[str, Array]
) -> tuple[list[tuple[str, Array]], dict[str, list[Array]]]:
    """meshio's ``vtk_cells_from_data`` for cells with a fixed node count."""
    if len(offsets) != len(types) or any(
        len(d) != len(types) for d in cell_data_raw.values()
    ):
        raise Unsupported("cell arrays of different lengths")
    breaks = np.where(types[:-1] != types[1:])[0] + 1
    starts = np.concatenate([[0], breaks])
    ends = np.concatenate([breaks, [len(types)]])
    cells = []
    cell_data: dict[str, list[Array]] = {}
    for start, end in zip(starts, ends, strict=True):
        code = int(types[start])
        if code not in VTK_CELLS:
            raise Unsupported(f"VTK cell type {code}")
        name, n = VTK_CELLS[code]
        order = np.array(_WEDGE if code == 13 else range(n), dtype=offsets.dtype)
        order -= n  # as meshio does, in the offsets' dtype (unsigned ones wrap)
        indices = np.add.outer(offsets[start:end], order)
        if indices.size and (indices.min() < 0 or indices.max() >= len(connectivity)):
            raise Unsupported("offsets out of range")
        cells.append((name, connectivity[indices]))
        for key, d in cell_data_raw.items():
            cell_data.setdefault(key, []).append(d[start:end])
    return cells, cell_data


def _decode(text: str, header: np.dtype[Any], dtype: np.dtype[Any]) -> Array:
    """meshio's ``read_uncompressed_binary``."""
    raw = base64.b64decode(text)
    nbytes = header.itemsize
    total = int(np.frombuffer(raw[:nbytes], header)[0])
    if len(raw) == nbytes:  # the header was encoded on its own (as VTK writes it)
        raw = base64.b64decode(text[len(base64.b64encode(raw)) :])
    else:
        raw = raw[nbytes:]
    if total > len(raw) or total % dtype.itemsize:
        raise Unsupported("binary array shorter than its header says")
    return np.frombuffer(raw[:total], dtype=dtype)


def _inflate(text: str, header: np.dtype[Any], dtype: np.dtype[Any]) -> Array:
    """meshio's ``read_compressed_binary`` (zlib)."""
    nbytes = header.itemsize
    head = base64.b64decode(text[: -(-nbytes // 3) * 4])[:nbytes]
    n_blocks = int(np.frombuffer(head, header)[0])
    n_chars = -(-nbytes * (3 + n_blocks) // 3) * 4
    sizes = np.frombuffer(base64.b64decode(text[:n_chars]), header)[3:]
    if len(sizes) != n_blocks:
        raise Unsupported("compressed header")
    data = base64.b64decode(text[n_chars:])
    bounds = np.concatenate([[0], np.cumsum(sizes, dtype=np.int64)])
    parts = [
        np.frombuffer(zlib.decompress(data[bounds[k] : bounds[k + 1]]), dtype=dtype)
        for k in range(n_blocks)
    ]
    if not parts:
        raise Unsupported("no compressed blocks")  # meshio's concatenate fails
    return np.concatenate(parts)


READERS: dict[str, Callable[[bytes], RawMesh]] = {
    "gmsh": read_gmsh,
    "medit": read_medit,
    "vtu": read_vtu,
}


# ------------------------------------------------------------------- writers
def _chunks(fmt: str, table: Array, rows: int = 20_000) -> Iterator[bytes]:
    """Format a 2-D table with a %-format per row, many rows per ``%`` call."""
    for i in range(0, len(table), rows):
        part = table[i : i + rows]
        yield ((fmt * len(part)) % tuple(part.ravel().tolist())).encode()


def write_gmsh22(
    path: str | Path,
    points: Array,
    cells: Sequence[tuple[str, Array]],
    cell_data: Mapping[str, Sequence[Array]],
    point_data: Mapping[str, Array],
) -> None:
    """Write Gmsh MSH 2.2 ASCII byte for byte as meshio's ``gmsh22`` writer.

    Data arrays (``$NodeData``/``$ElementData``) must hold Python floats (object
    dtype), as :func:`odt_cli.io.to_meshio` makes them: meshio writes each value
    by its ``repr``.

    Raises
    ------
    Unsupported
        Before writing anything, for what meshio would write otherwise or refuse.
    """
    points = np.asarray(points)
    if points.ndim != 2 or points.shape[1] != 3:
        raise Unsupported("points must be 3-D")
    tag_names = ("gmsh:physical", "gmsh:geometrical", "cell_tags")
    if not all(name in cell_data for name in tag_names[:2]):
        raise Unsupported("meshio fills missing tags (and warns)")
    tags = {k: v for k, v in cell_data.items() if k in tag_names}
    data = {k: v for k, v in cell_data.items() if k not in tag_names}
    node_data = {k: v for k, v in point_data.items() if k != "gmsh:dim_tags"}
    fields = [("NodeData", k, np.asarray(v)) for k, v in node_data.items()]
    fields += [
        ("ElementData", k, np.concatenate([np.asarray(b) for b in v]))
        for k, v in data.items()
    ]
    for _, _, values in fields:
        n_comp = values.shape[1] if values.ndim > 1 else 1
        if values.dtype != object or values.ndim > 2 or n_comp not in (1, 3, 9):
            raise Unsupported("data meshio writes by numpy repr or refuses")
        if not all(type(v) is float for v in values.ravel().tolist()):
            raise Unsupported("non-float data")
    blocks = []
    for k, (cell_type, block) in enumerate(cells):
        block = np.asarray(block)
        if (
            cell_type not in GMSH_CODES
            or block.ndim != 2
            or block.shape[1] != GMSH_TYPES[GMSH_CODES[cell_type]][1]
            or block.dtype.kind not in "iu"
        ):
            raise Unsupported(f"cell block {cell_type}")
        present = [tags[name][k] for name in tag_names if name in tags]
        fcd = np.concatenate([present]).astype(np.intc).T
        if len(fcd) != len(block):
            raise Unsupported("tags and cells differ in length")
        blocks.append((GMSH_CODES[cell_type], block, fcd))

    with open(path, "wb") as fh:
        fh.write(b"$MeshFormat\n2.2 0 8\n$EndMeshFormat\n")
        fh.write(f"$Nodes\n{len(points)}\n".encode())
        # ids as floats: "%d" prints them as integers, exactly below 2**53
        table = np.column_stack([np.arange(1, len(points) + 1), points])
        for chunk in _chunks("%d %.16e %.16e %.16e\n", table.astype(np.float64)):
            fh.write(chunk)
        fh.write(b"$EndNodes\n$Elements\n")
        fh.write(f"{sum(len(b) for _, b, _ in blocks)}\n".encode())
        first = 1
        for code, block, fcd in blocks:
            ntags, n_nodes = fcd.shape[1], block.shape[1]
            row = f"%d {code} {ntags} " + " ".join(["%d"] * ntags) + " "
            row += " ".join(["%d"] * n_nodes) + "\n"
            table = np.empty((len(block), 1 + ntags + n_nodes), dtype=np.int64)
            table[:, 0] = np.arange(first, first + len(block))
            table[:, 1 : 1 + ntags] = fcd
            table[:, 1 + ntags :] = block + np.array(1, dtype=block.dtype)
            for chunk in _chunks(row, table):
                fh.write(chunk)
            first += len(block)
        fh.write(b"$EndElements\n")
        for section, name, values in fields:
            n_comp = values.shape[1] if values.ndim > 1 else 1
            fh.write(
                f'${section}\n1\n"{name}"\n1\n0.0\n3\n0\n{n_comp}\n{len(values)}\n'.encode()
            )
            table = np.empty((len(values), 1 + n_comp), dtype=object)
            table[:, 0] = np.arange(1, len(values) + 1).tolist()
            table[:, 1:] = values.reshape(len(values), n_comp)
            for chunk in _chunks("%d" + " %r" * n_comp + "\n", table):
                fh.write(chunk)
            fh.write(f"$End{section}\n".encode())


def write_vtu(
    path: str | Path,
    points: Array,
    cells: Sequence[tuple[str, Array]],
    cell_data: Mapping[str, Sequence[Array]],
    point_data: Mapping[str, Array],
) -> None:
    """Write a VTK XML UnstructuredGrid with inline, uncompressed base64 arrays.

    Each array is written as VTK writes it: a base64 UInt64 byte count, then the
    base64 data.  meshio and ParaView read it; dtypes are kept (connectivity and
    offsets are Int32 when they fit, which meshio reads back as it reads its own).

    Raises
    ------
    Unsupported
        Before writing anything, for a mesh meshio would write otherwise or refuse
        (dtypes VTK has no name for, arrays of more than two dimensions, ...).
    """
    points = np.asarray(points)
    blocks = [(t, np.asarray(d)) for t, d in cells]
    if points.ndim != 2 or points.shape[1] != 3 or not blocks:
        raise Unsupported("points must be 3-D, with cells")
    for k, (cell_type, data) in enumerate(blocks):
        if (
            cell_type not in VTK_CODES
            or data.ndim != 2
            or data.shape[1] != VTK_CELLS[VTK_CODES[cell_type]][1]
            or data.dtype.kind not in "iu"
            or (len(data) == 0 and k < len(blocks) - 1)  # meshio fails on these
        ):
            raise Unsupported(f"cell block {cell_type}")
    raw_cell_data = {
        name: np.concatenate([np.asarray(b) for b in parts])
        for name, parts in cell_data.items()
    }
    arrays = [points, *point_data.values(), *raw_cell_data.values()]
    names = [*point_data, *raw_cell_data]
    for values in arrays:
        values = np.asarray(values)
        if _vtu_name(values.dtype) is None or values.ndim > 2:
            raise Unsupported(f"array of dtype {values.dtype}")
    if any(not _xml_safe(name) for name in names):
        raise Unsupported("array name")
    connectivity = np.concatenate(
        [(d[:, _WEDGE] if t == "wedge" else d).reshape(-1) for t, d in blocks]
    )
    sizes = np.concatenate([np.full(len(d), d.shape[1]) for _, d in blocks])
    offsets = np.cumsum(sizes)
    types = np.concatenate([np.full(len(d), VTK_CODES[t]) for t, d in blocks])
    fits = connectivity.size == 0 or (
        connectivity.min() >= 0 and connectivity.max() < 2**31
    )
    index_type = np.int32 if fits and offsets[-1] < 2**31 else np.int64
    n_cells = len(types)
    order = "LittleEndian" if sys.byteorder == "little" else "BigEndian"
    with open(path, "wb") as fh:
        fh.write(
            b'<?xml version="1.0"?>\n'
            b'<VTKFile type="UnstructuredGrid" version="1.0" '
            + f'byte_order="{order}" header_type="UInt64">\n'.encode()
            + b"<UnstructuredGrid>\n"
            + f'<Piece NumberOfPoints="{len(points)}" '.encode()
            + f'NumberOfCells="{n_cells}">\n'.encode()
        )
        fh.write(b"<Points>\n")
        _write_array(fh, "Points", points)
        fh.write(b"</Points>\n<Cells>\n")
        _write_array(fh, "connectivity", connectivity.astype(index_type))
        _write_array(fh, "offsets", offsets.astype(index_type))
        _write_array(fh, "types", types.astype(np.uint8))
        fh.write(b"</Cells>\n")
        for tag, group in (("PointData", point_data), ("CellData", raw_cell_data)):
            if group:
                fh.write(f"<{tag}>\n".encode())
                for name, values in group.items():
                    _write_array(fh, name, np.asarray(values))
                fh.write(f"</{tag}>\n".encode())
        fh.write(b"</Piece>\n</UnstructuredGrid>\n</VTKFile>\n")


def _vtu_name(dtype: np.dtype[Any]) -> str | None:
    """The VTK name of a numeric dtype (any byte order), ``None`` if it has none."""
    if dtype.kind not in "iuf":
        return None
    return VTU_NAMES.get(np.dtype(f"{dtype.kind}{dtype.itemsize}"))


def _xml_safe(name: str) -> bool:
    return not any(c in name for c in '<>&"') and name.isprintable()


def _write_array(fh: IO[bytes], name: str, values: Array) -> None:
    values = np.ascontiguousarray(values, dtype=values.dtype.newbyteorder("="))
    components = f' NumberOfComponents="{values.shape[1]}"' if values.ndim == 2 else ""
    fh.write(
        f'<DataArray type="{_vtu_name(values.dtype)}" Name="{name}"{components} '
        'format="binary">\n'.encode()
    )
    data = values.tobytes()
    fh.write(base64.b64encode(np.array([len(data)], dtype=np.uint64).tobytes()))
    fh.write(base64.b64encode(data))
    fh.write(b"\n</DataArray>\n")


WRITERS: dict[str, Callable[..., None]] = {
    "gmsh22": write_gmsh22,
    "vtu": write_vtu,
}
