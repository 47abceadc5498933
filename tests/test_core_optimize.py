"""The C++ optimisation and polish kernels (csrc/optimize.cpp, csrc/polish.cpp).

Every property is checked with the numpy measures of ``quality`` (signed by the
orientation), independently of the kernels' own arithmetic.
"""

from __future__ import annotations

import numpy as np
import pytest

from odt_cli.engine import core
from odt_cli.engine.boundary import slide_constraints
from odt_cli.engine.mesh import TetMesh
from odt_cli.engine.optimize import (
    SlideConstraints,
    _slide_arrays,
    optimize_vertices,
    smooth_mean_quality,
)
from odt_cli.engine.quality import mean_ratios, min_sines, radius_ratios
from odt_cli.engine.topology import color_class_arrays, vertex_tets

from .conftest import random_cube

METRICS = ("radius_ratio", "dihedral", "mean_ratio", "combined")
# (metric, guard) of the two polish kernels: polish_rho, then polish_mean
POLISH_CASES = (("radius_ratio", "dihedral"), ("mean_ratio", "radius_ratio"))


def signed_quality(tet_points: np.ndarray, metric: str) -> np.ndarray:
    """Quality of each tet by the numpy measures, negative when inverted."""
    sign = np.sign(np.linalg.det(tet_points[:, 1:] - tet_points[:, :1]))
    if metric == "combined":
        return sign * np.minimum(min_sines(tet_points), radius_ratios(tet_points))
    measure = {
        "radius_ratio": radius_ratios,
        "dihedral": min_sines,
        "mean_ratio": mean_ratios,
    }[metric]
    return sign * measure(tet_points)


def independent_set(tets: np.ndarray, candidates: np.ndarray) -> np.ndarray:
    """Greedily, candidates no two of which share a tet (so every star is moved
    by its own vertex only)."""
    claimed = np.zeros(len(tets), dtype=bool)
    star = [[] for _ in range(int(tets.max()) + 1)]
    for t, row in enumerate(tets):
        for v in row:
            star[v].append(t)
    out = []
    for v in candidates:
        if not claimed[star[v]].any():
            claimed[star[v]] = True
            out.append(v)
    return np.array(out, dtype=np.int64)


def star_figures(
    points: np.ndarray, tets: np.ndarray, v: int, metric: str
) -> tuple[float, float]:
    """Minimum and total quality of the tets around ``v``."""
    q = signed_quality(points[tets[(tets == v).any(axis=1)]], metric)
    return q.min(), q.sum()


@pytest.fixture(scope="module")
def cube() -> TetMesh:
    return TetMesh.from_arrays(*random_cube(800, seed=7))


def worst_vertices(mesh: TetMesh, metric: str, fraction: float = 0.1) -> np.ndarray:
    q = signed_quality(mesh.points[mesh.tets], metric)
    vs = np.unique(mesh.tets[q < np.quantile(q, fraction)])
    return vs[mesh.free_vertex_mask[vs]]


@pytest.mark.parametrize("metric", METRICS)
def test_optimisation_raises_each_star_minimum_and_moves_only_listed(cube, metric):
    vs = independent_set(cube.tets, worst_vertices(cube, metric))
    res = optimize_vertices(cube.points, cube.tets, vs, metric=metric)
    moved = np.flatnonzero((res.points != cube.points).any(axis=1))
    assert res.moved == len(moved) > 0
    assert np.isin(moved, vs).all()
    for v in vs:
        before, _ = star_figures(cube.points, cube.tets, v, metric)
        after, _ = star_figures(res.points, cube.tets, v, metric)
        if v in moved:
            assert after > before  # each accepted step is a strict gain
        else:
            assert after == before


@pytest.mark.parametrize("metric", METRICS)
def test_optimisation_never_inverts_nor_lowers_the_worst_tet(cube, metric):
    vs = worst_vertices(cube, metric)
    q = signed_quality(cube.points[cube.tets], metric)
    res = optimize_vertices(cube.points, cube.tets, vs, metric=metric)
    tp = res.points[cube.tets]
    assert (np.linalg.det(tp[:, 1:] - tp[:, :1]) > 0).all()
    assert signed_quality(tp, metric).min() >= q.min()
    fixed = np.setdiff1d(np.arange(cube.n_points), vs)
    assert np.array_equal(res.points[fixed], cube.points[fixed])


def test_guard_keeps_the_second_measure_above_its_limit(cube):
    vs = independent_set(cube.tets, worst_vertices(cube, "dihedral"))
    floor = 0.4
    res = optimize_vertices(
        cube.points,
        cube.tets,
        vs,
        metric="dihedral",
        guard="radius_ratio",
        guard_floor=floor,
    )
    assert res.moved > 0
    for v in vs:
        g0, _ = star_figures(cube.points, cube.tets, v, "radius_ratio")
        g1, _ = star_figures(res.points, cube.tets, v, "radius_ratio")
        assert g1 >= min(g0, floor) - 1e-12


