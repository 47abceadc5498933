"""The compiled whole-array kernels (csrc/measures.cpp, csrc/stars.cpp) against
the numpy measures of :mod:`quality`, hand cases and direct numpy loops."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from odt_cli.engine import core
from odt_cli.engine.kernels import METRIC_IDS
from odt_cli.engine.quality import (
    dihedral_angles,
    mean_ratios,
    min_sines,
    numpy_measure_columns,
    odt_energies,
    radius_ratios,
    signed_volumes,
)
from odt_cli.engine.topology import TET_FACES, unique_edges, vertex_tets
from odt_cli.io import read_mesh

from .conftest import SAMPLES, oriented, random_cube

_core = core.load()

REGULAR = np.array([[1, 1, 1], [-1, 1, -1], [1, -1, -1], [-1, -1, 1]], dtype=float)

random_tets = arrays(
    np.float64, (8, 4, 3), elements=st.floats(-10, 10, allow_nan=False, width=64)
)


def numpy_unique_edges(tets: np.ndarray) -> np.ndarray:
    """Every edge once, lower index first, by one numpy sort (the reference)."""
    t = np.asarray(tets, dtype=np.int64)
    a = t[:, [0, 0, 0, 1, 1, 2]].ravel()
    b = t[:, [1, 2, 3, 2, 3, 3]].ravel()
    lo, hi = np.minimum(a, b), np.maximum(a, b)
    n = int(hi.max()) + 1 if len(hi) else 1
    keys = np.unique(lo * n + hi)  # one int64 sort, far cheaper than axis=0
    return np.stack([keys // n, keys % n], axis=1)


def as_mesh(tet_points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(m, 4, 3) corners as a points array and tets with unshared corners."""
    return tet_points.reshape(-1, 3).copy(), np.arange(4 * len(tet_points)).reshape(
        -1, 4
    )


@pytest.fixture(scope="module")
def sample() -> tuple[np.ndarray, np.ndarray]:
    """A 16k-tet sample mesh: enough tets for every thread to get a share."""
    mesh = read_mesh(SAMPLES / "cube_random.vtk")
    return np.ascontiguousarray(mesh.points), np.ascontiguousarray(mesh.tets)


def test_regular_flat_and_inverted_hand_cases():
    assert signed_volumes(REGULAR[None])[0] > 0
    pts = np.concatenate(
        [
            REGULAR,
            REGULAR[[0, 2, 1, 3]],  # the mirror image: inverted
            [[0, 0, 0], [1, 0, 0], [0, 1, 0], [1, 1, 0]],  # flat, four in a plane
            np.zeros((4, 3)),  # collapsed to a point
        ]
    )
    tets = np.arange(16).reshape(4, 4)
    for name, metric in METRIC_IDS.items():
        q = _core.tet_qualities(pts, tets, metric)
        assert q[0] == pytest.approx(1.0, abs=1e-14), name
        # same shape, opposite orientation (min_sine may exceed 1 by an ulp, so
        # combined's min picks a different term on each side)
        assert q[1] < 0 and q[1] == pytest.approx(-q[0], abs=1e-14), name
        assert q[2] == 0.0 and q[3] == 0.0, name
    assert _core.inverted_and_flat(pts, tets) == (1, 3)
    meas = _core.tet_measures(pts, tets)
    assert meas.shape == (4, 6) and meas.dtype == np.float64
    # regular tet of edge 2 sqrt 2: 6 V = 16, every dihedral arccos(1/3),
    # ODT energy |V| sum(l^2) / 20 = (8/3) (6 * 8) / 20
    assert meas[0, 0] == pytest.approx(16.0, rel=1e-15)
    assert meas[0, 1] == pytest.approx(1.0, abs=1e-14)
    assert meas[0, 2:4] == pytest.approx([np.arccos(1 / 3)] * 2, abs=1e-14)
    assert meas[0, 4] == pytest.approx(1.0, abs=1e-14)
    assert meas[0, 5] == pytest.approx(8 / 3 * 48 / 20, rel=1e-14)
    assert np.array_equal(meas[1, 1:], meas[0, 1:]) and meas[1, 0] == -16.0
    assert np.all(meas[2:, [0, 1, 4, 5]] == 0.0)


