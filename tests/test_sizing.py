"""Sizes: the density-weighted ODT update, the sizing field, and graded meshes."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.optimize import minimize
from scipy.spatial import Delaunay

from odt_cli.engine.improve import ImproveOptions, improve
from odt_cli.engine.mesh import TetMesh
from odt_cli.engine.odt import odt_targets, star_entries, weighted_targets
from odt_cli.engine.sizing import (
    SizeFieldError,
    check_sizes,
    input_sizes,
    smooth_over_tets,
    star_sizes,
    tet_density,
    vertex_sizes,
)
from odt_cli.engine.topology import unique_edges, vertex_tets

from .conftest import oriented, random_cube

# Keast's 4-point rule, exact for polynomials of degree 2 on a tetrahedron
# (barycentric a = (5 + 3 sqrt 5) / 20 at one corner, b = (5 - sqrt 5) / 20 at
# the other three, equal weights).
_A = (5.0 + 3.0 * np.sqrt(5.0)) / 20.0
_B = (5.0 - np.sqrt(5.0)) / 20.0
_KEAST = np.full((4, 4), _B) + np.eye(4) * (_A - _B)


def _odt_error(p: np.ndarray) -> float:
    """int_T (u_I - u) dx for u = |x|^2, by quadrature (independent of the engine).

    u_I is linear with u_I(x_k) = |x_k|^2; u_I - u is quadratic, so the 4-point
    rule is exact.
    """
    vol = np.linalg.det(p[1:] - p[:1]) / 6.0
    u_corners = np.einsum("ki,ki->k", p, p)
    q = _KEAST @ p  # the four quadrature points
    u_i = _KEAST @ u_corners
    u = np.einsum("ki,ki->k", q, q)
    return float(vol * np.mean(u_i - u))


def _weighted_energy(y, points, star, rho, v):
    """sum_j rho_j int_{T_j} (u_I - u) with vertex v at y."""
    total = 0.0
    for tet, r in zip(star, rho, strict=True):
        p = points[tet].copy()
        p[int(np.flatnonzero(tet == v)[0])] = y
        total += r * _odt_error(p)
    return total


def _mesh_and_stars(n=300, seed=3):
    mesh = TetMesh.from_arrays(*random_cube(n, seed=seed))
    indptr, indices = vertex_tets(mesh.tets, mesh.n_points)
    free = np.flatnonzero(mesh.free_vertex_mask)
    return mesh, indptr, indices, free


def test_tet_energy_is_edge_sum_over_20():
    # the closed form the kernel minimises, against quadrature
    rng = np.random.default_rng(0)
    for _ in range(20):
        p = rng.normal(size=(4, 3))
        if np.linalg.det(p[1:] - p[:1]) < 0:
            p[[2, 3]] = p[[3, 2]]
        vol = np.linalg.det(p[1:] - p[:1]) / 6.0
        l2 = sum(np.sum((p[i] - p[j]) ** 2) for i in range(4) for j in range(i + 1, 4))
        assert _odt_error(p) == pytest.approx(vol * l2 / 20.0, rel=1e-12)


@pytest.mark.parametrize("value", [1.0, 7.3, 1e-4])
def test_constant_density_is_formula_5(value):
    mesh, indptr, indices, free = _mesh_and_stars()
    entries = star_entries(indptr, indices, mesh.tets, free)
    plain = odt_targets(mesh.points, mesh.tets, free, entries)
    rho = np.full(mesh.n_tets, value)
    weighted = weighted_targets(mesh.points, mesh.tets, free, rho, (indptr, indices))
    uniform = weighted_targets(mesh.points, mesh.tets, free, None, (indptr, indices))
    scale = np.ptp(mesh.points, axis=0).max()
    np.testing.assert_allclose(weighted, plain, rtol=0, atol=1e-12 * scale)
    np.testing.assert_allclose(uniform, plain, rtol=0, atol=1e-12 * scale)


def test_weighted_update_minimises_the_weighted_energy():
    mesh, indptr, indices, free = _mesh_and_stars(seed=5)
    rng = np.random.default_rng(1)
    # a smooth density with a 4x change across the cube, as a graded mesh has
    centroids = mesh.points[mesh.tets].mean(axis=1)
    rho = np.exp(1.4 * centroids[:, 0]) * (1.0 + 0.05 * rng.random(mesh.n_tets))
    targets = weighted_targets(mesh.points, mesh.tets, free, rho, (indptr, indices))
    plain = odt_targets(
        mesh.points, mesh.tets, free, star_entries(indptr, indices, mesh.tets, free)
    )
    checked = 0
    for i, v in enumerate(free[:15]):
        star_idx = indices[indptr[v] : indptr[v + 1]]
        star, r = mesh.tets[star_idx], rho[star_idx]
        h = np.linalg.norm(mesh.points[star].reshape(-1, 3) - mesh.points[v], axis=1)
        found = minimize(
            _weighted_energy,
            mesh.points[v],
            args=(mesh.points, star, r, v),
            method="BFGS",
            options={"gtol": 1e-14, "xrtol": 1e-12},
        ).x
        assert np.linalg.norm(targets[i] - found) < 1e-6 * h.max()
        # and the density matters: the weighted minimiser is not formula (5)'s
        assert np.linalg.norm(targets[i] - plain[i]) > 1e-4 * h.max()
        checked += 1
    assert checked == 15


def test_density_length_is_checked():
    mesh, indptr, indices, free = _mesh_and_stars()
    with pytest.raises(ValueError, match="one value per tet"):
        weighted_targets(mesh.points, mesh.tets, free, np.ones(3), (indptr, indices))


def test_vertex_sizes_are_mean_edge_lengths():
    points = np.array([[0, 0, 0], [1, 0, 0], [0, 2, 0], [0, 0, 3]], dtype=float)
    edges = unique_edges(np.array([[0, 1, 2, 3]]))
    assert len(edges) == 6
    h = vertex_sizes(points, edges)
    assert h[0] == pytest.approx((1 + 2 + 3) / 3)
    assert h[3] == pytest.approx((3 + np.sqrt(10) + np.sqrt(13)) / 3)


def test_smoothing_keeps_a_geometric_grading_and_damps_noise():
    # a chain of tets (i, i+1, i+2, i+3): log h linear along it is kept exactly
    # away from the ends (each vertex's tets are centred on it)
    n = 40
    tets = np.stack([np.arange(n - 3) + k for k in range(4)], axis=1)
    graded = 1.1 ** np.arange(n)
    out = smooth_over_tets(graded, tets, rounds=3)
    np.testing.assert_allclose(out[12:-12], graded[12:-12], rtol=1e-12)
    noisy = np.exp(np.random.default_rng(0).normal(0, 0.2, n))
    spread = np.std(np.log(smooth_over_tets(noisy, tets, rounds=3)[5:-5]))
    assert spread < 0.6 * np.std(np.log(noisy))


def test_star_sizes_of_a_regular_tet_are_its_edge():
    s = np.sqrt(8.0)  # edge of the alternate-corner tet below
    points = np.array([[1, 1, 1], [1, -1, -1], [-1, 1, -1], [-1, -1, 1]], float)
    np.testing.assert_allclose(star_sizes(points, np.array([[0, 1, 2, 3]])), s)


def numpy_star_sizes(points, tets):
    """Reference: |a . (b x c)| / 6 per tet, averaged per vertex by bincount."""
    tp = points[tets]
    vol = np.abs(np.linalg.det(tp[:, 1:] - tp[:, :1])) / 6.0
    n = len(points)
    total = np.bincount(tets.ravel(), weights=np.repeat(vol, 4), minlength=n)
    count = np.bincount(tets.ravel(), minlength=n)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.cbrt(6.0 * np.sqrt(2.0) * total / count)


def numpy_smooth_over_tets(sizes, tets, rounds):
    """Reference: the mean of log h per tet, then per vertex over its tets."""
    n = len(sizes)
    count = np.bincount(tets.ravel(), minlength=n).astype(np.float64)
    log_h = np.log(sizes)
    for _ in range(rounds):
        per_tet = log_h[tets].mean(axis=1)
        total = np.bincount(tets.ravel(), weights=np.repeat(per_tet, 4), minlength=n)
        with np.errstate(invalid="ignore", divide="ignore"):
            log_h = np.where(count > 0, total / count, log_h)
    return np.exp(log_h)


def test_compiled_sizes_match_numpy():
    mesh = TetMesh.from_arrays(*random_cube(400, seed=2))
    h = star_sizes(mesh.points, mesh.tets)
    np.testing.assert_allclose(h, numpy_star_sizes(mesh.points, mesh.tets), rtol=1e-12)
    for rounds in (0, 1, 3):
        np.testing.assert_allclose(
            smooth_over_tets(h, mesh.tets, rounds),
            numpy_smooth_over_tets(h, mesh.tets, rounds),
            rtol=1e-12,
        )
    # a vertex in no tet: no size, and smoothing leaves it alone
    pts = np.vstack([mesh.points, [[5.0, 5.0, 5.0]]])
    assert np.isnan(star_sizes(pts, mesh.tets)[-1])
    out = smooth_over_tets(np.append(h, 2.0), mesh.tets, 2)
    assert out[-1] == pytest.approx(2.0)


def test_check_sizes_errors():
    with pytest.raises(SizeFieldError, match="one size per vertex"):
        check_sizes(np.ones(3), 4, "h")
    with pytest.raises(SizeFieldError, match="NaN"):
        check_sizes([1, np.nan, 1, 1], 4, "h")
    with pytest.raises(SizeFieldError, match="> 0"):
        check_sizes([1, 0, 1, 1], 4, "h")
    assert check_sizes(np.ones((4, 1)), 4, "h").shape == (4,)


def test_tet_density_is_scale_free():
    h = np.array([1.0, 2.0, 4.0, 8.0, 1.0])
    tets = np.array([[0, 1, 2, 3], [1, 2, 3, 4]])
    a, b = tet_density(h, tets, 3.0), tet_density(10 * h, tets, 3.0)
    np.testing.assert_allclose(a, b, rtol=1e-12)
    assert a[0] / a[1] == pytest.approx((15 / 4) ** 3 / (15 / 4) ** 3 * 1.0)


def graded_cube(n_side: int = 11, seed: int = 0) -> TetMesh:
    """A cube graded toward the corner x = y = z = 0 (sizes ~4x finer there).

    A jittered grid mapped through ``x -> x ** 2.2`` per axis, then Delaunay:
    the spacing grows with the distance from the corner.
    """
    rng = np.random.default_rng(seed)
    g = np.linspace(0.0, 1.0, n_side)
    pts = np.stack(np.meshgrid(g, g, g, indexing="ij"), axis=-1).reshape(-1, 3)
    jitter = rng.uniform(-0.3, 0.3, pts.shape) / (n_side - 1)
    on_face = (pts == 0) | (pts == 1)
    pts = np.where(on_face, pts, pts + jitter)  # faces stay flat
    pts = np.clip(pts, 0.0, 1.0) ** 2.2
    tets = oriented(pts, Delaunay(pts).simplices)
    return TetMesh.from_arrays(pts, tets)


def _bin_ratios(before: np.ndarray, after: np.ndarray, mask: np.ndarray) -> np.ndarray:
    """(n_before / n_after) ** (1/3) of interior vertices in distance bins."""
    d0 = np.linalg.norm(before[mask], axis=1)
    d1 = np.linalg.norm(after[mask], axis=1)
    edges = np.quantile(d0, np.linspace(0, 1, 5))
    edges[-1] += 1e-9
    n0, n1 = np.histogram(d0, edges)[0], np.histogram(d1, edges)[0]
    return np.asarray((n0 / np.maximum(n1, 1)) ** (1 / 3))


@pytest.mark.slow
def test_input_sizing_keeps_a_graded_mesh_graded():
    mesh = graded_cube()
    h = input_sizes(mesh.points, mesh.tets)
    dist = np.linalg.norm(mesh.points, axis=1)
    assert np.median(h[dist > 0.9]) > 2.5 * np.median(h[dist < 0.3])  # graded
    free = mesh.free_vertex_mask
    drift = {}
    for sizing in ("input", "uniform"):
        res = improve(mesh, ImproveOptions(cycles=6, sizing=sizing, seed=0))
        assert res.mesh.n_points == mesh.n_points
        np.testing.assert_array_equal(res.mesh.points[~free], mesh.points[~free])
        drift[sizing] = np.abs(_bin_ratios(mesh.points, res.mesh.points, free) - 1)
        assert res.size is not None and res.size.sizing == sizing
    assert drift["input"].max() < 0.05
    assert drift["uniform"].max() > 2 * drift["input"].max()


def test_size_field_must_fit():
    mesh = graded_cube(n_side=5)
    with pytest.raises(SizeFieldError):
        improve(mesh, ImproveOptions(cycles=1), size_field=np.ones(3))
    with pytest.raises(ValueError, match="uniform"):
        improve(
            mesh,
            ImproveOptions(cycles=1, sizing="uniform"),
            size_field=np.ones(mesh.n_points),
        )


def test_a_mesh_without_grading_runs_formula_5_exactly():
    # random_cube's smoothed sizes vary by far less than GRADED_ABOVE: the default
    # run is the paper's formula (5), bit for bit
    from odt_cli.engine.sizing import GRADED_ABOVE, is_graded

    mesh = TetMesh.from_arrays(*random_cube(300, seed=4))
    h = input_sizes(mesh.points, mesh.tets)
    assert not is_graded(h) and np.quantile(h, 0.95) < GRADED_ABOVE * np.quantile(
        h, 0.05
    )
    runs = [
        improve(mesh, ImproveOptions(cycles=3, sizing=s)) for s in ("input", "uniform")
    ]
    np.testing.assert_array_equal(runs[0].mesh.points, runs[1].mesh.points)
    np.testing.assert_array_equal(runs[0].mesh.tets, runs[1].mesh.tets)
    assert not runs[0].size.weighted and not runs[1].size.weighted
    assert is_graded(input_sizes(graded_cube().points, graded_cube().tets))
