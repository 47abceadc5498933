"""The cycle loop: invariants on real shapes, the paper's Figure 1, rollback."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from odt_cli.engine.improve import ImproveOptions, improve
from odt_cli.engine.invariants import violations
from odt_cli.engine.mesh import TetMesh
from odt_cli.engine.quality import radius_ratios

from .conftest import carved_two_region, random_cube, shared_mesh
from .independent import radius_ratio_by_solve


def region_volumes(mesh: TetMesh) -> np.ndarray:
    tp = mesh.points[mesh.tets]
    vol = np.abs(np.linalg.det(tp[:, 1:] - tp[:, :1])) / 6.0
    return np.bincount(mesh.regions, weights=vol)


def sorted_faces(mesh: TetMesh, mask: np.ndarray) -> set[tuple[int, ...]]:
    t, k = np.nonzero(mask)
    faces = np.sort(
        mesh.tets[
            t[:, None], np.array([[1, 2, 3], [0, 2, 3], [0, 1, 3], [0, 1, 2]])[k]
        ],
        axis=1,
    )
    return {tuple(f) for f in faces}


def assert_invariants(before: TetMesh, after: TetMesh) -> None:
    """Every invariant, computed here without the engine's own checker."""
    assert after.n_points == before.n_points
    fixed = ~before.free_vertex_mask
    assert np.array_equal(after.points[fixed], before.points[fixed])
    tp = after.points[after.tets]
    assert (np.linalg.det(tp[:, 1:] - tp[:, :1]) > 0).all()
    assert np.allclose(region_volumes(after), region_volumes(before), rtol=1e-9, atol=0)
    # boundary faces (used once) and interface faces (regions differ) unchanged
    assert sorted_faces(after, after.neighbors < 0) == sorted_faces(
        before, before.neighbors < 0
    )
    nb_b, nb_a = before.neighbors, after.neighbors
    ifc_b = (nb_b >= 0) & (
        before.regions[:, None] != before.regions[np.maximum(nb_b, 0)]
    )
    ifc_a = (nb_a >= 0) & (after.regions[:, None] != after.regions[np.maximum(nb_a, 0)])
    assert sorted_faces(after, ifc_a) == sorted_faces(before, ifc_b)
    assert violations(before, after) == []


def test_two_region_nonconvex_mesh_keeps_every_invariant():
    mesh = carved_two_region(800, seed=21)
    result = improve(mesh, ImproveOptions(cycles=4, check_every_cycle=True))
    assert_invariants(mesh, result.mesh)
    assert result.after.radius_ratio_min >= result.before.radius_ratio_min
    assert result.after.radius_ratio_mean > result.before.radius_ratio_mean + 0.1
    # the material tag follows its tets
    assert np.array_equal(
        result.mesh.cell_data["material"], result.mesh.regions + 1
    ) or (len(np.unique(result.mesh.cell_data["material"])) == 2)
    rho = radius_ratio_by_solve(result.mesh.points[result.mesh.tets])
    assert result.after.radius_ratio_min == pytest.approx(rho.min(), rel=1e-6)


def test_paper_figure1_case():
    # Delaunay of random points in a cube, stored in scipy's mixed orientation
    mesh = TetMesh.from_arrays(*random_cube(1500, seed=22))
    assert mesh.n_reoriented > 0
    result = improve(mesh, ImproveOptions(cycles=10))
    assert result.history[0].illegal > 0
    assert result.history[0].fallback > 0
    assert_invariants(mesh, result.mesh)
    assert result.after.radius_ratio_mean >= 0.80
    assert result.after.below == 0
    # the paper alone: valid too, and the mean rises (Table 1's trend)
    paper = improve(mesh, ImproveOptions(cycles=10, quality_phase=False))
    assert paper.history[0].illegal > 0
    assert_invariants(mesh, paper.mesh)
    assert paper.after.radius_ratio_mean > paper.before.radius_ratio_mean + 0.15


def test_quality_phase_raises_the_worst_tet():
    mesh = TetMesh.from_arrays(*random_cube(1000, seed=23))
    plain = improve(mesh, ImproveOptions(cycles=5, quality_phase=False))
    full = improve(mesh, ImproveOptions(cycles=5))
    assert full.after.radius_ratio_min > max(plain.after.radius_ratio_min, 0.2)
    assert full.after.dihedral_min_deg > plain.after.dihedral_min_deg


def test_fallback_reject_is_the_papers_simplest_strategy():
    mesh = TetMesh.from_arrays(*random_cube(800, seed=24))
    result = improve(
        mesh, ImproveOptions(cycles=2, fallback="reject", quality_phase=False)
    )
    assert all(c.fallback == 0 and c.kept == c.illegal for c in result.history)
    assert_invariants(mesh, result.mesh)


def test_runs_are_deterministic_per_seed():
    mesh = carved_two_region(400, seed=25)
    a = improve(mesh, ImproveOptions(cycles=3, seed=5))
    b = improve(mesh, ImproveOptions(cycles=3, seed=5))
    assert np.array_equal(a.mesh.points, b.mesh.points)
    assert np.array_equal(a.mesh.tets, b.mesh.tets)


