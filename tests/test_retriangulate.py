"""Tests for the flip kernels of :mod:`odt_cli.engine.retriangulate`.

Every property is checked against a computation that does not use the engine:
circumspheres by a linear solve, qualities from their textbook definitions,
neighbours from :func:`~odt_cli.engine.topology.tet_neighbors`, Delaunay
triangulations from qhull (``scipy.spatial.Delaunay``).
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial import Delaunay

from odt_cli.engine import retriangulate as rt
from odt_cli.engine.retriangulate import FLIP_KINDS, flip_to_delaunay, flip_to_quality
from odt_cli.engine.topology import locked_face_mask, tet_neighbors

# Local face k omits vertex k (any order: only vertex sets are compared here).
FACES = np.array([[1, 2, 3], [0, 2, 3], [0, 1, 3], [0, 1, 2]])
SETTINGS = settings(derandomize=True, deadline=None, max_examples=30)


# --------------------------------------------------------------------------------
# independent references


def oriented(points: np.ndarray, tets: np.ndarray) -> np.ndarray:
    """Swap two vertices of every negatively oriented tet."""
    tets = np.asarray(tets, dtype=np.int64).copy()
    neg = volumes(points, tets) < 0
    tets[neg] = tets[neg][:, [1, 0, 2, 3]]
    return tets


def volumes(points: np.ndarray, tets: np.ndarray) -> np.ndarray:
    p = points[tets]
    return np.linalg.det(p[:, 1:] - p[:, :1]) / 6.0


def face_set(triples: np.ndarray) -> set[tuple[int, ...]]:
    return set(map(tuple, np.sort(triples, axis=1).tolist()))


def tet_set(tets: np.ndarray) -> set[tuple[int, ...]]:
    return set(map(tuple, np.sort(tets, axis=1).tolist()))


def boundary_triples(tets: np.ndarray, n_points: int) -> set[tuple[int, ...]]:
    """Faces used by exactly one tet, found by counting (not by neighbour links)."""
    faces = np.sort(tets[:, FACES].reshape(-1, 3), axis=1)
    uniq, counts = np.unique(faces, axis=0, return_counts=True)
    return face_set(uniq[counts == 1])


def locked_triples(tets: np.ndarray, locked: np.ndarray) -> set[tuple[int, ...]]:
    t, k = np.nonzero(locked)
    return face_set(tets[t[:, None], FACES[k]])


def circumspheres(
    points: np.ndarray, tets: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Centres and squared radii from ``2 (p_i - p_0) . c = |p_i|^2 - |p_0|^2``."""
    p = points[tets]
    a = 2.0 * (p[:, 1:] - p[:, :1])
    rhs = (p[:, 1:] ** 2).sum(-1) - (p[:, :1] ** 2).sum(-1)
    centres = np.linalg.solve(a, rhs[..., None])[..., 0]
    r2 = ((p[:, 0] - centres) ** 2).sum(-1)
    return centres, r2


def delaunay_violations(
    points: np.ndarray, tets: np.ndarray, locked: np.ndarray, rel: float = 1e-7
) -> int:
    """Count unlocked interior faces whose opposite apex is inside the circumsphere.

    ``rel`` is relative to the squared circumradius, far above round-off but far
    below a real violation for points in general position.
    """
    nbr = tet_neighbors(tets, len(points))
    t, k = np.nonzero((nbr >= 0) & ~locked)
    o = nbr[t, k]
    shared = (tets[o][:, :, None] == tets[t][:, None, :]).any(axis=2)
    apex = tets[o][~shared]  # one vertex per row
    centres, r2 = circumspheres(points, tets)
    d2 = ((points[apex] - centres[t]) ** 2).sum(-1)
    return int(np.count_nonzero(d2 < r2[t] * (1.0 - rel)))


def flippable_violations(
    points: np.ndarray, tets: np.ndarray, locked: np.ndarray, rel: float = 1e-7
) -> int:
    """Count non-Delaunay unlocked faces that a valid 2-3 or 3-2 flip would remove.

    With locked faces, flipping can get stuck: the union of the two tets is not
    convex and the edge it folds across does not have a free ring of three tets.
    Volumes are compared with ``1e-9 l^3``, well above the kernel's tolerance.
    """
    nbr = tet_neighbors(tets, len(points))
    t, k = np.nonzero((nbr >= 0) & ~locked)
    o = nbr[t, k]
    shared = (tets[o][:, :, None] == tets[t][:, None, :]).any(axis=2)
    apex = tets[o][~shared]
    centres, r2 = circumspheres(points, tets)
    d2 = ((points[apex] - centres[t]) ** 2).sum(-1)
    bad = d2 < r2[t] * (1.0 - rel)
    scale = np.ptp(points, axis=0).max() ** 3
    tl, kl = np.nonzero(locked)
    locked_faces = np.sort(tets[tl[:, None], FACES[kl]], axis=1)
    count = 0
    for tet, face, e in zip(t[bad], k[bad], apex[bad], strict=True):
        vols = []
        for x in range(4):
            if x != face:
                row = tets[tet].copy()
                row[x] = e
                vols.append((volumes(points, row[None])[0], x))
        folds = [x for v, x in vols if v <= 1e-9 * scale]
        if not folds:
            count += 1  # 2-3
            continue
        if len(folds) > 1:
            continue
        u, w = np.delete(tets[tet], [face, folds[0]])
        ring = tets[(tets == u).any(1) & (tets == w).any(1)]
        on_edge = (locked_faces == u).any(1) & (locked_faces == w).any(1)
        if len(ring) != 3 or on_edge.any():
            continue
        others = np.unique(ring[(ring != u) & (ring != w)])
        if len(others) != 3:
            continue
        v_u = volumes(points, np.append(others, u)[None])[0]
        v_w = volumes(points, np.append(others, w)[None])[0]
        ring_volume = volumes(points, ring).sum()
        if (
            v_u * v_w < 0
            and min(abs(v_u), abs(v_w)) > 1e-9 * scale
            and abs(abs(v_u) + abs(v_w) - ring_volume) <= 1e-9 * ring_volume
        ):
            count += 1  # 3-2
    return count


def radius_ratio(tp: np.ndarray) -> np.ndarray:
    """``3 r / R``: inradius ``3 V / S``, circumradius from the circumcentre solve."""
    a = tp[:, 1:] - tp[:, :1]
    vol = np.abs(np.linalg.det(a)) / 6.0
    area = sum(
        0.5
        * np.linalg.norm(
            np.cross(tp[:, f[1]] - tp[:, f[0]], tp[:, f[2]] - tp[:, f[0]]), axis=1
        )
        for f in FACES
    )
    centre = np.linalg.solve(2.0 * a, (a**2).sum(-1)[..., None])[..., 0]
    return 3.0 * (3.0 * vol / area) / np.linalg.norm(centre, axis=1)


def mean_ratio(tp: np.ndarray) -> np.ndarray:
    """``12 (3 V)^(2/3) / sum(l^2)``."""
    vol = np.abs(np.linalg.det(tp[:, 1:] - tp[:, :1])) / 6.0
    i, j = np.triu_indices(4, 1)
    l2 = ((tp[:, i] - tp[:, j]) ** 2).sum(-1).sum(-1)
    return 12.0 * (3.0 * vol) ** (2.0 / 3.0) / l2


