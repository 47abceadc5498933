"""Tests of the C++ flip kernels (csrc/flip_predicates.hpp, flips.cpp,
removal.cpp, flip_loops.cpp) through ``_core`` and the retriangulate drivers.

The predicates are checked against exact rational arithmetic on the same float
inputs (:class:`fractions.Fraction`); the drivers' results against numpy
computations that do not use the engine: volumes by determinants, neighbours
and boundaries by sorting faces, circumspheres by a linear solve.
"""

from __future__ import annotations

from fractions import Fraction

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from odt_cli.engine import core
from odt_cli.engine import retriangulate as rt
from odt_cli.engine.mesh import TetMesh
from odt_cli.engine.retriangulate import flip_to_delaunay, flip_to_quality

from .conftest import carved_two_region, random_cube

_core = core.load()
SETTINGS = settings(derandomize=True, deadline=None, max_examples=40)
FACES = np.array([[1, 2, 3], [0, 2, 3], [0, 1, 3], [0, 1, 2]])
# Round-off of the scaled predicates, in units of l^3 (orient) and L^5
# (insphere): a few dozen roundings of terms at most that large.
TOL = 1e-13


# --------------------------------------------------------------------------------
# exact references


def _q(p: np.ndarray) -> list[Fraction]:
    return [Fraction(float(x)) for x in p]


def _sub(a: list[Fraction], b: list[Fraction]) -> list[Fraction]:
    return [x - y for x, y in zip(a, b, strict=True)]


def _dot(a: list[Fraction], b: list[Fraction]) -> Fraction:
    return sum((x * y for x, y in zip(a, b, strict=True)), Fraction(0))


def _det3(a: list[Fraction], b: list[Fraction], c: list[Fraction]) -> Fraction:
    return (
        a[0] * (b[1] * c[2] - b[2] * c[1])
        - a[1] * (b[0] * c[2] - b[2] * c[0])
        + a[2] * (b[0] * c[1] - b[1] * c[0])
    )


def exact_orient(p: np.ndarray) -> tuple[Fraction, Fraction]:
    """det(b - a, c - a, d - a) of the float corners, exactly, and l_max^2."""
    a, b, c, d = (_q(x) for x in p)
    det = _det3(_sub(b, a), _sub(c, a), _sub(d, a))
    pts = [a, b, c, d]
    l2 = max(_dot(_sub(x, y), _sub(x, y)) for i, x in enumerate(pts) for y in pts[:i])
    return det, l2


def exact_power(p: np.ndarray) -> tuple[Fraction, Fraction, Fraction]:
    """(6 V of abcd, R^2 - |e - centre|^2, L^2) exactly: the circumcentre of abcd
    by Cramer's rule, L the largest distance from e to a, b, c, d."""
    a, b, c, d, e = (_q(x) for x in p)
    rows = [_sub(b, a), _sub(c, a), _sub(d, a)]
    rhs = [_dot(r, r) / 2 for r in rows]
    det = _det3(*rows)
    cols = [[r[k] for r in rows] for k in range(3)]
    x = []
    for k in range(3):
        m = [list(col) for col in cols]
        m[k] = rhs
        x.append(_det3(*[[m[j][i] for j in range(3)] for i in range(3)]) / det)
    centre = [a[k] + x[k] for k in range(3)]
    r2 = _dot(_sub(a, centre), _sub(a, centre))
    power = r2 - _dot(_sub(e, centre), _sub(e, centre))
    l2 = max(_dot(_sub(y, e), _sub(y, e)) for y in (a, b, c, d))
    return det, power, l2


def scaled(value: Fraction, l2: Fraction, power: float) -> float:
    """value / l^power as a float, l = sqrt(l2)."""
    return float(value) / float(l2) ** (power / 2)


def orient(points: np.ndarray) -> float:
    return float(_core.flip_orient_scaled(points, np.arange(4)[None])[0])


def insphere(points: np.ndarray) -> float:
    return float(_core.flip_insphere_scaled(points, np.arange(5)[None])[0])


def positive(p: np.ndarray) -> np.ndarray:
    """The corners with the first two swapped if abcd is negative."""
    det, _ = exact_orient(p[:4])
    return p[[1, 0, 2, 3, *range(4, len(p))]] if det < 0 else p


# --------------------------------------------------------------------------------
# predicates