def test_violations_are_detected():
    mesh = carved_two_region(300, seed=26)
    assert violations(mesh, mesh) == []
    fixed = np.flatnonzero(~mesh.free_vertex_mask)[0]
    moved = mesh.points.copy()
    moved[fixed] += 1e-3
    assert any(
        "constrained vertices moved" in p
        for p in violations(mesh, mesh.with_points(moved))
    )
    inverted = mesh.tets.copy()
    inverted[0] = inverted[0, [0, 1, 3, 2]]
    bad = mesh.with_tets(inverted, np.arange(mesh.n_tets))
    assert any("inverted" in p for p in violations(mesh, bad))
    dropped = mesh.with_tets(mesh.tets[1:], np.arange(1, mesh.n_tets))
    assert any(
        "volume" in p or "constrained faces" in p for p in violations(mesh, dropped)
    )


@settings(derandomize=True, deadline=None, max_examples=8)
@given(seed=st.integers(0, 10_000), n=st.integers(60, 300), carve=st.booleans())
def test_improve_keeps_invariants_on_random_meshes(seed, n, carve):
    mesh = (
        carved_two_region(n, seed)
        if carve
        else TetMesh.from_arrays(*random_cube(n, seed))
    )
    quality_phase = seed % 2 == 0
    opts = ImproveOptions(
        cycles=2, check_every_cycle=True, seed=seed, quality_phase=quality_phase
    )
    result = improve(mesh, opts)
    assert_invariants(mesh, result.mesh)
    if not quality_phase:
        return
    assert result.after.radius_ratio_min >= result.before.radius_ratio_min
    assert radius_ratios(result.mesh.points[result.mesh.tets]).min() == pytest.approx(
        result.after.radius_ratio_min
    )


def test_work_order_round_trip_and_locality():
    # improve works in a Morton numbering; going there and back must give the
    # input exactly (points, tets, regions, cell data), and the numbering must
    # bring the vertices of a tet closer together in memory
    from odt_cli.engine.state import WorkOrder as _WorkOrder

    base = carved_two_region(300, seed=3)
    rng = np.random.default_rng(0)
    shuffle = rng.permutation(base.n_points)
    inv = np.argsort(shuffle)
    mesh = TetMesh.from_arrays(
        base.points[shuffle],
        inv[base.tets],
        regions=base.regions,
        cell_data={"tag": np.arange(base.n_tets)},
    )
    order = _WorkOrder.of(mesh)
    assert np.array_equal(np.sort(order.perm), np.arange(mesh.n_points))
    assert np.array_equal(np.sort(order.tet_order), np.arange(mesh.n_tets))
    state = order.state(mesh, None)
    # the working neighbours are those of the working tets
    from odt_cli.engine.topology import tet_neighbors

    assert np.array_equal(state.neighbors, tet_neighbors(state.tets, mesh.n_points))
    back = order.mesh(mesh, state)
    assert np.array_equal(back.points, mesh.points)
    assert np.array_equal(back.tets, mesh.tets)
    assert np.array_equal(back.regions, mesh.regions)
    assert np.array_equal(back.cell_data["tag"], np.arange(mesh.n_tets))
    spread = np.ptp(mesh.tets, axis=1).mean()
    assert np.ptp(state.tets, axis=1).mean() < 0.5 * spread


def test_bad_tet_account_names_the_face_bound_ones():
    # the L-shape sample has needle boundary triangles (angles under 1 degree):
    # the tets on them stay bad, and the account says why, checked here by an
    # independent grid search of the best apex over each constrained face
    from odt_cli.io import read_mesh

    from .conftest import SAMPLES
    from .test_quality import grid_best_apex

    mesh = read_mesh(SAMPLES / "lshape_poor.msh")
    run = improve(mesh, ImproveOptions(cycles=3))
    out = run.mesh
    rho = radius_ratio_by_solve(out.points[out.tets])
    bad = np.flatnonzero(rho < run.bad.threshold)
    assert run.bad.count == len(bad) > 0
    faces = np.array([[1, 2, 3], [0, 3, 2], [0, 1, 3], [0, 2, 1]])
    expect = 0
    for t in bad:
        ceilings = [
            grid_best_apex(out.points[out.tets[t, faces[k]]])
            for k in np.flatnonzero(out.locked_faces[t])
        ]
        # the grid is a lower bound of the best apex: a clear margin either way
        assert all(c < 0.08 or c > 0.12 for c in ceilings)
        expect += any(c < 0.08 for c in ceilings)
    assert run.bad.face_bound == expect > 0


