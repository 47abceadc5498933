"""Gmsh MSH 2.2 and 4.1 (ASCII and binary) as meshio 5.3.5 reads them, and MSH 2.2
ASCII written byte for byte as meshio writes it."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np
import numpy.typing as npt

from ._text import (
    Array,
    RawBlock,
    RawMesh,
    Unsupported,
    _float_rows,
    _int_rows,
    _ints,
    _Lines,
    _newlines,
    _numbers,
)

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

    def _block(self, name: str, dtype: npt.DTypeLike) -> Array:
        """The numbers of the ASCII text from here to the ``$End<name>`` line."""
        start = self.lines.pos
        return _numbers(self.lines.buf, dtype, start, self.lines.skip_to_end(name))

    def _nodes2(self) -> None:
        lines = self.lines
        n = int(lines.text())
        if n <= 0:
            raise Unsupported("no nodes")
        if self.is_ascii:
            values = self._block("Nodes", np.float64)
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
            stop = lines.skip_to_end("Elements")
            if _newlines(lines.buf, start, stop) != total:  # one element a line
                raise Unsupported("one element per line expected")  # as meshio
            values = _numbers(lines.buf, np.int64, start, stop)
            # one pass over all the numbers spares a range check per column
            # (strided, 3x slower) before the int32 casts below
            fits_int32 = _fits_int32(values)
            for code, ntags, rows in _element_runs(values, total):
                runs.append((code, ntags, rows[:, 3 : 3 + ntags], rows[:, 3 + ntags :]))
        else:
            fits_int32 = True  # read as intc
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
        # nodes numbered 1..n in order (as Gmsh writes them): remap[i] is i
        identity = np.array_equal(point_tags, np.arange(len(point_tags)))
        for code, tag_parts, node_parts in merged:
            tags = np.vstack(tag_parts) if len(tag_parts) > 1 else tag_parts[0]
            nodes = np.vstack(node_parts) if len(node_parts) > 1 else node_parts[0]
            nodes = _int32(nodes, checked=fits_int32)  # a new array
            lo, hi = (int(nodes.min()), int(nodes.max())) if nodes.size else (1, 0)
            if hi - 1 >= len(remap):
                raise Unsupported("node index past the last node")  # IndexError
            nodes -= 1
            if not (identity and lo >= 1):  # (a node 0 is remap[-1], as meshio's)
                nodes = remap[nodes]  # else remap[i] is i: no gather
            self.blocks.append((GMSH_TYPES[code][0], nodes))
            for k in range(tags.shape[1]):
                self.tags.setdefault(_GMSH_TAGS[k], []).append(
                    _int32(tags[:, k], checked=fits_int32)  # intc is int32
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
            values = self._block(name, np.float64)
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
        tokens = self._block(name, np.int64 if ints else np.float64)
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


def _int32(values: Array, *, checked: bool = False) -> Array:
    """Cast to int32 as meshio's ``np.array(..., dtype="i")`` (it fails on overflow),
    always into a new array; ``checked``: the values are known to fit."""
    if not checked and not _fits_int32(values):
        raise Unsupported("integer out of int32 range")
    return values.astype(np.int32)


def _fits_int32(values: Array) -> bool:
    info = np.iinfo(np.int32)
    return not values.size or (values.min() >= info.min and values.max() <= info.max)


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
        for chunk in _float_rows(points.astype(np.float64, copy=False), repr_=False):
            fh.write(chunk)
        fh.write(b"$EndNodes\n$Elements\n")
        fh.write(f"{sum(len(b) for _, b, _ in blocks)}\n".encode())
        first = 1
        for code, block, fcd in blocks:
            ntags, n_nodes = fcd.shape[1], block.shape[1]
            # meshio's row: f"%d {code} {ntags} " + tags + " " + nodes, with
            # the type and tag count as columns of their own
            row = "%d %d %d " + " ".join(["%d"] * ntags) + " "
            row += " ".join(["%d"] * n_nodes) + "\n"
            table = np.empty((len(block), 3 + ntags + n_nodes), dtype=np.int64)
            table[:, 0] = np.arange(first, first + len(block))
            table[:, 1] = code
            table[:, 2] = ntags
            table[:, 3 : 3 + ntags] = fcd
            table[:, 3 + ntags :] = block + np.array(1, dtype=block.dtype)
            for chunk in _int_rows(row, table):
                fh.write(chunk)
            first += len(block)
        fh.write(b"$EndElements\n")
        for section, name, values in fields:
            n_comp = values.shape[1] if values.ndim > 1 else 1
            fh.write(
                f'${section}\n1\n"{name}"\n1\n0.0\n3\n0\n{n_comp}\n{len(values)}\n'.encode()
            )
            # Python floats (checked above): float64 holds each exactly
            floats = values.reshape(len(values), n_comp).astype(np.float64)
            for chunk in _float_rows(floats, repr_=True):
                fh.write(chunk)
            fh.write(f"$End{section}\n".encode())
