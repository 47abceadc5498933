"""Index-array topology: faces, neighbours, vertex stars.

Every function here takes integer arrays and returns new ones; nothing knows about
coordinates except the re-orientation helpers.  Conventions follow scipy's
``Delaunay``: local face ``k`` of a tet omits its local vertex ``k`` and
``neighbors[t, k]`` is the tet across that face (``-1`` on the boundary).  The
passes over every face, edge or star are compiled (``csrc/topology.cpp``: counting
sorts, threaded, the same result for any thread count); the numpy versions they
replaced are the reference of ``tests/test_core_topology.py``.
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

# Exact int64 face keys need n_points**3 < 2**63 (:func:`face_keys`).
MAX_KEY_POINTS = 2_097_151

# Bits of :func:`face_kinds`.
FACE_BOUNDARY = 1  # no tet across
FACE_INTERFACE = 2  # the tet across is of another region
FACE_LISTED = 4  # its key is among the keys given (embedded triangles)

# Status bits of :func:`match_faces`.
REPEATED_VERTEX = 1  # a tet lists one vertex twice
SHARED_FACE = 2  # a face of three or more tets, or one tet listed twice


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
    check_key_range(n_points)
    s = np.sort(np.asarray(faces, dtype=np.int64), axis=1)
    n = np.int64(max(n_points, 1))
    return (s[:, 0] * n + s[:, 1]) * n + s[:, 2]


def check_key_range(n_points: int) -> None:
    """Raise ``ValueError`` if ``n_points`` is too many for exact face keys."""
    if n_points >= MAX_KEY_POINTS:
        raise ValueError(
            f"face keys need fewer than {MAX_KEY_POINTS} points, got {n_points}"
        )


def match_faces(tets: IndexArray, n_points: int) -> tuple[IndexArray, int]:
    """Pair the faces of ``tets``: their neighbours, and whether the mesh is manifold.

    One pass in the compiled core (``csrc/topology.cpp``): the ``4 m`` local
    faces are bucketed by their smallest vertex and each bucket is sorted by the
    other two, so equal faces meet; about ten times the speed of sorting face
    keys in numpy, and the same result for any thread count.

    Parameters
    ----------
    tets : (m, 4) int64
        Vertex indices in ``0 .. n_points - 1``.
    n_points : int

    Returns
    -------
    neighbors : (m, 4) int64
        As :func:`tet_neighbors`.
    status : int
        ``REPEATED_VERTEX`` if a tet lists a vertex twice, ``SHARED_FACE`` if a
        face has three or more tets or a tet is listed twice; 0 for a valid mesh.

    Raises
    ------
    ValueError
        If a vertex index is outside ``0 .. n_points - 1``.
    """
    t = np.ascontiguousarray(tets, dtype=np.int64).reshape(-1, 4)
    neighbors, status = _core.match_faces(t, int(n_points), core.threads())
    return neighbors, int(status)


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
        them: the first (by tet, then local face) with the second, each later one
        with the one before; ``TetMesh.from_arrays`` refuses such meshes.
    """
    return match_faces(tets, n_points)[0]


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
    increasing order.  A counting sort, threaded (``csrc/topology.cpp``): linear
    in the number of tets.

    Raises
    ------
    ValueError
        If a vertex index is outside ``0 .. n_points - 1``.
    """
    t = np.ascontiguousarray(tets, dtype=np.int64).reshape(-1, 4)
    indptr, indices = _core.vertex_stars(t, int(n_points), core.threads())
    return indptr, indices


def unique_edges(tets: IndexArray) -> IndexArray:
    """Return every edge of ``tets`` once, shape ``(k, 2)``, lower index first.

    Sorted by the lower index, then the higher (the order of ``np.unique`` of
    the pairs); a counting sort in the compiled core (``csrc/topology.cpp``),
    threaded, ~12 times ``np.unique``'s speed at 445k tets.
    """
    return _core.unique_edges(tets, core.threads())  # type: ignore[no-any-return]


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
    keys = np.unique(np.asarray(constrained_keys, dtype=np.int64))
    return face_kinds(tets, neighbors, regions, keys, n_points) != 0


def face_kinds(
    tets: IndexArray,
    neighbors: IndexArray,
    regions: IndexArray,
    sorted_keys: npt.NDArray[np.int64],
    n_points: int,
) -> npt.NDArray[np.int8]:
    """Return what each local face is, as bits: boundary, interface, listed.

    One compiled pass (``csrc/topology.cpp``, a binary search per face for the
    listed ones), from which ``TetMesh`` derives its locked, embedded-only and
    interface faces.

    Parameters
    ----------
    tets : (m, 4) int64
    neighbors : (m, 4) int64
        From :func:`tet_neighbors`.
    regions : (m,) int64
    sorted_keys : (k,) int64
        Sorted :func:`face_keys` of the listed triangles (may be empty).
    n_points : int

    Returns
    -------
    kinds : (m, 4) int8
        ``FACE_BOUNDARY`` (no tet across), ``FACE_INTERFACE`` (the tet across is
        of another region), plus ``FACE_LISTED`` (the face's key is in
        ``sorted_keys``).

    Raises
    ------
    ValueError
        If ``sorted_keys`` is not sorted, or is not empty and ``n_points`` is
        too large for exact keys.
    """
    if len(sorted_keys):
        check_key_range(n_points)
    return _core.face_kinds(  # type: ignore[no-any-return]
        np.ascontiguousarray(tets, dtype=np.int64),
        np.ascontiguousarray(neighbors, dtype=np.int64),
        np.ascontiguousarray(regions, dtype=np.int64),
        np.ascontiguousarray(sorted_keys, dtype=np.int64),
        int(n_points),
        core.threads(),
    )


def vertex_masks(
    tets: IndexArray, face_mask: BoolArray, n_points: int
) -> tuple[BoolArray, BoolArray]:
    """Return which vertices are in a tet, and which are on a face of ``face_mask``
    (one compiled pass).

    Parameters
    ----------
    tets : (m, 4) int64
    face_mask : (m, 4) bool
        Local faces, as ``locked_face_mask`` gives them.
    n_points : int

    Returns
    -------
    used_mask : (n,) bool
    on_face_mask : (n,) bool
    """
    marks = _core.vertex_marks(
        np.ascontiguousarray(tets, dtype=np.int64),
        np.ascontiguousarray(face_mask, dtype=np.bool_),
        int(n_points),
    )
    return (marks & 1).astype(bool), (marks & 2).astype(bool)


def sorted_faces(tets: IndexArray, face_mask: BoolArray) -> IndexArray:
    """Return the local faces of ``face_mask`` once each, vertices and rows sorted.

    ``np.unique(np.sort(faces, axis=1), axis=0)`` of the masked faces, compiled.

    Returns
    -------
    faces : (k, 3) int64
    """
    return _core.masked_faces(  # type: ignore[no-any-return]
        np.ascontiguousarray(tets, dtype=np.int64),
        np.ascontiguousarray(face_mask, dtype=np.bool_),
    )


def stable_argsort(keys: IndexArray, n_keys: int) -> IndexArray:
    """``np.argsort(keys, kind="stable")`` for keys in ``0 .. n_keys - 1``.

    A counting sort in the compiled core: linear, where numpy's stable sort of
    int64 is a merge sort (445k keys: 5 ms instead of 30).

    Raises
    ------
    ValueError
        If a key is outside ``0 .. n_keys - 1``.
    """
    return _core.stable_order(  # type: ignore[no-any-return]
        np.ascontiguousarray(keys, dtype=np.int64), int(n_keys)
    )


def renumber_tets(
    tets: IndexArray, rows: IndexArray, vertex_map: IndexArray
) -> IndexArray:
    """``vertex_map[tets[rows]]``: the tets ``rows`` in that order, renumbered.

    One threaded pass in the compiled core, without numpy's (k, 4) temporary
    (1M tets: 25 ms instead of 90).

    Raises
    ------
    ValueError
        If a row or a vertex is out of range.
    """
    return _core.renumber_tets(  # type: ignore[no-any-return]
        np.ascontiguousarray(tets, dtype=np.int64),
        np.ascontiguousarray(rows, dtype=np.int64),
        np.ascontiguousarray(vertex_map, dtype=np.int64),
        core.threads(),
    )


def color_class_arrays(
    tets: IndexArray,
    n_points: int,
    vertex_idx: IndexArray,
    stars: tuple[IndexArray, IndexArray] | None = None,
) -> tuple[IndexArray, IndexArray]:
    """Colour classes of ``vertex_idx`` as a CSR pair ``(class_ptr, class_idx)``.

    No two vertices of a class share a tet (greedy colouring in the given
    order); each class keeps that order.  ``stars`` is the :func:`vertex_tets`
    pair of ``tets`` when the caller has it already.  The colouring and the
    counting sort into classes are one compiled call (``csrc/stars.cpp``).
    """
    indptr, indices = stars if stars is not None else vertex_tets(tets, n_points)
    vs = np.ascontiguousarray(vertex_idx, dtype=np.int64)
    t = np.ascontiguousarray(tets, dtype=np.int64).reshape(-1, 4)
    class_ptr, class_idx = _core.color_class_arrays(indptr, indices, t, vs, n_points)
    return class_ptr, class_idx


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
