"""Tests of the C++ fallback kernels (csrc/fallback.cpp, csrc/bfgs.cpp).

The penalty of eq. (11), the energy of eq. (7), the star volumes, the
feasibility threshold and the minimiser of a quadratic are recomputed here with
numpy (``numpy.linalg.det``, ``numpy.linalg.solve``), independently of the kernels.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial import Delaunay

from odt_cli.engine import core, fallback
from odt_cli.engine.fallback import solve_fallback

_core = core.load()


def _delaunay(n: int, seed: int) -> tuple[np.ndarray, ...]:
    """Points, positive tets, CSR stars and the interior vertices."""
    rng = np.random.default_rng(seed)
    corners = np.array([[i, j, k] for i in (0, 1) for j in (0, 1) for k in (0, 1)])
    pts = np.concatenate([corners, rng.uniform(0.02, 0.98, size=(n, 3))])
    dt = Delaunay(pts)
    tets = dt.simplices.astype(np.int64)
    tp = pts[tets]
    neg = np.linalg.det(tp[:, 1:] - tp[:, :1]) < 0
    tets[neg] = tets[neg][:, [0, 1, 3, 2]]
    order = np.argsort(tets.reshape(-1), kind="stable")
    indptr = np.zeros(len(pts) + 1, dtype=np.int64)
    np.cumsum(np.bincount(tets.reshape(-1), minlength=len(pts)), out=indptr[1:])
    interior = np.setdiff1d(np.arange(len(pts)), np.unique(dt.convex_hull))
    return pts, tets, indptr, (order // 4).astype(np.int64), interior


Arrays = tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]  # pts, tets, CSR


def _star(mesh: Arrays, v: int) -> np.ndarray:
    pts, tets, indptr, indices = mesh
    return tets[indices[indptr[v] : indptr[v + 1]]]


def _star_volumes(mesh: Arrays, v: int, x: np.ndarray) -> np.ndarray:
    star = _star(mesh, v)
    c = mesh[0][star]
    c[star == v] = x
    return np.linalg.det(c[:, 1:] - c[:, :1]) / 6.0


def _link_faces(mesh: Arrays, v: int) -> np.ndarray:
    """(nt, 3, 3): the corners of each star tet other than v."""
    star = _star(mesh, v)
    return mesh[0][star][star != v].reshape(len(star), 3, 3)


def _energy(mesh: Arrays, v: int, x: np.ndarray) -> float:
    """Eq. (7): 1/4 sum_j V_j(x) sum_{k != i} ||x - x_k||^2."""
    dist2 = np.sum((_link_faces(mesh, v) - x) ** 2, axis=(1, 2))
    return float(0.25 * np.sum(_star_volumes(mesh, v, x) * dist2))


def _link_length(mesh: Arrays, v: int) -> float:
    """L: the mean length of the link faces' edges, each counted per star tet."""
    face = _link_faces(mesh, v)
    return float(np.linalg.norm(face - np.roll(face, -1, axis=1), axis=2).mean())


@pytest.mark.parametrize("vol_eps", [1e-6, 2e-3])
def test_moved_vertices_are_strictly_feasible_and_lower_the_energy(
    vol_eps: float,
) -> None:
    pts, tets, indptr, indices, interior = _delaunay(300, seed=1)
    mesh = (pts, tets, indptr, indices)
    res = solve_fallback(*mesh, interior, vol_eps=vol_eps, rng=3)
    assert res.success_mask.mean() > 0.5
    for k, v in enumerate(interior):
        x_old, x = pts[v], res.positions[k]
        e_old = _energy(mesh, v, x_old)
        assert res.energy_before[k] == pytest.approx(e_old, rel=1e-9)
        if not res.success_mask[k]:
            np.testing.assert_array_equal(x, x_old)
            continue
        # eq. (8)'s constraints, held strictly: V_j > vol_eps * L**3 (rounding aside)
        vol = _star_volumes(mesh, v, x)
        assert vol.min() > (vol_eps - 1e-12) * _link_length(mesh, v) ** 3
        e_new = _energy(mesh, v, x)
        assert res.energy_after[k] == pytest.approx(e_new, rel=1e-9)
        assert e_new <= e_old * (1 + 1e-9)


def _random_quadratic(seed: int, nt: int = 9) -> tuple[np.ndarray, ...]:
    """Affine star data whose E (eq. 7) is a convex, anisotropic quadratic.

    With sum_j nrm_j = 0 the cubic term of E = 1/4 sum_j V_j d_j vanishes:
    E(y) = 1/2 y^T H y + b^T y + const with H = 1/2 (3 C I - (N^T S + S^T N)),
    C = sum_j cst_j, b = 1/4 (N^T qsum - 2 S^T cst).  C is chosen so the
    eigenvalues of H run from 1 to 1 + half the spread of those of N^T S + S^T N.
    """
    rng = np.random.default_rng(seed)
    nrm = rng.normal(size=(nt, 3))
    nrm -= nrm.mean(axis=0)
    ssum = rng.normal(size=(nt, 3))
    m = nrm.T @ ssum + ssum.T @ nrm
    c_total = (np.linalg.eigvalsh(m).max() + 2.0) / 3.0
    cst = c_total / nt + rng.normal(scale=0.1, size=nt)
    cst += (c_total - cst.sum()) / nt
    qsum = rng.uniform(1.0, 3.0, size=nt)
    h = 0.5 * (3.0 * cst.sum() * np.eye(3) - m)
    b = 0.25 * (nrm.T @ qsum - 2.0 * ssum.T @ cst)
    return nrm, cst, ssum, qsum, h, b