@pytest.mark.parametrize(("metric", "guard"), POLISH_CASES)
def test_polish_raises_star_totals_and_keeps_both_floors(cube, metric, guard):
    free = np.flatnonzero(cube.free_vertex_mask)
    vs = independent_set(cube.tets, free)
    tp = cube.points[cube.tets]
    floor = signed_quality(tp, metric).min()
    guard_floor = signed_quality(tp, guard).min()
    res = smooth_mean_quality(
        cube.points,
        cube.tets,
        vs,
        metric=metric,
        guard=guard,
        floor=floor,
        guard_floor=guard_floor,
    )
    moved = np.flatnonzero((res.points != cube.points).any(axis=1))
    assert res.moved == len(moved) > 0
    assert np.isin(moved, vs).all()
    for v in moved:
        w0, s0 = star_figures(cube.points, cube.tets, v, metric)
        w1, s1 = star_figures(res.points, cube.tets, v, metric)
        g0, _ = star_figures(cube.points, cube.tets, v, guard)
        g1, _ = star_figures(res.points, cube.tets, v, guard)
        assert s1 > s0
        assert w1 >= min(w0, floor) - 1e-12
        assert g1 >= min(g0, guard_floor) - 1e-12


def test_a_displaced_centre_goes_back_toward_the_centroid(regular_tet):
    # star of the centre of a regular tet: by symmetry its best place (for the
    # worst tet of any of the measures) is the centroid
    corners = regular_tet[0][[0, 1, 3, 2]]  # positively oriented
    centroid = corners.mean(axis=0)
    start = centroid + np.array([0.35, -0.2, 0.1])
    points = np.vstack([corners, start])
    tets = np.array([[4, 1, 2, 3], [0, 4, 2, 3], [0, 1, 4, 3], [0, 1, 2, 4]])
    tp = points[tets]
    assert (np.linalg.det(tp[:, 1:] - tp[:, :1]) > 0).all()
    for metric in METRICS:
        res = optimize_vertices(points, tets, np.array([4]), metric=metric)
        before = signed_quality(points[tets], metric).min()
        after = signed_quality(res.points[tets], metric).min()
        assert after > before
        d0 = np.linalg.norm(start - centroid)
        assert np.linalg.norm(res.points[4] - centroid) < 0.5 * d0


def rotated_cube() -> TetMesh:
    # a rotation, so no plane or line of the boundary is axis-aligned and the
    # projections leave rounding to measure
    points, tets = random_cube(600, seed=11)
    a, b = 0.7, 0.4
    rz = np.array([[np.cos(a), -np.sin(a), 0], [np.sin(a), np.cos(a), 0], [0, 0, 1]])
    rx = np.array([[1, 0, 0], [0, np.cos(b), -np.sin(b)], [0, np.sin(b), np.cos(b)]])
    return TetMesh.from_arrays(points @ (rx @ rz).T, tets)


def check_slides(
    slide: SlideConstraints, before: np.ndarray, after: np.ndarray
) -> dict[int, int]:
    """Assert every slide constraint (plane and line within 1e-12 of the mesh's
    size, cap); return how many vertices of each mode moved."""
    step = after - before
    d = slide.direction
    scale = np.abs(before).max()
    off_plane = np.abs(np.einsum("ij,ij->i", step, d))
    off_line = np.linalg.norm(np.cross(step, d), axis=1)
    planar = (slide.mode == 1) | (slide.mode == 3)
    assert (off_plane[planar] <= 1e-12 * scale).all()
    assert (off_line[slide.mode == 2] <= 1e-12 * scale).all()
    capped = np.isfinite(slide.cap)
    dist = np.linalg.norm(after[capped] - slide.anchor[capped], axis=1)
    assert (dist <= slide.cap[capped] * (1 + 1e-12)).all()
    moved = (step != 0).any(axis=1)
    return {int(m): int(moved[slide.mode == m].sum()) for m in (1, 2, 3)}


def test_slide_constraints_keep_planes_and_lines():
    mesh = rotated_cube()
    slide = slide_constraints(mesh)
    movable = mesh.free_vertex_mask | (slide.mode > 0)
    q = radius_ratios(mesh.points[mesh.tets])
    vs = np.unique(mesh.tets[q < np.quantile(q, 0.3)])
    vs = vs[movable[vs]]
    res = optimize_vertices(mesh.points, mesh.tets, vs, slide=slide)
    counts = check_slides(slide, mesh.points, res.points)
    assert counts[1] > 0 and counts[2] > 0
    for metric, guard in POLISH_CASES:
        res = smooth_mean_quality(
            mesh.points,
            mesh.tets,
            np.flatnonzero(movable),
            metric=metric,
            guard=guard,
            floor=0.0,
            slide=slide,
        )
        counts = check_slides(slide, mesh.points, res.points)
        assert counts[1] > 0 and counts[2] > 0


