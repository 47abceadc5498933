"""Index-array topology: faces, neighbours, vertex stars.

Every function here takes integer arrays and returns new ones; nothing knows about
coordinates except the re-orientation helpers.  Conventions follow scipy's
``Delaunay``: local face ``k`` of a tet omits its local vertex ``k`` and
``neighbors[t, k]`` is the tet across that face (``-1`` on the boundary).
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from . import core

_core = core.load()

IndexArray = npt.NDArray[np.int64]
BoolArray = npt.NDArray[np.bool_]

# Local face k omits vertex k.  The order of the three remaining vertices is chosen
# so that, for a positively oriented tet, the face's normal (right-hand rule) points
# out of the tet.
TET_FACES = np.array([[1, 2, 3], [0, 3, 2], [0, 1, 3], [0, 2, 1]], dtype=np.int64)
TET_EDGES = np.array([[0, 1], [0, 2], [0, 3], [1, 2], [1, 3], [2, 3]], dtype=np.int64)


def face_keys(faces: IndexArray, n_points: int) -> npt.NDArray[np.int64]:
    """Return one int64 key per triangle, independent of its vertex order.

    Parameters
    ----------
    faces : (k, 3) int64
        Vertex indices.
    n_points : int
        Number of points; keys are exact while ``n_points**3 < 2**63``.

    Returns
    -------
    keys : (k,) int64
        Equal exactly when the two triangles have the same vertex set.

    Raises
    ------
    ValueError
        If ``n_points`` is too large for exact int64 keys (over 2 million).
    """
    if n_points >= 2_097_151:
        raise ValueError(f"face keys need fewer than 2097151 points, got {n_points}")
    s = np.sort(np.asarray(faces, dtype=np.int64), axis=1)
    n = np.int64(max(n_points, 1))
    return (s[:, 0] * n + s[:, 1]) * n + s[:, 2]


def tet_neighbors(tets: IndexArray, n_points: int) -> IndexArray:
    """Return the tet across each local face, ``-1`` on the boundary.

    Parameters
    ----------
    tets : (m, 4) int64
    n_points : int

    Returns
    -------
    neighbors : (m, 4) int64
        ``neighbors[t, k]`` shares the face of ``t`` that omits local vertex ``k``.
        A face used by more than two tets (non-manifold input) pairs only two of
        them; ``TetMesh.from_arrays`` refuses such meshes.
    """
    m = len(tets)
    keys = face_keys(tets[:, TET_FACES].reshape(-1, 3), n_points)
    # any sort order pairs the two uses of a face (quicksort: 2.5x a stable one)
    order = np.argsort(keys)
    sorted_keys = keys[order]
    same = sorted_keys[1:] == sorted_keys[:-1]
    neighbors = np.full(4 * m, -1, dtype=np.int64)
    a = order[:-1][same]
    b = order[1:][same]
    neighbors[a] = b // 4
    neighbors[b] = a // 4
    return neighbors.reshape(m, 4)


def boundary_faces(tets: IndexArray, neighbors: IndexArray) -> IndexArray:
    """Return the faces with no neighbour, outward-oriented for positive tets.

    Returns
    -------
    faces : (k, 3) int64
    """
    t, k = np.nonzero(neighbors < 0)
    return tets[t[:, None], TET_FACES[k]]


def vertex_tets(tets: IndexArray, n_points: int) -> tuple[IndexArray, IndexArray]:
    """Return the star of every vertex as a CSR pair ``(indptr, indices)``.

    ``indices[indptr[v]:indptr[v + 1]]`` are the tets containing vertex ``v``, in
    increasing order.  A counting sort: linear in the number of tets.
    """
    flat = np.ascontiguousarray(tets, dtype=np.int64).reshape(-1)
    counts = np.bincount(flat, minlength=n_points)
    indptr = np.zeros(n_points + 1, dtype=np.int64)
    np.cumsum(counts, out=indptr[1:])
    return indptr, _core.fill_stars(flat, indptr)


def unique_edges(tets: IndexArray) -> IndexArray:
    """Return every edge of ``tets`` once, shape ``(k, 2)``, lower index first.

    Sorted by the lower index, then the higher (the order of ``np.unique`` of
    the pairs); a counting sort in the compiled core, ~6 times ``np.unique``'s
    speed at 445k tets.
    """
    return _core.unique_edges(tets)  # type: ignore[no-any-return]


def locked_face_mask(
    tets: IndexArray,
    neighbors: IndexArray,
    regions: IndexArray,
    constrained_keys: npt.NDArray[np.int64],
    n_points: int,
) -> BoolArray:
    """Return which local faces must never be removed by a re-triangulation.

    A face is locked when it is on the boundary, between tets of different
    regions, or listed in ``constrained_keys`` (embedded surfaces).

    Returns
    -------
    locked : (m, 4) bool
    """
    locked = neighbors < 0
    inner = ~locked
    t, k = np.nonzero(inner)
    locked[t, k] = regions[t] != regions[neighbors[t, k]]
    if len(constrained_keys):
        keys = face_keys(tets[:, TET_FACES].reshape(-1, 3), n_points).reshape(-1, 4)
        # a binary search per face (np.isin sorts all 4 m keys: 3x slower)
        ck = np.unique(constrained_keys)
        at = np.minimum(np.searchsorted(ck, keys), len(ck) - 1)
        locked |= ck[at] == keys
    return locked


def color_class_arrays(
    tets: IndexArray,
    n_points: int,
    vertex_idx: IndexArray,
    stars: tuple[IndexArray, IndexArray] | None = None,
) -> tuple[IndexArray, IndexArray]:
    """Colour classes of ``vertex_idx`` as a CSR pair ``(class_ptr, class_idx)``.

    No two vertices of a class share a tet (greedy colouring in the given
    order); each class keeps that order.  ``stars`` is the :func:`vertex_tets`
    pair of ``tets`` when the caller has it already.
    """
    indptr, indices = stars if stars is not None else vertex_tets(tets, n_points)
    vs = np.asarray(vertex_idx, dtype=np.int64)
    c = _core.greedy_colors(indptr, indices, tets, vs, n_points)[vs]
    # greedy colours are 0..k with none skipped
    class_ptr = np.zeros(int(c.max(initial=-1)) + 2, dtype=np.int64)
    np.cumsum(np.bincount(c, minlength=len(class_ptr) - 1), out=class_ptr[1:])
    return class_ptr, vs[np.argsort(c, kind="stable")]


def color_classes(
    tets: IndexArray,
    n_points: int,
    vertex_idx: IndexArray,
    stars: tuple[IndexArray, IndexArray] | None = None,
) -> list[IndexArray]:
    """Split ``vertex_idx`` into classes of which no two members share a tet."""
    class_ptr, class_idx = color_class_arrays(tets, n_points, vertex_idx, stars)
    return np.split(class_idx, class_ptr[1:-1])


def _spread_bits(q: npt.NDArray[np.uint64]) -> npt.NDArray[np.uint64]:
    """Put bit i of each 21-bit value at bit 3 i (for a 3-D Morton code)."""
    q = q & np.uint64(0x1FFFFF)
    for shift, mask in (
        (32, 0x1F00000000FFFF),
        (16, 0x1F0000FF0000FF),
        (8, 0x100F00F00F00F00F),
        (4, 0x10C30C30C30C30C3),
        (2, 0x1249249249249249),
    ):
        q = (q | (q << np.uint64(shift))) & np.uint64(mask)
    return q


def locality_order(
    points: npt.NDArray[np.float64], tets: IndexArray
) -> tuple[IndexArray, IndexArray]:
    """A numbering of points and tets that keeps neighbours close in memory.

    Points are sorted along a Morton (Z-order) curve of their coordinates; tets
    by their smallest new vertex number.  Every kernel walks stars and
    neighbours, so this cuts cache misses (445k tets: ``improve`` 26 % faster).

    Returns
    -------
    perm : (n,) int64
        ``perm[i]`` is the old index of new point ``i``.
    tet_order : (m,) int64
        ``tet_order[j]`` is the old index of new tet ``j``.
    """
    lo = points.min(axis=0)
    span = float((points.max(axis=0) - lo).max()) or 1.0
    q = ((points - lo) * ((2**21 - 1) / span)).astype(np.uint64)
    code = (
        _spread_bits(q[:, 0])
        | (_spread_bits(q[:, 1]) << np.uint64(1))
        | (_spread_bits(q[:, 2]) << np.uint64(2))
    )
    perm = np.argsort(code, kind="stable")
    inv = np.empty_like(perm)
    inv[perm] = np.arange(len(perm))
    tet_order = np.argsort(inv[tets].min(axis=1))  # ties: any fixed order
    return perm, tet_order
