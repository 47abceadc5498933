"""Quality measures against closed forms and invariances."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays
from scipy.spatial.transform import Rotation

from odt_cli.engine.quality import (
    dihedral_angles,
    mean_ratios,
    min_sines,
    odt_energies,
    radius_ratios,
    signed_volumes,
)

RIGHT = np.array([[[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]]], dtype=float)


def test_regular_tet_is_perfect(regular_tet):
    # a regular tet has rho = 1, mean ratio 1 and all dihedrals arccos(1/3)
    assert np.allclose(radius_ratios(regular_tet), 1.0)
    assert np.allclose(mean_ratios(regular_tet), 1.0)
    assert np.allclose(min_sines(regular_tet), 1.0)
    assert np.allclose(dihedral_angles(regular_tet), np.arccos(1.0 / 3.0))
    # edge 2 sqrt 2: V = a^3 / (6 sqrt 2) = 8/3, and this corner order is negative
    assert np.isclose(abs(signed_volumes(regular_tet)[0]), 8.0 / 3.0)


def test_right_corner_tet():
    # r_in = 1 / (3 + sqrt 3), R = sqrt(3)/2  =>  rho = 3 r / R = sqrt(3) - 1
    assert np.isclose(radius_ratios(RIGHT)[0], np.sqrt(3.0) - 1.0)
    ang = np.sort(np.degrees(dihedral_angles(RIGHT)[0]))
    # three right angles at the corner edges, three arccos(1/sqrt 3) at the far ones
    assert np.allclose(ang[3:], 90.0)
    assert np.allclose(ang[:3], np.degrees(np.arccos(1 / np.sqrt(3.0))))
    assert np.isclose(signed_volumes(RIGHT)[0], 1.0 / 6.0)
    # Q = |T|/20 * sum l^2 = (1/6)/20 * (3 * 1 + 3 * 2)
    assert np.isclose(odt_energies(RIGHT)[0], 9.0 / 120.0)


def test_flat_tet_scores_zero():
    flat = np.array([[[0, 0, 0], [1, 0, 0], [0, 1, 0], [1, 1, 0]]], dtype=float)
    assert radius_ratios(flat)[0] == 0.0
    assert mean_ratios(flat)[0] == 0.0
    assert set(np.round(np.degrees(dihedral_angles(flat)[0]))) <= {0.0, 180.0}
    collapsed = np.zeros((1, 4, 3))
    assert radius_ratios(collapsed)[0] == 0.0
    assert np.isfinite(dihedral_angles(collapsed)).all()


def test_odt_energy_matches_quadrature():
    # independent: Monte Carlo-free exact check with the Grundmann-Moeller-like
    # degree-2 rule on the interpolation error f_I - f for f = |x|^2
    rng = np.random.default_rng(0)
    p = rng.normal(size=(1, 4, 3))
    # sample barycentric points on a fine lattice and integrate numerically
    k = 60
    idx = np.array(
        [
            (a, b, c)
            for a in range(k + 1)
            for b in range(k + 1 - a)
            for c in range(k + 1 - a - b)
        ]
    )
    lam = np.column_stack([idx, k - idx.sum(axis=1)]) / k
    x = lam @ p[0]
    err = lam @ (p[0] ** 2).sum(axis=1) - (x**2).sum(axis=1)
    # lattice average of a quadratic over a simplex converges at O(1/k^2)
    approx = err.mean() * abs(signed_volumes(p)[0])
    assert np.isclose(odt_energies(p)[0], approx, rtol=0.05)


tets_strategy = arrays(
    np.float64, (3, 4, 3), elements=st.floats(-10, 10, allow_nan=False, width=64)
)


@settings(derandomize=True, deadline=None, max_examples=60)
@given(
    tets=tets_strategy,
    scale=st.floats(1e-3, 1e3),
    shift=arrays(np.float64, 3, elements=st.floats(-100, 100)),
    rot=st.integers(0, 2**31 - 1),
    perm=st.permutations(range(4)),
)
def test_invariant_under_similarity_and_order(tets, scale, shift, rot, perm):
    tp = tets
    rho = radius_ratios(tp)
    keep = rho > 1e-3  # near-flat tets are ill-conditioned; invariance is for real tets
    if not keep.any():
        return
    tp = tp[keep]
    r = Rotation.random(random_state=rot).as_matrix()
    moved = (tp @ r.T) * scale + shift
    reordered = tp[:, list(perm)]
    for f in (radius_ratios, mean_ratios, min_sines):
        base = f(tp)
        assert np.allclose(f(moved), base, rtol=1e-6, atol=1e-9)
        assert np.allclose(f(reordered), base, rtol=1e-9, atol=1e-12)
    assert np.allclose(
        np.sort(dihedral_angles(moved), axis=1),
        np.sort(dihedral_angles(tp), axis=1),
        atol=1e-6,
    )
    assert np.allclose(
        np.sort(dihedral_angles(reordered), axis=1),
        np.sort(dihedral_angles(tp), axis=1),
        atol=1e-9,
    )
    v = signed_volumes(tp)
    assert np.allclose(np.abs(signed_volumes(moved)), np.abs(v) * scale**3, rtol=1e-6)
    assert np.allclose(odt_energies(moved), odt_energies(tp) * scale**5, rtol=1e-6)


def test_dihedral_angles_match_normals():
    # independent check: interior angle equals arccos of minus the normals' cosine
    rng = np.random.default_rng(5)
    tp = rng.normal(size=(50, 4, 3))
    ang = dihedral_angles(tp)
    faces = [[1, 2, 3], [0, 3, 2], [0, 1, 3], [0, 2, 1]]
    pairs = [(2, 3), (1, 3), (1, 2), (0, 3), (0, 2), (0, 1)]
    for t in range(5):
        normals = []
        for f in faces:
            a, b, c = tp[t, f]
            n = np.cross(b - a, c - a)
            normals.append(n / np.linalg.norm(n))
        for e, (i, j) in enumerate(pairs):
            expect = np.pi - np.arccos(np.clip(normals[i] @ normals[j], -1, 1))
            assert np.isclose(ang[t, e], expect, atol=1e-7)


@settings(derandomize=True, deadline=None, max_examples=40)
@given(tets=tets_strategy)
def test_compiled_measures_match_numpy(tets):
    # the compiled one-pass kernel that `summarize` uses in the engine against the
    # numpy reference measures, on random tets of both orientations (some flat)
    from odt_cli.engine.kernels import tet_measures
    from odt_cli.engine.quality import numpy_measure_columns

    # plus a collapsed tet and tets with a repeated corner (volume exactly 0)
    tp = np.concatenate([tets, np.zeros((1, 4, 3)), tets[:, [0, 1, 2, 0]]])
    points = tp.reshape(-1, 3)
    idx = np.arange(len(points)).reshape(-1, 4)
    got = tet_measures(points, idx)
    ref = numpy_measure_columns(tp)
    # the numpy path's columns are this module's measures, column by column
    dih = dihedral_angles(tp)
    assert np.array_equal(ref[:, 0], 6.0 * signed_volumes(tp))
    assert np.array_equal(ref[:, 1], radius_ratios(tp))
    assert np.array_equal(ref[:, 2], dih.min(axis=1))
    assert np.array_equal(ref[:, 3], dih.max(axis=1))
    assert np.array_equal(ref[:, 4], mean_ratios(tp))
    assert np.array_equal(ref[:, 5], odt_energies(tp))
    scale = np.abs(ref).max(axis=0) + 1e-300
    assert np.all(np.abs(got - ref) <= 1e-9 * scale + 1e-12)


def test_stats_measures_do_not_load_numba():
    # `odt stats` must stay quick in a cold process: its summary runs the compiled
    # core's one-pass kernel and never imports numba (about 0.5 s to load)
    import subprocess
    import sys

    code = (
        "import sys, numpy as np\n"
        "from odt_cli.engine.mesh import TetMesh\n"
        "from odt_cli.engine.quality import summarize\n"
        "p = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1.0]])\n"
        "s = summarize(TetMesh.from_arrays(p, np.array([[0, 1, 2, 3]])))\n"
        "assert abs(s.volume - 1 / 6) < 1e-15, s.volume\n"
        "assert 'numba' not in sys.modules\n"
    )
    subprocess.run([sys.executable, "-c", code], check=True)


def grid_best_apex(tri: np.ndarray, k: int = 25) -> float:
    """Best radius ratio over a grid of apex positions (independent, numpy)."""
    a, b, c = tri
    n = np.cross(b - a, c - a)
    n /= np.linalg.norm(n)
    e1 = (b - a) / np.linalg.norm(b - a)
    e2 = np.cross(n, e1)
    size = max(np.linalg.norm(b - a), np.linalg.norm(c - a), np.linalg.norm(c - b))
    cen = tri.mean(axis=0)
    s = np.linspace(-1.0, 1.0, k) * size
    h = np.linspace(0.02, 1.5, k) * size
    u, v, w = np.meshgrid(s, s, h, indexing="ij")
    apex = cen + u.reshape(-1, 1) * e1 + v.reshape(-1, 1) * e2 + w.reshape(-1, 1) * n
    tp = np.concatenate(
        [np.repeat(tri[None], len(apex), axis=0), apex[:, None]], axis=1
    )
    return float(radius_ratios(tp).max())


@settings(derandomize=True, deadline=None, max_examples=25)
@given(tri=arrays(np.float64, (3, 3), elements=st.floats(-5, 5, width=64)))
def test_best_apex_matches_a_grid_search(tri):
    from odt_cli.engine.kernels import face_rho_bounds

    area = np.linalg.norm(np.cross(tri[1] - tri[0], tri[2] - tri[0]))
    if area < 1e-3:
        return  # degenerate triangles: the grid cannot resolve them
    got = face_rho_bounds(tri, np.array([[0, 1, 2]]))[0]
    assert got <= 1.0 + 1e-12
    # the ascent finds at least what a 25^3 grid finds, up to the grid's spacing
    assert got >= grid_best_apex(tri) - 2e-3


def test_best_apex_of_known_triangles():
    from odt_cli.engine.kernels import face_rho_bounds

    eq = np.array([[0, 0, 0], [1, 0, 0], [0.5, np.sqrt(3) / 2, 0]])
    a = np.radians(0.5)
    needle = np.array([[0, 0, 0], [1, 0, 0], [np.cos(a), np.sin(a), 0]])
    got = face_rho_bounds(
        np.concatenate([eq, needle]), np.array([[0, 1, 2], [3, 4, 5]])
    )
    assert got[0] == pytest.approx(1.0, abs=1e-9)  # the regular tet
    assert got[1] < 0.05  # nothing on a 0.5-degree needle is any good
    assert got[1] >= grid_best_apex(needle) - 1e-3


@settings(max_examples=30, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), n=st.integers(1, 40))
def test_vertex_min_matches_a_direct_loop(seed: int, n: int) -> None:
    from odt_cli.engine.kernels import vertex_min

    rng = np.random.default_rng(seed)
    m = int(rng.integers(1, 60))
    tets = rng.integers(0, n, size=(m, 4))
    q = rng.normal(size=m)
    mask = rng.random(m) < 0.6
    expected = np.full(n, np.inf)
    for t in range(m):
        if mask[t]:
            for v in tets[t]:
                expected[v] = min(expected[v], q[t])
    assert np.array_equal(vertex_min(tets, q, mask, n), expected)
