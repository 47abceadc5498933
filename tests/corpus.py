"""A corpus of bad and awkward mesh files, built on demand into a folder.

``BAD`` maps a case name to ``(builder, fragment)``: ``builder(folder)`` writes the
file (or makes the folder) and returns its path, and ``fragment`` is a piece of the
``Error:`` line ``odt`` must print for it.  ``AWKWARD`` maps a case name to a
builder of a file that is valid but unusual and must be improved, not refused.

The files come in every format the robustness issue names: Gmsh 2.2 and 4.1, ASCII
and binary, VTU, legacy VTK (binary and ASCII), Medit ``.mesh`` and Abaqus ``.inp``.
Where meshio refuses to write a broken mesh, the file is written by hand.
"""

from __future__ import annotations

import os
from collections.abc import Callable
from pathlib import Path

import meshio
import numpy as np
from scipy.spatial import Delaunay

from .conftest import carved_two_region, oriented, random_cube

Builder = Callable[[Path], Path]

# meshio writer name and keyword arguments per corpus "format"
WRITERS: dict[str, tuple[str, str, dict[str, object]]] = {
    "msh22": (".msh", "gmsh22", {"binary": False}),
    "msh22b": (".msh", "gmsh22", {"binary": True}),
    "msh41": (".msh", "gmsh", {"binary": False}),
    "msh41b": (".msh", "gmsh", {"binary": True}),
    "vtu": (".vtu", "vtu", {}),
    "vtk": (".vtk", "vtk", {}),
    "vtka": (".vtk", "vtk", {"binary": False}),
    "mesh": (".mesh", "medit", {}),
    "inp": (".inp", "abaqus", {}),
}


def cube(n: int = 80, seed: int = 5) -> tuple[np.ndarray, np.ndarray]:
    """A small positively oriented Delaunay mesh of the unit cube."""
    points, tets = random_cube(n, seed)
    return points, oriented(points, tets)


def write(
    folder: Path,
    name: str,
    fmt: str,
    points: np.ndarray,
    cells: list[tuple[str, np.ndarray]],
    cell_data: dict[str, list[np.ndarray]] | None = None,
) -> Path:
    """Write a mesh with meshio in corpus format ``fmt`` (a key of ``WRITERS``)."""
    suffix, writer, kwargs = WRITERS[fmt]
    path = folder / f"{name}{suffix}"
    mesh = meshio.Mesh(points, cells, cell_data=cell_data or {})
    meshio.write(path, mesh, file_format=writer, **kwargs)
    return path


def _text(folder: Path, filename: str, text: str) -> Path:
    path = folder / filename
    path.write_text(text)
    return path


def _gmsh22_text(points: np.ndarray, tets: np.ndarray, *, base: int = 1) -> str:
    """Gmsh 2.2 ASCII, written by hand so that any index can be stored."""
    lines = ["$MeshFormat", "2.2 0 8", "$EndMeshFormat", "$Nodes", str(len(points))]
    lines += [
        f"{i + 1} {float(x)!r} {float(y)!r} {float(z)!r}"
        for i, (x, y, z) in enumerate(points)
    ]
    lines += ["$EndNodes", "$Elements", str(len(tets))]
    lines += [
        f"{i + 1} 4 2 1 1 " + " ".join(str(int(v) + base) for v in t)
        for i, t in enumerate(tets)
    ]
    lines += ["$EndElements", ""]
    return "\n".join(lines)


def _medit_text(points: np.ndarray, tets: np.ndarray, *, dim: int = 3) -> str:
    """Medit ASCII, written by hand (1-based indices, any dimension)."""
    lines = ["MeshVersionFormatted 2", f"Dimension {dim}", "Vertices", str(len(points))]
    lines += [" ".join(repr(float(c)) for c in p[:dim]) + " 0" for p in points]
    lines += ["Tetrahedra", str(len(tets))]
    lines += [" ".join(str(int(v) + 1) for v in t) + " 1" for t in tets]
    lines += ["End", ""]
    return "\n".join(lines)


# ----------------------------------------------------------------------- bad
def _missing(folder: Path) -> Path:
    return folder / "missing.msh"


def _directory(folder: Path) -> Path:
    path = folder / "folder.vtu"
    path.mkdir()
    return path


def _unreadable(folder: Path) -> Path:
    path = write(folder, "unreadable", "vtu", *_tet_cells())
    os.chmod(path, 0)
    return path


def _unknown_suffix(folder: Path) -> Path:
    path = write(folder, "mesh", "vtu", *_tet_cells())
    return path.rename(folder / "mesh.xyz")


