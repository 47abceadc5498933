"""Tests of the constrained fallback optimisation (paper section 4, eqs. 7-11).

Every reference quantity here (volumes, the energy of eq. 7, formula (5), the
unconstrained and the constrained optimum) is recomputed independently of the
module, with ``numpy.linalg.det`` and ``scipy.optimize``.
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import assume, example, given, settings
from hypothesis import strategies as st
from scipy.optimize import minimize
from scipy.spatial import Delaunay

from odt_cli.engine import fallback
from odt_cli.engine.fallback import FallbackResult, local_energy, solve_fallback

# --------------------------------------------------------------------- helpers


def _orient(points: np.ndarray, tets: np.ndarray) -> np.ndarray:
    p = points[tets]
    neg = np.linalg.det(p[:, 1:] - p[:, :1]) < 0
    out = tets.astype(np.int64).copy()
    out[neg] = out[neg][:, [0, 1, 3, 2]]
    return out


def _stars(tets: np.ndarray, n: int) -> tuple[np.ndarray, np.ndarray]:
    flat = tets.reshape(-1)
    order = np.argsort(flat, kind="stable")
    indptr = np.zeros(n + 1, dtype=np.int64)
    np.cumsum(np.bincount(flat, minlength=n), out=indptr[1:])
    return indptr, (order // 4).astype(np.int64)


class Mesh:
    """Points, positive tets and CSR stars, plus reference computations."""

    def __init__(
        self, points: np.ndarray, tets: np.ndarray, orient: bool = True
    ) -> None:
        self.points = np.asarray(points, dtype=np.float64)
        tets = np.asarray(tets, dtype=np.int64)
        self.tets = _orient(self.points, tets) if orient else tets
        self.indptr, self.indices = _stars(self.tets, len(self.points))

    def star(self, v: int) -> np.ndarray:
        return self.tets[self.indices[self.indptr[v] : self.indptr[v + 1]]]

    def volumes(self, v: int, x: np.ndarray) -> np.ndarray:
        """Signed volumes of the star of ``v`` with ``v`` moved to ``x``."""
        star = self.star(v)
        c = self.points[star]
        c[star == v] = x
        return np.linalg.det(c[:, 1:] - c[:, :1]) / 6.0

    def energy(self, v: int, x: np.ndarray) -> float:
        """Eq. (7), written out tet by tet."""
        total = 0.0
        for tet, vol in zip(self.star(v), self.volumes(v, x), strict=True):
            others = self.points[tet[tet != v]]
            total += 0.25 * vol * np.sum((x - others) ** 2)
        return float(total)

    def scale(self, v: int) -> float:
        """A length of the star (cube root of its mean tet volume)."""
        return float(np.cbrt(self.volumes(v, self.points[v]).mean()))

    def affine_volumes(self, v: int) -> tuple[np.ndarray, np.ndarray]:
        """``A, b`` with ``volumes(v, x) = A @ x + b`` (volumes are affine in x)."""
        x0 = self.points[v]
        b0 = self.volumes(v, x0)
        a = np.stack(
            [
                (self.volumes(v, x0 + e) - self.volumes(v, x0 - e)) / 2.0
                for e in np.eye(3)
            ],
            axis=1,
        )
        return a, b0 - a @ x0

    def formula5(self, v: int) -> np.ndarray:
        """The explicit ODT update of the paper's formula (5)."""
        x = self.points[v]
        a, _ = self.affine_volumes(v)
        omega = self.volumes(v, x).sum()
        dist2 = np.array(
            [np.sum((x - self.points[t[t != v]]) ** 2) for t in self.star(v)]
        )
        return x - (a * dist2[:, None]).sum(axis=0) / (2.0 * omega)

    def unconstrained_min(self, v: int) -> np.ndarray:
        res = minimize(
            lambda x: self.energy(v, x),
            self.points[v],
            method="BFGS",
            options={"gtol": 1e-14 * self.scale(v) ** 4},
        )
        return res.x

    def constrained_min(self, v: int) -> np.ndarray:
        """``min E`` subject to ``V_j >= 0`` (closed constraints), by SLSQP."""
        a, b = self.affine_volumes(v)
        s = self.scale(v)
        x0 = self.points[v]
        # solve in units of s around x0 for good conditioning
        res = minimize(
            lambda y: self.energy(v, x0 + s * y) / s**5,
            np.zeros(3),
            method="SLSQP",
            constraints=[
                {"type": "ineq", "fun": lambda y: (a @ (x0 + s * y) + b) / s**3}
            ],
            options={"ftol": 1e-15, "maxiter": 1000},
        )
        return x0 + s * res.x

    def solve(self, vertices: np.ndarray, **kw: object) -> FallbackResult:
        return solve_fallback(
            self.points, self.tets, self.indptr, self.indices, vertices, **kw
        )


