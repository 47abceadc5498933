"""The sizing benchmark's measures (benchmarks/sizing.py) on data with a known
answer, its fallback when odt has no --sizing, and one graded mesh maker run."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

from .conftest import oriented, random_cube

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "benchmarks"))
sizing = pytest.importorskip("sizing")
peers = pytest.importorskip("peers")

CORNER = sizing.Feature("point", (0.0, 0.0, 0.0))


def test_feature_distances_by_hand() -> None:
    # 3-4-5 triangles, and a segment's ends: each value worked out by hand
    plane = sizing.Feature("plane", (0.0, 0.0, 1.0), (0.0, 0.0, 2.0))
    axis = sizing.Feature("axis", (1.0, 0.0, 0.0), (3.0, 0.0, 0.0))
    segment = sizing.Feature("segment", (0.0, 0.0, 0.0), (0.0, 0.0, 1.0))
    p = np.array([[3.0, 4.0, 0.0], [5.0, 5.0, 3.0], [7.0, 3.0, 4.0]])
    dist = sizing.feature_distances
    np.testing.assert_allclose(dist(p, CORNER), [5, 59**0.5, 74**0.5])
    np.testing.assert_allclose(dist(p, plane), [1, 2, 3])
    np.testing.assert_allclose(dist(p, axis), [4, 34**0.5, 5])
    q = np.array([[0.0, 0.0, 3.0], [3.0, 4.0, 0.5], [0.0, 0.0, -1.0]])
    np.testing.assert_allclose(dist(q, segment), [2, 5, 1])
    with pytest.raises(ValueError, match="feature kind"):
        sizing.feature_distances(p, sizing.Feature("cone", (0.0, 0.0, 0.0)))


def test_bin_edges_start_at_the_fine_zone_and_hold_enough_vertices() -> None:
    rng = np.random.default_rng(4)
    # dense near 0, sparse far: the far shells must merge to reach min_count
    dist = rng.exponential(0.1, 3000)
    edges = sizing.distance_bin_edges(dist, 0.05, n_bins=8, min_count=200)
    counts = sizing.bin_counts(dist, edges)
    assert edges[0] == 0.0 and edges[1] == 0.05
    assert np.all(np.diff(edges) > 0)
    assert counts.sum() == len(dist)  # every distance in one bin
    assert counts.min() >= 200
    assert len(counts) < 8  # some were merged
    # too few points for two bins: one bin holding them all
    one = sizing.distance_bin_edges(dist[:150], 0.05, min_count=200)
    assert len(one) == 2 and sizing.bin_counts(dist[:150], one)[0] == 150


def test_doubled_density_in_one_bin_gives_the_cube_root_of_two_there() -> None:
    rng = np.random.default_rng(7)
    points = rng.uniform(-1.0, 1.0, (6000, 3))
    d_after = sizing.feature_distances(points, CORNER)
    edges = sizing.distance_bin_edges(d_after, 0.3, n_bins=6, min_count=100)
    k = 2
    in_k = (d_after > edges[k]) & (d_after <= edges[k + 1])
    # "before" had twice the vertices of "after" in bin k: sizes grew there
    d_before = np.concatenate([d_after, d_after[in_k]])
    ratios = sizing.size_ratios(
        sizing.bin_counts(d_before, edges), sizing.bin_counts(d_after, edges)
    )
    expected = np.ones(len(edges) - 1)
    expected[k] = 2.0 ** (1.0 / 3.0)
    np.testing.assert_allclose(ratios, expected, rtol=1e-15)
    assert sizing.worst_bin(ratios) == k


def _box(seed: int = 2) -> peers.TetMesh:
    points, tets = random_cube(1500, seed=seed)
    tets = oriented(points, tets).astype(np.int32)
    return peers.TetMesh(points, tets, np.zeros(len(tets), np.int32))


def test_identical_meshes_give_ratio_one_and_share_one() -> None:
    mesh = _box()
    ref = sizing.reference(mesh, CORNER, 0.4, min_count=50)
    assert ref.counts[0] >= 50 and len(ref.counts) >= 3
    same = peers.TetMesh(mesh.points.copy(), mesh.tets, mesh.tet_refs)
    row = sizing.measure(ref, same)
    assert row["ratios"] == [1.0] * len(ref.counts)
    assert row["fine_kept"] == 1.0 and row["fine_by"] == "i"
    assert row["boundary_kept"] and row["vertices_kept"]


def test_fine_zone_moved_out_gives_share_zero_by_index() -> None:
    mesh = _box()
    ref = sizing.reference(mesh, CORNER, 0.4, min_count=50)
    fine = ref.interior & (ref.distances <= 0.4)
    moved = mesh.points.copy()
    moved[fine] += [0.5, 0.0, 0.0]  # |p| grows past 0.4 for every one of them
    row = sizing.measure(ref, peers.TetMesh(moved, mesh.tets, mesh.tet_refs))
    assert row["fine_by"] == "i"  # the boundary did not move: same numbering
    assert row["fine_kept"] == 0.0
    assert row["boundary_kept"]


def test_renumbered_mesh_is_measured_by_counts_and_its_boundary_as_a_set() -> None:
    mesh = _box()
    ref = sizing.reference(mesh, CORNER, 0.4, min_count=50)
    perm = np.random.default_rng(0).permutation(len(mesh.points))
    inverse = np.argsort(perm)
    out = peers.TetMesh(mesh.points[perm], inverse[mesh.tets], mesh.tet_refs)
    row = sizing.measure(ref, out)
    assert row["fine_by"] == "c" and row["fine_kept"] == 1.0
    assert row["ratios"] == [1.0] * len(ref.counts)
    assert row["boundary_kept"]
    # one boundary vertex pushed off the boundary's position set
    b = np.flatnonzero(ref.boundary)[0]
    shifted = mesh.points.copy()
    shifted[b] += 1e-3
    row = sizing.measure(ref, peers.TetMesh(shifted, mesh.tets, mesh.tet_refs))
    assert not row["boundary_kept"] and row["fine_by"] == "c"


def test_odt_runner_drops_sizing_when_click_rejects_it(monkeypatch) -> None:
    calls: list[list[str]] = []

    def fake(args: list[str], in_path: Path, out_path: Path) -> dict:
        calls.append(args)
        if "--sizing" in args:
            err = "Try 'odt improve -h'.\n\nError: No such option: --sizing"
            return {"error": f"exit 2: {err} Did you mean --seed?"}
        return {"wall_seconds": 1.0, "report": {}}

    monkeypatch.setattr(sizing.peers, "run_odt_process", fake)
    odt = sizing.OdtRunner()
    key, res = odt.run(Path("a.msh"), Path("b.vtu"), cycles=10, sizing="input")
    assert key == "odt-none" and "error" not in res and odt.has_sizing is False
    key, _ = odt.run(Path("a.msh"), Path("b.vtu"), cycles=10, sizing="uniform")
    assert key == "odt-none"
    assert [("--sizing" in a) for a in calls] == [True, False, False]


def test_odt_runner_keeps_sizing_when_accepted_and_other_errors_stay(
    monkeypatch,
) -> None:
    answers = iter([{"wall_seconds": 1.0}, {"error": "exit 2: Error: bad mesh"}])
    monkeypatch.setattr(sizing.peers, "run_odt_process", lambda *a: next(answers))
    odt = sizing.OdtRunner()
    key, _ = odt.run(Path("a"), Path("b"), cycles=10, sizing="uniform")
    assert key == "odt-uniform" and odt.has_sizing
    key, res = odt.run(Path("a"), Path("b"), cycles=10, sizing="input")
    assert key == "odt-input" and res["error"].endswith("bad mesh")


def test_click_rejects_an_unknown_option_the_way_the_runner_detects(
    tmp_path: Path, monkeypatch
) -> None:
    # the real odt process: click's own wording of an unknown option
    monkeypatch.setenv("PYTHONPATH", str(ROOT))
    res = peers.run_odt_process(
        ["--no-such-flag-for-the-test"], tmp_path / "in.msh", tmp_path / "out.vtu"
    )
    assert sizing.sizing_unsupported(res["error"])


def test_graded_maker_grades(tmp_path: Path) -> None:
    pytest.importorskip("gmsh")
    graded = pytest.importorskip("graded")
    case = next(c for c in graded.CASES if c.name == "corner_box")
    stats = graded.make(case, tmp_path, scale=2.5)
    mesh = peers.read_tet_mesh(stats.path)
    assert 1000 < len(mesh.tets) < 20000
    corners = mesh.points[mesh.tets]
    volumes = np.linalg.det(corners[:, 1:] - corners[:, :1])
    np.testing.assert_allclose(np.abs(volumes).sum() / 6.0, 1.2 * 1.0 * 0.8, rtol=1e-9)
    ref = sizing.reference(mesh, case.feature, case.fine_radius, min_count=30)
    assert len(ref.counts) >= 3
    # the size field asks for 10x; the raw Delaunay mesh must show at least 4x
    assert ref.edge_lengths[-1] >= 4.0 * ref.edge_lengths[0]
