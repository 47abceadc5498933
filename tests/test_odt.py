"""ODT smoothing: formula (5) against an independent minimiser, and legality."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.optimize import minimize

from odt_cli.engine.mesh import TetMesh
from odt_cli.engine.odt import (
    check_moves,
    color_classes,
    container_mask,
    odt_targets,
    smooth_odt,
    star_entries,
)
from odt_cli.engine.topology import vertex_tets

from .conftest import random_cube
from .independent import radius_ratio_by_solve


def _star_energy(x, points, tets, v):
    """Eq. (4) with x_i = x and every other vertex fixed, volumes signed."""
    e = 0.0
    omega = 0.0
    for t in tets:
        p = points[t].copy()
        k = int(np.flatnonzero(t == v)[0])
        p[k] = x
        vol = np.linalg.det(p[1:] - p[:1]) / 6.0
        others = [points[w] for w in t if w != v]
        e += vol * sum(float(q @ q) for q in others)
        omega += vol
    return 0.25 * e + 0.25 * omega * float(x @ x)


def _odt_targets(n: int, seed: int):
    """A random cube mesh, its vertex stars, free vertices and formula-(5) targets."""
    mesh = TetMesh.from_arrays(*random_cube(n, seed=seed))
    indptr, indices = vertex_tets(mesh.tets, mesh.n_points)
    free = np.flatnonzero(mesh.free_vertex_mask)
    entries = star_entries(indptr, indices, mesh.tets, free)
    return (
        mesh,
        indptr,
        indices,
        free,
        odt_targets(mesh.points, mesh.tets, free, entries),
    )


def test_formula5_is_the_minimiser_of_eq4():
    mesh, indptr, indices, free, targets = _odt_targets(300, seed=8)
    free, targets = free[:12], targets[:12]
    for i, v in enumerate(free):
        star = mesh.tets[indices[indptr[v] : indptr[v + 1]]]
        # |Omega_i| is the star's volume with x at its current place; eq. (4) treats
        # the outer faces as fixed, so Omega is constant and E is a quadratic in x
        res = minimize(
            _star_energy,
            mesh.points[v],
            args=(mesh.points, star, v),
            method="BFGS",
            options={"gtol": 1e-14},
        )
        assert np.allclose(targets[i], res.x, atol=1e-6), (v, targets[i], res.x)


def test_formula5_is_the_volume_weighted_circumcentre_average():
    # a second, independent characterisation (Alliez et al. 2005, sec. 4)
    mesh, indptr, indices, free, targets = _odt_targets(200, seed=9)
    for i, v in enumerate(free[:20]):
        star = mesh.tets[indices[indptr[v] : indptr[v + 1]]]
        p = mesh.points[star]
        a = p[:, 1:] - p[:, :1]
        centres = (
            p[:, 0] + np.linalg.solve(a, 0.5 * (a**2).sum(axis=2)[..., None])[..., 0]
        )
        vol = np.linalg.det(a) / 6.0
        expect = (vol[:, None] * centres).sum(axis=0) / vol.sum()
        assert np.allclose(targets[i], expect, atol=1e-9)


def test_legality_check_matches_brute_force():
    mesh = TetMesh.from_arrays(*random_cube(300, seed=10))
    indptr, indices = vertex_tets(mesh.tets, mesh.n_points)
    free = np.flatnonzero(mesh.free_vertex_mask)
    entries = star_entries(indptr, indices, mesh.tets, free)
    rng = np.random.default_rng(0)
    targets = mesh.points[free] + rng.normal(scale=0.05, size=(len(free), 3))
    check = check_moves(mesh.points, mesh.tets, entries, targets)
    inside = container_mask(mesh.points, mesh.tets, entries, targets)
    for i, v in enumerate(free):
        star = mesh.tets[indices[indptr[v] : indptr[v + 1]]]
        p = mesh.points[star].copy()
        p[star == v] = targets[i]
        legal = (np.linalg.det(p[:, 1:] - p[:, :1]) > 0).all()
        assert check.legal[i] == legal
        if legal:  # the container test never rejects a legal move
            assert inside[i]


def test_colour_classes_are_independent_sets():
    mesh = TetMesh.from_arrays(*random_cube(300, seed=12))
    free = np.flatnonzero(mesh.free_vertex_mask)
    classes = color_classes(mesh.tets, mesh.n_points, free)
    assert np.array_equal(np.sort(np.concatenate(classes)), free)
    for cls in classes:
        member = np.zeros(mesh.n_points, dtype=bool)
        member[cls] = True
        assert (member[mesh.tets].sum(axis=1) <= 1).all()


@pytest.mark.parametrize("mode", ["sweep", "jacobi"])
@pytest.mark.parametrize("fallback", ["chaos-bfgs", "reject"])
def test_smoothing_never_inverts_and_only_moves_free_vertices(mode, fallback):
    mesh = TetMesh.from_arrays(*random_cube(400, seed=13))
    res = smooth_odt(
        mesh.points, mesh.tets, mesh.free_vertex_mask, mode=mode, fallback=fallback
    )
    tp = res.points[mesh.tets]
    assert (np.linalg.det(tp[:, 1:] - tp[:, :1]) > 0).all()
    fixed = ~mesh.free_vertex_mask
    assert np.array_equal(res.points[fixed], mesh.points[fixed])
    assert res.moved > 0
    assert res.illegal == res.fallback + res.kept
    if fallback == "reject":
        assert res.fallback == 0
    changed = (res.points != mesh.points).any(axis=1).sum()
    assert changed == res.moved


def test_illegal_moves_happen_and_are_placed_by_the_fallback():
    # the paper's Figure 1: random points in a cube make formula (5) illegal
    mesh = TetMesh.from_arrays(*random_cube(1500, seed=14))
    res = smooth_odt(
        mesh.points, mesh.tets, mesh.free_vertex_mask, fallback="chaos-bfgs"
    )
    assert res.illegal > 0
    assert res.fallback > 0


@settings(derandomize=True, deadline=None, max_examples=15)
@given(seed=st.integers(0, 10_000), n=st.integers(30, 200))
def test_smoothing_is_valid_on_random_meshes(seed, n):
    mesh = TetMesh.from_arrays(*random_cube(n, seed))
    res = smooth_odt(mesh.points, mesh.tets, mesh.free_vertex_mask, rng=seed)
    tp = res.points[mesh.tets]
    assert (np.linalg.det(tp[:, 1:] - tp[:, :1]) > 0).all()
    vol_before = np.abs(
        np.linalg.det(mesh.points[mesh.tets][:, 1:] - mesh.points[mesh.tets][:, :1])
    ).sum()
    vol_after = np.abs(np.linalg.det(tp[:, 1:] - tp[:, :1])).sum()
    assert vol_after == pytest.approx(vol_before, rel=1e-9)


def _star_min(points, tets, star):
    return radius_ratio_by_solve(points[tets[star]]).min()


def test_guarded_move_is_shortened_before_it_is_refused():
    # find vertices whose formula-(5) step lowers their star's worst tet while half
    # of it does not; with the guard at 1 (never lower a star) the sweep must put
    # each there, at the half step exactly (it tries 1, 1/2, 1/4, 1/8)
    mesh, indptr, indices, free, targets = _odt_targets(400, seed=21)
    found = 0
    for i, v in enumerate(free):
        star = indices[indptr[v] : indptr[v + 1]]
        before = _star_min(mesh.points, mesh.tets, star)
        full, half = mesh.points.copy(), mesh.points.copy()
        full[v] = targets[i]
        half[v] = 0.5 * (mesh.points[v] + targets[i])
        box = mesh.points[mesh.tets[star]].reshape(-1, 3)
        inside = (box.min(axis=0) <= targets[i]).all() and (
            targets[i] <= box.max(axis=0)
        ).all()
        vol = np.linalg.det(full[mesh.tets[star]][:, 1:] - full[mesh.tets[star]][:, :1])
        if (
            not inside
            or (vol <= 1e-9).any()
            or not (
                _star_min(full, mesh.tets, star) < before - 1e-9
                and _star_min(half, mesh.tets, star) > before + 1e-9
            )
        ):
            continue
        only = np.zeros(mesh.n_points, dtype=bool)
        only[v] = True
        res = smooth_odt(mesh.points, mesh.tets, only, min_quality=1.0)
        assert res.moved == 1 and res.guarded == 0
        assert np.allclose(res.points[v], half[v], rtol=0, atol=1e-12)
        found += 1
    assert found >= 3


@pytest.mark.parametrize("guard", [0.05, 0.2, 1.0])
def test_guarded_sweep_never_lowers_the_worst_tet_below_the_guard(guard):
    # every move (whole, shortened or by the fallback) keeps its star at least at
    # min(its old worst, guard), so the mesh's worst cannot fall below
    # min(its old worst, guard); unguarded it does fall on this mesh
    mesh = TetMesh.from_arrays(*random_cube(1500, seed=14))
    worst = radius_ratio_by_solve(mesh.points[mesh.tets]).min()
    res = smooth_odt(mesh.points, mesh.tets, mesh.free_vertex_mask, min_quality=guard)
    after = radius_ratio_by_solve(res.points[mesh.tets])
    assert after.min() >= min(worst, guard) - 1e-12
    assert res.moved > 0
    free = smooth_odt(mesh.points, mesh.tets, mesh.free_vertex_mask)
    assert radius_ratio_by_solve(free.points[mesh.tets]).min() < min(worst, guard)
