"""The compiled topology kernels (csrc/topology.cpp, csrc/checks.cpp) against
independent computations: scipy's Delaunay neighbours, the numpy sorts the
engine used before them (kept here as the reference), and hand cases."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial import Delaunay

from odt_cli.engine import core, topology
from odt_cli.engine.mesh import TetMesh, _negative_tets, _signed_volumes
from odt_cli.engine.topology import TET_FACES
from odt_cli.errors import InvalidMeshError

from .conftest import carved_two_region, oriented, random_cube

_core = core.load()


# ---------------------------------------------------------------- references
def numpy_face_keys(faces: np.ndarray, n: int) -> np.ndarray:
    s = np.sort(faces, axis=1)
    return (s[:, 0] * n + s[:, 1]) * n + s[:, 2]


def numpy_neighbors(tets: np.ndarray, n: int) -> np.ndarray:
    """The tet across each face by one sort of the face keys (manifold input)."""
    keys = numpy_face_keys(tets[:, TET_FACES].reshape(-1, 3), n)
    order = np.argsort(keys, kind="stable")
    same = keys[order][1:] == keys[order][:-1]
    out = np.full(4 * len(tets), -1, dtype=np.int64)
    a, b = order[:-1][same], order[1:][same]
    out[a], out[b] = b // 4, a // 4
    return out.reshape(-1, 4)


def numpy_kinds(
    tets: np.ndarray, nbr: np.ndarray, regions: np.ndarray, listed: np.ndarray, n: int
) -> np.ndarray:
    kinds = np.where(nbr < 0, 1, 0)
    t, k = np.nonzero(nbr >= 0)
    kinds[t, k] = np.where(regions[t] != regions[nbr[t, k]], 2, 0)
    keys = numpy_face_keys(tets[:, TET_FACES].reshape(-1, 3), n).reshape(-1, 4)
    return (kinds | np.where(np.isin(keys, listed), 4, 0)).astype(np.int8)


def grid_tets(k: int) -> tuple[np.ndarray, np.ndarray]:
    """A k^3 grid of cubes, 6 tets each (Kuhn), positively oriented."""
    g = np.arange(k + 1)
    points = np.stack(np.meshgrid(g, g, g, indexing="ij"), -1).reshape(-1, 3) * 1.0
    idx = np.arange((k + 1) ** 3).reshape(k + 1, k + 1, k + 1)
    c = idx[:-1, :-1, :-1].ravel()
    dx, dy, dz = (k + 1) ** 2, k + 1, 1
    paths = [(dx, dy, dz), (dx, dz, dy), (dy, dx, dz), (dy, dz, dx), (dz, dx, dy)]
    paths.append((dz, dy, dx))
    tets = []
    for a, b, _ in paths:
        tets.append(np.stack([c, c + a, c + a + b, c + dx + dy + dz], axis=1))
    tets = np.concatenate(tets)
    return points, oriented(points, tets)


# ------------------------------------------------------------------ neighbours
def test_two_tets_share_one_face():
    tets = np.array([[0, 1, 2, 3], [1, 2, 3, 4]])
    nbr, status = topology.match_faces(tets, 5)
    # tet 0's face 0 omits vertex 0: {1, 2, 3}, which tet 1 omits its vertex 4 for
    assert nbr.tolist() == [[1, -1, -1, -1], [-1, -1, -1, 0]]
    assert status == 0


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_neighbors_match_scipy_delaunay(seed):
    rng = np.random.default_rng(seed)
    points = rng.random((400, 3))
    tri = Delaunay(points)
    tets = tri.simplices.astype(np.int64)
    # scipy: neighbors[t, k] is opposite vertex k, -1 on the hull
    assert np.array_equal(topology.tet_neighbors(tets, len(points)), tri.neighbors)


def test_neighbors_match_the_numpy_sort_and_threads_do_not_matter():
    points, tets = grid_tets(32)  # 197k tets: every thread gets a block
    assert len(tets) > 2 * 65536
    ref = numpy_neighbors(tets, len(points))
    one, s1 = _core.match_faces(tets, len(points), 1)
    two, s2 = _core.match_faces(tets, len(points), 2)
    assert s1 == s2 == 0
    assert np.array_equal(one, ref) and np.array_equal(two, ref)
    # shuffled tets and vertex orders: the same pairs, renumbered
    rng = np.random.default_rng(0)
    perm = rng.permutation(len(tets))
    shuffled = rng.permuted(tets[perm], axis=1)
    ref = numpy_neighbors(shuffled, len(points))
    assert np.array_equal(_core.match_faces(shuffled, len(points), 2)[0], ref)


def test_a_face_of_three_tets_is_flagged_and_refused():
    points = np.array(
        [[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1], [0, 0, -1], [1, 1, 1]], float
    )
    tets = np.array([[0, 1, 2, 3], [0, 2, 1, 4], [0, 1, 2, 5]])
    nbr, status = topology.match_faces(tets, len(points))
    assert status == topology.SHARED_FACE
    # the three uses of {0, 1, 2}: the first with the second, the third with it
    assert (nbr[0, 3], nbr[1, 3], nbr[2, 3]) == (1, 0, 1)
    with pytest.raises(InvalidMeshError, match="shared by more than two tets"):
        TetMesh.from_arrays(points, tets)


def test_a_tet_listed_twice_is_flagged_and_refused():
    points = np.eye(4, 3, k=-1)
    tets = np.array([[0, 1, 2, 3], [1, 0, 3, 2]])
    assert topology.match_faces(tets, 4)[1] == topology.SHARED_FACE
    with pytest.raises(InvalidMeshError, match="listed more than once"):
        TetMesh.from_arrays(points, tets)


def test_a_repeated_vertex_is_flagged_and_refused():
    points = np.eye(5, 3, k=-1)
    tets = np.array([[0, 1, 2, 3], [1, 2, 3, 3]])
    assert topology.match_faces(tets, 5)[1] & topology.REPEATED_VERTEX
    with pytest.raises(InvalidMeshError, match="repeated vertex"):
        TetMesh.from_arrays(points, tets)


def test_match_faces_refuses_vertices_out_of_range():
    with pytest.raises(ValueError, match="outside 0..3"):
        topology.match_faces(np.array([[0, 1, 2, 4]]), 4)


def test_from_arrays_keeps_the_face_kinds_of_its_oriented_tets():
    points, tets = random_cube(300, seed=4)  # scipy's mixed orientation
    mesh = TetMesh.from_arrays(points, tets)
    assert mesh.n_reoriented > 0
    # the kinds come from the neighbours of the re-oriented tets; the neighbours
    # themselves are not kept, and match when asked for
    assert "face_kinds" in mesh.__dict__ and "neighbors" not in mesh.__dict__
    nbr = numpy_neighbors(mesh.tets, mesh.n_points)
    assert np.array_equal(mesh.neighbors, nbr)
    assert np.array_equal(mesh.face_kinds, np.where(nbr < 0, 1, 0).astype(np.int8))
    t, k = np.nonzero(nbr < 0)
    assert np.array_equal(mesh.boundary_faces, mesh.tets[t[:, None], TET_FACES[k]])


# ---------------------------------------------------------------- face kinds
def listed_mesh() -> tuple[TetMesh, np.ndarray]:
    """Two regions, with listed triangles on the boundary, on the interface and
    inside one region (vertex orders shuffled)."""
    base = carved_two_region()
    nbr = numpy_neighbors(base.tets, base.n_points)
    rng = np.random.default_rng(5)
    t, k = np.nonzero(nbr < 0)
    pick = [(t[0], k[0])]
    inner = np.nonzero(nbr >= 0)
    same = base.regions[inner[0]] == base.regions[nbr[inner]]
    pick += [(inner[0][i], inner[1][i]) for i in np.flatnonzero(same)[:40:4]]
    pick += [(inner[0][i], inner[1][i]) for i in np.flatnonzero(~same)[:3]]
    faces = np.array([rng.permutation(base.tets[a, TET_FACES[b]]) for a, b in pick])
    mesh = TetMesh.from_arrays(
        base.points, base.tets, regions=base.regions, embedded_faces=faces
    )
    return mesh, faces


def test_face_kinds_match_numpy():
    mesh, faces = listed_mesh()
    listed = numpy_face_keys(faces, mesh.n_points)
    ref = numpy_kinds(mesh.tets, mesh.neighbors, mesh.regions, listed, mesh.n_points)
    assert np.array_equal(mesh.face_kinds, ref)
    assert np.array_equal(mesh.locked_faces, ref != 0)
    # interior listed faces are marked from both sides, the others not at all
    assert np.count_nonzero(mesh.embedded_only_faces) == 2 * 10
    assert mesh.embedded_face_count == 10
    assert mesh.interface_face_count == np.count_nonzero(ref & 2) // 2
    one = _core.face_kinds(
        mesh.tets, mesh.neighbors, mesh.regions, mesh.embedded_keys, mesh.n_points, 1
    )
    two = _core.face_kinds(
        mesh.tets, mesh.neighbors, mesh.regions, mesh.embedded_keys, mesh.n_points, 2
    )
    assert np.array_equal(one, two)


def test_face_kinds_need_sorted_keys_and_exact_keys():
    mesh, _ = listed_mesh()
    keys = mesh.embedded_keys[::-1].copy()
    with pytest.raises(ValueError, match="sorted"):
        _core.face_kinds(
            mesh.tets, mesh.neighbors, mesh.regions, keys, mesh.n_points, 1
        )
    with pytest.raises(ValueError, match="2097151"):
        topology.face_kinds(
            mesh.tets, mesh.neighbors, mesh.regions, mesh.embedded_keys, 2_097_151
        )
    # locked_face_mask sorts the keys it is given
    lk = topology.locked_face_mask(
        mesh.tets, mesh.neighbors, mesh.regions, keys, mesh.n_points
    )
    assert np.array_equal(lk, mesh.locked_faces)


def test_constrained_faces_and_vertex_masks_match_numpy():
    mesh, _ = listed_mesh()
    t, k = np.nonzero(mesh.locked_faces)
    faces = mesh.tets[t[:, None], TET_FACES[k]]
    assert np.array_equal(
        mesh.constrained_faces, np.unique(np.sort(faces, axis=1), axis=0)
    )
    on_locked = np.zeros(mesh.n_points, bool)
    on_locked[faces.ravel()] = True
    used = np.zeros(mesh.n_points, bool)
    used[mesh.tets.ravel()] = True
    assert np.array_equal(mesh.free_vertex_mask, used & ~on_locked)
    got_used, got_on = topology.vertex_masks(
        mesh.tets, mesh.locked_faces, mesh.n_points
    )
    assert np.array_equal(got_used, used) and np.array_equal(got_on, on_locked)
    none = topology.sorted_faces(mesh.tets, np.zeros(mesh.tets.shape, bool))
    assert none.shape == (0, 3)


def test_ignoring_the_listed_faces_keeps_the_other_kinds():
    mesh, _ = listed_mesh()
    plain = mesh.with_embedded("ignore")
    assert "face_kinds" in plain.__dict__
    fresh = TetMesh.from_arrays(mesh.points, mesh.tets, regions=mesh.regions)
    assert np.array_equal(plain.face_kinds, fresh.face_kinds)
    assert plain.embedded_face_count == 0
    assert np.array_equal(plain.locked_faces, mesh.face_kinds & 3 != 0)


# ---------------------------------------------------------------- orientation
def test_orientation_signs_agree_with_numpy_det_bit_for_bit():
    rng = np.random.default_rng(7)
    base = rng.normal(size=(4000, 4, 3))
    flat = base.copy()
    # nearly flat tets: the fourth corner on (or a hair off) the plane of the rest
    w = rng.random((4000, 3))
    w /= w.sum(axis=1, keepdims=True)
    flat[:, 3] = np.einsum("mk,mki->mi", w, flat[:, :3])
    flat[2000:, 3] += rng.normal(scale=1e-15, size=(2000, 3))
    corners = np.concatenate([base, flat, base * 1e-20, base * 1e20])
    points = corners.reshape(-1, 3)
    tets = np.arange(len(points)).reshape(-1, 4)
    signs = _core.orientation_signs(points, tets, 2)
    det = np.linalg.det(corners[:, 1:] - corners[:, :1])
    sure = signs != 0
    assert np.array_equal(signs[sure] > 0, det[sure] > 0)
    assert np.count_nonzero(~sure) >= 2000  # the flat ones go to numpy
    assert np.array_equal(
        _negative_tets(points, tets), _signed_volumes(points, tets) < 0
    )


def test_volumes_and_flat_match_the_numpy_check():
    from odt_cli.engine.invariants import volumes_and_flat

    mesh = carved_two_region()
    pts = mesh.points.copy()
    pts[mesh.tets[:3, 3]] = pts[mesh.tets[:3, 0]] * 0.999999 + 1e-7  # some slivers
    vol, flat = _core.volumes_and_flat(pts, mesh.tets, 2)
    ref_vol, ref_flat = volumes_and_flat(pts, mesh.tets)
    assert flat == ref_flat > 0
    np.testing.assert_allclose(vol, ref_vol, rtol=1e-12, atol=1e-18)


# ------------------------------------------------------------ edges, orders
def test_unique_edges_match_numpy_for_any_thread_count():
    from .test_core_measures import numpy_unique_edges

    points, tets = grid_tets(32)  # 197k tets: two blocks of tets
    rng = np.random.default_rng(1)
    shuffled = rng.permuted(tets[rng.permutation(len(tets))], axis=1)
    ref = numpy_unique_edges(shuffled)
    # a Kuhn grid: the 3 axis edges, 3 face diagonals and the body diagonal
    assert len(ref) == 3 * 33 * 33 * 32 + 3 * 33 * 32 * 32 + 32**3
    for threads in (1, 2):
        assert np.array_equal(_core.unique_edges(shuffled, threads), ref)


def test_stable_argsort_matches_numpy():
    rng = np.random.default_rng(2)
    keys = rng.integers(0, 50, 1000)  # many ties: stability matters
    assert np.array_equal(
        topology.stable_argsort(keys, 50), np.argsort(keys, kind="stable")
    )
    assert topology.stable_argsort(np.zeros(0, np.int64), 0).shape == (0,)
    with pytest.raises(ValueError, match="0..n-1"):
        topology.stable_argsort(np.array([0, 3]), 3)


def test_edge_lengths_are_numpys_norm_bit_for_bit():
    mesh = carved_two_region()
    edges = topology.unique_edges(mesh.tets)
    pts = mesh.points * np.array([1e-3, 7.0, 1e5])  # unequal scales: rounding
    want = np.linalg.norm(pts[edges[:, 1]] - pts[edges[:, 0]], axis=1)
    for threads in (1, 2):
        assert np.array_equal(_core.edge_lengths(pts, edges, threads), want)
    with pytest.raises(ValueError, match="out of range"):
        _core.edge_lengths(pts, np.array([[0, len(pts)]]), 1)


def test_vertex_stars_are_the_stable_counting_sort_for_any_thread_count():
    points, tets = grid_tets(32)
    flat = tets.reshape(-1)
    # the reference: tet of each entry of the raveled tets, stably by vertex
    order = np.argsort(flat, kind="stable")
    indptr = np.searchsorted(flat[order], np.arange(len(points) + 1))
    for threads in (1, 2):
        got_ptr, got = _core.vertex_stars(tets, len(points), threads)
        assert np.array_equal(got_ptr, indptr) and np.array_equal(got, order // 4)
    with pytest.raises(ValueError, match="outside"):
        topology.vertex_tets(tets, len(points) - 1)


def test_renumber_tets_is_numpys_gather():
    points, tets = grid_tets(8)
    rng = np.random.default_rng(3)
    rows = rng.integers(0, len(tets), 500)
    vertex_map = rng.permutation(len(points))
    want = vertex_map[tets[rows]]
    assert np.array_equal(topology.renumber_tets(tets, rows, vertex_map), want)
    with pytest.raises(ValueError, match="rows"):
        topology.renumber_tets(tets, np.array([len(tets)]), vertex_map)
    with pytest.raises(ValueError, match="outside"):
        topology.renumber_tets(tets, rows, vertex_map[:-1])