def _tet_cells() -> tuple[np.ndarray, list[tuple[str, np.ndarray]]]:
    points, tets = cube()
    return points, [("tetra", tets)]


def _empty(suffix: str) -> Builder:
    def build(folder: Path) -> Path:
        path = folder / f"empty{suffix}"
        path.write_bytes(b"")
        return path

    return build


def _garbage(suffix: str) -> Builder:
    def build(folder: Path) -> Path:
        path = folder / f"garbage{suffix}"
        path.write_bytes(np.random.default_rng(1).bytes(3000))
        return path

    return build


def _truncated(fmt: str) -> Builder:
    def build(folder: Path) -> Path:
        path = write(folder, f"truncated_{fmt}", fmt, *_tet_cells())
        data = path.read_bytes()
        path.write_bytes(data[: len(data) // 2])
        return path

    return build


def _triangles_only(folder: Path) -> Path:
    points, tets = cube()
    tris = np.unique(np.sort(tets[:, :3], axis=1), axis=0)
    return write(folder, "triangles_only", "vtu", points, [("triangle", tris)])


def _hexahedra_only(folder: Path) -> Path:
    g = np.array([[i, j, k] for k in (0, 1) for j in (0, 1) for i in (0, 1)], float)
    hexa = np.array([[0, 1, 3, 2, 4, 5, 7, 6]])
    return write(folder, "hexahedra_only", "msh22b", g, [("hexahedron", hexa)])


def _points_only(folder: Path) -> Path:
    points, _ = cube()
    return write(folder, "points_only", "msh22", points, [])


def _points_2d_mesh(folder: Path) -> Path:
    points, tets = cube(20)
    return _text(folder, "points_2d.mesh", _medit_text(points, tets, dim=2))


def _points_2d_vtu(folder: Path) -> Path:
    points, tets = cube(20)
    path = write(folder, "points_2d", "vtu", points, [("tetra", tets)])
    # meshio pads 2-D points with zeros, so rewrite the points as two components
    xml = f"""<?xml version="1.0"?>
<VTKFile type="UnstructuredGrid" version="0.1" byte_order="LittleEndian">
<UnstructuredGrid><Piece NumberOfPoints="{len(points)}" NumberOfCells="{len(tets)}">
<Points><DataArray type="Float64" NumberOfComponents="2" format="ascii">
{" ".join(repr(float(c)) for c in points[:, :2].ravel())}
</DataArray></Points>
<Cells>
<DataArray type="Int64" Name="connectivity" format="ascii">
{" ".join(str(int(v)) for v in tets.ravel())}
</DataArray>
<DataArray type="Int64" Name="offsets" format="ascii">
{" ".join(str(4 * (i + 1)) for i in range(len(tets)))}
</DataArray>
<DataArray type="UInt8" Name="types" format="ascii">
{" ".join("10" for _ in range(len(tets)))}
</DataArray>
</Cells></Piece></UnstructuredGrid></VTKFile>
"""
    path.write_text(xml)
    return path


def _nan_vtu(folder: Path) -> Path:
    points, tets = cube()
    points[7, 2] = np.nan
    return write(folder, "nan", "vtu", points, [("tetra", tets)])


def _inf_msh(folder: Path) -> Path:
    points, tets = cube()
    points[3, 0] = np.inf
    return _text(folder, "inf.msh", _gmsh22_text(points, tets))


def _too_large(folder: Path) -> Path:
    points, tets = cube()
    return write(folder, "too_large", "vtk", points * 1e35, [("tetra", tets)])


def _too_small(folder: Path) -> Path:
    points, tets = cube()
    return write(folder, "too_small", "msh41b", points * 1e-35, [("tetra", tets)])


def _out_of_range_msh(folder: Path) -> Path:
    points, tets = cube(20)
    tets = tets.copy()
    tets[5, 2] = len(points) + 4
    return _text(folder, "out_of_range.msh", _gmsh22_text(points, tets))


def _out_of_range_mesh(folder: Path) -> Path:
    points, tets = cube(20)
    tets = tets.copy()
    tets[2, 1] = len(points)  # one past the last point, 1-based
    return _text(folder, "out_of_range.mesh", _medit_text(points, tets))


def _index_zero_mesh(folder: Path) -> Path:
    points, tets = cube(20)
    tets = tets.copy()
    tets[0, 0] = -1  # written as 0: Medit indices start at 1
    return _text(folder, "index_zero.mesh", _medit_text(points, tets))


def _repeated_vertex_vtk(folder: Path) -> Path:
    points, tets = cube()
    tets = tets.copy()
    tets[4, 3] = tets[4, 0]
    return write(folder, "repeated_vertex", "vtk", points, [("tetra", tets)])


def _duplicate_tets_vtk(folder: Path) -> Path:
    points, tets = cube()
    tets = np.vstack([tets, tets[10:12, [1, 0, 3, 2]]])  # same vertices, reordered
    return write(folder, "duplicate_tets", "vtka", points, [("tetra", tets)])


def _face_shared_by_three_inp(folder: Path) -> Path:
    points, tets = cube()
    # a third tet on a boundary face, and a fourth on an interior one
    apex = np.array([[0.5, 0.5, 2.0], [0.5, 0.5, -2.0]])
    pts = np.vstack([points, apex])
    inner = tets[0, :3]
    extra = np.array([[*inner, len(points)], [*tets[1, [0, 1, 2]], len(points) + 1]])
    return write(
        folder, "face_shared_by_3", "inp", pts, [("tetra", np.vstack([tets, extra]))]
    )


def _tetra10_only(folder: Path) -> Path:
    points, tets = cube(20)
    edges = [(0, 1), (1, 2), (0, 2), (0, 3), (1, 3), (2, 3)]  # VTK/meshio order
    mids, cells = [], []
    for t in tets:
        row = list(t)
        for a, b in edges:
            row.append(len(points) + len(mids))
            mids.append((points[t[a]] + points[t[b]]) / 2)
        cells.append(row)
    pts = np.vstack([points, mids])
    return write(folder, "tetra10_only", "msh41", pts, [("tetra10", np.array(cells))])


BAD: dict[str, tuple[Builder, str]] = {
    "missing": (_missing, "no such file"),
    "directory": (_directory, "is a directory"),
    "unreadable": (_unreadable, "cannot open"),
    "unknown_suffix": (_unknown_suffix, "use one of"),
    **{
        f"empty_{s[1:]}": (_empty(s), "empty")
        for s in (".msh", ".vtu", ".vtk", ".mesh", ".inp")
    },
    **{
        f"garbage_{s[1:]}": (_garbage(s), "not a valid")
        for s in (".msh", ".vtu", ".vtk", ".mesh", ".inp")
    },
    **{
        f"truncated_{fmt}": (_truncated(fmt), "")
        for fmt in (
            "msh22",
            "msh22b",
            "msh41",
            "msh41b",
            "vtu",
            "vtk",
            "vtka",
            "mesh",
            "inp",
        )
    },
    "triangles_only": (_triangles_only, "no tetrahedra"),
    "hexahedra_only": (_hexahedra_only, "no tetrahedra"),
    "points_only": (_points_only, "its cells: none"),
    "points_2d_mesh": (_points_2d_mesh, "3-D"),
    "points_2d_vtu": (_points_2d_vtu, "3-D"),
    "nan": (_nan_vtu, "NaN or infinite"),
    "inf": (_inf_msh, "NaN or infinite"),
    "too_large": (_too_large, "rescale"),
    "too_small": (_too_small, "rescale"),
    "out_of_range_msh": (_out_of_range_msh, "index points past"),
    "out_of_range_mesh": (_out_of_range_mesh, "point indices"),
    "index_zero_mesh": (_index_zero_mesh, "point indices"),
    "repeated_vertex": (_repeated_vertex_vtk, "repeated vertex"),
    "duplicate_tets": (_duplicate_tets_vtk, "more than once"),
    "face_shared_by_3": (_face_shared_by_three_inp, "more than two"),
    "tetra10_only": (_tetra10_only, "linear"),
}


# ------------------------------------------------------------------- awkward
def _all_negative(folder: Path) -> Path:
    points, tets = cube()
    return write(
        folder, "all_negative", "vtu", points, [("tetra", tets[:, [1, 0, 2, 3]])]
    )


def _half_negative(folder: Path) -> Path:
    points, tets = cube()
    tets = tets.copy()
    tets[::2] = tets[::2][:, [0, 1, 3, 2]]
    return write(folder, "half_negative", "msh22b", points, [("tetra", tets)])


def _unused_points(folder: Path) -> Path:
    points, tets = cube()
    extra = np.array([[5.0, 5.0, 5.0], [0.5, 0.5, 0.5], [-1.0, 2.0, 0.0]])
    # unused points first and last, so the used ones are renumbered
    pts = np.vstack([extra[:1], points, extra[1:]])
    return write(folder, "unused_points", "vtk", pts, [("tetra", tets + 1)])


def _cross(o: np.ndarray, p: np.ndarray, r: np.ndarray) -> float:
    """z of ``(p - o) x (r - o)`` in 2-D: which side of line ``o p`` ``r`` is on."""
    return float((p[0] - o[0]) * (r[1] - o[1]) - (p[1] - o[1]) * (r[0] - o[0]))


def _boundary_quads(
    points: np.ndarray, tets: np.ndarray, axis: int, side: float
) -> list[tuple[int, int, int, int]]:
    """Convex quads ``a, b, c, d`` of two boundary triangles ``abc``, ``acd``."""
    faces = np.sort(
        tets[:, [[1, 2, 3], [0, 2, 3], [0, 1, 3], [0, 1, 2]]].reshape(-1, 3), 1
    )
    uniq, counts = np.unique(faces, axis=0, return_counts=True)
    bnd = [tuple(f) for f in uniq[counts == 1] if np.allclose(points[f, axis], side)]
    others = [a for a in range(3) if a != axis]
    quads = []
    for i, f in enumerate(bnd):
        for g in bnd[i + 1 :]:
            shared = sorted(set(f) & set(g))
            if len(shared) != 2:
                continue
            a, c = shared
            (b,) = set(f) - {a, c}
            (d,) = set(g) - {a, c}
            q = points[[a, b, c, d]][:, others]
            # convex when each diagonal separates the other two corners
            if (
                _cross(q[0], q[2], q[1]) * _cross(q[0], q[2], q[3]) < 0
                and _cross(q[1], q[3], q[0]) * _cross(q[1], q[3], q[2]) < 0
            ):
                quads.append((a, b, c, d))
    return quads


def _flat_on_boundary(folder: Path) -> Path:
    """A flat tet glued onto the bottom face: its two other faces become boundary."""
    points, tets = cube()
    a, b, c, d = _boundary_quads(points, tets, 2, 0.0)[0]
    tets = np.vstack([tets, [[a, b, c, d]]])
    return write(folder, "zero_volume_boundary", "msh22", points, [("tetra", tets)])


def _flat_inside(folder: Path) -> Path:
    """A flat tet between the bottom face and a pyramid glued under it."""
    points, tets = cube()
    a, b, c, d = _boundary_quads(points, tets, 2, 0.0)[0]
    quad = points[[a, b, c, d]]
    size = np.linalg.norm(quad[0] - quad[2])
    apex = quad.mean(axis=0) - [0.0, 0.0, 0.3 * size]
    e = len(points)
    new = np.array([[a, b, c, d], [a, b, d, e], [b, c, d, e]])
    pts = np.vstack([points, apex])
    tets = oriented(pts, np.vstack([tets, new]))
    return write(folder, "zero_volume_inside", "vtu", pts, [("tetra", tets)])


def _flat_free(folder: Path) -> Path:
    """Two half-cubes glued on z = 0.5 with a flat tet whose corners are free.

    Both halves are Delaunay meshes of the same points on z = 0.5; one quad of that
    plane is split along the other diagonal in the lower half, and the flat tet on
    its four corners fills the gap, so the corners stay interior (free) vertices.
    """
    rng = np.random.default_rng(8)
    g = np.linspace(0, 1, 4)
    uu, vv = (x.ravel() for x in np.meshgrid(g, g, indexing="ij"))
    jitter = np.where((uu > 0) & (uu < 1), rng.uniform(-0.05, 0.05, uu.size), 0)
    plane = np.column_stack([uu + jitter, vv, np.full(uu.size, 0.5)])
    plane[:, 1] += np.where((vv > 0) & (vv < 1), rng.uniform(-0.05, 0.05, vv.size), 0)

    def half(z_far: float, seed: int) -> tuple[np.ndarray, np.ndarray]:
        r = np.random.default_rng(seed)
        far = plane.copy()  # the far face, jittered apart from the plane's points
        far[:, 2] = z_far
        for axis in (0, 1):
            inside = (far[:, axis] > 0) & (far[:, axis] < 1)
            far[inside, axis] = np.clip(
                far[inside, axis] + r.uniform(-0.04, 0.04, int(inside.sum())),
                0.05,
                0.95,
            )
        lo, hi = sorted((0.5, z_far))
        inner = np.column_stack(
            [r.uniform(0.1, 0.9, (25, 2)), r.uniform(lo + 0.05, hi - 0.05, 25)]
        )
        pts = np.vstack([plane, far, inner])
        tets = oriented(pts, Delaunay(pts).simplices.astype(np.int64))
        assert not (
            np.abs(np.linalg.det(pts[tets[:, 1:]] - pts[tets[:, :1]])) < 1e-12
        ).any()
        return pts, tets

    up_pts, up_tets = half(1.0, 1)
    lo_pts, lo_tets = half(0.0, 2)
    k = len(plane)
    # merge: the plane points are the first k of both halves
    pts = np.vstack([up_pts, lo_pts[k:]])
    lo = np.where(lo_tets < k, lo_tets, lo_tets - k + len(up_pts))
    interior = [
        q
        for q in _boundary_quads(pts, lo, 2, 0.5)
        if all(0 < pts[v, 0] < 1 and 0 < pts[v, 1] < 1 for v in q)
    ]
    for a, b, c, d in interior:
        # the lower tets on abc and acd must share their apex to swap the diagonal
        fa = [t for t in lo if {a, b, c} <= set(t)]
        fb = [t for t in lo if {a, c, d} <= set(t)]
        (ra,) = set(fa[0]) - {a, b, c}
        (rb,) = set(fb[0]) - {a, c, d}
        if ra == rb:
            break
    else:
        raise RuntimeError("no quad with a common apex; change the seeds")
    keep = [t for t in lo if not ({a, b, c} <= set(t) or {a, c, d} <= set(t))]
    new = np.array([[a, b, d, ra], [b, c, d, ra], [a, b, c, d]])
    tets = oriented(pts, np.vstack([up_tets, keep, new]))
    return write(folder, "zero_volume_free", "mesh", pts, [("tetra", tets)])


def _no_free_vertex(folder: Path) -> Path:
    g = np.array([[i, j, k] for k in (0, 1) for j in (0, 1) for i in (0, 1)], float)
    # Kuhn's six tets around the main diagonal 0-7: every vertex is a corner
    paths = [(1, 3), (2, 3), (2, 6), (4, 6), (4, 5), (1, 5)]
    tets = np.array([[0, p, q, 7] for p, q in paths])
    return write(folder, "no_free_vertex", "vtka", g, [("tetra", oriented(g, tets))])


def _huge(folder: Path) -> Path:
    points, tets = cube(150, seed=9)
    return write(folder, "huge", "vtu", points * 1e6 + 1e8, [("tetra", tets)])


def _tiny(folder: Path) -> Path:
    points, tets = cube(150, seed=9)
    return write(folder, "tiny", "msh41", points * 1e-6, [("tetra", tets)])


def _single_tet(folder: Path) -> Path:
    pts = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]], float)
    return write(
        folder, "single_tet", "inp", pts, [("tetra", np.array([[0, 1, 2, 3]]))]
    )