def min_sine(tp: np.ndarray) -> np.ndarray:
    """Smallest sine of the dihedral angles (via normals) over its regular value."""
    normals = [
        np.cross(tp[:, f[1]] - tp[:, f[0]], tp[:, f[2]] - tp[:, f[0]]) for f in FACES
    ]
    normals = [n / np.linalg.norm(n, axis=1, keepdims=True) for n in normals]
    sines = [
        np.linalg.norm(np.cross(normals[f], normals[g]), axis=1)
        for f in range(4)
        for g in range(f + 1, 4)
    ]
    return np.min(sines, axis=0) / np.sin(np.arccos(1.0 / 3.0))


def min_sine_rho(tp: np.ndarray) -> np.ndarray:
    """The smaller of the min sine and ``SINE_RHO_WEIGHT`` times the radius ratio."""
    return np.minimum(min_sine(tp), rt.SINE_RHO_WEIGHT * radius_ratio(tp))


REFERENCE = {
    "radius_ratio": radius_ratio,
    "mean_ratio": mean_ratio,
    "min_sine": min_sine,
    "min_sine_rho": min_sine_rho,
}


def containing_tet(points: np.ndarray, tets: np.ndarray, q: np.ndarray) -> np.ndarray:
    """Index of a tet containing each query point (brute-force barycentrics)."""
    p = points[tets]
    inv = np.linalg.inv(np.transpose(p[:, 1:] - p[:, :1], (0, 2, 1)))  # (m, 3, 3)
    lam = np.einsum("mij,qmj->qmi", inv, q[:, None, :] - p[None, :, 0])  # (k, m, 3)
    lam = np.concatenate([1.0 - lam.sum(-1, keepdims=True), lam], axis=-1)
    return np.argmax(lam.min(-1), axis=1)


def interior(tets: np.ndarray, n_points: int) -> np.ndarray:
    """Mask of the points on no boundary face."""
    mask = np.ones(n_points, dtype=bool)
    mask[list({v for f in boundary_triples(tets, n_points) for v in f})] = False
    return mask


def perturbed(
    points: np.ndarray,
    tets: np.ndarray,
    movable: np.ndarray,
    scale: float,
    rng: np.random.Generator,
) -> np.ndarray:
    """Move the movable points randomly, undoing the moves that invert a tet.

    Only points off the boundary should move: a moved boundary can fold over and
    leave positive tets that overlap, which no local flip can repair.
    """
    moved = points.copy()
    moved[movable] += scale * rng.standard_normal((int(movable.sum()), 3))
    while True:
        bad = np.unique(tets[volumes(moved, tets) <= 1e-9])
        if len(bad) == 0:
            return moved
        moved[bad] = points[bad]


