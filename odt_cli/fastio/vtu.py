"""VTK XML ``.vtu`` (inline ASCII or base64, zlib-compressed or not) as meshio
5.3.5 reads it, and written with uncompressed inline base64 arrays."""

from __future__ import annotations

import base64
import os
import sys
import zlib
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import IO, Any, Literal

import numpy as np

from ._b64 import b64decode, matches_b64, write_b64
from ._text import (
    Array,
    RawBlock,
    RawMesh,
    Unsupported,
)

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
    raw = b64decode(text)
    nbytes = header.itemsize
    total = int(np.frombuffer(raw[:nbytes], header)[0])
    if len(raw) == nbytes:  # the header was encoded on its own (as VTK writes it)
        raw = b64decode(text[len(base64.b64encode(raw)) :])
    else:
        raw = raw[nbytes:]
    if total > len(raw) or total % dtype.itemsize:
        raise Unsupported("binary array shorter than its header says")
    return np.frombuffer(raw[:total], dtype=dtype)


def _inflate(text: str, header: np.dtype[Any], dtype: np.dtype[Any]) -> Array:
    """meshio's ``read_compressed_binary`` (zlib)."""
    nbytes = header.itemsize
    head = b64decode(text[: -(-nbytes // 3) * 4])[:nbytes]
    n_blocks = int(np.frombuffer(head, header)[0])
    n_chars = -(-nbytes * (3 + n_blocks) // 3) * 4
    sizes = np.frombuffer(b64decode(text[:n_chars]), header)[3:]
    if len(sizes) != n_blocks:
        raise Unsupported("compressed header")
    data = b64decode(text[n_chars:])
    bounds = np.concatenate([[0], np.cumsum(sizes, dtype=np.int64)])
    parts = [
        np.frombuffer(zlib.decompress(data[bounds[k] : bounds[k + 1]]), dtype=dtype)
        for k in range(n_blocks)
    ]
    if not parts:
        raise Unsupported("no compressed blocks")  # meshio's concatenate fails
    return np.concatenate(parts)


def write_vtu(
    path: str | Path,
    points: Array,
    cells: Sequence[tuple[str, Array]],
    cell_data: Mapping[str, Sequence[Array]],
    point_data: Mapping[str, Array],
) -> VtuWritten:
    """Write a VTK XML UnstructuredGrid with inline, uncompressed base64 arrays.

    Each array is written as VTK writes it: a base64 UInt64 byte count, then the
    base64 data.  meshio and ParaView read it; dtypes are kept (connectivity and
    offsets are Int32 when they fit, which meshio reads back as it reads its own).

    Returns
    -------
    written : VtuWritten
        What went into the file, to check it against (:meth:`VtuWritten.check`).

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
    fits = (
        all(d.size == 0 or (d.min() >= 0 and d.max() < 2**31) for _, d in blocks)
        and sum(d.size for _, d in blocks) < 2**31
    )
    index_type = np.dtype(np.int32 if fits else np.int64)
    # one cast, straight into the joined array (no int64 copy on the way)
    connectivity = np.empty(sum(d.size for _, d in blocks), dtype=index_type)
    at = 0
    for t, d in blocks:
        connectivity[at : at + d.size] = (d[:, _WEDGE] if t == "wedge" else d).ravel()
        at += d.size
    sizes = np.concatenate([np.full(len(d), d.shape[1], index_type) for _, d in blocks])
    offsets = np.cumsum(sizes, dtype=index_type)
    types = np.concatenate([np.full(len(d), VTK_CODES[t], np.uint8) for t, d in blocks])
    order = "LittleEndian" if sys.byteorder == "little" else "BigEndian"
    out = _VtuOut(len(points), len(types))
    with open(path, "wb") as fh:
        out.text(
            fh,
            '<?xml version="1.0"?>\n'
            '<VTKFile type="UnstructuredGrid" version="1.0" '
            f'byte_order="{order}" header_type="UInt64">\n'
            "<UnstructuredGrid>\n"
            f'<Piece NumberOfPoints="{len(points)}" NumberOfCells="{len(types)}">\n'
            "<Points>\n",
        )
        out.array(fh, "Points", points)
        out.text(fh, "</Points>\n<Cells>\n")
        out.array(fh, "connectivity", connectivity)
        out.array(fh, "offsets", offsets)
        out.array(fh, "types", types)
        out.text(fh, "</Cells>\n")
        for tag, group in (("PointData", point_data), ("CellData", raw_cell_data)):
            if group:
                out.text(fh, f"<{tag}>\n")
                for name, values in group.items():
                    out.array(fh, name, np.asarray(values))
                out.text(fh, f"</{tag}>\n")
        out.text(fh, "</Piece>\n</UnstructuredGrid>\n</VTKFile>\n")
    return out.written(types)


@dataclass
class _Payload:
    """One array's base64 text in the file: the byte count, then the data."""

    name: str
    values: Array  # C-contiguous, native byte order: what was encoded
    start: int  # where the count's text starts
    split: int  # where the data's text starts
    stop: int


@dataclass
class VtuWritten:
    """What :func:`write_vtu` put in a file, and the check that the file holds it.

    Reading the whole file back (ElementTree, then base64 into new arrays) cost
    more than writing it (1M tets: 0.35 s); :meth:`check` gets the same
    assurance from the same bytes at a tenth of the cost.  It reads the file
    from disk and

    * parses everything but the base64 text with a real XML parser, and finds
      the one grid, its counts, and each DataArray's name, type and components
      where they must be;
    * decodes the text of each array, which must be exactly the padded
      encoding of the array the writer was given (the byte count first), with
      nothing before or after;
    * requires the file to be as long as what was written.

    A truncated, padded or altered file fails one of these; a file that passes
    reads back (by meshio or :func:`read_vtu`) to exactly these arrays.
    """

    size: int
    n_points: int
    n_cells: int
    payloads: list[_Payload]
    types: Array  # the VTK cell type of each cell, as written

    def check(self, path: str | Path) -> dict[str, int]:
        """Check the file at ``path``; return the count of cells of each type.

        Raises
        ------
        ValueError
            Saying what differs from what was written.
        """
        from xml.etree import ElementTree as ET

        with open(path, "rb") as fh:
            size = os.fstat(fh.fileno()).st_size
            if size != self.size:
                raise ValueError(f"{size} bytes on disk, {self.size} written")
            parser = ET.XMLParser()
            at = 0
            try:
                for p in [*self.payloads, None]:
                    stop = p.start if p is not None else size
                    fh.seek(at)
                    parser.feed(fh.read(stop - at))
                    at = p.stop if p is not None else size
                root = parser.close()
            except ET.ParseError as err:  # a SyntaxError
                raise ValueError(f"it is not well-formed XML ({err})") from None
            self._check_tree(root)
            for p in self.payloads:
                count = np.array([p.values.nbytes], dtype=np.uint64)
                if not (
                    matches_b64(fh, p.start, p.split, count)
                    and matches_b64(fh, p.split, p.stop, p.values)
                ):
                    raise ValueError(
                        f"the {p.name} array differs from what was written"
                    )
        counts = np.bincount(self.types, minlength=256)
        present = np.flatnonzero(counts).tolist()
        return {VTK_CELLS[c][0]: int(counts[c]) for c in present}

    def _check_tree(self, root: Any) -> None:
        grids = list(root)
        pieces = list(grids[0]) if len(grids) == 1 else []
        if (
            root.tag != "VTKFile"
            or root.attrib.get("type") != "UnstructuredGrid"
            or root.attrib.get("header_type") != "UInt64"
            or len(pieces) != 1
            or pieces[0].attrib.get("NumberOfPoints") != str(self.n_points)
            or pieces[0].attrib.get("NumberOfCells") != str(self.n_cells)
        ):
            raise ValueError("its grid is not the one written")
        arrays = list(root.iter("DataArray"))
        if len(arrays) != len(self.payloads):
            raise ValueError(f"{len(arrays)} arrays, {len(self.payloads)} written")
        for da, p in zip(arrays, self.payloads, strict=True):
            components = str(p.values.shape[1]) if p.values.ndim == 2 else None
            if (
                da.attrib.get("Name") != p.name
                or da.attrib.get("type") != _vtu_name(p.values.dtype)
                or da.attrib.get("format") != "binary"
                or da.attrib.get("NumberOfComponents") != components
                or (da.text or "").strip()
                or len(da)
            ):
                raise ValueError(f"the {p.name} array is not the one written")


class _VtuOut:
    """Writes a .vtu piece by piece, noting where each array's text lies."""

    def __init__(self, n_points: int, n_cells: int) -> None:
        self.n_points, self.n_cells = n_points, n_cells
        self.pos = 0
        self.payloads: list[_Payload] = []

    def text(self, fh: IO[bytes], text: str) -> None:
        self.pos += fh.write(text.encode())

    def array(self, fh: IO[bytes], name: str, values: Array) -> None:
        values = np.ascontiguousarray(values, dtype=values.dtype.newbyteorder("="))
        components = (
            f' NumberOfComponents="{values.shape[1]}"' if values.ndim == 2 else ""
        )
        self.text(
            fh,
            f'<DataArray type="{_vtu_name(values.dtype)}" Name="{name}"{components} '
            'format="binary">\n',
        )
        start = self.pos
        self.pos += write_b64(fh, np.array([values.nbytes], dtype=np.uint64))
        split = self.pos
        self.pos += write_b64(fh, values)
        self.payloads.append(_Payload(name, values, start, split, self.pos))
        self.text(fh, "\n</DataArray>\n")

    def written(self, types: Array) -> VtuWritten:
        return VtuWritten(self.pos, self.n_points, self.n_cells, self.payloads, types)


def _vtu_name(dtype: np.dtype[Any]) -> str | None:
    """The VTK name of a numeric dtype (any byte order), ``None`` if it has none."""
    if dtype.kind not in "iuf":
        return None
    return VTU_NAMES.get(np.dtype(f"{dtype.kind}{dtype.itemsize}"))


def _xml_safe(name: str) -> bool:
    return not any(c in name for c in '<>&"') and name.isprintable()