def delaunay_mesh(n: int, seed: int) -> tuple[Mesh, np.ndarray]:
    """Delaunay of the unit cube's corners plus ``n`` random points.

    Returns the mesh and its interior vertices with non-degenerate stars.
    """
    rng = np.random.default_rng(seed)
    corners = np.array(
        [[i, j, k] for i in (0, 1) for j in (0, 1) for k in (0, 1)], dtype=float
    )
    points = np.concatenate([corners, rng.uniform(0.02, 0.98, size=(n, 3))])
    dt = Delaunay(points)
    mesh = Mesh(points, dt.simplices)
    hull = np.unique(dt.convex_hull)
    interior = [
        v
        for v in range(len(points))
        if v not in hull
        and mesh.volumes(v, points[v]).min() > 1e-9 * mesh.volumes(v, points[v]).mean()
    ]
    return mesh, np.array(interior, dtype=np.int64)


def rotation(a: float, b: float, c: float) -> np.ndarray:
    rz = np.array([[np.cos(a), -np.sin(a), 0], [np.sin(a), np.cos(a), 0], [0, 0, 1]])
    ry = np.array([[np.cos(b), 0, np.sin(b)], [0, 1, 0], [-np.sin(b), 0, np.cos(b)]])
    rx = np.array([[1, 0, 0], [0, np.cos(c), -np.sin(c)], [0, np.sin(c), np.cos(c)]])
    return rz @ ry @ rx


def dented_star(
    h: float = 1.0,
    depth: float = 0.5,
    z: float = 0.5,
    jitter: np.ndarray | None = None,
    rot: np.ndarray | None = None,
    scale: float = 1.0,
    shift: np.ndarray | None = None,
) -> Mesh:
    """The star of vertex 0: an octahedron whose top apex is pushed down.

    The link is the square (+-1, 0, 0), (0, +-1, 0), the bottom apex (0, 0, -h)
    and the top apex (0, 0, -depth * h), so the star is not convex.  Vertex 0
    sits on the axis, a fraction ``z`` of the way from the bottom apex to the
    dented one.  For ``depth > ~0.45`` the volume centroid of the star (and the
    unconstrained minimiser of eq. 7) lies above the dent, outside the kernel.
    """
    top = -depth * h
    pts = np.array(
        [
            [0.0, 0.0, -h + z * (top + h)],
            [1, 0, 0],
            [0, 1, 0],
            [-1, 0, 0],
            [0, -1, 0],
            [0, 0, top],
            [0, 0, -h],
        ],
        dtype=float,
    )
    ring = [1, 2, 3, 4]
    tets = []
    for k in range(4):
        a, b = ring[k], ring[(k + 1) % 4]
        tets += [[0, a, b, 5], [0, b, a, 6]]
    # Orientation is fixed on the exact star; jitter may then invert tets, which
    # callers detect with ``volumes`` (re-orienting would fake a valid star).
    tets_arr = _orient(pts, np.array(tets))
    if jitter is not None:
        pts[1:] += jitter
    if rot is not None:
        pts = pts @ rot.T
    pts = pts * scale
    if shift is not None:
        pts = pts + shift
    return Mesh(pts, tets_arr, orient=False)