def random_delaunay(n: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    points = np.random.default_rng(seed).random((n, 3))
    return points, oriented(points, Delaunay(points).simplices)


def assert_valid(
    points: np.ndarray, before: np.ndarray, locked: np.ndarray, result: rt.FlipResult
) -> None:
    """The invariants every flip sequence keeps."""
    tets = result.tets
    assert tets.dtype == np.int64 and result.neighbors.dtype == np.int64
    assert tets.shape[1] == 4 and result.locked.shape == tets.shape
    assert result.parent.shape == (len(tets),)
    assert result.parent.min() >= 0 and result.parent.max() < len(before)
    vol = volumes(points, tets)
    assert vol.min() > 0.0
    total = volumes(points, before).sum()
    assert abs(vol.sum() - total) <= 1e-12 * abs(total)
    assert set(np.unique(tets).tolist()) == set(np.unique(before).tolist())
    assert boundary_triples(tets, len(points)) == boundary_triples(before, len(points))
    np.testing.assert_array_equal(result.neighbors, tet_neighbors(tets, len(points)))
    # locked faces survive, keep their flag, and no new face is locked
    assert locked_triples(tets, result.locked) == locked_triples(before, locked)
    assert sum(result.n_flips_by_kind.values()) == result.n_flips
    assert set(result.n_flips_by_kind) == set(FLIP_KINDS)


# --------------------------------------------------------------------------------
# hand-built configurations


def bipyramid(h: float, lower: float | None = None) -> np.ndarray:
    """Equilateral triangle of circumradius 1 in z = 0, apexes at +h and -lower."""
    ang = 2.0 * np.pi * np.arange(3) / 3.0
    tri = np.column_stack([np.cos(ang), np.sin(ang), np.zeros(3)])
    low = h if lower is None else lower
    return np.vstack([tri, [[0.0, 0.0, h], [0.0, 0.0, -low]]])


TWO = np.array([[0, 1, 2, 3], [0, 1, 2, 4]])  # share face 012
THREE = np.array([[0, 1, 3, 4], [1, 2, 3, 4], [2, 0, 3, 4]])  # share edge 34


def run_delaunay(points: np.ndarray, tets: np.ndarray, **kw: object) -> rt.FlipResult:
    tets = oriented(points, tets)
    locked = tet_neighbors(tets, len(points)) < 0
    result = flip_to_delaunay(points, tets, locked, **kw)
    assert_valid(points, tets, locked, result)
    return result


@given(h=st.floats(0.05, 0.95))
@SETTINGS
def test_two_three_flip_when_apex_inside_circumsphere(h: float) -> None:
    # The sphere through the triangle and (0, 0, h) has centre z0 = (h^2 - 1) / 2h;
    # the lower apex -h is inside it exactly when h < 1.
    points = bipyramid(h)
    result = run_delaunay(points, TWO)
    assert result.n_flips_by_kind["2-3"] == 1 and result.n_flips == 1
    assert len(result.tets) == 3
    assert tet_set(result.tets) == tet_set(Delaunay(points).simplices)
    np.testing.assert_allclose(volumes(points, result.tets).sum(), 2 * h * 3**1.5 / 12)


@given(h=st.floats(1.05, 5.0))
@SETTINGS
def test_three_two_flip_when_edge_is_not_delaunay(h: float) -> None:
    points = bipyramid(h)
    result = run_delaunay(points, THREE)
    assert result.n_flips_by_kind["3-2"] == 1 and result.n_flips == 1
    assert len(result.tets) == 2
    assert tet_set(result.tets) == tet_set(TWO)
    np.testing.assert_allclose(volumes(points, result.tets).sum(), 2 * h * 3**1.5 / 12)


@pytest.mark.parametrize(("h", "start"), [(0.5, THREE), (2.0, TWO)])
def test_delaunay_configurations_are_left_alone(h: float, start: np.ndarray) -> None:
    # the reverse situations of the two tests above: already Delaunay
    points = bipyramid(h)
    result = run_delaunay(points, start)
    assert result.n_flips == 0
    assert tet_set(result.tets) == tet_set(start)


def test_unflippable_face_is_kept() -> None:
    # de passes outside triangle 012, across edge 12: the union of the two tets
    # is not convex (no 2-3) and edge 12 has two tets only (no 3-2), though the
    # shared face is not Delaunay
    points = bipyramid(0.3)
    points[3] = [-0.6, -0.4, 0.1]
    points[4] = [-0.1, 1.0, -1.1]
    tets = oriented(points, TWO)
    assert delaunay_violations(points, tets, np.zeros((2, 4), bool)) == 2
    # the 2-3 candidates: tet 0 (apex 3) with one face vertex replaced by 4
    candidates = np.repeat(tets[:1], 3, axis=0)
    for s, x in enumerate(np.flatnonzero(tets[0] != 3)):
        candidates[s, x] = 4
    assert np.sort(volumes(points, candidates) > 0).tolist() == [False, True, True]
    result = run_delaunay(points, tets)
    assert result.n_flips == 0
    assert tet_set(result.tets) == tet_set(TWO)


@given(
    h=st.floats(0.05, 0.95),
    lower=st.floats(0.05, 0.95),
    metric=st.sampled_from(sorted(REFERENCE)),
)
@SETTINGS
def test_guard_vetoes_delaunay_flips_that_lower_quality(
    h: float, lower: float, metric: str
) -> None:
    points = bipyramid(h, lower)
    tets = oriented(points, TWO)
    ref = REFERENCE[metric]
    three = oriented(points, THREE)
    assert delaunay_violations(points, tets, np.zeros((2, 4), bool)) == 2
    locked = tet_neighbors(tets, 5) < 0
    result = flip_to_delaunay(points, tets, locked, guard_metric=metric)
    assert_valid(points, tets, locked, result)
    if ref(points[three]).min() < ref(points[tets]).min() - 1e-9:
        assert result.n_flips == 0
    elif ref(points[three]).min() > ref(points[tets]).min() + 1e-9:
        assert result.n_flips == 1


@pytest.mark.parametrize("kind", ["delaunay", "quality"])
def test_locked_face_is_never_removed(kind: str) -> None:
    points = bipyramid(0.2)  # flat pair: non-Delaunay and poor
    tets = oriented(points, TWO)
    nbr = tet_neighbors(tets, len(points))
    locked = np.ones((2, 4), dtype=bool)  # the shared face too
    if kind == "delaunay":
        result = flip_to_delaunay(points, tets, locked)
    else:
        result = flip_to_quality(points, tets, locked)
    assert result.n_flips == 0
    assert tet_set(result.tets) == tet_set(TWO)
    # locked on one side only still counts as locked
    one_sided = nbr < 0
    one_sided[0, 3] = True  # face 012 of tet 0 omits its local vertex 3
    assert flip_to_delaunay(points, tets, one_sided).n_flips == 0
    assert flip_to_quality(points, tets, one_sided).n_flips == 0
    # and on the other side only
    other_side = nbr < 0
    other_side[1, int(np.flatnonzero(~np.isin(tets[1], tets[0]))[0])] = True
    assert flip_to_delaunay(points, tets, other_side).n_flips == 0
    assert flip_to_quality(points, tets, other_side).n_flips == 0
    assert flip_to_delaunay(points, tets, nbr < 0).n_flips == 1  # unlocked: it flips


def octahedron(dz: float) -> tuple[np.ndarray, np.ndarray]:
    """Edge ab (x axis), ring c, d, f, e; a, b, d, e in the plane z = 0 if dz = 0."""
    points = np.array(
        [[-1, 0, 0], [1, 0, 0], [0, 0, 1], [0, -0.3, 0], [0, 0.3, dz], [0, 0, -1.0]]
    )
    a, b, c, d, e, f = range(6)
    tets = [[a, b, c, d], [a, b, d, f], [a, b, f, e], [a, b, e, c]]
    return points, oriented(points, np.array(tets))


def test_four_four_flip_on_coplanar_configuration() -> None:
    # In the plane z = 0 the circle through a, b, d has centre (0, 1.517) and radius
    # 1.817, so e = (0, 0.3) is inside: diagonal de replaces ab.
    points, tets = octahedron(0.0)
    result = run_delaunay(points, tets)
    assert result.n_flips_by_kind["4-4"] == 1 and result.n_flips == 1
    assert len(result.tets) == 4
    assert all({3, 4} <= set(t) for t in result.tets.tolist())
    assert delaunay_violations(points, result.tets, result.locked) == 0


@pytest.mark.parametrize("dz", [1e-9, -1e-9, 1e-4, -1e-4])
def test_nearly_coplanar_configuration_reaches_delaunay(dz: float) -> None:
    points, tets = octahedron(dz)
    result = run_delaunay(points, tets)
    assert result.n_flips >= 1
    assert all({3, 4} <= set(t) for t in result.tets.tolist())
    assert delaunay_violations(points, result.tets, result.locked) == 0


def kuhn_cube_mesh(n: int) -> tuple[np.ndarray, np.ndarray]:
    """Each cube of an n^3 lattice split into 6 tets around its main diagonal."""
    g = np.arange(n + 1, dtype=float)
    points = np.stack(np.meshgrid(g, g, g, indexing="ij"), -1).reshape(-1, 3)
    idx = np.arange((n + 1) ** 3).reshape(n + 1, n + 1, n + 1)
    corner = np.array([[q >> 2 & 1, q >> 1 & 1, q & 1] for q in range(8)])
    base = np.stack(np.meshgrid(*[np.arange(n)] * 3, indexing="ij"), -1).reshape(-1, 3)
    c = base[:, None, :] + corner[None]  # (cubes, 8, 3)
    cube_vertices = idx[c[..., 0], c[..., 1], c[..., 2]]
    split = np.array(
        [
            [0, 1, 3, 7],
            [0, 1, 5, 7],
            [0, 2, 3, 7],
            [0, 2, 6, 7],
            [0, 4, 5, 7],
            [0, 4, 6, 7],
        ]
    )
    return points, oriented(points, cube_vertices[:, split].reshape(-1, 4))


@pytest.mark.parametrize("offset", [0.0, 1e5])
def test_cospherical_lattice_never_flips(offset: float) -> None:
    # Every cube's 8 corners are co-spherical: each insphere test is 0 up to
    # round-off, which must never trigger a flip (else flipping could cycle).
    points, tets = kuhn_cube_mesh(4)
    points = points + offset
    result = run_delaunay(points, tets)
    assert result.n_flips == 0
    assert tet_set(result.tets) == tet_set(tets)


# --------------------------------------------------------------------------------
# whole meshes


@given(
    seed=st.integers(0, 2**32 - 1),
    n=st.integers(20, 120),
    scale=st.sampled_from([0.01, 0.03, 0.1]),
)
@SETTINGS
def test_convex_mesh_reaches_scipy_delaunay(seed: int, n: int, scale: float) -> None:
    points, tets = random_delaunay(n, seed)
    hull = np.zeros(n, dtype=bool)
    hull[Delaunay(points).convex_hull] = True
    moved = perturbed(points, tets, ~hull, scale, np.random.default_rng(seed + 1))
    locked = tet_neighbors(tets, n) < 0
    result = flip_to_delaunay(moved, tets, locked)
    assert_valid(moved, tets, locked, result)
    assert delaunay_violations(moved, result.tets, result.locked) == 0
    if delaunay_violations(moved, tets, locked):
        assert result.n_flips > 0
    # the hull did not move, so in general position the Delaunay tets are unique
    assert tet_set(result.tets) == tet_set(Delaunay(moved).simplices)


def test_convex_mesh_needs_flips_of_both_kinds() -> None:
    # one fixed case, to make sure the property test above is not vacuous
    points, tets = random_delaunay(300, 0)
    hull = np.zeros(300, dtype=bool)
    hull[Delaunay(points).convex_hull] = True
    moved = perturbed(points, tets, ~hull, 0.02, np.random.default_rng(0))
    locked = tet_neighbors(tets, 300) < 0
    assert delaunay_violations(moved, tets, locked) > 10
    result = flip_to_delaunay(moved, tets, locked)
    assert result.n_flips_by_kind["2-3"] > 10 and result.n_flips_by_kind["3-2"] > 10
    assert tet_set(result.tets) == tet_set(Delaunay(moved).simplices)


def carved_two_regions(n: int, seed: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Delaunay of cube points minus the tets centred in one octant; x < 0.5 is 1."""
    rng = np.random.default_rng(seed)
    corners = np.array(
        [[i, j, k] for i in (0, 1) for j in (0, 1) for k in (0, 1)], float
    )
    points = np.vstack([corners, rng.random((n, 3))])
    tets = oriented(points, Delaunay(points).simplices)
    centroid = points[tets].mean(axis=1)
    tets = tets[~(centroid > 0.5).all(axis=1)]
    regions = np.where(points[tets].mean(axis=1)[:, 0] < 0.5, 1, 2).astype(np.int64)
    used = np.unique(tets)
    renumber = np.full(len(points), -1)
    renumber[used] = np.arange(len(used))
    return points[used], renumber[tets], regions


def moved_two_regions(seed: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A carved two-region mesh with its free points moved off Delaunay, and its
    locked faces: (points, tets, locked)."""
    points, tets, regions = carved_two_regions(150, seed)
    nbr = tet_neighbors(tets, len(points))
    locked = locked_face_mask(tets, nbr, regions, np.zeros(0, np.int64), len(points))
    moved = perturbed(
        points, tets, interior(tets, len(points)), 0.03, np.random.default_rng(seed)
    )
    return moved, tets, locked


@given(seed=st.integers(0, 2**32 - 1), floor=st.floats(0.05, 0.3))
@SETTINGS
def test_guard_floor_only_vetoes_flips_below_it(seed: int, floor: float) -> None:
    # with a floor the guard lets a flip lower the local minimum as long as no
    # new tet ends below min(worst tet replaced, floor): the mesh's worst tet
    # stays at or above min(its old value, floor); a floor of 0 vetoes nothing
    moved, tets, locked = moved_two_regions(seed)
    q_in = radius_ratio(moved[tets]).min()
    soft = flip_to_delaunay(
        moved, tets, locked, guard_metric="radius_ratio", guard_floor=floor
    )
    assert_valid(moved, tets, locked, soft)
    assert radius_ratio(moved[soft.tets]).min() >= min(q_in, floor) - 1e-12
    free = flip_to_delaunay(moved, tets, locked)
    zero = flip_to_delaunay(
        moved, tets, locked, guard_metric="radius_ratio", guard_floor=0.0
    )
    assert zero.n_flips == free.n_flips
    assert tet_set(zero.tets) == tet_set(free.tets)


@given(seed=st.integers(0, 2**32 - 1), floor=st.floats(0.2, 0.6))
@SETTINGS
def test_quality_flip_guard_keeps_the_second_measure(seed: int, floor: float) -> None:
    # mean-raising flips that must not make a dihedral sine worse than
    # min(worst tet replaced, floor): so the mesh's worst sine stays at or above
    # min(its old value, floor), while the mean radius ratio still rises
    moved, tets, locked = moved_two_regions(seed)
    s_in = min_sine(moved[tets]).min()
    result = flip_to_quality(
        moved,
        tets,
        locked,
        objective="sum",
        guard_metric="min_sine",
        guard_floor=floor,
    )
    assert_valid(moved, tets, locked, result)
    assert min_sine(moved[result.tets]).min() >= min(s_in, floor) - 1e-12
    assert radius_ratio(moved[result.tets]).mean() >= radius_ratio(moved[tets]).mean()


@given(seed=st.integers(0, 2**32 - 1), n=st.integers(60, 250))
@SETTINGS
def test_nonconvex_two_region_mesh_keeps_interface(seed: int, n: int) -> None:
    points, tets, regions = carved_two_regions(n, seed)
    nbr = tet_neighbors(tets, len(points))
    locked = locked_face_mask(tets, nbr, regions, np.zeros(0, np.int64), len(points))
    # move every point off the boundary (interface points too): with a fixed
    # boundary and positive volumes the mesh stays embedded, the locked faces stay
    # faces, but many unlocked ones become non-Delaunay
    moved = perturbed(
        points, tets, interior(tets, len(points)), 0.03, np.random.default_rng(seed)
    )
    guarded = flip_to_delaunay(moved, tets, locked, guard_metric="radius_ratio")
    assert_valid(moved, tets, locked, guarded)
    assert radius_ratio(moved[guarded.tets]).min() >= radius_ratio(moved[tets]).min()
    result = flip_to_delaunay(moved, tets, locked, neighbors=nbr)
    assert_valid(moved, tets, locked, result)
    assert flippable_violations(moved, tets, locked) > 0
    # the locks can leave non-Delaunay faces, but none that a flip could remove
    assert flippable_violations(moved, result.tets, result.locked) == 0
    new_regions = regions[result.parent]
    # each new tet lies inside an input tet of its inherited region
    inside = containing_tet(moved, tets, moved[result.tets].mean(axis=1))
    np.testing.assert_array_equal(regions[inside], new_regions)
    for r in (1, 2):
        before = volumes(moved, tets[regions == r]).sum()
        after = volumes(moved, result.tets[new_regions == r]).sum()
        assert abs(after - before) <= 1e-12 * before
    # every interface face has the same pair of regions on its two sides
    rnbr = result.neighbors
    t, k = np.nonzero(rnbr >= 0)
    differ = new_regions[t] != new_regions[rnbr[t, k]]
    assert result.locked[t[differ], k[differ]].all()
    t0, k0 = np.nonzero((nbr >= 0) & (regions[:, None] != regions[np.maximum(nbr, 0)]))
    interface_before = face_set(tets[t0[:, None], FACES[k0]])
    interface_after = face_set(result.tets[t[differ][:, None], FACES[k[differ]]])
    assert interface_after == interface_before


def test_max_flips_bounds_the_work() -> None:
    points, tets = random_delaunay(200, 5)
    moved = perturbed(points, tets, interior(tets, 200), 0.05, np.random.default_rng(5))
    locked = tet_neighbors(tets, 200) < 0
    full = flip_to_delaunay(moved, tets, locked)
    assert full.n_flips > 5
    for bound in (0, 1, 5):
        part = flip_to_delaunay(moved, tets, locked, max_flips=bound)
        assert part.n_flips == bound
        assert_valid(moved, tets, locked, part)


def test_results_do_not_depend_on_spare_capacity(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    points, tets = random_delaunay(300, 3)
    moved = perturbed(points, tets, interior(tets, 300), 0.05, np.random.default_rng(3))
    locked = tet_neighbors(tets, 300) < 0
    runs = []
    # no spare slot at all: the kernels must grow their arrays at the first flip
    for fraction, spare in ((0.25, 64), (0.0, 0)):
        monkeypatch.setattr(rt, "_SPARE_FRACTION", fraction)
        monkeypatch.setattr(rt, "_SPARE_MIN", spare)
        d = flip_to_delaunay(moved, tets, locked)
        q = flip_to_quality(moved, tets, locked)
        assert d.n_flips > 0 and q.n_flips > 0
        runs.append((d, q))
    for a, b in zip(*runs, strict=True):
        np.testing.assert_array_equal(a.tets, b.tets)
        np.testing.assert_array_equal(a.neighbors, b.neighbors)
        np.testing.assert_array_equal(a.parent, b.parent)


def test_parent_points_to_itself_or_to_a_removed_tet() -> None:
    points, tets = random_delaunay(150, 7)
    moved = perturbed(points, tets, interior(tets, 150), 0.05, np.random.default_rng(7))
    locked = tet_neighbors(tets, 150) < 0
    result = flip_to_delaunay(moved, tets, locked)
    assert result.n_flips > 0
    before = np.sort(tets, axis=1)
    after = np.sort(result.tets, axis=1)
    itself = (before[result.parent] == after).all(axis=1)
    removed = np.ones(len(tets), dtype=bool)
    removed[result.parent[itself]] = False
    kept = tet_set(tets) & tet_set(result.tets)
    assert removed.sum() == len(tets) - len(kept)
    # a tet that is not an input tet inherits from one that the flips removed
    new = np.array([tuple(row) not in kept for row in after.tolist()])
    assert not itself[new].any()
    assert removed[result.parent[new]].all()


# --------------------------------------------------------------------------------
# quality


@given(
    seed=st.integers(0, 2**32 - 1),
    metric=st.sampled_from(sorted(REFERENCE)),
)
@SETTINGS
def test_kernel_metrics_match_definitions(seed: int, metric: str) -> None:
    rng = np.random.default_rng(seed)
    points = rng.standard_normal((4, 3)) * rng.uniform(0.01, 100.0)
    tets = oriented(points, np.array([[0, 1, 2, 3]]))
    code = rt.METRICS.index(metric)
    got = rt._quality(points, code, *tets[0])
    np.testing.assert_allclose(got, REFERENCE[metric](points[tets])[0], rtol=1e-9)
    # inverted tets score negative
    assert rt._quality(points, code, tets[0, 1], tets[0, 0], tets[0, 2], tets[0, 3]) < 0


def test_regular_tet_scores_one() -> None:
    # alternate cube corners form a regular tet
    points = np.array([[1, 1, 1], [1, -1, -1], [-1, 1, -1], [-1, -1, 1]], dtype=float)
    tets = oriented(points, np.array([[0, 1, 2, 3]]))[0]
    for code in range(len(rt.METRICS)):
        assert rt._quality(points, code, *tets) == pytest.approx(1.0, rel=1e-12)


@given(
    h=st.floats(0.05, 3.0),
    lower=st.floats(0.05, 3.0),
    start=st.sampled_from(["two", "three"]),
    metric=st.sampled_from(sorted(REFERENCE)),
)
@SETTINGS
def test_quality_picks_the_better_of_two_triangulations(
    h: float, lower: float, start: str, metric: str
) -> None:
    # five points in convex position have exactly two triangulations
    points = bipyramid(h, lower)
    two, three = oriented(points, TWO), oriented(points, THREE)
    ref = REFERENCE[metric]
    q_two, q_three = ref(points[two]).min(), ref(points[three]).min()
    tets = two if start == "two" else three
    locked = tet_neighbors(tets, 5) < 0
    result = flip_to_quality(points, tets, locked, metric=metric)
    assert_valid(points, tets, locked, result)
    q_start = q_two if start == "two" else q_three
    q_other = q_three if start == "two" else q_two
    if q_other > q_start + 1e-6:
        assert result.n_flips == 1
        assert tet_set(result.tets) == tet_set(TWO if start == "three" else THREE)
    elif q_other < q_start - 1e-6:
        assert result.n_flips == 0
    assert ref(points[result.tets]).min() >= q_start - 1e-12


@given(
    seed=st.integers(0, 2**32 - 1),
    metric=st.sampled_from(sorted(REFERENCE)),
    scale=st.sampled_from([0.0, 0.02, 0.05]),
)
@SETTINGS
def test_quality_never_lowers_the_minimum(seed: int, metric: str, scale: float) -> None:
    points, tets, regions = carved_two_regions(80, seed)
    nbr = tet_neighbors(tets, len(points))
    locked = locked_face_mask(tets, nbr, regions, np.zeros(0, np.int64), len(points))
    moved = perturbed(
        points, tets, interior(tets, len(points)), scale, np.random.default_rng(seed)
    )
    result = flip_to_quality(moved, tets, locked, metric=metric)
    assert_valid(moved, tets, locked, result)
    ref = REFERENCE[metric]
    assert ref(moved[result.tets]).min() >= ref(moved[tets]).min() - 1e-12
    new_regions = regions[result.parent]
    inside = containing_tet(moved, tets, moved[result.tets].mean(axis=1))
    np.testing.assert_array_equal(regions[inside], new_regions)


def sandwiched_polygon(
    m: int, h: float, centre: bool = False
) -> tuple[np.ndarray, np.ndarray]:
    """A regular m-gon in z = 0 fanned from vertex 0 (or, with ``centre``, from
    a vertex at its centre), every triangle coned to u = (0, 0, h) and to
    w = (0, 0, -h): 2 (m - 2) tets (2 m with ``centre``) with no edge uw."""
    ang = 2 * np.pi * np.arange(m) / m
    ring = np.c_[np.cos(ang), np.sin(ang), np.zeros(m)]
    points = np.vstack([ring, [[0, 0, h], [0, 0, -h]], [[0, 0, 0]]])
    u, w, c = m, m + 1, m + 2
    if centre:
        tris = [(c, i, (i + 1) % m) for i in range(m)]
    else:
        tris = [(0, i, i + 1) for i in range(1, m - 1)]
        points = points[:-1]
    tets = np.array([(*t, u) for t in tris] + [(*t, w) for t in tris])
    return points, oriented(points, tets)


MULTI_FACE = {5: "6-5", 6: "8-6", 7: "10-7"}


@pytest.mark.parametrize("m", sorted(MULTI_FACE))
@pytest.mark.parametrize("h", [0.5, 0.8])
def test_multi_face_removal_replaces_a_sandwich_by_the_edge(m: int, h: float) -> None:
    # the m - 2 triangles between u and w go; the m tets around uw come
    points, tets = sandwiched_polygon(m, h)
    locked = tet_neighbors(tets, len(points)) < 0
    result = flip_to_quality(points, tets, locked)
    assert_valid(points, tets, locked, result)
    assert result.n_flips == 1 and result.n_flips_by_kind[MULTI_FACE[m]] == 1
    u, w = m, m + 1
    assert tet_set(result.tets) == {
        tuple(sorted((i, (i + 1) % m, u, w))) for i in range(m)
    }
    assert radius_ratio(points[result.tets]).min() > radius_ratio(points[tets]).min()


def test_multi_face_removal_keeps_a_locked_sandwiched_face() -> None:
    points, tets = sandwiched_polygon(6, 0.5)
    nbr = tet_neighbors(tets, len(points))
    locked = nbr < 0
    # lock the triangle (0, 2, 3) on both of its tets, as an embedded face would be
    mid = [r for r, t in enumerate(tets.tolist()) if {0, 2, 3} <= set(t)]
    for r in mid:
        k = [j for j in range(4) if tets[r, j] not in (0, 2, 3)][0]
        locked[r, k] = True
    result = flip_to_quality(points, tets, locked)
    assert_valid(points, tets, locked, result)
    assert sum(result.n_flips_by_kind[k] for k in MULTI_FACE.values()) == 0


def test_sandwich_with_an_inner_vertex_is_not_removed() -> None:
    # the edge uw would pass through the centre vertex: not a multi-face removal
    points, tets = sandwiched_polygon(5, 0.5, centre=True)
    locked = tet_neighbors(tets, len(points)) < 0
    result = flip_to_quality(points, tets, locked)
    assert_valid(points, tets, locked, result)
    assert sum(result.n_flips_by_kind[k] for k in MULTI_FACE.values()) == 0


@pytest.mark.parametrize("h", [0.5, 1.5, 3.0])
def test_mean_objective_removes_a_sandwich_only_when_the_mean_rises(h: float) -> None:
    # the five tets around uw average 0.99, 0.51, 0.15 against the six tets'
    # 0.38, 0.74, 0.55: only the first raises the mean
    points, tets = sandwiched_polygon(5, h)
    locked = tet_neighbors(tets, len(points)) < 0
    result = flip_to_quality(points, tets, locked, objective="sum")
    assert_valid(points, tets, locked, result)
    fan = oriented(points, np.array([(i, (i + 1) % 5, 5, 6) for i in range(5)]))
    rises = radius_ratio(points[fan]).mean() > radius_ratio(points[tets]).mean()
    assert result.n_flips_by_kind["6-5"] == int(rises)
    assert (tet_set(result.tets) == tet_set(fan)) == rises


@pytest.mark.parametrize("seed", [0, 1])
def test_multi_face_removal_on_a_two_material_mesh(seed: int) -> None:
    # every kind of multi-face removal happens on a carved two-region Delaunay
    # mesh; the interface stays, every tet keeps its region, the minimum (here
    # a locked hull sliver) does not drop
    points, tets, regions = carved_two_regions(300, seed)
    nbr = tet_neighbors(tets, len(points))
    locked = locked_face_mask(tets, nbr, regions, np.zeros(0, np.int64), len(points))
    result = flip_to_quality(points, tets, locked)
    assert_valid(points, tets, locked, result)
    assert all(result.n_flips_by_kind[k] > 0 for k in MULTI_FACE.values())
    inside = containing_tet(points, tets, points[result.tets].mean(axis=1))
    np.testing.assert_array_equal(regions[inside], regions[result.parent])
    before = radius_ratio(points[tets]).min()
    assert radius_ratio(points[result.tets]).min() >= before - 1e-12


def sliver_mesh(seed: int) -> tuple[np.ndarray, np.ndarray]:
    """Cube corners plus a slightly jittered interior lattice: Delaunay of nearly
    co-spherical points, full of slivers away from the (locked) hull."""
    rng = np.random.default_rng(seed)
    g = np.linspace(0.2, 0.8, 4)
    lattice = np.stack(np.meshgrid(g, g, g, indexing="ij"), -1).reshape(-1, 3)
    lattice += 1e-3 * rng.standard_normal(lattice.shape)
    corners = np.array(
        [[i, j, k] for i in (0, 1) for j in (0, 1) for k in (0, 1)], float
    )
    points = np.vstack([corners, lattice])
    return points, oriented(points, Delaunay(points).simplices)


@pytest.mark.parametrize("metric", sorted(REFERENCE))
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_quality_raises_the_minimum_on_slivers(metric: str, seed: int) -> None:
    points, tets = sliver_mesh(seed)
    locked = tet_neighbors(tets, len(points)) < 0
    ref = REFERENCE[metric]
    before = ref(points[tets])
    assert before.min() < 0.05  # there are slivers ...
    interior = ~locked.any(axis=1)
    assert before[interior].min() == before.min()  # ... and the worst is unlocked
    result = flip_to_quality(points, tets, locked, metric=metric)
    assert_valid(points, tets, locked, result)
    after = ref(points[result.tets])
    assert after.min() > before.min() + 1e-3
    assert np.count_nonzero(after < 0.05) < np.count_nonzero(before < 0.05)


def test_candidate_mask_selects_where_to_start() -> None:
    points, tets = sliver_mesh(0)
    locked = tet_neighbors(tets, len(points)) < 0
    none = flip_to_quality(
        points, tets, locked, candidate_mask=np.zeros(len(tets), bool)
    )
    assert none.n_flips == 0
    assert tet_set(none.tets) == tet_set(tets)
    q = radius_ratio(points[tets])
    worst = q < 0.05
    some = flip_to_quality(points, tets, locked, candidate_mask=worst)
    assert_valid(points, tets, locked, some)
    assert some.n_flips > 0
    assert radius_ratio(points[some.tets]).min() > q.min()


def test_quality_flips_are_bounded_and_deterministic() -> None:
    points, tets = sliver_mesh(1)
    locked = tet_neighbors(tets, len(points)) < 0
    a = flip_to_quality(points, tets, locked, max_flips=3)
    assert a.n_flips == 3
    assert_valid(points, tets, locked, a)
    b = flip_to_quality(points, tets, locked, max_flips=3)
    np.testing.assert_array_equal(a.tets, b.tets)


# --------------------------------------------------------------------------------
# quality: the mean objective ("sum") and skip_above


def mean_of(metric: str, points: np.ndarray, tets: np.ndarray) -> float:
    return float(REFERENCE[metric](points[tets]).mean())


# h = 0.2, lower = 2.3: two tets (min 0.111, mean 0.498, sum 0.995) against three
# (min 0.477, mean 0.477, sum 1.43) by radius ratio.  The minimum prefers three
# tets, the mean two, a plain sum three.
H_MEAN, LOWER_MEAN = 0.2, 2.3


def test_sum_objective_is_count_neutral() -> None:
    points = bipyramid(H_MEAN, LOWER_MEAN)
    two, three = oriented(points, TWO), oriented(points, THREE)
    q_two, q_three = radius_ratio(points[two]), radius_ratio(points[three])
    assert q_three.min() > q_two.min() + 0.3  # "min" wants three tets
    assert q_three.sum() > q_two.sum() + 0.3  # so would a plain sum
    assert q_two.mean() > q_three.mean() + 0.02  # the mean wants two
    lk2, lk3 = tet_neighbors(two, 5) < 0, tet_neighbors(three, 5) < 0
    assert flip_to_quality(points, two, lk2).n_flips_by_kind["2-3"] == 1
    assert flip_to_quality(points, two, lk2, objective="sum", floor=0.0).n_flips == 0
    result = flip_to_quality(points, three, lk3, objective="sum", floor=0.0)
    assert_valid(points, three, lk3, result)
    assert result.n_flips_by_kind["3-2"] == 1
    assert tet_set(result.tets) == tet_set(TWO)


@pytest.mark.parametrize(("floor", "flips"), [(None, 0), (0.2, 0), (0.1, 1), (0.0, 1)])
def test_sum_objective_respects_the_floor(floor: float | None, flips: int) -> None:
    # from three tets (all 0.477) the better mean has a tet of 0.111: allowed only
    # when the floor is below it; the default floor is the input's minimum
    points = bipyramid(H_MEAN, LOWER_MEAN)
    three = oriented(points, THREE)
    locked = tet_neighbors(three, 5) < 0
    result = flip_to_quality(points, three, locked, objective="sum", floor=floor)
    assert result.n_flips == flips


@given(
    h=st.floats(0.05, 3.0),
    lower=st.floats(0.05, 3.0),
    start=st.sampled_from(["two", "three"]),
    metric=st.sampled_from(sorted(REFERENCE)),
)
@SETTINGS
def test_sum_objective_picks_the_better_mean(
    h: float, lower: float, start: str, metric: str
) -> None:
    points = bipyramid(h, lower)
    two, three = oriented(points, TWO), oriented(points, THREE)
    tets = two if start == "two" else three
    other = three if start == "two" else two
    locked = tet_neighbors(tets, 5) < 0
    result = flip_to_quality(
        points, tets, locked, metric=metric, objective="sum", floor=0.0
    )
    assert_valid(points, tets, locked, result)
    m_start, m_other = mean_of(metric, points, tets), mean_of(metric, points, other)
    if m_other > m_start + 1e-6:
        assert result.n_flips == 1
        assert tet_set(result.tets) == tet_set(other)
    elif m_other < m_start - 1e-6:
        assert result.n_flips == 0
    assert mean_of(metric, points, result.tets) >= m_start - 1e-12


@given(
    seed=st.integers(0, 2**32 - 1),
    metric=st.sampled_from(sorted(REFERENCE)),
    scale=st.sampled_from([0.0, 0.02, 0.05]),
    floor=st.sampled_from([None, 0.0, 0.2, 0.5]),
)
@SETTINGS
def test_sum_objective_raises_the_mean_above_the_floor(
    seed: int, metric: str, scale: float, floor: float | None
) -> None:
    points, tets, regions = carved_two_regions(80, seed)
    nbr = tet_neighbors(tets, len(points))
    locked = locked_face_mask(tets, nbr, regions, np.zeros(0, np.int64), len(points))
    moved = perturbed(
        points, tets, interior(tets, len(points)), scale, np.random.default_rng(seed)
    )
    result = flip_to_quality(
        moved, tets, locked, metric=metric, objective="sum", floor=floor
    )
    assert_valid(moved, tets, locked, result)
    ref = REFERENCE[metric]
    before, after = ref(moved[tets]), ref(moved[result.tets])
    if result.n_flips:
        assert after.mean() > before.mean()
    assert (
        after.min()
        >= min(before.min(), before.min() if floor is None else floor) - 1e-12
    )
    # every new tet scores at least the floor or the worst tet of the input
    new = np.array(
        [tuple(r) not in tet_set(tets) for r in np.sort(result.tets, 1).tolist()]
    )
    bound = before.min() if floor is None else min(floor, before.min())
    assert (after[new] >= bound - 1e-12).all()
    new_regions = regions[result.parent]
    inside = containing_tet(moved, tets, moved[result.tets].mean(axis=1))
    np.testing.assert_array_equal(regions[inside], new_regions)


@pytest.mark.parametrize("metric", sorted(REFERENCE))
@pytest.mark.parametrize("seed", [0, 1])
def test_sum_objective_after_min_keeps_the_minimum(metric: str, seed: int) -> None:
    points, tets = sliver_mesh(seed)
    locked = tet_neighbors(tets, len(points)) < 0
    ref = REFERENCE[metric]
    first = flip_to_quality(points, tets, locked, metric=metric)
    q_first = ref(points[first.tets])
    second = flip_to_quality(
        points,
        first.tets,
        first.locked,
        neighbors=first.neighbors,
        metric=metric,
        objective="sum",
    )
    assert_valid(points, first.tets, first.locked, second)
    q_second = ref(points[second.tets])
    assert second.n_flips > 0
    assert q_second.mean() > q_first.mean()
    assert q_second.min() >= q_first.min() - 1e-12
    # a local optimum: a second call finds nothing
    again = flip_to_quality(
        points,
        second.tets,
        second.locked,
        neighbors=second.neighbors,
        metric=metric,
        objective="sum",
    )
    assert again.n_flips == 0


def ring_configuration(n: int, seed: int) -> tuple[np.ndarray, int, int, np.ndarray]:
    """Edge uv on the z axis with a ring of n points around it, (u, v, p_s, p_s+1)
    positive.  Returns points, u, v and the ring vertex indices."""
    rng = np.random.default_rng(seed)
    ang = 2 * np.pi * (np.arange(n) + rng.uniform(-0.3, 0.3, n)) / n
    r = rng.uniform(0.6, 1.4, n)
    ring = np.column_stack(
        [r * np.cos(ang), r * np.sin(ang), rng.uniform(-0.3, 0.3, n)]
    )
    poles = np.array(
        [[0.0, 0.0, -rng.uniform(0.5, 1.5)], [0.0, 0.0, rng.uniform(0.5, 1.5)]]
    )
    points = np.vstack([poles, ring])
    ring_p = np.arange(2, n + 2)
    if volumes(points, np.array([[0, 1, 2, 3]]))[0] < 0:
        ring_p = ring_p[::-1].copy()
    return points, 0, 1, ring_p


def polygon_triangulations(i: int, j: int) -> list[list[tuple[int, int, int]]]:
    """All triangulations of the convex polygon i..j (indices), as triangle lists."""
    if j - i < 2:
        return [[]]
    out = []
    for k in range(i + 1, j):
        for left in polygon_triangulations(i, k):
            for right in polygon_triangulations(k, j):
                out.append([*left, (i, k, j), *right])
    return out


def ring_scores(
    points: np.ndarray,
    u: int,
    v: int,
    ring_p: np.ndarray,
    tris: list[tuple[int, int, int]],
    metric: str,
) -> np.ndarray | None:
    """Qualities of the 2 (n - 2) tets coned from a ring triangulation, or None
    if one of them fails the kernel's ``6 V > VOLUME_EPS l_max^3`` test."""
    corners = []
    for i, k, j in tris:
        pi, pk, pj = ring_p[i], ring_p[k], ring_p[j]
        corners += [[pi, pk, pj, v], [pk, pi, pj, u]]
    rows = np.array(corners)
    tp = points[rows]
    l2 = np.max(
        [((tp[:, a] - tp[:, b]) ** 2).sum(-1) for a in range(4) for b in range(a)], 0
    )
    if (6 * volumes(points, rows) <= rt.VOLUME_EPS * l2**1.5).any():
        return None
    return REFERENCE[metric](tp)


@pytest.mark.parametrize("n", [3, 4, 5, 6, 7])
@pytest.mark.parametrize("seed", range(6))
@pytest.mark.parametrize("metric", ["radius_ratio", "min_sine"])
def test_ring_dynamic_programme_matches_brute_force(
    n: int, seed: int, metric: str
) -> None:
    points, u, v, ring_p = ring_configuration(n, seed)
    code = rt.METRICS.index(metric)
    scores = []
    for tr in polygon_triangulations(0, n - 1):
        s = ring_scores(points, u, v, ring_p, tr, metric)
        if s is not None:
            scores.append(s)
    assert scores
    tris = np.empty((rt.MAX_RING - 2, 3), dtype=np.int64)

    def run(by_sum: bool, lo: float, mu: float, target: float) -> float:
        return rt._best_ring(
            points, code, u, v, ring_p, n, by_sum, lo, mu, target, tris
        )

    def chosen() -> np.ndarray:
        got = ring_scores(points, u, v, ring_p, tris[: n - 2].tolist(), metric)
        assert got is not None
        return got

    # max-min
    want = max(s.min() for s in scores)
    assert run(False, 0.0, 0.0, 0.0) == pytest.approx(want, rel=1e-9)
    assert chosen().min() == pytest.approx(want, rel=1e-9)
    assert run(False, want + 1e-9, 0.0, 0.0) == -np.inf
    # max-sum of (q - mu) over triangulations whose tets are all >= lo
    for mu in (0.0, 0.5, 0.9):
        # lo between two of the triangulations' minima (never on one: the
        # kernel's and the reference's qualities differ by round-off)
        mins = np.unique([s.min() for s in scores])
        half = len(mins) // 2
        for lo in [0.0] + ([float(mins[half - 1 : half + 1].mean())] if half else []):
            ok = [s for s in scores if s.min() >= lo]
            want = max((s - mu).sum() for s in ok)
            assert run(True, lo, mu, -np.inf) == pytest.approx(
                want, rel=1e-9, abs=1e-12
            )
            got = chosen()
            assert got.min() >= lo
            assert (got - mu).sum() == pytest.approx(want, abs=1e-12)
            # the pruning by target never changes the answer, only says "no"
            assert run(True, lo, mu, want - 1e-6) == pytest.approx(want, abs=1e-12)
            assert run(True, lo, mu, want + 1e-9) == -np.inf


@pytest.mark.parametrize("objective", ["min", "sum"])
def test_skip_above(objective: str) -> None:
    points, tets = sliver_mesh(0)
    locked = tet_neighbors(tets, len(points)) < 0
    q = radius_ratio(points[tets])
    # no tet is a starting point
    none = flip_to_quality(
        points, tets, locked, objective=objective, skip_above=0.5 * q.min()
    )
    assert none.n_flips == 0
    # above every tet: the default
    full = flip_to_quality(points, tets, locked, objective=objective)
    same = flip_to_quality(points, tets, locked, objective=objective, skip_above=1.5)
    np.testing.assert_array_equal(full.tets, same.tets)
    # starting from the bad tets only still repairs them
    some = flip_to_quality(points, tets, locked, objective=objective, skip_above=0.2)
    assert_valid(points, tets, locked, some)
    assert 0 < some.n_flips < full.n_flips
    after = radius_ratio(points[some.tets])
    assert after.min() > q.min()
    if objective == "sum":
        assert after.mean() > q.mean()


def test_skip_above_still_raises_every_minimum_below_it() -> None:
    # "min": every flip whose cavity holds a tet below skip_above is still tried,
    # so the worst tets end where the full run leaves them
    points, tets = sliver_mesh(1)
    locked = tet_neighbors(tets, len(points)) < 0
    full = flip_to_quality(points, tets, locked)
    some = flip_to_quality(points, tets, locked, skip_above=0.3)
    assert radius_ratio(points[some.tets]).min() >= radius_ratio(points[tets]).min()
    assert radius_ratio(points[some.tets]).min() == pytest.approx(
        radius_ratio(points[full.tets]).min(), abs=0.05
    )


@pytest.mark.parametrize("objective", ["min", "sum"])
def test_sum_results_do_not_depend_on_spare_capacity(
    monkeypatch: pytest.MonkeyPatch, objective: str
) -> None:
    points, tets = random_delaunay(300, 4)
    moved = perturbed(points, tets, interior(tets, 300), 0.05, np.random.default_rng(4))
    locked = tet_neighbors(tets, 300) < 0
    runs = []
    for fraction, spare in ((0.25, 64), (0.0, 0)):
        monkeypatch.setattr(rt, "_SPARE_FRACTION", fraction)
        monkeypatch.setattr(rt, "_SPARE_MIN", spare)
        q = flip_to_quality(moved, tets, locked, objective=objective)
        assert q.n_flips > 0
        assert_valid(moved, tets, locked, q)
        runs.append(q)
    np.testing.assert_array_equal(runs[0].tets, runs[1].tets)
    np.testing.assert_array_equal(runs[0].neighbors, runs[1].neighbors)


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"objective": "mean"}, "objective must be one of"),
        ({"floor": 0.3}, "floor only applies"),
        ({"objective": "sum", "floor": np.nan}, "floor must be finite"),
        ({"skip_above": np.inf}, "skip_above must be finite"),
    ],
)
def test_bad_objective_options_are_rejected(
    kwargs: dict[str, object], match: str
) -> None:
    tet = np.array([[0, 1, 2, 3]])
    with pytest.raises(ValueError, match=match):
        flip_to_quality(bipyramid(0.5)[:4], tet, np.ones((1, 4), bool), **kwargs)  # type: ignore[arg-type]