@settings(derandomize=True, deadline=None, max_examples=60)
@given(tp=random_tets)
def test_tet_qualities_match_the_numpy_measures(tp):
    # each metric id against quality.py's vectorised measure, signed by the
    # orientation; the arithmetic differs, so equal to round-off only
    points, tets = as_mesh(tp)
    vol = signed_volumes(tp)
    rho, sine, mr = radius_ratios(tp), min_sines(tp), mean_ratios(tp)
    ok = np.abs(vol) > 1e-9 * np.abs(tp).max() ** 3  # orientation well defined
    sign = np.sign(vol)
    expect = {
        "radius_ratio": sign * rho,
        "dihedral": sign * sine,
        "mean_ratio": sign * mr,
        # the smaller of the two signed figures (for an inverted tet the larger
        # magnitude)
        "combined": np.minimum(sign * sine, sign * rho),
    }
    for name, metric in METRIC_IDS.items():
        got = _core.tet_qualities(points, tets, metric)
        assert np.all(np.abs(got - expect[name])[ok] <= 1e-9), name
        assert np.all(np.abs(got) <= 1.0 + 1e-12), name


@settings(derandomize=True, deadline=None, max_examples=60)
@given(tp=random_tets)
def test_inverted_and_flat_match_numpy_volumes(tp):
    # a tet with a repeated corner too (volume exactly 0: flat, not inverted)
    tp = np.concatenate([tp, tp[:, [0, 1, 2, 0]]])
    points, tets = as_mesh(tp)
    vol6 = 6.0 * signed_volumes(tp)
    edges = tp[:, [0, 0, 0, 1, 1, 2]] - tp[:, [1, 2, 3, 2, 3, 3]]
    floor = 6e-12 * np.sqrt((edges**2).sum(axis=2).max(axis=1)) ** 3
    # the numpy volume differs from the kernel's in the last bits: leave out
    # tets at the threshold, where the two may disagree
    keep = ~((np.abs(np.abs(vol6) - floor) <= 1e-9 * floor) & (floor > 0))
    vol6, floor = vol6[keep], floor[keep]
    expect = (int(np.sum(vol6 < -floor)), int(np.sum(vol6 <= floor)))
    assert _core.inverted_and_flat(points, tets[keep]) == expect


@settings(derandomize=True, deadline=None, max_examples=40)
@given(tp=random_tets)
def test_tet_measures_match_the_numpy_columns(tp):
    points, tets = as_mesh(tp)
    got = _core.tet_measures(points, tets)
    ref = numpy_measure_columns(tp)
    dih = dihedral_angles(tp)
    # the reference's columns, spelled out: quality.py's measures
    assert np.array_equal(ref[:, 1], radius_ratios(tp))
    assert np.array_equal(ref[:, 2], dih.min(axis=1))
    assert np.array_equal(ref[:, 5], odt_energies(tp))
    scale = np.abs(ref).max(axis=0) + 1e-300
    assert np.all(np.abs(got - ref) <= 1e-9 * scale + 1e-12)


