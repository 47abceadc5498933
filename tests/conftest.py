"""Shared fixtures: small hand-made meshes with known properties."""

from __future__ import annotations

import os
from collections.abc import Mapping
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial import Delaunay

from odt_cli.engine.mesh import TetMesh

ROOT = Path(__file__).resolve().parents[1]
SAMPLES = ROOT / "sample_meshes"


def shared_folder(environ: Mapping[str, str] = os.environ) -> Path:
    """The folder of the real-world meshes (see their SOURCES.md).

    ``ODT_SHARED_MESHES`` when it is set, else ``../shared/meshes`` beside the
    checkout; tests that need a mesh missing there skip.
    """
    folder = environ.get("ODT_SHARED_MESHES", "").strip()
    return Path(folder).expanduser() if folder else ROOT.parent / "shared" / "meshes"


SHARED = shared_folder()


@pytest.fixture
def regular_tet() -> np.ndarray:
    """(1, 4, 3) regular tet of edge 2*sqrt(2) (alternate cube corners)."""
    return np.array([[[1, 1, 1], [1, -1, -1], [-1, 1, -1], [-1, -1, 1]]], dtype=float)


def oriented(points: np.ndarray, tets: np.ndarray) -> np.ndarray:
    """Return ``tets`` re-ordered to positive volume (independent of the engine)."""
    p = points[tets]
    neg = np.linalg.det(p[:, 1:] - p[:, :1]) < 0
    out = tets.astype(np.int64).copy()
    out[neg] = out[neg][:, [0, 1, 3, 2]]
    return out


def random_cube(n: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """Delaunay of ``n`` seeded random points in the unit cube, as scipy stores it.

    The corners and a jittered grid on every face (in-plane jitter, so the faces
    stay flat but no four points are co-circular) make a boundary as fine as the
    interior; scipy's tets come in mixed orientation.
    """
    rng = np.random.default_rng(seed)
    k = max(int(round(n ** (1.0 / 3.0))), 2)
    g = np.linspace(0.0, 1.0, k + 1)
    uu, vv = np.meshgrid(g, g, indexing="ij")
    faces = []
    for axis in range(3):
        for side in (0.0, 1.0):
            p = np.zeros((uu.size, 3))
            others = [a for a in range(3) if a != axis]
            p[:, axis] = side
            p[:, others[0]] = uu.ravel()
            p[:, others[1]] = vv.ravel()
            faces.append(p)
    surf = np.unique(np.concatenate(faces), axis=0)
    inside = (surf > 1e-9) & (surf < 1 - 1e-9)
    surf = np.where(inside, surf + rng.uniform(-0.25 / k, 0.25 / k, surf.shape), surf)
    inner = rng.uniform(0.3 / k, 1 - 0.3 / k, size=(n, 3))
    points = np.concatenate([surf, inner])
    return points, Delaunay(points).simplices.astype(np.int64)


@pytest.fixture
def cube_mesh() -> TetMesh:
    """Delaunay of 300 random points in the unit cube plus its corners."""
    points, tets = random_cube(300, seed=1)
    return TetMesh.from_arrays(points, tets)


def carved_two_region(n: int = 600, seed: int = 3) -> TetMesh:
    """A non-convex (one octant carved away), two-material mesh."""
    points, tets = random_cube(n, seed)
    c = points[tets].mean(axis=1)
    keep = ~((c > 0.5).all(axis=1))
    tets = tets[keep]
    region = np.where(c[keep, 0] < 0.5, 1, 2)
    return TetMesh.from_arrays(
        points, tets, regions=region, cell_data={"material": region}
    )


@pytest.fixture
def two_region_mesh() -> TetMesh:
    """See :func:`carved_two_region`."""
    return carved_two_region()


def shared_mesh(name: str) -> Path:
    """Path of a mesh in ``SHARED``, skipping the test when it is absent."""
    path = SHARED / name
    if not path.exists():
        pytest.skip(f"{path} not present (set ODT_SHARED_MESHES to its folder)")
    return path