V0 = np.array([0], dtype=np.int64)


# ------------------------------------------------------------- local energy


def test_local_energy_matches_eq7_written_out() -> None:
    mesh, interior = delaunay_mesh(80, seed=0)
    rng = np.random.default_rng(1)
    vs = interior[:20]
    pos = mesh.points[vs] + rng.normal(scale=0.05, size=(len(vs), 3))
    got = local_energy(mesh.points, mesh.tets, mesh.indptr, mesh.indices, vs, pos)
    want = [mesh.energy(v, x) for v, x in zip(vs, pos, strict=True)]
    np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-18)


def test_local_energy_of_empty_star_and_empty_batch() -> None:
    mesh, _ = delaunay_mesh(20, seed=0)
    pts = np.concatenate([mesh.points, [[5.0, 5.0, 5.0]]])  # isolated point
    indptr = np.append(mesh.indptr, mesh.indptr[-1])
    e = local_energy(pts, mesh.tets, indptr, mesh.indices, [len(pts) - 1], pts[-1:])
    assert e.shape == (1,) and e[0] == 0.0
    empty = local_energy(pts, mesh.tets, indptr, mesh.indices, [], np.empty((0, 3)))
    assert empty.shape == (0,)


def test_eq7_is_isotropic_quadratic_around_blend_of_formula5_and_centroid() -> None:
    """The structural claim of the module docstring, checked numerically."""
    mesh, interior = delaunay_mesh(60, seed=2)
    rng = np.random.default_rng(3)
    for v in interior[:10]:
        x = mesh.points[v]
        vol = mesh.volumes(v, x)
        omega = vol.sum()
        centroid = (vol[:, None] * mesh.points[mesh.star(v)].mean(axis=1)).sum(
            0
        ) / omega
        x_e = (mesh.formula5(v) + 4.0 * centroid) / 5.0
        np.testing.assert_allclose(mesh.unconstrained_min(v), x_e, atol=1e-6)
        for y in x + rng.normal(scale=0.1, size=(3, 3)):
            np.testing.assert_allclose(
                mesh.energy(v, y) - mesh.energy(v, x_e),
                1.25 * omega * np.sum((y - x_e) ** 2),
                rtol=1e-7,
                atol=1e-15,
            )


# ----------------------------------------------------------- optimisation


def test_interior_optimum_is_reached() -> None:
    """Where the unconstrained minimiser of E is well inside the kernel, take it."""
    mesh, interior = delaunay_mesh(250, seed=4)
    chosen = []
    for v in interior:
        xu = mesh.unconstrained_min(v)
        vol = mesh.volumes(v, mesh.points[v])
        if mesh.volumes(v, xu).min() > 0.2 * vol.mean():
            chosen.append((v, xu))
        if len(chosen) == 25:
            break
    assert len(chosen) == 25
    vs = np.array([v for v, _ in chosen])
    # The default q = 100 biases the optimum by at most ~exp(-q * min g / g_ref)
    # (about 2e-4 L here, for stars with a flat tet); q = 1000 removes the bias.
    for q, tol, rtol in ((None, 1e-3, 1e-6), (1000.0, 1e-6, 1e-12)):
        res = mesh.solve(vs, q=q, rng=0)
        assert res.success_mask.all()
        for k, (v, xu) in enumerate(chosen):
            assert np.linalg.norm(res.positions[k] - xu) < tol * mesh.scale(v)
            assert res.energy_after[k] <= res.energy_before[k]
            assert res.energy_after[k] == pytest.approx(mesh.energy(v, xu), rel=rtol)