def test_face_rho_bounds_bound_every_tet_on_the_face(sample):
    points, tets = sample
    sub = tets[:2000]
    faces = np.ascontiguousarray(sub[:, TET_FACES].reshape(-1, 3))
    bound = _core.face_rho_bounds(points, faces)
    # the apex of each tet on the face is one candidate the ascent beats
    rho = np.repeat(radius_ratios(points[sub]), 4)
    assert np.all(rho <= bound + 1e-9)
    assert np.all(bound <= 1.0)
    # power-of-two scaling changes no rounding: the same bounds bit for bit
    assert np.array_equal(_core.face_rho_bounds(4.0 * points, faces), bound)
    tri = np.array([[0, 0, 0], [1, 0, 0], [2, 0, 0.0]])  # collinear: no apex helps
    assert _core.face_rho_bounds(tri, np.array([[0, 1, 2]]))[0] == 0.0


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_fill_stars_is_a_stable_counting_sort(seed):
    points, tets = random_cube(200, seed)
    flat = tets.astype(np.int64).reshape(-1)
    n = len(points)
    indptr = np.concatenate([[0], np.cumsum(np.bincount(flat, minlength=n))])
    got = _core.fill_stars(flat, indptr)
    assert got.dtype == np.int64
    assert np.array_equal(got, np.argsort(flat, kind="stable") // 4)
    assert np.array_equal(vertex_tets(tets, n)[1], got)
    with pytest.raises(ValueError):
        _core.fill_stars(flat, indptr[:-1])  # buckets do not add up
    bad = indptr.copy()
    bad[1] += 1  # bucket 0 one too large, bucket 1 one too small
    with pytest.raises(ValueError):
        _core.fill_stars(flat, bad)


@pytest.mark.parametrize("order", ["all", "shuffled_half"])
def test_greedy_colors_are_proper_and_greedy(order):
    points, tets = random_cube(400, seed=4)
    tets = oriented(points, tets)
    n = len(points)
    indptr, indices = vertex_tets(tets, n)
    rng = np.random.default_rng(5)
    vs = np.arange(n) if order == "all" else rng.permutation(n)[: n // 2]
    colors = _core.greedy_colors(indptr, indices, tets, vs, n)
    assert colors.dtype == np.int64 and colors.shape == (n,)
    chosen = np.zeros(n, dtype=bool)
    chosen[vs] = True
    assert np.all(colors[~chosen] == -1) and np.all(colors[chosen] >= 0)
    # proper: no two coloured corners of a tet share a colour
    for tet in tets:
        c = colors[tet][colors[tet] >= 0]
        assert len(np.unique(c)) == len(c)
    # greedy: each colour is the smallest free one when the vertex came
    position = np.full(n, n)
    position[vs] = np.arange(len(vs))
    for v in vs:
        star = np.unique(tets[indices[indptr[v] : indptr[v + 1]]])
        earlier = star[(position[star] < position[v]) & (star != v)]
        taken = set(colors[earlier].tolist())
        assert colors[v] == min(set(range(len(taken) + 1)) - taken)
    with pytest.raises(ValueError):
        _core.greedy_colors(indptr, indices, tets, np.array([n]), n)
    # what the listed stars read must be in range: a star's tet, a tet's corner,
    # the star's slice of indices (stars of vertices not listed are not read)
    v = int(vs[0])
    star = slice(int(indptr[v]), int(indptr[v + 1]))
    for damage in ("tet", "corner", "slice"):
        ix, tt, ip = indices.copy(), tets.copy(), indptr.copy()
        if damage == "tet":
            ix[star.start] = len(tets)
        elif damage == "corner":
            tt[ix[star.start], 0] = n
        else:
            ip[v + 1 :] = len(ix) + 1
        with pytest.raises(ValueError, match="out of range"):
            _core.greedy_colors(ip, ix, tt, np.array([v]), n)
    w = int(np.setdiff1d(np.arange(n), vs)[0]) if order != "all" else None
    if w is not None:
        ix = indices.copy()
        ix[indptr[w]] = len(tets)  # an unlisted star: never read
        rest = np.setdiff1d(vs, np.unique(tets[indices[indptr[w] : indptr[w + 1]]]))
        _core.greedy_colors(indptr, ix, tets, rest[:5], n)


@pytest.mark.parametrize("seed", [0, 1])
def test_unique_edges_match_numpy_unique(seed):
    points, tets = random_cube(300, seed)
    tets = np.concatenate([tets, [[0, 1, 2, 0]]])  # a repeated corner: edge (0, 0)
    pairs = np.sort(tets[:, [0, 0, 0, 1, 1, 2, 1, 2, 3, 2, 3, 3]].reshape(-1, 2, 6), 1)
    expect = np.unique(pairs.transpose(0, 2, 1).reshape(-1, 2), axis=0)
    got = unique_edges(tets)
    assert got.dtype == np.int64 and np.array_equal(got, expect)
    assert np.array_equal(got, numpy_unique_edges(tets))  # sizing.py's version
    assert unique_edges(np.zeros((0, 4), dtype=np.int64)).shape == (0, 2)
    with pytest.raises(ValueError):
        unique_edges(np.array([[0, 1, 2, -1]]))


def test_largest_star_matches_numpy():
    points, tets = random_cube(300, seed=6)
    n = len(points)
    indptr, _ = vertex_tets(tets, n)
    sizes = np.diff(indptr)
    for vs in (np.arange(n), np.arange(0, n, 7), np.array([], dtype=np.int64)):
        assert _core.largest_star(indptr, vs) == max(1, int(sizes[vs].max(initial=0)))


def test_blocked_qualities_are_the_per_tet_ones_bit_for_bit(sample):
    """tet_qualities runs blocks of tets through vectorised lane loops;
    carried_qualities with nothing kept measures tet by tet with the scalar
    helpers: the same bits, over a count that is no multiple of a block, with
    inverted, flat and collapsed tets among them."""
    points, tets = sample
    pert = points + np.random.default_rng(3).normal(scale=0.03, size=points.shape)
    bad = tets[:1001].copy()
    bad[::3, [0, 1]] = bad[::3, [1, 0]]  # inverted
    bad[1::7, 1] = bad[1::7, 0]  # a repeated corner: flat
    odd = np.ascontiguousarray(np.concatenate([bad, tets[1001:]])[:-37])
    nothing = np.zeros(len(odd), dtype=bool)
    for name, metric in METRIC_IDS.items():
        for pts in (points, pert):
            blocked = _core.tet_qualities(pts, odd, metric, threads=2)
            scalar = _core.carried_qualities(
                pts, odd, metric, np.zeros(0), nothing, np.zeros(0, dtype=bool)
            )
            assert blocked.tobytes() == scalar.tobytes(), name
            assert (blocked < 0).any() and (blocked == 0).any(), name


def test_results_do_not_depend_on_the_thread_count(sample):
    points, tets = sample
    for metric in METRIC_IDS.values():
        one = _core.tet_qualities(points, tets, metric, threads=1)
        two = _core.tet_qualities(points, tets, metric, threads=2)
        assert one.tobytes() == two.tobytes()
    pert = points + np.random.default_rng(8).normal(scale=0.02, size=points.shape)
    assert _core.inverted_and_flat(pert, tets, threads=1) == _core.inverted_and_flat(
        pert, tets, threads=2
    )
    assert _core.inverted_and_flat(pert, tets, threads=2)[0] > 0
    one = _core.tet_measures(points, tets, threads=1)
    assert one.tobytes() == _core.tet_measures(points, tets, threads=2).tobytes()
    faces = np.ascontiguousarray(tets[:300, 1:])
    one = _core.face_rho_bounds(points, faces, threads=1)
    assert one.tobytes() == _core.face_rho_bounds(points, faces, threads=2).tobytes()


def test_bad_arguments_raise_value_errors(sample):
    points, tets = sample
    with pytest.raises(ValueError):
        _core.tet_qualities(points, tets, 4)
    with pytest.raises(TypeError):  # not (m, 4)
        _core.tet_measures(points, tets[:, :3])


def _atan2_extremes(tp: np.ndarray) -> np.ndarray:
    """Smallest and largest dihedral angle of each tet by a direct loop: atan2 of
    all six normal pairs, in the kernel's arithmetic (Python floats are doubles,
    and the core is built with -ffp-contract=off)."""
    faces = ((1, 2, 3), (0, 3, 2), (0, 1, 3), (0, 2, 1))  # csrc/tet.hpp face_normals
    out = np.empty((len(tp), 2))
    for t, p in enumerate(tp.tolist()):
        nrm = []
        for a, b, c in faces:
            u = [p[b][i] - p[a][i] for i in range(3)]
            w = [p[c][i] - p[a][i] for i in range(3)]
            nrm.append(
                (
                    u[1] * w[2] - u[2] * w[1],
                    u[2] * w[0] - u[0] * w[2],
                    u[0] * w[1] - u[1] * w[0],
                )
            )
        angles = []
        for i in range(4):
            for j in range(i + 1, 4):
                n, m = nrm[i], nrm[j]
                cx = n[1] * m[2] - n[2] * m[1]
                cy = n[2] * m[0] - n[0] * m[2]
                cz = n[0] * m[1] - n[1] * m[0]
                dot = n[0] * m[0] + n[1] * m[1] + n[2] * m[2]
                angles.append(math.atan2(math.sqrt(cx * cx + cy * cy + cz * cz), -dot))
        out[t] = min(angles), max(angles)
    return out


def test_dihedral_extremes_are_those_of_all_six_atan2_bit_for_bit():
    # tet_measures ranks the six angles by a pseudo-angle and takes atan2 only
    # near the extremes: ties (regular tets, integer corners, perturbations at
    # round-off) are where a wrong pick would show
    rng = np.random.default_rng(7)
    tp = np.concatenate(
        [
            REGULAR[None].repeat(4, axis=0),
            REGULAR[None] + 1e-13 * rng.standard_normal((300, 4, 3)),
            REGULAR[None] + 1e-7 * rng.standard_normal((300, 4, 3)),
            rng.integers(-2, 3, (600, 4, 3)).astype(float),
            rng.uniform(-10, 10, (300, 4, 3)),
            rng.uniform(-1, 1, (100, 4, 3)) * [1.0, 1.0, 1e-9],
        ]
    )
    points, tets = as_mesh(tp)
    got = _core.tet_measures(points, tets)[:, 2:4]
    ref = _atan2_extremes(tp)
    same = (got == ref) | (np.isnan(got) & np.isnan(ref))
    assert same.all(), np.flatnonzero(~same.all(axis=1))[:5]