@given(
    seed=st.integers(0, 2**32 - 1),
    scale=st.floats(1e-3, 1e3),
    offset=st.floats(0.0, 10.0),
)
@SETTINGS
def test_orient_matches_exact_determinant(
    seed: int, scale: float, offset: float
) -> None:
    rng = np.random.default_rng(seed)
    p = scale * (offset + rng.standard_normal((4, 3)))
    det, l2 = exact_orient(p)
    got = orient(p)
    assert abs(got - scaled(det, l2, 3)) <= TOL
    assert np.sign(got) == np.sign(det)


@pytest.mark.parametrize("delta", [0.0, 1e-16, -1e-16, 1e-13, -1e-13, 1e-9, -1e-9])
@pytest.mark.parametrize("seed", range(8))
def test_orient_near_coplanar(delta: float, seed: int) -> None:
    rng = np.random.default_rng(seed)
    a, b, c = rng.standard_normal((3, 3))
    normal = np.cross(b - a, c - a)
    normal /= np.linalg.norm(normal)
    s, t = rng.uniform(-1.0, 2.0, 2)
    d = a + s * (b - a) + t * (c - a) + delta * normal
    p = np.array([a, b, c, d])
    det, l2 = exact_orient(p)
    got = orient(p)
    assert abs(got - scaled(det, l2, 3)) <= TOL
    if abs(got) > TOL:
        assert np.sign(got) == np.sign(det)
    # the robustness claim of the flips: "safely positive" is truly positive
    if got > rt.VOLUME_EPS:
        assert det > 0
    # the quality's built-in test gives the same verdict, bit for bit
    q = _core.flip_tet_quality(p, 0, 0, 1, 2, 3, check=True)
    assert (q == -np.inf) == (not got > rt.VOLUME_EPS)


@given(seed=st.integers(0, 2**32 - 1), scale=st.floats(1e-3, 1e3))
@SETTINGS
def test_insphere_matches_exact_circumsphere(seed: int, scale: float) -> None:
    rng = np.random.default_rng(seed)
    p = positive(scale * rng.standard_normal((5, 3)))
    det, power, l2 = exact_power(p)
    got = insphere(p)
    # the lifted determinant is 6 V (R^2 - |e - c|^2): > 0 exactly inside
    assert abs(got - scaled(det * power, l2, 5)) <= TOL
    assert np.sign(got) == np.sign(power)


@pytest.mark.parametrize("delta", [0.0, 1e-15, -1e-15, 1e-12, -1e-12, 1e-8, -1e-8])
@pytest.mark.parametrize("seed", range(8))
def test_insphere_near_cospherical(delta: float, seed: int) -> None:
    rng = np.random.default_rng(seed)
    centre = rng.standard_normal(3)
    dirs = rng.standard_normal((5, 3))
    dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
    radius = np.array([1.0, 1.0, 1.0, 1.0, 1.0 + delta])
    p = positive(centre + radius[:, None] * dirs)
    det, power, l2 = exact_power(p)
    if det * det < Fraction(1, 10**6) * l2**3:
        pytest.skip("abcd nearly flat for this seed")
    got = insphere(p)
    assert abs(got - scaled(det * power, l2, 5)) <= TOL
    if abs(got) > TOL:
        assert np.sign(got) == np.sign(power)
    if got > rt.INSPHERE_EPS:  # the Delaunay flips' trigger
        assert power > 0


@pytest.mark.parametrize("offset", [0.0, 1e5])
def test_cospherical_lattice_scores_zero(offset: float) -> None:
    # cube corners: every five are on one sphere, and integer coordinates make
    # every difference exact
    corners = np.array(
        [[x, y, z] for x in (0, 1) for y in (0, 1) for z in (0, 1)], dtype=float
    )
    p = positive(corners[[0, 1, 2, 4, 7]] + offset)
    det, power, _ = exact_power(p)
    assert det != 0 and power == 0
    assert abs(insphere(p)) <= TOL < rt.INSPHERE_EPS


def test_constants_agree_with_python() -> None:
    assert _core.FLIP_SINE_RHO_WEIGHT == rt.SINE_RHO_WEIGHT
    assert rt.MAX_SANDWICH == rt.MAX_RING - 2


# --------------------------------------------------------------------------------
# drivers


def volumes(points: np.ndarray, tets: np.ndarray) -> np.ndarray:
    p = points[tets]
    return np.linalg.det(p[:, 1:] - p[:, :1]) / 6.0