# --------------------------------------------------------------------------------
# input handling


def test_read_only_inputs_are_accepted_and_untouched() -> None:
    # TetMesh hands out read-only arrays
    points, tets = sliver_mesh(2)
    locked = tet_neighbors(tets, len(points)) < 0
    copies = [a.copy() for a in (points, tets, locked)]
    for a in (points, tets, locked):
        a.flags.writeable = False
    d = flip_to_delaunay(points, tets, locked)
    q = flip_to_quality(points, tets, locked)
    assert q.n_flips > 0
    assert_valid(points, tets, locked, d)
    assert_valid(points, tets, locked, q)
    for a, b in zip((points, tets, locked), copies, strict=True):
        np.testing.assert_array_equal(a, b)


def test_empty_mesh() -> None:
    points = np.zeros((0, 3))
    tets = np.zeros((0, 4), dtype=np.int64)
    locked = np.zeros((0, 4), dtype=bool)
    for result in (
        flip_to_delaunay(points, tets, locked),
        flip_to_quality(points, tets, locked),
    ):
        assert result.tets.shape == (0, 4) and result.n_flips == 0


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"tets": np.zeros((1, 3), np.int64)}, "tets must have shape"),
        ({"locked": np.zeros((2, 4), bool)}, "locked must have shape"),
        ({"tets": np.array([[0, 1, 2, 9]])}, "point indices"),
        ({"neighbors": np.zeros((1, 3), np.int64)}, "neighbors must have shape"),
        ({"max_flips": -1}, "max_flips"),
        ({"guard_metric": "volume"}, "guard_metric"),
    ],
)
def test_bad_input_is_rejected(kwargs: dict[str, object], match: str) -> None:
    args: dict[str, object] = {
        "points": bipyramid(0.5)[:4],
        "tets": np.array([[0, 1, 2, 3]]),
        "locked": np.ones((1, 4), bool),
    }
    args.update(kwargs)
    with pytest.raises(ValueError, match=match):
        flip_to_delaunay(**args)  # type: ignore[arg-type]