def test_vertices_with_illegal_formula5_point() -> None:
    """The paper's use case: formula (5) would invert a tet, the fallback does not."""
    mesh, interior = delaunay_mesh(400, seed=5)
    bad = np.array(
        [v for v in interior if mesh.volumes(v, mesh.formula5(v)).min() <= 0.0]
    )
    assert len(bad) > 50
    res = mesh.solve(bad, rng=1)
    assert res.success_mask.mean() > 0.97
    achieved = []
    for k, v in enumerate(bad):
        x = res.positions[k]
        assert mesh.volumes(v, x).min() > 0.0
        assert res.energy_after[k] <= res.energy_before[k]
        if res.success_mask[k]:
            assert res.energy_after[k] < res.energy_before[k]
            e_c = mesh.energy(v, mesh.constrained_min(v))
            # feasible points cannot beat the constrained optimum
            assert res.energy_after[k] >= e_c * (1 - 1e-9)
            achieved.append(
                (res.energy_before[k] - res.energy_after[k])
                / (res.energy_before[k] - e_c)
            )
    # the q-margin costs only a small part of the achievable decrease
    assert np.median(achieved) > 0.9


@settings(derandomize=True, deadline=None, max_examples=40)
@given(
    n=st.integers(10, 120),
    seed=st.integers(0, 2**31),
    starts=st.integers(0, 6),
    chaos_iters=st.integers(0, 60),
    bfgs_iters=st.integers(0, 40),
    q=st.sampled_from([None, 5.0, 1000.0, 1e5]),
    alpha=st.sampled_from([None, 0.01, 1.0, 1e4]),
    require_decrease=st.booleans(),
)
def test_result_is_always_feasible(
    n: int,
    seed: int,
    starts: int,
    chaos_iters: int,
    bfgs_iters: int,
    q: float | None,
    alpha: float | None,
    require_decrease: bool,
) -> None:
    mesh, interior = delaunay_mesh(n, seed)
    assume(len(interior) > 0)
    res = mesh.solve(
        interior,
        starts=starts,
        chaos_iters=chaos_iters,
        bfgs_iters=bfgs_iters,
        q=q,
        alpha=alpha,
        require_decrease=require_decrease,
        rng=seed,
    )
    old = mesh.points[interior]
    assert res.positions.shape == (len(interior), 3)
    np.testing.assert_array_equal(
        res.positions[~res.success_mask], old[~res.success_mask]
    )
    assert not np.any(
        np.all(res.positions[res.success_mask] == old[res.success_mask], 1)
    )
    for k, v in enumerate(interior):
        assert mesh.volumes(v, res.positions[k]).min() > 0.0
    args = (mesh.points, mesh.tets, mesh.indptr, mesh.indices, interior)
    np.testing.assert_allclose(res.energy_before, local_energy(*args, old), rtol=1e-9)
    np.testing.assert_allclose(
        res.energy_after, local_energy(*args, res.positions), rtol=1e-9
    )
    if require_decrease:
        assert np.all(res.energy_after <= res.energy_before * (1 + 1e-12))


def test_dented_star_moves_to_the_kernel_boundary() -> None:
    mesh = dented_star()
    xu = mesh.unconstrained_min(0)
    assert mesh.volumes(0, xu).min() < 0  # the unconstrained optimum is illegal
    xc = mesh.constrained_min(0)
    np.testing.assert_allclose(xc, [0, 0, -0.5], atol=1e-6)  # the dent's apex
    res = mesh.solve(V0, rng=0)
    assert res.success_mask[0]
    assert mesh.volumes(0, res.positions[0]).min() > 0
    assert res.energy_after[0] < res.energy_before[0]
    # close to the apex, inside the kernel (below it)
    np.testing.assert_allclose(res.positions[0, :2], 0.0, atol=1e-6)
    assert -0.6 < res.positions[0, 2] < -0.5


