"""The dihedral-angle window: no figure of the report made worse than the input's.

Every move and flip kernel takes a window ``(lo, hi)`` of dihedral angles
(csrc/angle_window.hpp); ``improve`` reruns with the input's range as the window
when a free run widens it (``keep_angles``).  The angles are checked here with
numpy's :func:`quality.dihedral_angles`, independent of the kernels.
"""

from __future__ import annotations

import json

import numpy as np
import pytest
from click.testing import CliRunner

from odt_cli.cli import main
from odt_cli.engine.improve import ImproveOptions, improve
from odt_cli.engine.kernels import window_excess
from odt_cli.engine.mesh import TetMesh
from odt_cli.engine.odt import smooth_odt
from odt_cli.engine.optimize import optimize_vertices, smooth_mean_quality
from odt_cli.engine.quality import dihedral_angles
from odt_cli.engine.retriangulate import flip_to_delaunay, flip_to_quality
from odt_cli.io import read_mesh, write_mesh

from .conftest import random_cube, shared_mesh


def angle_range(points: np.ndarray, tets: np.ndarray) -> tuple[float, float]:
    a = dihedral_angles(points[tets])
    return float(a.min()), float(a.max())


def test_window_excess_is_the_sine_of_the_distance_to_the_window() -> None:
    rng = np.random.default_rng(4)
    points = rng.random((300, 3))
    tets = np.array([rng.choice(300, 4, replace=False) for _ in range(3000)])
    angles = dihedral_angles(points[tets])
    for lo, hi in [(0.3, 2.5), (0.6, 1.9), (0.0, 1.8), (0.2, np.pi)]:
        excess = window_excess(points, tets, (lo, hi))
        inside = (angles.min(axis=1) >= lo) & (angles.max(axis=1) <= hi)
        np.testing.assert_array_equal(excess <= 0, inside)
        # how far outside (or inside, negative), as the sine of that angle
        d = np.maximum(lo - angles.min(axis=1), angles.max(axis=1) - hi)
        near = np.abs(d) < 1.5
        np.testing.assert_allclose(excess[near], np.sin(d[near]), atol=1e-12)


def test_a_flat_tet_is_outside_every_window() -> None:
    points = np.array([[0.0, 0, 0], [1, 0, 0], [2, 0, 0], [0, 1, 0]])
    excess = window_excess(points, np.array([[0, 1, 2, 3]]), (0.01, 3.1))
    assert excess[0] == 4.0
    assert window_excess(points, np.array([[0, 1, 2, 3]]), None)[0] == -np.inf


@pytest.fixture(scope="module")
def polished() -> TetMesh:
    """A random cube after three free cycles: dihedral angles 28-135 degrees,
    which every kernel below widens when it is not held."""
    points, tets = random_cube(400, seed=2)
    mesh = TetMesh.from_arrays(points, tets)
    return improve(mesh, ImproveOptions(cycles=3, keep_angles=False)).mesh


def _moves(m: TetMesh, kernel, **kw):
    return kernel(
        m.points, m.tets, np.flatnonzero(m.free_vertex_mask), **kw
    ).points, m.tets


def _flips(m: TetMesh, kernel, **kw):
    return m.points, kernel(m.points, m.tets, m.locked_faces, **kw).tets


def _sweep(m: TetMesh, **kw):
    return smooth_odt(m.points, m.tets, m.free_vertex_mask, **kw).points, m.tets


# name -> (mesh, window) -> (points, tets) after the kernel
KERNELS = {
    "odt sweep": lambda m, w: _sweep(m, angles=w),
    "odt jacobi": lambda m, w: _sweep(m, mode="jacobi", angles=w),
    "delaunay flips": lambda m, w: _flips(m, flip_to_delaunay, angles=w),
    "quality flips (min)": lambda m, w: _flips(m, flip_to_quality, angles=w),
    "quality flips (sum)": lambda m, w: _flips(
        m, flip_to_quality, objective="sum", angles=w
    ),
    "optimisation": lambda m, w: _moves(m, optimize_vertices, angles=w),
    "optimisation (mean ratio)": lambda m, w: _moves(
        m, optimize_vertices, metric="mean_ratio", angles=w
    ),
    "polish (radius ratio)": lambda m, w: _moves(m, smooth_mean_quality, angles=w),
    "polish (mean ratio)": lambda m, w: _moves(
        m, smooth_mean_quality, metric="mean_ratio", guard="radius_ratio", angles=w
    ),
}


