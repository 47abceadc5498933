"""Make the sample meshes shipped in this folder (deterministic, numpy + scipy).

    python sample_meshes/make_samples.py

Every mesh is a Delaunay tetrahedralisation (scipy/qhull) of seeded random points,
carved to its shape, so each is of the poor "unoptimised Delaunay" quality the tool
is for: slivers, mixed tet orientation (scipy's output is stored as is).

* ``lshape_poor.msh``: an L-shaped block (non-convex), Gmsh 2.2 ASCII;
* ``two_materials.vtu``: a cube with a ball of a second material (cell data
  ``material``), VTK XML;
* ``cube_random.vtk``: random points in a cube, the paper's Figure 1 case, legacy VTK;
* ``lshape_surface.stl``: the closed boundary surface of the L-shape, for
  ``odt generate``.
"""

from __future__ import annotations

import sys
from pathlib import Path

import meshio
import numpy as np
from scipy.spatial import Delaunay

HERE = Path(__file__).resolve().parent


def _face_points(
    lo: np.ndarray, hi: np.ndarray, h: float, rng: np.random.Generator
) -> np.ndarray:
    """Points on the six faces of a box, on a jittered grid (jitter stays in-plane)."""
    pts = []
    for axis in range(3):
        others = [a for a in range(3) if a != axis]
        n0 = max(int(round((hi[others[0]] - lo[others[0]]) / h)), 1)
        n1 = max(int(round((hi[others[1]] - lo[others[1]]) / h)), 1)
        u = np.linspace(lo[others[0]], hi[others[0]], n0 + 1)
        v = np.linspace(lo[others[1]], hi[others[1]], n1 + 1)
        uu, vv = np.meshgrid(u, v, indexing="ij")
        for side in (lo[axis], hi[axis]):
            p = np.zeros((uu.size, 3))
            p[:, axis] = side
            p[:, others[0]] = uu.ravel()
            p[:, others[1]] = vv.ravel()
            pts.append(p)
    out = np.unique(np.round(np.concatenate(pts), 12), axis=0)
    # jitter along every axis where the point is strictly inside the box, so the
    # points stay on their faces and edges but no four are co-circular (a grid's
    # squares would make qhull emit flat tets)
    inside = (out > lo + 1e-9) & (out < hi - 1e-9)
    shake = rng.uniform(-0.3 * h, 0.3 * h, size=out.shape)
    return np.where(inside, out + shake, out)


def _delaunay(points: np.ndarray) -> np.ndarray:
    return Delaunay(points).simplices.astype(np.int64)


def peel_flat(
    points: np.ndarray, tets: np.ndarray, rho_min: float = 1e-3
) -> np.ndarray:
    """Peel near-flat tets off the boundary (qhull leaves them on coplanar hull faces).

    Removing a tet that has a boundary face keeps the domain (it has no volume to
    speak of) and leaves a valid mesh; repeat until none is left on the boundary.
    """
    while True:
        faces = np.sort(tets[:, [[1, 2, 3], [0, 3, 2], [0, 1, 3], [0, 2, 1]]], axis=2)
        flat = faces.reshape(-1, 3)
        _, inverse, counts = np.unique(
            flat, axis=0, return_inverse=True, return_counts=True
        )
        on_boundary = (counts[inverse.reshape(-1)] == 1).reshape(-1, 4).any(axis=1)
        p = points[tets]
        e = p[:, 1:] - p[:, :1]
        d = np.einsum("ij,ij->i", e[:, 0], np.cross(e[:, 1], e[:, 2]))
        l3 = (
            np.linalg.norm(
                p[:, [0, 0, 0, 1, 1, 2]] - p[:, [1, 2, 3, 2, 3, 3]], axis=2
            ).max(axis=1)
        ) ** 3
        bad = on_boundary & (np.abs(d) < rho_min * l3)
        if not bad.any():
            return tets
        tets = tets[~bad]


def _centroids(points: np.ndarray, tets: np.ndarray) -> np.ndarray:
    return points[tets].mean(axis=1)


