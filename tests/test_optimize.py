"""Optimisation-based smoothing: monotone in the worst tet, never inverting."""

from __future__ import annotations

import numpy as np
import pytest

from odt_cli.engine.kernels import METRIC_IDS
from odt_cli.engine.mesh import TetMesh
from odt_cli.engine.optimize import optimize_vertices, smooth_mean_quality
from odt_cli.engine.quality import mean_ratios, min_sines, radius_ratios

from .conftest import random_cube

MEASURES = {
    "radius_ratio": radius_ratios,
    "dihedral": min_sines,
    "mean_ratio": mean_ratios,
}


@pytest.mark.parametrize("metric", sorted(MEASURES))
def test_worst_tet_optimisation_is_monotone(metric):
    mesh = TetMesh.from_arrays(*random_cube(600, seed=31))
    measure = MEASURES[metric]
    q = measure(mesh.points[mesh.tets])
    bad = q < np.quantile(q, 0.1)
    vs = np.unique(mesh.tets[bad])
    vs = vs[mesh.free_vertex_mask[vs]]
    res = optimize_vertices(mesh.points, mesh.tets, vs, metric=metric)
    tp = res.points[mesh.tets]
    assert (np.linalg.det(tp[:, 1:] - tp[:, :1]) > 0).all()
    fixed = ~mesh.free_vertex_mask
    assert np.array_equal(res.points[fixed], mesh.points[fixed])
    after = measure(tp)
    assert after.min() > q.min()  # the worst tet has a free vertex here
    assert res.moved > 0
    # tets away from the optimised vertices are untouched
    touched = np.isin(mesh.tets, vs).any(axis=1)
    assert np.array_equal(after[~touched], q[~touched])


def test_mean_smoothing_raises_total_and_keeps_floors():
    mesh = TetMesh.from_arrays(*random_cube(600, seed=32))
    q = radius_ratios(mesh.points[mesh.tets])
    s = min_sines(mesh.points[mesh.tets])
    free = np.flatnonzero(mesh.free_vertex_mask)
    res = smooth_mean_quality(
        mesh.points,
        mesh.tets,
        free,
        floor=q.min(),
        guard="dihedral",
        guard_floor=s.min(),
    )
    tp = res.points[mesh.tets]
    q2, s2 = radius_ratios(tp), min_sines(tp)
    assert q2.sum() > q.sum()
    assert q2.min() >= q.min() - 1e-12
    assert s2.min() >= s.min() - 1e-12
    assert (np.linalg.det(tp[:, 1:] - tp[:, :1]) > 0).all()


def test_kernel_metrics_match_numpy():
    from odt_cli.engine.kernels import tet_qualities

    rng = np.random.default_rng(3)
    points = rng.normal(size=(120, 3))
    tets = np.arange(120, dtype=np.int64).reshape(30, 4)
    tp = points[tets]
    sign = np.sign(np.linalg.det(tp[:, 1:] - tp[:, :1]))
    for name, measure in MEASURES.items():
        got = tet_qualities(points, tets, METRIC_IDS[name])
        assert np.allclose(got, sign * measure(tp))


def test_unknown_metric_is_refused():
    mesh = TetMesh.from_arrays(*random_cube(50, seed=1))
    with pytest.raises(ValueError, match="metric"):
        optimize_vertices(mesh.points, mesh.tets, np.array([0]), metric="nope")


def test_guarded_optimisation_keeps_the_guard_floor():
    # raise the smallest dihedral sines while the radius ratio is guarded: every
    # accepted move keeps its star's worst radius ratio >= min(old, floor), so
    # the mesh's worst cannot fall below min(its old value, floor); unguarded,
    # the same optimisation trades it away
    from odt_cli.engine.improve import ImproveOptions, improve

    mesh = TetMesh.from_arrays(*random_cube(600, seed=33))
    mesh = improve(mesh, ImproveOptions(cycles=3, polish_rounds=0)).mesh
    tp = mesh.points[mesh.tets]
    s, q = min_sines(tp), radius_ratios(tp)
    bad = s < np.quantile(s, 0.1)
    vs = np.unique(mesh.tets[bad])
    vs = vs[mesh.free_vertex_mask[vs]]
    floor = 0.45
    res = optimize_vertices(
        mesh.points,
        mesh.tets,
        vs,
        metric="dihedral",
        guard="radius_ratio",
        guard_floor=floor,
    )
    tp2 = res.points[mesh.tets]
    assert (np.linalg.det(tp2[:, 1:] - tp2[:, :1]) > 0).all()
    # the worst stars' angles rise (the very worst tet may have no free vertex)
    assert res.moved > 0
    assert min_sines(tp2)[bad].mean() > s[bad].mean()
    assert radius_ratios(tp2).min() >= min(q.min(), floor) - 1e-12
    free = optimize_vertices(mesh.points, mesh.tets, vs, metric="dihedral")
    assert radius_ratios(free.points[mesh.tets]).min() < q.min()