@settings(derandomize=True, deadline=None, max_examples=30)
@example(  # near the constrained optimum the q-margin costs ~40 % of the gain
    h=1.0,
    depth=0.75,
    z=0.875,
    jitter=[0.0] * 18,
    angles=(0.0, 0.0, 0.0),
    log_scale=0.0,
    shift=(0.0, 0.0, 0.0),
)
@given(
    h=st.floats(0.5, 2.0),
    depth=st.floats(0.6, 0.95),
    z=st.floats(0.1, 0.9),
    jitter=st.lists(st.floats(-0.08, 0.08), min_size=18, max_size=18),
    angles=st.tuples(st.floats(0, 6.3), st.floats(0, 6.3), st.floats(0, 6.3)),
    log_scale=st.floats(-2.0, 2.0),
    shift=st.tuples(st.floats(-10, 10), st.floats(-10, 10), st.floats(-10, 10)),
)
def test_lopsided_star_is_improved_and_stays_valid(
    h: float,
    depth: float,
    z: float,
    jitter: list[float],
    angles: tuple[float, float, float],
    log_scale: float,
    shift: tuple[float, float, float],
) -> None:
    mesh = dented_star(
        h,
        depth,
        z,
        jitter=np.reshape(jitter, (6, 3)) * min(1.0, h),
        rot=rotation(*angles),
        scale=10.0**log_scale,
        shift=np.array(shift),
    )
    vol = mesh.volumes(0, mesh.points[0])
    # a valid star whose vertex is not already next to the constrained optimum
    # (there the q-margin may cost more than is to gain, and the vertex stays)
    assume(vol.min() > 0.2 * vol.mean())
    assume(mesh.volumes(0, mesh.unconstrained_min(0)).min() < 0)
    res = mesh.solve(V0, rng=7)
    assert res.success_mask[0]
    assert mesh.volumes(0, res.positions[0]).min() > 0
    e_before, e_after = res.energy_before[0], res.energy_after[0]
    assert e_after < e_before
    e_c = mesh.energy(0, mesh.constrained_min(0))
    # the finite-q margin keeps the flattened tet a few percent of a mean tet
    # thick, which costs part of the decrease: at least half of it remains
    assert e_c * (1 - 1e-9) <= e_after <= e_c + 0.5 * (e_before - e_c)


def test_margin_shrinks_as_q_grows() -> None:
    mesh = dented_star(1.0, 0.7, 0.3)
    xc = mesh.constrained_min(0)
    e_c = mesh.energy(0, xc)
    min_vols, energies = [], []
    for q in (30.0, 100.0, 1000.0, 1e4):
        res = mesh.solve(V0, q=q, rng=0)
        assert res.success_mask[0]
        min_vols.append(mesh.volumes(0, res.positions[0]).min())
        energies.append(res.energy_after[0])
    assert min(min_vols) > 0
    assert np.all(np.diff(min_vols) < 0)
    assert np.all(np.diff(energies) < 0)
    assert energies[-1] == pytest.approx(e_c, rel=1e-3)
    assert np.linalg.norm(res.positions[0] - xc) < 2e-3 * mesh.scale(0)


def test_unreachable_threshold_leaves_vertices_in_place() -> None:
    mesh, interior = delaunay_mesh(60, seed=6)
    res = mesh.solve(interior, vol_eps=10.0, rng=0)
    assert not res.success_mask.any()
    np.testing.assert_array_equal(res.positions, mesh.points[interior])
    np.testing.assert_array_equal(res.energy_after, res.energy_before)


def test_empty_batch_and_empty_star() -> None:
    mesh, _ = delaunay_mesh(20, seed=0)
    res = mesh.solve(np.empty(0, dtype=np.int64), rng=0)
    assert res.positions.shape == (0, 3) and res.success_mask.shape == (0,)
    pts = np.concatenate([mesh.points, [[5.0, 5.0, 5.0]]])
    indptr = np.append(mesh.indptr, mesh.indptr[-1])
    res = solve_fallback(pts, mesh.tets, indptr, mesh.indices, [len(pts) - 1], rng=0)
    assert not res.success_mask[0]
    np.testing.assert_array_equal(res.positions[0], pts[-1])
    assert res.energy_before[0] == res.energy_after[0] == 0.0


# ------------------------------------------------------------- invariances