def test_overshooting_odt_moves_are_shortened_not_discarded():
    # an anisotropic mesh (min 0.165): unguarded, every cycle's ODT moves leave
    # tets below the input's worst that the repair cannot lift, so every cycle was
    # discarded and the run returned mean 0.298; the shortened, guarded moves
    # keep the worst and the cycles' gains (0.44 measured).  With the angles
    # free: held at the input's 4.1-104.7 degrees (the default) the mean stays
    # 0.298 (test_angle_window)
    from odt_cli.io import read_mesh

    mesh = read_mesh(shared_mesh("cylinder_plate_gmsh.vtk"))
    res = improve(mesh, ImproveOptions(keep_angles=False))
    assert violations(mesh, res.mesh) == []
    rho_in = radius_ratio_by_solve(mesh.points[mesh.tets])
    rho = radius_ratio_by_solve(res.mesh.points[res.mesh.tets])
    assert rho.min() >= rho_in.min() - 1e-12
    assert rho.mean() > rho_in.mean() + 0.08
    assert "best cycle" not in res.stop_reason


def icosahedron_star(offset: np.ndarray) -> TetMesh:
    """A free vertex at ``offset`` from the centre of a fixed icosahedron, joined
    to its 20 faces."""
    from scipy.spatial import ConvexHull

    g = (1 + 5**0.5) / 2
    ico = np.array([[s1, s2 * g, 0.0] for s1 in (-1, 1) for s2 in (-1, 1)])
    ico = np.vstack([ico, np.roll(ico, 1, axis=1), np.roll(ico, 2, axis=1)])
    faces = ConvexHull(ico).simplices
    points = np.vstack([ico, offset[None, :]])
    return TetMesh.from_arrays(points, np.column_stack([faces, np.full(20, 12)]))


def _state_of(mesh: TetMesh):  # type: ignore[no-untyped-def]
    from odt_cli.engine.state import WorkOrder

    order = WorkOrder.of(mesh)
    return order, order.state(mesh, None), mesh.free_vertex_mask[order.perm]


def test_last_resort_keeps_a_move_that_clears_every_angle() -> None:
    from odt_cli.engine import quality_phase as engine
    from odt_cli.engine.quality import dihedral_angles

    mesh = icosahedron_star(np.array([0.0, 0.0, 0.0]))
    centred = np.degrees(dihedral_angles(mesh.points[mesh.tets]))
    assert centred.min() > 30.0 and centred.max() < 150.0  # reachable
    mesh = icosahedron_star(np.array([1.1, 0.2, 0.1]))
    angles = np.degrees(dihedral_angles(mesh.points[mesh.tets]))
    assert angles.min() < 30.0  # the precondition: an angle to clear
    order, state, movable = _state_of(mesh)
    rho_before = radius_ratios(mesh.points[mesh.tets]).min()
    engine.last_resort(state, movable)
    out = order.mesh(mesh, state)
    tp = out.points[out.tets]
    angles = np.degrees(dihedral_angles(tp))
    assert angles.min() >= 30.0 and angles.max() <= 150.0
    rho = radius_ratios(tp)
    assert rho.min() >= min(rho_before, engine.LAST_RESORT_RHO) - 1e-9
    assert (np.linalg.det(tp[:, 1:] - tp[:, :1]) > 0).all()
    assert np.array_equal(out.points[:12], mesh.points[:12])  # the shell is fixed


def test_last_resort_is_undone_where_an_angle_stays() -> None:
    from odt_cli.engine import quality_phase as engine

    # the same star plus a fixed sliver glued on a face: nothing can lift it
    base = icosahedron_star(np.array([1.1, 0.2, 0.1]))
    tets = np.asarray(base.tets)
    face = tets[0][tets[0] != 12]
    pts = np.asarray(base.points)
    c = pts[face].mean(axis=0)
    outward = c / np.linalg.norm(c)
    apex = c + 0.02 * outward  # nearly flat over that face, all four fixed
    mesh = TetMesh.from_arrays(
        np.vstack([pts, apex]), np.vstack([tets, np.append(face, 13)[None, :]])
    )
    order, state, movable = _state_of(mesh)
    before = state.points
    engine.last_resort(state, movable)
    assert state.points is before  # restored: the saved arrays themselves


def test_the_output_measures_kept_are_its_own():
    # improve keeps its output's measures for its summary, its bad tets and the
    # cell arrays written with it: they must be what a fresh pass measures
    from odt_cli.engine.outcome import bad_tets
    from odt_cli.engine.quality import (
        kept_measures,
        mesh_measures,
        summarize_arrays,
        tet_measure_columns,
    )

    mesh = carved_two_region(400, seed=25)
    result = improve(mesh, ImproveOptions(cycles=2, seed=1))
    out = result.mesh
    kept = kept_measures(out)
    assert kept is not None
    fresh = tet_measure_columns(out.points, out.tets)
    assert kept.tobytes() == fresh.tobytes()
    fixed = ~mesh.free_vertex_mask
    for threshold in (0.1, 0.3, 0.6):
        with_kept = bad_tets(out, fixed, threshold)
        assert kept_measures(out, release=True) is not None
        assert bad_tets(out, fixed, threshold) == with_kept  # measured afresh
        assert kept_measures(out) is None
        mesh_measures(out, keep=True)  # as improve left it
    plain = summarize_arrays(out.points, out.tets, threshold=0.01)
    reread = summarize_arrays(out.points, out.tets, threshold=0.01, measures=kept)
    assert plain == reread
    assert result.after.radius_ratio_min == plain.radius_ratio_min