def test_curved_slide_stays_in_its_tangent_plane_and_cap(cube):
    # mode 3 by hand on interior vertices: a random tangent plane each and a cap
    # small enough to bind
    rng = np.random.default_rng(5)
    n = cube.n_points
    free = cube.free_vertex_mask
    normal = rng.normal(size=(n, 3))
    normal /= np.linalg.norm(normal, axis=1, keepdims=True)
    cap = np.where(free, 2e-3, np.inf)
    slide = SlideConstraints(
        np.where(free, 3, 0).astype(np.int8), normal, cube.points.copy(), cap
    )
    vs = worst_vertices(cube, "radius_ratio")
    res = optimize_vertices(cube.points, cube.tets, vs, slide=slide)
    assert check_slides(slide, cube.points, res.points)[3] > 0
    dist = np.linalg.norm(res.points - cube.points, axis=1)
    assert dist.max() > 1e-3  # some vertex went as far as the cap allows
    for metric, guard in POLISH_CASES:
        res = smooth_mean_quality(
            cube.points, cube.tets, vs, metric=metric, guard=guard, slide=slide
        )
        assert check_slides(slide, cube.points, res.points)[3] > 0


def test_thread_count_does_not_change_the_result():
    mesh = TetMesh.from_arrays(*random_cube(3000, seed=13))
    vs = worst_vertices(mesh, "radius_ratio", fraction=0.2)
    free = np.flatnonzero(mesh.free_vertex_mask)
    stars = vertex_tets(mesh.tets, mesh.n_points)
    for idx in (vs, free):
        class_ptr, _ = color_class_arrays(mesh.tets, mesh.n_points, idx, stars)
        # 2 threads only split a class of at least 2 x kVerticesPerThread (32)
        assert np.diff(class_ptr).max() >= 64
    runs = []
    try:
        for threads in (1, 2):
            core.set_threads(threads)
            out = [
                optimize_vertices(mesh.points, mesh.tets, vs, metric=m).points
                for m in METRICS
            ]
            out += [
                smooth_mean_quality(
                    mesh.points, mesh.tets, free, metric=m, guard=g
                ).points
                for m, g in POLISH_CASES
            ]
            runs.append(out)
    finally:
        core.set_threads(None)
    for one, two in zip(*runs, strict=True):
        assert np.array_equal(one, two)
        assert not np.array_equal(one, mesh.points)


def test_bindings_refuse_inconsistent_arrays(cube):
    _core = core.load()
    pts = cube.points.copy()
    tets = np.ascontiguousarray(cube.tets, dtype=np.int64)
    indptr, indices = vertex_tets(tets, len(pts))
    vs = np.array([int(np.flatnonzero(cube.free_vertex_mask)[0])])
    class_ptr = np.array([0, 1], dtype=np.int64)
    slide = _slide_arrays(None, len(pts))

    def run(**change):
        args = dict(
            points=pts,
            tets=tets,
            indptr=indptr,
            indices=indices,
            class_ptr=class_ptr,
            class_idx=vs,
            metric=0,
            guard=-1,
        )
        args.update(change)
        return _core.optimize_vertices(
            args["points"],
            args["tets"],
            args["indptr"],
            args["indices"],
            args["class_ptr"],
            args["class_idx"],
            args["metric"],
            20,
            0.02,
            args["guard"],
            0.0,
            *slide,
            1,
        )

    assert run() in (0, 1)
    with pytest.raises(ValueError, match="indptr"):
        run(indptr=indptr[:-1])
    with pytest.raises(ValueError, match="out of range"):
        run(class_idx=np.array([len(pts)]))
    with pytest.raises(ValueError, match="class_ptr"):
        run(class_ptr=np.array([0, 2], dtype=np.int64))
    with pytest.raises(ValueError, match="metric"):
        run(metric=4)
    with pytest.raises(ValueError, match="metric"):
        run(guard=-2)
    bad_tets = tets.copy()
    bad_tets[0, 0] = len(pts)
    with pytest.raises(ValueError, match="tets"):
        run(tets=bad_tets)
    with pytest.raises(ValueError, match="slide"):
        _core.polish_mean(
            pts,
            tets,
            indptr,
            indices,
            vs,
            0,
            5,
            0.3,
            1,
            0.0,
            *[a[:-1] for a in slide],
        )