def face_keys(tets: np.ndarray) -> np.ndarray:
    """(m * 4, 3) sorted vertex triples of every (tet, local face)."""
    return np.sort(tets[:, FACES].reshape(-1, 3), axis=1)


def neighbours_by_sorting(tets: np.ndarray) -> np.ndarray:
    """The tet across each face (-1 if none), from sorting the face triples."""
    keys = face_keys(tets)
    order = np.lexsort(keys.T[::-1])
    sk = keys[order]
    same = (sk[1:] == sk[:-1]).all(axis=1)
    out = np.full(len(keys), -1, dtype=np.int64)
    i = np.flatnonzero(same)
    out[order[i]] = order[i + 1] // 4
    out[order[i + 1]] = order[i] // 4
    return out.reshape(-1, 4)


def triples(tets: np.ndarray, mask: np.ndarray) -> set[tuple[int, ...]]:
    return set(map(tuple, face_keys(tets)[mask.ravel()].tolist()))


def assert_valid(
    points: np.ndarray, tets: np.ndarray, locked: np.ndarray, result: rt.FlipResult
) -> None:
    """Positive tets, consistent neighbours, the locked faces and the boundary
    kept, the same volume."""
    out = result.tets
    assert (volumes(points, out) > 0).all()
    np.testing.assert_array_equal(result.neighbors, neighbours_by_sorting(out))
    # a face locked on either side of the input is locked, on both sides, in
    # the output, and no other face is
    locked_in = triples(tets, locked)
    on_locked = [f in locked_in for f in map(tuple, face_keys(out).tolist())]
    np.testing.assert_array_equal(result.locked.ravel(), on_locked)
    assert triples(out, result.locked) == locked_in
    boundary_in = triples(tets, neighbours_by_sorting(tets) < 0)
    assert triples(out, result.neighbors < 0) == boundary_in
    assert volumes(points, out).sum() == pytest.approx(
        volumes(points, tets).sum(), rel=1e-12
    )
    assert ((result.parent >= 0) & (result.parent < len(tets))).all()