def _compact(points: np.ndarray, tets: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    used = np.unique(tets)
    remap = np.full(len(points), -1, dtype=np.int64)
    remap[used] = np.arange(len(used))
    return points[used], remap[tets]


def lshape(rng: np.random.Generator, h: float = 0.1) -> tuple[np.ndarray, np.ndarray]:
    """L-shaped block [0,2]x[0,2]x[0,1] minus [1,2]x[1,2]x[0,1]."""
    boxes = [
        (np.array([0.0, 0.0, 0.0]), np.array([2.0, 1.0, 1.0])),
        (np.array([0.0, 1.0, 0.0]), np.array([1.0, 2.0, 1.0])),
    ]
    surf = np.concatenate([_face_points(lo, hi, h, rng) for lo, hi in boxes])
    # drop the points of the internal wall between the two boxes
    internal = (np.isclose(surf[:, 1], 1.0)) & (surf[:, 0] < 1.0 - 1e-9)
    internal &= (surf[:, 2] > 1e-9) & (surf[:, 2] < 1.0 - 1e-9) & (surf[:, 0] > 1e-9)
    surf = np.unique(np.round(surf[~internal], 12), axis=0)
    n_in = int(3.0 / h**3 * 0.6)
    inner = rng.uniform([0, 0, 0], [2, 2, 1], size=(4 * n_in, 3))
    keep = ~((inner[:, 0] > 1) & (inner[:, 1] > 1))
    inner = inner[keep][:n_in]
    inner = inner[
        (inner > h / 3).all(axis=1)
        & (inner < [2 - h / 3, 2 - h / 3, 1 - h / 3]).all(axis=1)
    ]
    inner = inner[~((inner[:, 0] > 1 - h / 3) & (inner[:, 1] > 1 - h / 3))]
    points = np.concatenate([surf, inner])
    tets = _delaunay(points)
    c = _centroids(points, tets)
    tets = peel_flat(points, tets[~((c[:, 0] > 1) & (c[:, 1] > 1))])
    return _compact(points, tets)


def two_materials(
    rng: np.random.Generator, h: float = 0.08
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Unit cube with a ball of radius 0.3 at its centre as material 2."""
    surf = _face_points(np.zeros(3), np.ones(3), h, rng)
    n_sphere = int(4 * np.pi * 0.3**2 / (h * h) * 1.2)
    d = rng.normal(size=(n_sphere, 3))
    sphere = 0.5 + 0.3 * d / np.linalg.norm(d, axis=1, keepdims=True)
    inner = rng.uniform(h / 3, 1 - h / 3, size=(int(1.0 / h**3 * 0.6), 3))
    r = np.linalg.norm(inner - 0.5, axis=1)
    inner = inner[np.abs(r - 0.3) > h / 3]
    points = np.concatenate([surf, sphere, inner])
    tets = peel_flat(points, _delaunay(points))
    c = _centroids(points, tets)
    material = np.where(np.linalg.norm(c - 0.5, axis=1) < 0.3, 2, 1).astype(np.int64)
    return points, tets, material


def cube_random(
    rng: np.random.Generator, n: int = 2000
) -> tuple[np.ndarray, np.ndarray]:
    """The paper's Figure 1: Delaunay of random points in a cube.

    The cube's faces carry random points at the interior's density (a hull of
    only the corners would leave every tet at the boundary a needle).
    """
    h = n ** (-1.0 / 3.0)
    surf = _face_points(np.zeros(3), np.ones(3), h, rng)
    points = np.concatenate([surf, rng.uniform(h / 3, 1 - h / 3, size=(n, 3))])
    return points, peel_flat(points, _delaunay(points))


def boundary_triangles(tets: np.ndarray) -> np.ndarray:
    """Faces used once, oriented outward when tets are positively oriented."""
    faces = tets[:, [[1, 2, 3], [0, 3, 2], [0, 1, 3], [0, 2, 1]]].reshape(-1, 3)
    key = np.sort(faces, axis=1)
    _, inverse, counts = np.unique(key, axis=0, return_inverse=True, return_counts=True)
    return faces[counts[inverse.reshape(-1)] == 1]


def _orient(points: np.ndarray, tets: np.ndarray) -> np.ndarray:
    p = points[tets]
    neg = np.linalg.det(p[:, 1:] - p[:, :1]) < 0
    out = tets.copy()
    out[neg] = out[neg][:, [0, 1, 3, 2]]
    return out


def main(out: Path = HERE) -> None:
    """Write every sample into ``out``."""
    rng = np.random.default_rng(20261214)
    pts, tets = lshape(rng)
    meshio.write(
        out / "lshape_poor.msh",
        meshio.Mesh(pts, [("tetra", tets)]),
        file_format="gmsh22",
        binary=False,
    )
    tris = boundary_triangles(_orient(pts, tets))
    used = np.unique(tris)
    remap = np.full(len(pts), -1)
    remap[used] = np.arange(len(used))
    meshio.write(
        out / "lshape_surface.stl",
        meshio.Mesh(pts[used], [("triangle", remap[tris])]),
        file_format="stl",
        binary=False,
    )
    pts, tets, material = two_materials(rng)
    meshio.write(
        out / "two_materials.vtu",
        meshio.Mesh(pts, [("tetra", tets)], cell_data={"material": [material]}),
        file_format="vtu",
    )
    pts, tets = cube_random(rng)
    meshio.write(
        out / "cube_random.vtk",
        meshio.Mesh(pts, [("tetra", tets)]),
        file_format="vtk",
        binary=False,
    )
    for f in sorted(out.glob("*.*")):
        if f.suffix != ".py":
            print(f"{f.name}: {f.stat().st_size:,} bytes", file=sys.stderr)


if __name__ == "__main__":
    main()