@pytest.mark.parametrize("name", list(KERNELS))
def test_every_kernel_keeps_the_window(polished: TetMesh, name: str) -> None:
    run = KERNELS[name]
    lo, hi = angle_range(polished.points, polished.tets)
    free_lo, free_hi = angle_range(*run(polished, None))
    # free, the kernel widens the range: the window below has something to hold
    assert free_lo < lo or free_hi > hi
    held_lo, held_hi = angle_range(*run(polished, (lo, hi)))
    assert lo <= held_lo and held_hi <= hi


@pytest.fixture(scope="module")
def stretched(polished: TetMesh) -> TetMesh:
    """``polished`` squashed to 0.3 of its height: a free run ends with a smaller
    smallest dihedral angle than this input's (8.6 against 9.4 degrees)."""
    return TetMesh.from_arrays(polished.points * [1.0, 1.0, 0.3], polished.tets)


def test_improve_reruns_with_the_input_range_kept(stretched: TetMesh) -> None:
    free = improve(stretched, ImproveOptions(keep_angles=False))
    assert free.after.dihedral_min_deg < free.before.dihedral_min_deg
    assert "angles" not in free.notes
    kept = improve(stretched, ImproveOptions())
    b, a = kept.before, kept.after
    assert a.dihedral_min_deg >= b.dihedral_min_deg
    assert a.dihedral_max_deg <= b.dihedral_max_deg
    assert a.radius_ratio_min >= b.radius_ratio_min
    # the figures of the report against numpy's, not the engine's own
    lo, hi = angle_range(kept.mesh.points, kept.mesh.tets)
    assert np.degrees(lo) >= b.dihedral_min_deg - 1e-9
    assert np.degrees(hi) <= b.dihedral_max_deg + 1e-9
    assert "--free-angles" in kept.notes["angles"]
    assert "rerun" in kept.stop_reason
    # the vertex count, the boundary and the volume are kept as by any run
    assert kept.mesh.n_points == stretched.n_points
    assert _volume(kept.mesh) == pytest.approx(_volume(stretched), rel=1e-9)


def _volume(m: TetMesh) -> float:
    p = m.points[m.tets]
    return float(np.abs(np.linalg.det(p[:, 1:] - p[:, :1])).sum() / 6.0)


def test_the_window_is_off_without_the_quality_phase(stretched: TetMesh) -> None:
    paper = improve(stretched, ImproveOptions(quality_phase=False))
    assert "angles" not in paper.notes
    assert "rerun" not in paper.stop_reason


def test_cli_free_angles_releases_them(stretched: TetMesh, tmp_path) -> None:
    src = tmp_path / "in.vtu"
    write_mesh(stretched, src)
    runner = CliRunner()
    reports = {}
    for flag in ("--keep-angles", "--free-angles"):
        out = tmp_path / f"out{flag}.vtu"
        res = runner.invoke(
            main, ["improve", str(src), str(out), flag, "--json", "-", "-q"]
        )
        assert res.exit_code == 0, res.output
        reports[flag] = json.loads(res.stdout)
        after = read_mesh(out)
        reports[flag]["range"] = np.degrees(angle_range(after.points, after.tets))
    lo = reports["--keep-angles"]["input"]["dihedral_deg"]["min"]
    assert reports["--keep-angles"]["range"][0] >= lo - 1e-9
    assert reports["--free-angles"]["range"][0] < lo
    # the JSON says why the run took longer, and --free-angles has no such note
    assert "--free-angles" in reports["--keep-angles"]["notes"]["angles"]
    assert reports["--free-angles"]["notes"] == {}
    # the progress lines (not a terminal) say why the cycles start again, and the
    # closing lines name the option
    res = runner.invoke(main, ["improve", str(src), str(tmp_path / "v.vtu")])
    assert res.exit_code == 0, res.output
    assert "running again with it kept" in res.stderr
    assert "--free-angles releases them" in res.stderr


@pytest.mark.parametrize(
    "name", ["cylinder_plate_gmsh.vtk", "dinosaur_polyfem.msh", "knight_igl.mesh"]
)
def test_real_meshes_keep_their_dihedral_range(name: str) -> None:
    mesh = read_mesh(shared_mesh(name))
    res = improve(mesh)
    b, a = res.before, res.after
    assert a.dihedral_min_deg >= b.dihedral_min_deg
    assert a.dihedral_max_deg <= b.dihedral_max_deg
    assert a.radius_ratio_min >= b.radius_ratio_min