def perturbed_cube(
    n: int, seed: int, scale: float = 0.04
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """random_cube with its interior points moved, moves that invert undone."""
    points, tets = random_cube(n, seed)
    tets = np.where(volumes(points, tets)[:, None] < 0, tets[:, [1, 0, 2, 3]], tets)
    locked = neighbours_by_sorting(tets) < 0
    fixed = np.zeros(len(points), dtype=bool)
    fixed[np.unique(face_keys(tets)[locked.ravel()])] = True
    rng = np.random.default_rng(seed)
    moved = points.copy()
    moved[~fixed] += scale * rng.standard_normal((int((~fixed).sum()), 3))
    while True:
        bad = np.unique(tets[volumes(moved, tets) <= 1e-12])
        if len(bad) == 0:
            return moved, tets, locked
        moved[bad] = points[bad]


def violations(points: np.ndarray, result: rt.FlipResult) -> np.ndarray:
    """6 V (R^2 - |e - c|^2) / L^5 of every unlocked interior face (t, k), e the
    apex across it: circumcentres by a linear solve."""
    tets, nbr = result.tets, result.neighbors
    t, k = np.nonzero((nbr >= 0) & ~result.locked)
    o = nbr[t, k]
    face = np.sort(tets[t[:, None], FACES[k]], axis=1)
    other = np.sort(tets[o], axis=1)
    # the apex: the vertex of o not on the face
    on = (other[:, :, None] == face[:, None, :]).any(axis=2)
    e = other[~on]
    p = points[tets[t]]
    a = p[:, 1:] - p[:, :1]
    rhs = 0.5 * (a**2).sum(axis=2)
    centre = np.linalg.solve(a, rhs[..., None])[..., 0] + p[:, 0]
    r2 = ((p[:, 0] - centre) ** 2).sum(axis=1)
    power = r2 - ((points[e] - centre) ** 2).sum(axis=1)
    l2 = ((p - points[e][:, None]) ** 2).sum(axis=2).max(axis=1)
    return np.linalg.det(a) * power / l2**2.5


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_delaunay_result_is_valid_and_locally_delaunay(seed: int) -> None:
    points, tets, locked = perturbed_cube(400, seed)
    before = flip_to_delaunay(points, tets, locked, max_flips=0)
    assert (violations(points, before) > 1e-3).any()  # there is work to do
    result = flip_to_delaunay(points, tets, locked)
    assert result.n_flips > 0
    assert_valid(points, tets, locked, result)
    # no unlocked face left with its apex inside (the kernels' tolerance, plus
    # the round-off of this check)
    assert violations(points, result).max() <= rt.INSPHERE_EPS + 1e-12


def two_region() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    mesh: TetMesh = carved_two_region(500, seed=5)
    return np.array(mesh.points), np.array(mesh.tets), np.array(mesh.locked_faces)


@pytest.mark.parametrize("objective", ["min", "sum"])
@pytest.mark.parametrize("metric", rt.METRICS)
def test_quality_result_is_valid(objective: str, metric: str) -> None:
    points, tets, locked = two_region()
    d = flip_to_delaunay(points, tets, locked)
    assert_valid(points, tets, locked, d)
    q = flip_to_quality(points, d.tets, d.locked, metric=metric, objective=objective)
    assert q.n_flips > 0
    assert_valid(points, d.tets, d.locked, q)
    # flips stay inside one region (interfaces are locked) and new tets inherit
    # from a tet of it: each region keeps its volume
    regions = carved_two_region(500, seed=5).regions
    for r in (1, 2):
        inside = regions[d.parent[q.parent]] == r
        assert volumes(points, q.tets[inside]).sum() == pytest.approx(
            volumes(points, tets[regions == r]).sum(), rel=1e-12
        )


def test_threads_do_not_change_results() -> None:
    points, tets, locked = perturbed_cube(1500, 7)
    assert len(tets) > 2 * 2048  # so that two threads share the scans
    runs = []
    try:
        for n in (1, 2):
            core.set_threads(n)
            d = flip_to_delaunay(points, tets, locked)
            runs.append(
                [
                    d,
                    flip_to_quality(points, tets, locked, metric="min_sine"),
                    flip_to_quality(points, d.tets, d.locked, objective="sum"),
                ]
            )
    finally:
        core.set_threads(None)
    for a, b in zip(*runs, strict=True):
        assert a.n_flips > 0 and a.n_flips_by_kind == b.n_flips_by_kind
        for name in ("tets", "neighbors", "locked", "parent"):
            np.testing.assert_array_equal(getattr(a, name), getattr(b, name))


def test_kernels_reject_out_of_range_indices() -> None:
    points, tets, locked = perturbed_cube(50, 0)
    nbr = neighbours_by_sorting(tets)
    nbr[0, 0] = len(tets)
    with pytest.raises(ValueError, match="neighbor"):
        _core.flip_delaunay(points, tets, nbr, locked, 100, 10, -1, np.inf, 1)
    bad = tets.copy()
    bad[0, 0] = len(points)
    with pytest.raises(ValueError, match="tet index"):
        _core.flip_delaunay(points, bad, nbr * 0 - 1, locked, 100, 10, -1, np.inf, 1)


@pytest.mark.parametrize("seed", [0, 1])
def test_capacity_never_changes_a_result(seed: int) -> None:
    """Started with no spare slot, the kernels grow their storage (uninitialised
    past the slots in use) many times over, and give the same mesh as with the
    default spare: growing must keep every slot in use and touch nothing else."""
    points, tets, locked = perturbed_cube(400, seed)
    nbr = neighbours_by_sorting(tets)
    lk = np.ascontiguousarray(locked)
    runs = {}
    for cap in (len(tets), rt._capacity(len(tets))):
        delaunay = _core.flip_delaunay(
            points,
            tets,
            nbr,
            lk,
            cap=cap,
            max_flips=20 * len(tets),
            guard=-1,
            guard_floor=np.inf,
            threads=2,
        )
        quality = [
            _core.flip_quality(
                points,
                tets,
                nbr,
                lk,
                cap=cap,
                cand=np.ones(len(tets), bool),
                metric=0,
                objective=objective,
                min_gain=1e-9,
                floor=np.nan,
                skip_above=np.inf,
                max_passes=10,
                max_flips=20 * len(tets),
                guard=-1,
                guard_floor=np.inf,
                threads=2,
            )
            for objective in (0, 1)
        ]
        runs[cap] = [delaunay, *quality]
    small, default = runs.values()
    for a, b in zip(small, default, strict=True):
        assert int(a[-1].sum()) > 0  # flips were made
        for x, y in zip(a, b, strict=True):
            np.testing.assert_array_equal(x, y)
    for result in small:
        assert (volumes(points, result[0]) > 0).all()
        np.testing.assert_array_equal(result[1], neighbours_by_sorting(result[0]))