@pytest.mark.parametrize("seed", range(5))
def test_bfgs_reaches_the_minimiser_of_a_convex_quadratic(seed: int) -> None:
    nrm, cst, ssum, qsum, h, b = _random_quadratic(seed)
    eig = np.linalg.eigvalsh(h)
    assert eig.min() == pytest.approx(1.0) and eig.max() / eig.min() > 2.0
    y_star = np.linalg.solve(h, -b)
    # alpha = 0 switches the penalty off: psi = E.  The initial inverse Hessian
    # 1/h0 I is not H^-1, so BFGS must build the curvature up itself; 15
    # iterations suffice (8-11 here), where steepest descent with exact line
    # searches would need ~50 at a condition number of 10.
    y0 = np.random.default_rng(seed + 10).normal(scale=2.0, size=3)
    h0 = float(eig.mean())
    y, psi = _core.fallback_bfgs(nrm, cst, ssum, qsum, y0, h0, 15, 0.0, 1.0)
    np.testing.assert_allclose(y, y_star, atol=1e-8)
    e_star = _core.fallback_psi(nrm, cst, ssum, qsum, *y_star, 0.0, 1.0)[1]
    assert psi == pytest.approx(e_star, rel=1e-12, abs=1e-12)
    # an iteration limit stops it early, not at the minimiser
    y1, _ = _core.fallback_bfgs(nrm, cst, ssum, qsum, y0, h0, 1, 0.0, 1.0)
    assert np.linalg.norm(y1 - y_star) > 1e-6


def test_psi_is_eq11_and_its_gradient_is_exact() -> None:
    nrm, cst, ssum, qsum, _, _ = _random_quadratic(7)
    rng = np.random.default_rng(8)
    for alpha, q in ((0.0, 1.0), (5.0, 3.0), (90.0, 40.0)):
        for y in rng.normal(size=(4, 3)):
            vol = nrm @ y + cst
            d = 3.0 * y @ y - 2.0 * ssum @ y + qsum
            g = -0.25 * vol * d  # eq. (9)
            e = -g.sum()
            want = e + alpha / q * np.logaddexp.reduce(np.append(q * g, 0.0))
            psi, energy, grad = _core.fallback_psi(nrm, cst, ssum, qsum, *y, alpha, q)
            assert energy == pytest.approx(e, rel=1e-12)
            assert psi == pytest.approx(want, rel=1e-12)
            step = 1e-6
            fd = [
                (
                    _core.fallback_psi(nrm, cst, ssum, qsum, *(y + u), alpha, q)[0]
                    - _core.fallback_psi(nrm, cst, ssum, qsum, *(y - u), alpha, q)[0]
                )
                / (2 * step)
                for u in step * np.eye(3)
            ]
            np.testing.assert_allclose(grad, fd, rtol=1e-6, atol=1e-6)


def test_threads_do_not_change_the_result() -> None:
    pts, tets, indptr, indices, interior = _delaunay(900, seed=4)
    assert len(interior) >= fallback._PARALLEL_MIN_BATCH
    z0 = np.random.default_rng(5).uniform(0.05, 0.95, size=(len(interior), 5, 3))
    opts = (40, 30, -1.0, 10.0, 100.0, 1e-6, True)  # solve_fallback's defaults
    runs = [
        _core.fallback_solve(pts, tets, indptr, indices, interior, z0, *opts, threads)
        for threads in (1, 2, 3)
    ]
    assert runs[0][1].sum() > 0.5 * len(interior)
    for other in runs[1:]:
        for a, b in zip(runs[0], other, strict=True):
            np.testing.assert_array_equal(a, b)
    # and through the module, with the thread budget the CLI sets
    try:
        core.set_threads(1)
        one = solve_fallback(pts, tets, indptr, indices, interior, rng=6)
        core.set_threads(2)
        two = solve_fallback(pts, tets, indptr, indices, interior, rng=6)
    finally:
        core.set_threads(None)
    for field in ("positions", "success_mask", "energy_before", "energy_after"):
        np.testing.assert_array_equal(getattr(one, field), getattr(two, field))


def test_kernel_rejects_bad_arrays() -> None:
    pts, tets, indptr, indices, interior = _delaunay(30, seed=2)
    z0 = np.full((len(interior), 2, 3), 0.3)
    args = (40, 30, -1.0, 10.0, 100.0, 1e-6, True, 1)
    with pytest.raises(ValueError, match="z0"):
        _core.fallback_solve(pts, tets, indptr, indices, interior, z0[:-1], *args)
    with pytest.raises(ValueError, match="vidx"):
        bad = interior.copy()
        bad[0] = len(pts)
        _core.fallback_solve(pts, tets, indptr, indices, bad, z0, *args)
    with pytest.raises(ValueError, match="indptr"):
        _core.fallback_solve(pts, tets, indptr[:-1], indices, interior, z0, *args)