def _embedded_two_regions(folder: Path) -> Path:
    mesh = carved_two_region(300, seed=7)
    tets, regions = np.asarray(mesh.tets), np.asarray(mesh.regions)
    nb = mesh.neighbors
    t, k = np.nonzero(nb >= 0)
    local = np.array([[1, 2, 3], [0, 2, 3], [0, 1, 3], [0, 1, 2]])  # face k omits k
    faces = np.sort(np.take_along_axis(tets[t], local[k], axis=1), axis=1)
    interface = regions[t] != regions[nb[t, k]]
    inside = np.unique(faces[~interface], axis=0)[::40]  # a few inner faces
    tris = np.vstack([np.unique(faces[interface], axis=0), inside])
    return write(
        folder,
        "embedded_two_regions",
        "mesh",
        np.asarray(mesh.points),
        [("tetra", tets), ("triangle", tris)],
        {"medit:ref": [regions + 1, np.full(len(tris), 7)]},
    )


def _msh41_binary(folder: Path) -> Path:
    points, tets = cube(120, seed=4)
    return write(folder, "msh41_binary", "msh41b", points, [("tetra", tets)])


AWKWARD: dict[str, Builder] = {
    "all_negative": _all_negative,
    "half_negative": _half_negative,
    "unused_points": _unused_points,
    "zero_volume_boundary": _flat_on_boundary,
    "zero_volume_inside": _flat_inside,
    "zero_volume_free": _flat_free,
    "no_free_vertex": _no_free_vertex,
    "huge": _huge,
    "tiny": _tiny,
    "single_tet": _single_tet,
    "embedded_two_regions": _embedded_two_regions,
    "msh41_binary": _msh41_binary,
}


def build_corpus(folder: Path) -> dict[str, Path]:
    """Write every case of ``BAD`` and ``AWKWARD`` into ``folder``; return the paths."""
    out = {}
    for name, (builder, _) in BAD.items():
        sub = folder / "bad" / name
        sub.mkdir(parents=True)
        out[name] = builder(sub)
    for name, builder in AWKWARD.items():
        sub = folder / "awkward" / name
        sub.mkdir(parents=True)
        out[name] = builder(sub)
    return out