@settings(derandomize=True, deadline=None, max_examples=25)
@given(
    log_scale=st.floats(-3.0, 3.0),
    shift=st.tuples(st.floats(-1e3, 1e3), st.floats(-1e3, 1e3), st.floats(-1e3, 1e3)),
)
def test_result_follows_translation_and_scaling(
    log_scale: float, shift: tuple[float, float, float]
) -> None:
    mesh, interior = delaunay_mesh(120, seed=8)
    bad = np.array(
        [v for v in interior if mesh.volumes(v, mesh.formula5(v)).min() <= 0.0]
    )
    s, t = 10.0**log_scale, np.array(shift)
    moved = Mesh(mesh.points * s + t, mesh.tets, orient=False)
    ref = mesh.solve(bad, rng=3)
    got = moved.solve(bad, rng=3)
    np.testing.assert_array_equal(got.success_mask, ref.success_mask)
    lengths = np.array([mesh.scale(v) for v in bad])[:, None]
    err = np.abs((got.positions - t) / s - ref.positions) / lengths
    # rounding of the shift, relative to the star size, plus solver tolerance
    tol = 1e-7 + 1e-12 * np.linalg.norm(t) / (s * lengths)
    assert np.all(err < tol)
    np.testing.assert_allclose(got.energy_after, ref.energy_after * s**5, rtol=1e-6)
    np.testing.assert_allclose(got.energy_before, ref.energy_before * s**5, rtol=1e-9)


def test_same_seed_same_result() -> None:
    mesh, interior = delaunay_mesh(150, seed=9)
    a = mesh.solve(interior, rng=42)
    b = mesh.solve(interior, rng=np.random.default_rng(42))
    for field in ("positions", "success_mask", "energy_before", "energy_after"):
        np.testing.assert_array_equal(getattr(a, field), getattr(b, field))


def test_seeds_only_change_the_starts() -> None:
    """Different chaos seeds still find (nearly) the same optimum."""
    mesh, interior = delaunay_mesh(150, seed=9)
    a = mesh.solve(interior, rng=1)
    b = mesh.solve(interior, rng=2)
    assert np.mean(np.isclose(a.energy_after, b.energy_after, rtol=1e-4)) > 0.95


def test_parallel_and_serial_kernels_agree(monkeypatch: pytest.MonkeyPatch) -> None:
    mesh, interior = delaunay_mesh(900, seed=10)
    vs = interior[:400]
    assert len(vs) >= fallback._PARALLEL_MIN_BATCH
    par = mesh.solve(vs, rng=5)
    monkeypatch.setattr(fallback, "_PARALLEL_MIN_BATCH", 10**9)
    ser = mesh.solve(vs, rng=5)
    for field in ("positions", "success_mask", "energy_before", "energy_after"):
        np.testing.assert_array_equal(getattr(par, field), getattr(ser, field))


def test_bad_arguments() -> None:
    mesh, interior = delaunay_mesh(20, seed=0)
    with pytest.raises(ValueError):
        mesh.solve(np.array([len(mesh.points)]))
    with pytest.raises(ValueError):
        mesh.solve(interior, q=0.0)
    with pytest.raises(ValueError):
        mesh.solve(interior, alpha=-1.0)
    with pytest.raises(ValueError):
        solve_fallback(mesh.points[:, :2], mesh.tets, mesh.indptr, mesh.indices, [0])


def test_inconsistent_star_data_leave_the_vertex_alone() -> None:
    mesh, interior = delaunay_mesh(40, seed=11)
    v = interior[0]
    foreign = np.nonzero(~np.any(mesh.tets == v, axis=1))[0][0]
    for bogus in (foreign, len(mesh.tets) + 5, -3):
        indices = mesh.indices.copy()
        indices[mesh.indptr[v]] = bogus
        res = solve_fallback(mesh.points, mesh.tets, mesh.indptr, indices, [v], rng=0)
        assert not res.success_mask[0]
        np.testing.assert_array_equal(res.positions[0], mesh.points[v])
        assert np.isnan(res.energy_before[0])