@pytest.mark.parametrize(
    ("tets", "neighbors", "match"),
    [
        ([[0, 1, 2, 9]], [[-1, -1, -1, -1]], "tet index out of range"),
        ([[0, 1, 2, 3]], [[-1, 1, -1, -1]], "neighbor out of range"),
        ([[0, 1, 2, 3]], [[-1, -2, -1, -1]], "neighbor out of range"),
    ],
)
def test_given_neighbors_are_range_checked(
    tets: list[list[int]], neighbors: list[list[int]], match: str
) -> None:
    """With neighbours given, the kernels' own check refuses bad indices."""
    args = {
        "points": bipyramid(0.5)[:4],
        "tets": np.array(tets),
        "locked": np.ones((1, 4), bool),
        "neighbors": np.array(neighbors),
    }
    for driver in (flip_to_delaunay, flip_to_quality):
        with pytest.raises(ValueError, match=match):
            driver(**args)  # type: ignore[arg-type]


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"guard_metric": "volume"}, "guard_metric must be None"),
        ({"metric": "volume"}, "metric must be one of"),
        ({"min_gain": -1.0}, "min_gain"),
        ({"candidate_mask": np.ones(3, bool)}, "candidate_mask"),
    ],
)
def test_bad_quality_options_are_rejected(
    kwargs: dict[str, object], match: str
) -> None:
    points = bipyramid(0.5)[:4]
    with pytest.raises(ValueError, match=match):
        flip_to_quality(
            points, np.array([[0, 1, 2, 3]]), np.ones((1, 4), bool), **kwargs
        )  # type: ignore[arg-type]
