"""ASCII Medit ``.mesh`` as meshio 5.3.5 reads it."""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from ._text import (
    Array,
    RawBlock,
    RawMesh,
    Unsupported,
    _Lines,
    _numbers,
    logger,
)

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
        values = _numbers(buf, dtype, start, end)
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
