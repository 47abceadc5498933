"""Re-triangulation by topological flips, with locked faces never removed.

A global re-Delaunay is not an option for real meshes: they are non-convex, carry
several materials and embed surfaces.  Instead the mesh is improved in place by
local flips (2-3, 3-2, 4-4 and, for quality, edge removal and multi-face
removal), each replacing a few
tets by others filling exactly the same polyhedron, so the boundary, the material
interfaces and every locked face survive by construction.

Two drivers share the machinery:

- :func:`flip_to_delaunay` restores the Delaunay property face by face (Joe's flip
  algorithm, constrained: a locked face is never tested).  This is the
  re-triangulation step of the paper's smoothing/re-triangulation alternation.
- :func:`flip_to_quality` accepts a flip only if it raises the minimum quality of
  the tets it touches (Shewchuk's edge removal, by dynamic programming over the
  ring of tets around an edge, and his multi-face removal, here of the whole set
  of triangles sandwiched between two vertices), or, with ``objective="sum"``,
  only if it raises the mesh's mean quality without creating a tet below a floor.

Robustness.  Every flip builds its new tets combinatorially from the old ones, so
their boundary (as an oriented surface) equals the boundary of the removed tets;
it is then accepted only if every new tet has ``6 V > VOLUME_EPS * l_max**3``.
Tets that are positively oriented and share the boundary of a valid cavity tile
it, so (given an embedded input mesh) no flip can ever create an inverted,
zero-volume or overlapping tet, whatever the round-off of the predicates.  The
insphere test is scaled by the local edge length so that co-spherical
configurations (lattices) never trigger flips, and the work is bounded by
``max_flips``.

All loops over elements run in ``numba`` kernels on preallocated arrays with spare
capacity (a free list recycles the slots of removed tets); neighbour links are
maintained incrementally.  The result is compacted in numpy.

Compile time and speed.  Every kernel is compiled once (``cache=True``), for
C-contiguous float64 / int64 / bool arrays (:func:`_prepare` casts to those, and
makes them writeable: numba compiles read-only arrays as another type).  Inside
the kernels: no literal arguments to compiled calls (numba would compile the
callee once more per literal, see ``_I64``), no array slice assignment (its error
formatting costs seconds of compile time), and in hot loops no arrays passed to
compiled calls nor arrays reassigned inside the loop (each costs numba atomic
reference-count updates per iteration).

References
----------
.. [1] B. Joe, "Construction of three-dimensional Delaunay triangulations using
   local transformations", Computer Aided Geometric Design 8 (1991) 123-142.
.. [2] J. R. Shewchuk, "Two Discrete Optimization Algorithms for the Topological
   Improvement of Tetrahedral Meshes", unpublished manuscript (2002).
.. [3] B. M. Klingner and J. R. Shewchuk, "Aggressive Tetrahedral Mesh
   Improvement", Proc. 16th International Meshing Roundtable (2007).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numba
import numpy as np
import numpy.typing as npt

from .kernels import others_of
from .topology import tet_neighbors

FloatArray = npt.NDArray[np.float64]
IndexArray = npt.NDArray[np.int64]
BoolArray = npt.NDArray[np.bool_]

__all__ = [
    "FLIP_KINDS",
    "METRICS",
    "OBJECTIVES",
    "FlipResult",
    "flip_to_delaunay",
    "flip_to_quality",
]

# Order of the per-kind counters returned by the kernels.  "n-2(n-2)" is the
# removal of an edge with a ring of n tets; "2n-(n+2)" the multi-face removal of
# n >= 3 triangles sandwiched between two vertices; "2-2" never happens (it needs
# a boundary face, and the boundary is locked) but is reported for completeness.
FLIP_KINDS = ("2-3", "3-2", "4-4", "2-2", "5-6", "6-8", "7-10", "6-5", "8-6", "10-7")
_N_KINDS = len(FLIP_KINDS)
METRICS = ("radius_ratio", "mean_ratio", "min_sine", "min_sine_rho")

# "min_sine_rho" is min(min_sine, SINE_RHO_WEIGHT * radius_ratio): a tet scores as
# well as one whose smallest dihedral angle is 30 degrees only if its radius ratio
# is at least 0.45 too, so maximising it raises small angles without trading the
# radius ratio below that.
SINE_RHO_WEIGHT = float(np.sin(np.radians(30.0)) / (2.0 * np.sqrt(2.0) / 3.0) / 0.45)
# What flip_to_quality maximises: the minimum quality of the tets a flip touches,
# or the mesh's mean quality (subject to a floor on the minimum).
OBJECTIVES = ("min", "sum")

# A new tet is accepted only if 6 V > VOLUME_EPS * (its longest edge)^3.  A regular
# tet has 6 V / l^3 = 0.707; round-off in 6 V is below 1e-15 l^3.
VOLUME_EPS = 1e-12
# e is "strictly inside" the circumsphere of abcd only if the insphere determinant
# exceeds INSPHERE_EPS * L^5 (L = largest distance from e to a, b, c, d).  The
# determinant's round-off is about 1e-15 L^5, so co-spherical points never flip.
INSPHERE_EPS = 1e-10
# d, e and the edge ab count as coplanar (4-4 flip) when 6 V(abde) / l_max^3 lies in
# (-COPLANAR_EPS, VOLUME_EPS]: far above round-off, far below any real tet.
COPLANAR_EPS = 1e-8
# Largest ring of tets around an edge that edge removal considers.
MAX_RING = 7
_MAX_NEW = 2 * (MAX_RING - 2)  # tets created by the largest edge removal
# Largest number of sandwiched triangles multi-face removal considers: 10 tets
# become 7 around the new edge (the inverse of the largest edge removal).
MAX_SANDWICH = MAX_RING - 2
# Fresh slots one visit of a tet can use in flip_to_quality: a 2-3 flip per face
# (+1 each) and an edge removal per edge (+3 at most each); multi-face removal
# only frees slots.
_SLOTS_PER_VISIT = 4 * 1 + 6 * (_MAX_NEW - MAX_RING)
_NO_QUALITY = -np.inf
# Every metric is at most 1 (the regular tet); the margin covers round-off.  Only
# used to bound what a partial triangulation can still gain in the "sum" objective.
_QMAX = 1.0 + 1e-6
# Initial spare slots: a Delaunay pass after smoothing adds a few percent of tets.
_SPARE_FRACTION = 0.25
_SPARE_MIN = 64
# Non-literal constants for the kernels: numba compiles a callee once more for a
# literal argument (``f(x, 0)`` types 0 as ``Literal[int](0)``), ``_I64(0)`` is a
# plain int64 (and ``_BOOL(True)`` a plain bool).
_I64: Callable[[int], int] = np.int64  # type: ignore[assignment]
_BOOL: Callable[[bool], bool] = np.bool_  # type: ignore[assignment]
# The six edges (i, j) of a tet, by local vertex.
_EDGE_I = (0, 0, 0, 1, 1, 2)
_EDGE_J = (1, 2, 3, 2, 3, 3)
_EDGE_X = (2, 1, 1, 0, 0, 0)  # the other two local vertices
_EDGE_Y = (3, 3, 2, 3, 2, 1)


@dataclass(frozen=True, eq=False)  # eq=False: `==` on arrays is ambiguous
class FlipResult:
    """The mesh after flips, with the data needed to carry cell data along.

    Attributes
    ----------
    tets : (m', 4) int64
        Positively oriented, compacted (no dead slots).
    parent : (m',) int64
        Index into the *input* tets of the tet whose cell data this tet inherits.
        All tets touched by one flip lie in one region (interfaces are locked), so
        a new tet inherits from the first tet its flip removed.
    locked : (m', 4) bool
        Outer faces keep their flag; faces created by a flip are unlocked.
    neighbors : (m', 4) int64
        ``neighbors[t, k]`` is the tet across the face omitting local vertex ``k``,
        ``-1`` on the boundary; consistent with ``tets``.
    n_flips : int
        Total number of flips performed.
    n_flips_by_kind : dict[str, int]
        Counts per kind, keys :data:`FLIP_KINDS`: ``"2-3"``, ``"3-2"``, ``"4-4"``,
        ``"2-2"`` (always 0), the edge removals ``"5-6"``, ``"6-8"``, ``"7-10"``
        (ring of 5, 6, 7 tets) and the multi-face removals ``"6-5"``, ``"8-6"``,
        ``"10-7"`` (3, 4, 5 triangles; both :func:`flip_to_quality` only).
    """

    tets: IndexArray
    parent: IndexArray
    locked: BoolArray
    neighbors: IndexArray
    n_flips: int
    n_flips_by_kind: dict[str, int]


def flip_to_delaunay(
    points: npt.ArrayLike,
    tets: npt.ArrayLike,
    locked: npt.ArrayLike,
    *,
    neighbors: npt.ArrayLike | None = None,
    max_flips: int | None = None,
    guard_metric: str | None = None,
    guard_floor: float = np.inf,
) -> FlipResult:
    """Flip unlocked faces until every one of them is locally Delaunay.

    A stack of faces to test starts with every unlocked interior face.  For a face
    ``abc`` shared by ``abcd`` and ``abce`` with ``e`` strictly inside the
    circumsphere of ``abcd``: a 2-3 flip if segment ``de`` crosses triangle ``abc``;
    else a 3-2 flip if ``de`` passes across an edge of ``abc`` that has a ring of
    exactly three tets with unlocked faces; else a 4-4 flip if ``d``, ``e`` and that
    edge are coplanar and its ring has four tets with unlocked faces; otherwise the
    face waits until a neighbouring flip changes its surroundings.  The outer faces
    of every flip's new tets are pushed on the stack.

    Parameters
    ----------
    points : (n, 3) float64
        Never moved here.
    tets : (m, 4) int64
        Positively oriented: ``det(p1 - p0, p2 - p0, p3 - p0) > 0``.
    locked : (m, 4) bool
        ``locked[t, k]``: the face of ``t`` omitting local vertex ``k`` is never
        removed (boundary, material interfaces, embedded surfaces).  A face locked
        on either side counts as locked.
    neighbors : (m, 4) int64, optional
        As from :func:`~odt_cli.engine.topology.tet_neighbors`, which is called
        when omitted.  Trusted when given.
    max_flips : int, optional
        Bound on the number of flips; ``20 * m`` by default.
    guard_metric : {None, "radius_ratio", "mean_ratio", "min_sine"}
        If given, a Delaunay flip is also vetoed when one of its new tets scores
        lower (by this metric) than the worst tet it replaces, so the mesh's
        minimum quality never drops; the result is then only "as Delaunay as that
        allows".  Off by default.
    guard_floor : float
        With ``guard_metric``, veto only flips whose new tets score below
        ``min(worst replaced tet, guard_floor)``: a flip may lower the local
        minimum as long as it stays at or above ``guard_floor`` (default: never).

    Returns
    -------
    FlipResult
        Every unlocked interior face of the result is locally Delaunay unless the
        bound was hit, the guard vetoed a flip, or a non-Delaunay face admits no
        valid flip (the locks can cause that: the union of its two tets is not
        convex and the edge it folds across has no free ring of three tets).

    Raises
    ------
    ValueError
        If the arrays have the wrong shapes, indices are out of range, or
        ``guard_metric`` is unknown.

    Notes
    -----
    Each flip replaces tets by the lower hull of the lifted points, so in exact
    arithmetic the lifted surface strictly descends and the sequence terminates;
    the scaled insphere tolerance keeps that true under round-off, and
    ``max_flips`` bounds the work regardless.

    The input must be an embedded triangulation: positive tets whose boundary does
    not fold over itself (true when boundary vertices have not moved).  Flips are
    local, so tets that overlap far-away ones cannot be detected or repaired.

    In 3-D, Delaunay flips routinely create slivers on meshes that were not
    Delaunay; follow with :func:`flip_to_quality`, or pass ``guard_metric``.

    References
    ----------
    B. Joe, "Construction of three-dimensional Delaunay triangulations using local
    transformations", CAGD 8 (1991) 123-142.
    """
    state = _prepare(points, tets, locked, neighbors)
    m = state[1].shape[0]
    max_flips = _flip_budget(max_flips, m)
    guard = _guard_id(guard_metric)
    pts, t, nbr, lk, parent, alive, free, ctr = _allocate(*state)
    t, nbr, lk, parent, alive, counts = _delaunay_kernel(
        pts,
        t,
        nbr,
        lk,
        parent,
        alive,
        free,
        ctr,
        _violating_faces(pts, t, nbr, lk, int(ctr[0])),
        max_flips,
        guard,
        float(guard_floor),
    )
    return _compact(t, nbr, lk, parent, alive, ctr[0], counts)


def flip_to_quality(
    points: npt.ArrayLike,
    tets: npt.ArrayLike,
    locked: npt.ArrayLike,
    *,
    neighbors: npt.ArrayLike | None = None,
    metric: str = "radius_ratio",
    min_gain: float = 1e-9,
    max_passes: int = 10,
    candidate_mask: npt.ArrayLike | None = None,
    max_flips: int | None = None,
    objective: str = "min",
    floor: float | None = None,
    skip_above: float | None = None,
    guard_metric: str | None = None,
    guard_floor: float = np.inf,
) -> FlipResult:
    """Flip wherever that raises the minimum (or the mean) quality.

    Each pass visits the candidate tets; for each unlocked interior face it tries
    the 2-3 flip, and for each edge whose ring of ``3..7`` tets has no locked face
    it tries edge removal: the ring polygon is re-triangulated by the best
    triangulation (dynamic programming over the polygon, Klincsek's algorithm as
    used by Shewchuk).  A ring of 3 gives the 3-2 flip and a ring of 4 the 4-4
    flip.  Then, for each unlocked face, multi-face removal: the triangles
    sandwiched between the face's two apexes ``u`` and ``w`` (reached across
    unlocked faces), if they triangulate a polygon of 5 to 7 vertices without an
    inner vertex, give way to the tets around the new edge ``uw`` (6-5, 8-6 and
    10-7 flips).  Passes repeat, with the tets created by the previous pass as
    candidates, until a pass flips nothing.

    With ``objective="min"`` a flip is applied only if the minimum quality of the
    new tets exceeds that of the removed tets by more than ``min_gain`` (the
    triangulation maximises that minimum), so the mesh's minimum quality never
    drops.

    With ``objective="sum"`` the flip must raise the mesh's *mean* quality: with
    ``mu`` the current mean over all tets, replacing ``k`` tets of total quality
    ``s_old`` by ``k'`` tets of total ``s_new`` changes the mean from ``S / M``
    to ``(S - s_old + s_new) / (M - k + k')``, which is larger exactly when
    ``s_new - k' mu > s_old - k mu``.  A flip is applied when that holds with a
    margin of ``min_gain`` and every new tet scores at least
    ``min(worst removed tet, floor)``, so the minimum never drops below
    ``floor`` (nor below where it was, where it already was lower).  Edge removal
    maximises ``sum(q - mu)`` over the ring triangulations whose every tet meets
    that bound.  ``mu`` is kept exact as flips are applied (every flip raises it,
    which also guarantees termination).

    Parameters
    ----------
    points : (n, 3) float64
    tets : (m, 4) int64
        Positively oriented.
    locked : (m, 4) bool
        As in :func:`flip_to_delaunay`.
    neighbors : (m, 4) int64, optional
        Computed when omitted.
    metric : {"radius_ratio", "mean_ratio", "min_sine", "min_sine_rho"}
        ``3 r_in / R_circ``; ``12 (3 V)^(2/3) / sum(l^2)``; the smallest sine of
        the six dihedral angles over ``2 sqrt(2) / 3``; the smaller of that and
        ``SINE_RHO_WEIGHT`` times the radius ratio.  Each is 1 for the regular
        tet (``min_sine_rho``: at least), 0 for a flat one.  The objective
        (minimum or mean) is of this metric.
    min_gain : float
        Smallest improvement worth a flip: of the local minimum quality
        (``"min"``), or of ``sum(q - mu)``, i.e. ``M`` times the mesh mean
        (``"sum"``); > 0 also guarantees termination.
    max_passes : int
        Bound on the passes.
    candidate_mask : (m,) bool, optional
        Only the faces and edges of these tets are tried in the first pass (all
        tets by default); tets created by flips are always candidates.
    max_flips : int, optional
        Bound on the number of flips; ``20 * m`` by default.
    objective : {"min", "sum"}
        Raise the local minimum (default), or the mesh mean above a floor.
    floor : float, optional
        ``"sum"`` only: no flip creates a tet scoring below
        ``min(floor, worst tet it removes)``.  Default: the input's minimum
        quality, so the mesh minimum never drops.  A higher value (say 0.3)
        forbids flips that would create new tets below it; a lower one lets the
        mean trade against the worst tets.
    skip_above : float, optional
        Tets scoring ``>= skip_above`` are not used as starting points (their
        faces and edges are still tried from worse tets that share them), which
        makes a pass over a good mesh much cheaper.  With ``"min"`` every flip
        that can raise a minimum below ``skip_above`` is still tried; flips among
        tets that all score above it are not.  Default: no tet is skipped.

    Returns
    -------
    FlipResult

    Raises
    ------
    ValueError
        On bad shapes, an unknown ``metric`` or ``objective``, negative bounds,
        a non-finite ``floor`` or ``skip_above``, or ``floor`` with ``"min"``.

    References
    ----------
    J. R. Shewchuk, "Two Discrete Optimization Algorithms for the Topological
    Improvement of Tetrahedral Meshes" (2002).
    """
    if metric not in METRICS:
        raise ValueError(f"metric must be one of {METRICS}, got {metric!r}")
    if objective not in OBJECTIVES:
        raise ValueError(f"objective must be one of {OBJECTIVES}, got {objective!r}")
    if not min_gain >= 0.0:
        raise ValueError(f"min_gain must be >= 0, got {min_gain}")
    if max_passes < 0:
        raise ValueError(f"max_passes must be >= 0, got {max_passes}")
    if floor is not None:
        if objective != "sum":
            raise ValueError('floor only applies to objective="sum"')
        if not np.isfinite(floor):
            raise ValueError(f"floor must be finite, got {floor}")
    if skip_above is not None and not np.isfinite(skip_above):
        raise ValueError(f"skip_above must be finite, got {skip_above}")
    guard = _guard_id(guard_metric)
    state = _prepare(points, tets, locked, neighbors)
    m = state[1].shape[0]
    max_flips = _flip_budget(max_flips, m)
    if candidate_mask is None:
        cand = np.ones(m, dtype=np.bool_)
    else:
        cand = np.asarray(candidate_mask, dtype=np.bool_)
        if cand.shape != (m,):
            raise ValueError(f"candidate_mask must have shape ({m},), got {cand.shape}")
    pts, t, nbr, lk, parent, alive, free, ctr = _allocate(*state)
    cap = t.shape[0]
    cand_cap = np.zeros(cap, dtype=np.bool_)
    cand_cap[:m] = cand
    metric_id = METRICS.index(metric)
    t, nbr, lk, parent, alive, counts = _quality_kernel(
        pts,
        t,
        nbr,
        lk,
        parent,
        alive,
        free,
        ctr,
        cand_cap,
        _initial_qualities(pts, t, int(ctr[0]), metric_id),
        metric_id,
        OBJECTIVES.index(objective),
        float(min_gain),
        np.nan if floor is None else float(floor),
        np.inf if skip_above is None else float(skip_above),
        int(max_passes),
        max_flips,
        guard,
        float(guard_floor),
    )
    return _compact(t, nbr, lk, parent, alive, ctr[0], counts)


# --------------------------------------------------------------------------------
# numpy glue


def _flip_budget(max_flips: int | None, m: int) -> int:
    """``max_flips``, by default 20 flips per tet; refuses a negative one."""
    if max_flips is None:
        return 20 * m
    if max_flips < 0:
        raise ValueError(f"max_flips must be >= 0, got {max_flips}")
    return int(max_flips)


def _guard_id(guard_metric: str | None) -> int:
    """The kernels' index of ``guard_metric`` in :data:`METRICS`, -1 for none."""
    if guard_metric is None:
        return -1
    if guard_metric not in METRICS:
        raise ValueError(
            f"guard_metric must be None or one of {METRICS}, got {guard_metric!r}"
        )
    return METRICS.index(guard_metric)


def _prepare(
    points: npt.ArrayLike,
    tets: npt.ArrayLike,
    locked: npt.ArrayLike,
    neighbors: npt.ArrayLike | None,
) -> tuple[FloatArray, IndexArray, IndexArray, BoolArray]:
    """Cast and validate the inputs; compute neighbours if needed."""
    # writeable too: numba compiles (and caches) read-only arrays as another type,
    # and TetMesh hands out read-only ones
    pts = np.require(points, dtype=np.float64, requirements=["C", "W"])
    t = np.ascontiguousarray(tets, dtype=np.int64)
    lk = np.ascontiguousarray(locked, dtype=np.bool_)
    if pts.ndim != 2 or pts.shape[1] != 3:
        raise ValueError(f"points must have shape (n, 3), got {pts.shape}")
    if t.ndim != 2 or t.shape[1] != 4:
        raise ValueError(f"tets must have shape (m, 4), got {t.shape}")
    if lk.shape != t.shape:
        raise ValueError(f"locked must have shape {t.shape}, got {lk.shape}")
    if t.size and not 0 <= t.min() <= t.max() < len(pts):
        raise ValueError(
            f"tets use point indices {t.min()}..{t.max()}, "
            f"but there are {len(pts)} points"
        )
    if neighbors is None:
        nbr = tet_neighbors(t, len(pts))
    else:
        nbr = np.ascontiguousarray(neighbors, dtype=np.int64)
        if nbr.shape != t.shape:
            raise ValueError(f"neighbors must have shape {t.shape}, got {nbr.shape}")
        if nbr.size and not -1 <= nbr.min() <= nbr.max() < len(t):
            raise ValueError(f"neighbors must lie in -1..{len(t) - 1}")
    return pts, t, nbr, lk


def _allocate(
    pts: FloatArray, tets: IndexArray, nbr: IndexArray, locked: BoolArray
) -> tuple[
    FloatArray,
    IndexArray,
    IndexArray,
    BoolArray,
    IndexArray,
    BoolArray,
    IndexArray,
    IndexArray,
]:
    """Copy the mesh into arrays with spare capacity for the kernels."""
    m = len(tets)
    cap = m + int(_SPARE_FRACTION * m) + _SPARE_MIN  # the kernels grow it if needed
    t, nb, lk, parent, alive = _allocate_kernel(tets, nbr, locked, cap)
    free = np.zeros(cap, dtype=np.int64)
    ctr = np.array([m, 0], dtype=np.int64)  # slots used, free-list length
    return pts, t, nb, lk, parent, alive, free, ctr


@numba.njit(cache=True, parallel=True)
def _allocate_kernel(
    tets: IndexArray, nbr: IndexArray, locked: BoolArray, cap: int
) -> tuple[IndexArray, IndexArray, BoolArray, IndexArray, BoolArray]:
    """The arrays of :func:`_allocate`; a face locked on either side is locked on
    both.  Each slot is written by one thread, from the inputs only."""
    m = tets.shape[0]
    t = np.zeros((cap, 4), dtype=np.int64)
    nb = np.full((cap, 4), -1, dtype=np.int64)
    lk = np.zeros((cap, 4), dtype=np.bool_)
    parent = np.full(cap, -1, dtype=np.int64)
    alive = np.zeros(cap, dtype=np.bool_)
    for i in numba.prange(m):
        for k in range(4):
            t[i, k] = tets[i, k]
            o = nbr[i, k]
            nb[i, k] = o
            lock = locked[i, k]
            if not lock and o >= 0:
                for j in range(4):
                    if nbr[o, j] == i and locked[o, j]:
                        lock = True
            lk[i, k] = lock
        parent[i] = i
        alive[i] = True
    return t, nb, lk, parent, alive


def _compact(
    tets: IndexArray,
    nbr: IndexArray,
    lk: BoolArray,
    parent: IndexArray,
    alive: BoolArray,
    n_used: int,
    counts: IndexArray,
) -> FlipResult:
    """Drop dead slots and renumber the neighbour links."""
    out_t, out_nb, out_lk, out_parent = _compact_kernel(
        tets, nbr, lk, parent, alive, n_used
    )
    by_kind = {kind: int(c) for kind, c in zip(FLIP_KINDS, counts, strict=True)}
    return FlipResult(
        tets=out_t,
        parent=out_parent,
        locked=out_lk,
        neighbors=out_nb,
        n_flips=int(counts.sum()),
        n_flips_by_kind=by_kind,
    )


@numba.njit(cache=True, parallel=True)
def _compact_kernel(
    tets: IndexArray,
    nbr: IndexArray,
    lk: BoolArray,
    parent: IndexArray,
    alive: BoolArray,
    n_used: int,
) -> tuple[IndexArray, IndexArray, BoolArray, IndexArray]:
    remap = np.full(n_used, -1, dtype=np.int64)
    count = 0
    for i in range(n_used):
        if alive[i]:
            remap[i] = count
            count += 1
    out_t = np.empty((count, 4), dtype=np.int64)
    out_nb = np.empty((count, 4), dtype=np.int64)
    out_lk = np.empty((count, 4), dtype=np.bool_)
    out_parent = np.empty(count, dtype=np.int64)
    for i in numba.prange(n_used):
        r = remap[i]
        if r < 0:
            continue
        for k in range(4):
            out_t[r, k] = tets[i, k]
            o = nbr[i, k]
            out_nb[r, k] = remap[o] if o >= 0 else -1
            out_lk[r, k] = lk[i, k]
        out_parent[r] = parent[i]
    return out_t, out_nb, out_lk, out_parent


# --------------------------------------------------------------------------------
# numba kernels: geometry


@numba.njit(cache=True)
def _orient_scaled(points: FloatArray, a: int, b: int, c: int, d: int) -> float:
    """Return ``det(b - a, c - a, d - a) / l_max^3`` (0 for a collapsed tet)."""
    ax = points[b, 0] - points[a, 0]
    ay = points[b, 1] - points[a, 1]
    az = points[b, 2] - points[a, 2]
    bx = points[c, 0] - points[a, 0]
    by = points[c, 1] - points[a, 1]
    bz = points[c, 2] - points[a, 2]
    cx = points[d, 0] - points[a, 0]
    cy = points[d, 1] - points[a, 1]
    cz = points[d, 2] - points[a, 2]
    det = ax * (by * cz - bz * cy) - ay * (bx * cz - bz * cx) + az * (bx * cy - by * cx)
    l2 = max(ax * ax + ay * ay + az * az, bx * bx + by * by + bz * bz)
    l2 = max(l2, cx * cx + cy * cy + cz * cz)
    dx, dy, dz = bx - ax, by - ay, bz - az
    l2 = max(l2, dx * dx + dy * dy + dz * dz)
    dx, dy, dz = cx - ax, cy - ay, cz - az
    l2 = max(l2, dx * dx + dy * dy + dz * dz)
    dx, dy, dz = cx - bx, cy - by, cz - bz
    l2 = max(l2, dx * dx + dy * dy + dz * dz)
    if l2 == 0.0:
        return 0.0
    return det / (l2 * np.sqrt(l2))


@numba.njit(cache=True)
def _insphere_scaled(
    points: FloatArray, a: int, b: int, c: int, d: int, e: int
) -> float:
    """Return > 0 when ``e`` is inside the circumsphere of positive ``abcd``.

    The lifted 4x4 determinant (rows ``p - e, |p - e|^2``), sign-adjusted for the
    orientation convention ``det(b - a, c - a, d - a) > 0``, divided by ``L^5`` with
    ``L`` the largest distance from ``e`` to the other four points.
    """
    aex = points[a, 0] - points[e, 0]
    aey = points[a, 1] - points[e, 1]
    aez = points[a, 2] - points[e, 2]
    bex = points[b, 0] - points[e, 0]
    bey = points[b, 1] - points[e, 1]
    bez = points[b, 2] - points[e, 2]
    cex = points[c, 0] - points[e, 0]
    cey = points[c, 1] - points[e, 1]
    cez = points[c, 2] - points[e, 2]
    dex = points[d, 0] - points[e, 0]
    dey = points[d, 1] - points[e, 1]
    dez = points[d, 2] - points[e, 2]
    ab = aex * bey - bex * aey
    bc = bex * cey - cex * bey
    cd = cex * dey - dex * cey
    da = dex * aey - aex * dey
    ac = aex * cey - cex * aey
    bd = bex * dey - dex * bey
    abc = aez * bc - bez * ac + cez * ab
    bcd = bez * cd - cez * bd + dez * bc
    cda = cez * da + dez * ac + aez * cd
    dab = dez * ab + aez * bd + bez * da
    alift = aex * aex + aey * aey + aez * aez
    blift = bex * bex + bey * bey + bez * bez
    clift = cex * cex + cey * cey + cez * cez
    dlift = dex * dex + dey * dey + dez * dez
    det = (dlift * abc - clift * dab) + (blift * cda - alift * bcd)
    l2 = max(max(alift, blift), max(clift, dlift))
    if l2 == 0.0:
        return 0.0
    # Shewchuk's insphere is positive inside for his orientation, which is the
    # opposite of det(b - a, c - a, d - a) > 0.
    return -det / (l2 * l2 * np.sqrt(l2))


@numba.njit(cache=True)
def _quality(
    points: FloatArray, metric: int, i0: int, i1: int, i2: int, i3: int
) -> float:
    """Return the signed quality of tet ``(i0, i1, i2, i3)``: 1 regular, < 0 inverted.

    ``metric`` indexes :data:`METRICS`.  With ``a, b, c`` the edges from corner 0,
    ``D = a . (b x c)``, ``N = |a|^2 (b x c) + |b|^2 (c x a) + |c|^2 (a x b)`` and
    ``S`` the total face area: radius ratio ``3 D |D| / (S |N|)``; mean ratio
    ``12 (3 V)^(2/3) / sum(l^2)``; min sine ``min_e 3 V l_e / (2 A_f A_g)`` over
    ``2 sqrt(2) / 3`` (``A_f, A_g`` the faces at edge ``e``).
    """
    # _BOOL: one compiled _quality_xyz serves both (a literal would not)
    return _quality_xyz(
        metric,
        _BOOL(False),
        points[i0, 0],
        points[i0, 1],
        points[i0, 2],
        points[i1, 0],
        points[i1, 1],
        points[i1, 2],
        points[i2, 0],
        points[i2, 1],
        points[i2, 2],
        points[i3, 0],
        points[i3, 1],
        points[i3, 2],
    )


@numba.njit(cache=True, inline="always")
def _tet_quality(
    points: FloatArray, metric: int, a: int, b: int, c: int, d: int
) -> float:
    """:func:`_quality` of ``abcd`` if ``_orient_scaled > VOLUME_EPS``, else ``-inf``.

    One pass over the coordinates for both tests, bit for bit the same values as
    the two separate functions.  Inlined, and :func:`_quality_xyz` takes no
    array: passing an array to a compiled call costs numba two atomic reference
    count updates, which were a quarter of the run time of the quality flips.
    """
    return _quality_xyz(
        metric,
        _BOOL(True),
        points[a, 0],
        points[a, 1],
        points[a, 2],
        points[b, 0],
        points[b, 1],
        points[b, 2],
        points[c, 0],
        points[c, 1],
        points[c, 2],
        points[d, 0],
        points[d, 1],
        points[d, 2],
    )


@numba.njit(cache=True)
def _quality_xyz(
    metric: int,
    check: bool,
    p0x: float,
    p0y: float,
    p0z: float,
    p1x: float,
    p1y: float,
    p1z: float,
    p2x: float,
    p2y: float,
    p2z: float,
    p3x: float,
    p3y: float,
    p3z: float,
) -> float:
    ax, ay, az = p1x - p0x, p1y - p0y, p1z - p0z
    bx, by, bz = p2x - p0x, p2y - p0y, p2z - p0z
    cx, cy, cz = p3x - p0x, p3y - p0y, p3z - p0z
    # cross products
    bcx, bcy, bcz = by * cz - bz * cy, bz * cx - bx * cz, bx * cy - by * cx
    cax, cay, caz = cy * az - cz * ay, cz * ax - cx * az, cx * ay - cy * ax
    abx, aby, abz = ay * bz - az * by, az * bx - ax * bz, ax * by - ay * bx
    det = ax * bcx + ay * bcy + az * bcz
    la = ax * ax + ay * ay + az * az
    lb = bx * bx + by * by + bz * bz
    lc = cx * cx + cy * cy + cz * cz
    ux, uy, uz = bx - ax, by - ay, bz - az
    vx, vy, vz = cx - ax, cy - ay, cz - az
    wx, wy, wz = cx - bx, cy - by, cz - bz
    lu = ux * ux + uy * uy + uz * uz
    lv = vx * vx + vy * vy + vz * vz
    lw = wx * wx + wy * wy + wz * wz
    if check:
        # _orient_scaled, same operations in the same order (the determinant
        # there is ax (by cz - bz cy) - ay (bx cz - bz cx) + az (...), which
        # rounds exactly as det here)
        l2 = max(la, lb)
        l2 = max(l2, lc)
        l2 = max(l2, lu)
        l2 = max(l2, lv)
        l2 = max(l2, lw)
        if l2 == 0.0 or not det / (l2 * np.sqrt(l2)) > VOLUME_EPS:
            return _NO_QUALITY
    # face opposite corner 0 has normal (b - a) x (c - a) = bc + ca + ab
    f0x, f0y, f0z = bcx + cax + abx, bcy + cay + aby, bcz + caz + abz
    area0 = 0.5 * np.sqrt(f0x * f0x + f0y * f0y + f0z * f0z)
    area1 = 0.5 * np.sqrt(bcx * bcx + bcy * bcy + bcz * bcz)  # omits corner 1
    area2 = 0.5 * np.sqrt(cax * cax + cay * cay + caz * caz)  # omits corner 2
    area3 = 0.5 * np.sqrt(abx * abx + aby * aby + abz * abz)  # omits corner 3
    rho = 0.0
    if metric == 0 or metric == 3:
        nx = la * bcx + lb * cax + lc * abx
        ny = la * bcy + lb * cay + lc * aby
        nz = la * bcz + lb * caz + lc * abz
        denom = (area0 + area1 + area2 + area3) * np.sqrt(nx * nx + ny * ny + nz * nz)
        if denom <= 0.0:
            return 0.0
        rho = 3.0 * det * abs(det) / denom
        if metric == 0:
            return rho
    vol = det / 6.0
    if metric == 1:
        l2 = la + lb + lc + lu + lv + lw
        if l2 <= 0.0:
            return 0.0
        q = 12.0 * np.cbrt(3.0 * abs(vol)) ** 2 / l2
        return q if vol >= 0.0 else -q
    # min sine: edge (i, j) lies on the two faces omitting the other two corners
    prods = (
        (la, area2 * area3),  # edge 0-1
        (lb, area1 * area3),  # edge 0-2
        (lc, area1 * area2),  # edge 0-3
        (lu, area0 * area3),  # edge 1-2
        (lv, area0 * area2),  # edge 1-3
        (lw, area0 * area1),  # edge 2-3
    )
    best = np.inf
    for k in range(6):
        l2, aa = prods[k]
        if aa <= 0.0:
            return 0.0
        s = 1.5 * abs(vol) * np.sqrt(l2) / aa
        if s < best:
            best = s
    best = best / (2.0 * np.sqrt(2.0) / 3.0)
    best = best if vol >= 0.0 else -best
    if metric == 3:
        return min(best, SINE_RHO_WEIGHT * rho)
    return best


# --------------------------------------------------------------------------------
# numba kernels: topology


@numba.njit(cache=True)
def _is_even(i: int, j: int, x: int, y: int) -> bool:
    """Whether ``(i, j, x, y)`` is an even permutation of ``(0, 1, 2, 3)``."""
    p = (i, j, x, y)
    inv = 0
    for s in range(4):
        for r in range(s + 1, 4):
            if p[s] > p[r]:
                inv += 1
    return inv % 2 == 0


@numba.njit(cache=True)
def _edge_ring(
    tets: IndexArray,
    nbr: IndexArray,
    lk: BoolArray,
    t: int,
    i: int,
    j: int,
    ring_t: IndexArray,
    ring_p: IndexArray,
    seen: BoolArray,
    limit: int,
) -> int:
    """Walk the tets around edge ``(tets[t, i], tets[t, j])``.

    On success ``ring_t[:n]`` are the tets and ``ring_p[:n]`` the ring vertices,
    ordered so that ``(u, v, ring_p[s], ring_p[s + 1])`` is positively oriented and
    is tet ``ring_t[s]``.  Returns ``n``, or 0 when the edge cannot be removed: it
    reaches the boundary, a face around it is locked, the ring exceeds
    :data:`MAX_RING` tets, or the links are inconsistent.  Also 0, as soon as it
    is found, when another tet ``r`` of the ring has ``r < limit`` and
    ``seen[r]`` (the quality driver: the edge was tried from ``r`` already);
    ``limit <= 0`` never reads ``seen``.
    """
    u = tets[t, i]
    v = tets[t, j]
    x = _I64(-1)  # _I64: a literal would compile _is_even once more
    y = _I64(-1)
    for s in range(4):
        if s != i and s != j:
            if x < 0:
                x = s
            else:
                y = s
    if not _is_even(i, j, x, y):
        x, y = y, x
    # the ring closes through the face of t omitting y: check that tet first
    back = nbr[t, y]
    if 0 <= back < limit and seen[back]:
        return 0
    ring_t[0] = t
    ring_p[0] = tets[t, x]
    ring_p[1] = tets[t, y]
    cur = t
    ix = x  # local index in `cur` of the vertex whose opposite face leads on
    n = 1
    while True:
        if lk[cur, ix]:
            return 0
        nxt = nbr[cur, ix]
        if nxt < 0:
            return 0
        if nxt == t:
            break
        if n >= MAX_RING or (nxt < limit and seen[nxt]):
            return 0
        pn = ring_p[n]
        ix = -1
        w = -1
        hits = 0
        for s in range(4):
            q = tets[nxt, s]
            if q == pn:
                ix = s
            elif q == u or q == v:
                hits += 1
            else:
                w = q
        if ix < 0 or hits != 2 or w < 0:
            return 0
        ring_t[n] = nxt
        ring_p[n + 1] = w
        cur = nxt
        n += 1
    if ring_p[n] != ring_p[0] or n < 3:
        return 0
    return n


@numba.njit(cache=True)
def _ring_tets(
    u: int,
    v: int,
    ring_p: IndexArray,
    tris: IndexArray,
    n_tris: int,
    newv: IndexArray,
) -> int:
    """Cone each ring triangle (in cyclic ring order) to ``u`` and ``v``.

    With ``(u, v, p_i, p_i+1)`` positive, triangle ``(p_i, p_j, p_k)`` in ring order
    gives the positive tets ``(p_i, p_j, p_k, v)`` and ``(p_j, p_i, p_k, u)``.
    """
    for s in range(n_tris):
        pi = ring_p[tris[s, 0]]
        pj = ring_p[tris[s, 1]]
        pk = ring_p[tris[s, 2]]
        newv[2 * s, 0] = pi
        newv[2 * s, 1] = pj
        newv[2 * s, 2] = pk
        newv[2 * s, 3] = v
        newv[2 * s + 1, 0] = pj
        newv[2 * s + 1, 1] = pi
        newv[2 * s + 1, 2] = pk
        newv[2 * s + 1, 3] = u
    return 2 * n_tris


@numba.njit(cache=True)
def _local_index(tets: IndexArray, t: int, v: int) -> int:
    """Local index of vertex ``v`` in tet ``t``, or -1."""
    for k in range(4):
        if tets[t, k] == v:
            return k
    return -1


@numba.njit(cache=True)
def _sandwich(
    tets: IndexArray,
    nbr: IndexArray,
    lk: BoolArray,
    t: int,
    k: int,
    su: IndexArray,
    sw: IndexArray,
    tri: IndexArray,
    newv: IndexArray,
) -> int:
    """Multi-face removal around the face of ``t`` omitting local ``k``.

    With ``u = tets[t, k]`` and ``w`` the apex across that face, collect every
    triangle sandwiched between them (both ``(u, tri)`` and ``(w, tri)`` are
    tets), growing across the triangles' edges where the two faces at the edge
    and the next triangle are unlocked.  If they form a polygon of ``n + 2``
    vertices triangulated without an inner vertex, the ``2 n`` tets can be
    replaced by the ``n + 2`` tets around the new edge ``uw`` (the inverse of
    edge removal, Shewchuk's multi-face removal with all the faces).

    On success ``su[:n]`` and ``sw[:n]`` are the old tets on ``u``'s and ``w``'s
    side, ``newv[:n + 2]`` the new tets (positively oriented if ``uw`` crosses the
    polygon, which the caller checks), and ``n >= 3`` is returned (1 is a 2-3
    flip, 2 a 4-4 flip: found elsewhere); 0 otherwise, or when the sandwich
    exceeds :data:`MAX_SANDWICH` triangles.  ``tri`` is ``(MAX_SANDWICH, 3)``
    scratch: each triangle ordered so that ``(tri, u)`` is positive.
    """
    o = nbr[t, k]
    if o < 0 or lk[t, k]:
        return 0
    u = tets[t, k]
    w = _opposite_apex(tets, t, k, o)
    if w < 0:
        return 0
    a, b, c = others_of(tets, t, k)  # (u, a, b, c) positive, so (a, c, b, u) is
    su[0] = t
    sw[0] = o
    tri[0, 0] = a
    tri[0, 1] = c
    tri[0, 2] = b
    n = 1
    head = 0
    while head < n:
        tu = su[head]
        tw = sw[head]
        for e in range(3):
            p = tri[head, e]
            q = tri[head, (e + 1) % 3]
            r = tri[head, (e + 2) % 3]
            ku = _local_index(tets, tu, r)
            kw = _local_index(tets, tw, r)
            if ku < 0 or kw < 0 or lk[tu, ku] or lk[tw, kw]:
                continue
            un = nbr[tu, ku]  # across (u, p, q)
            wn = nbr[tw, kw]  # across (w, p, q)
            if un < 0 or wn < 0:
                continue
            x = _opposite_apex(tets, tu, ku, un)
            if x < 0 or x == w or x != _opposite_apex(tets, tw, kw, wn):
                continue
            ku2 = _local_index(tets, un, u)
            if ku2 < 0 or nbr[un, ku2] != wn or lk[un, ku2]:
                continue
            dup = False
            for s in range(n):
                if su[s] == un:
                    dup = True
            if dup:
                continue
            if n >= MAX_SANDWICH:
                return 0
            su[n] = un
            sw[n] = wn
            # the triangle across edge (p, q), oriented like its neighbour
            tri[n, 0] = q
            tri[n, 1] = p
            tri[n, 2] = x
            n += 1
        head += 1
    if n < 3:
        return 0
    # a disk without an inner vertex: n + 2 boundary edges; each gives the new
    # tet (p, q, w, u), positive when uw crosses the polygon
    n_new = 0
    for s in range(n):
        for e in range(3):
            p = tri[s, e]
            q = tri[s, (e + 1) % 3]
            inner = False
            for r in range(n):
                for f in range(3):
                    if tri[r, f] == q and tri[r, (f + 1) % 3] == p:
                        inner = True
            if not inner:
                if n_new >= n + 2:
                    return 0
                newv[n_new, 0] = p
                newv[n_new, 1] = q
                newv[n_new, 2] = w
                newv[n_new, 3] = u
                n_new += 1
    if n_new != n + 2:
        return 0
    # the boundary visits each of its vertices once (no pinched polygon), so
    # every new face (p, w, u) lies on exactly two new tets
    for s in range(n_new):
        for r in range(s + 1, n_new):
            if newv[s, 0] == newv[r, 0]:
                return 0
    return n


@numba.njit(cache=True)
def _all_positive(points: FloatArray, newv: IndexArray, n_new: int) -> bool:
    for s in range(n_new):
        o = _orient_scaled(points, newv[s, 0], newv[s, 1], newv[s, 2], newv[s, 3])
        if not o > VOLUME_EPS:
            return False
    return True


@numba.njit(cache=True)
def _face_has(f0: int, f1: int, f2: int, rows: IndexArray, row: int, skip: int) -> bool:
    """Whether the face of ``rows[row]`` omitting local ``skip`` is {f0, f1, f2}.

    Takes the row index, not a row view: a view costs numba two atomic
    reference-count updates.
    """
    hits = 0
    for s in range(4):
        if s != skip:
            q = rows[row, s]
            if q == f0 or q == f1 or q == f2:
                hits += 1
    return hits == 3


@numba.njit(cache=True)
def _apply_flip(
    old: IndexArray,
    n_old: int,
    newv: IndexArray,
    n_new: int,
    tets: IndexArray,
    nbr: IndexArray,
    lk: BoolArray,
    parent: IndexArray,
    alive: BoolArray,
    free: IndexArray,
    ctr: IndexArray,
    ids: IndexArray,
    outer: IndexArray,
    match: IndexArray,
) -> bool:
    """Replace tets ``old[:n_old]`` by ``newv[:n_new]``, relinking neighbours.

    The new tets must fill the same cavity (same boundary triangles).  Their slots
    go to ``ids[:n_new]``: the old slots first, then the free list, then fresh
    slots.  ``outer`` (``4 * MAX_RING``, 5) and ``match`` (``_MAX_NEW``, 4) are
    scratch.  Returns False, changing nothing, unless the boundary triangles of
    the new tets are exactly the outer faces of the old ones, each once (which a
    correct caller always ensures).
    """
    # outer faces of the cavity: (old tet, local face) whose neighbour is outside
    n_out = 0
    for s in range(n_old):
        t = old[s]
        for k in range(4):
            o = nbr[t, k]
            inner = False
            for r in range(n_old):
                if old[r] == o:
                    inner = True
            if not inner:
                outer[n_out, 0] = t
                outer[n_out, 1] = k
                outer[n_out, 2] = o
                outer[n_out, 3] = 1 if lk[t, k] else 0
                outer[n_out, 4] = 0  # times matched below
                n_out += 1
    # match every face of every new tet before touching anything
    # match[s, k] >= 0: outer face index; -2 - r: shared with new tet r
    for s in range(n_new):
        for k in range(4):
            f0 = newv[s, (k + 1) % 4]
            f1 = newv[s, (k + 2) % 4]
            f2 = newv[s, (k + 3) % 4]
            found = -1
            for r in range(n_new):
                if r != s:
                    for kk in range(4):
                        if (
                            newv[r, kk] != f0
                            and newv[r, kk] != f1
                            and newv[r, kk] != f2
                        ):
                            if _face_has(f0, f1, f2, newv, r, kk):
                                found = -2 - r
                            break
                if found != -1:
                    break
            if found == -1:
                for q in range(n_out):
                    if _face_has(f0, f1, f2, tets, outer[q, 0], outer[q, 1]):
                        found = q
                        break
            if found == -1:
                return False
            if found >= 0:
                outer[found, 4] += 1
            match[s, k] = found
    for q in range(n_out):
        if outer[q, 4] != 1:
            return False  # the new tets would not have the cavity's boundary
    par = parent[old[0]]
    for s in range(n_new):
        if s < n_old:
            slot = old[s]
        elif ctr[1] > 0:
            ctr[1] -= 1
            slot = free[ctr[1]]
        else:
            slot = ctr[0]
            ctr[0] += 1
        ids[s] = slot
        for k in range(4):
            tets[slot, k] = newv[s, k]
        alive[slot] = True
        parent[slot] = par
    for s in range(n_new, n_old):
        alive[old[s]] = False
        free[ctr[1]] = old[s]
        ctr[1] += 1
    for s in range(n_new):
        slot = ids[s]
        for k in range(4):
            f = match[s, k]
            if f <= -2:
                nbr[slot, k] = ids[-2 - f]
                lk[slot, k] = False
            else:
                o = outer[f, 2]
                nbr[slot, k] = o
                lk[slot, k] = outer[f, 3] != 0
                if o >= 0:
                    # the face of o pointing back omits o's vertex not on the face
                    for j in range(4):
                        q = tets[o, j]
                        if (
                            q != newv[s, (k + 1) % 4]
                            and q != newv[s, (k + 2) % 4]
                            and q != newv[s, (k + 3) % 4]
                        ):
                            nbr[o, j] = slot
                            break
    return True


@numba.njit(cache=True)
def _grow(
    tets: IndexArray,
    nbr: IndexArray,
    lk: BoolArray,
    parent: IndexArray,
    alive: BoolArray,
    free: IndexArray,
) -> tuple[IndexArray, IndexArray, BoolArray, IndexArray, BoolArray, IndexArray]:
    """Return copies of the per-slot arrays with 1.5 times the capacity.

    Element loops and ``np.empty`` only: numba's slice assignment drags in the
    formatting of its shape-mismatch error (seconds of compile time), and every
    other array constructor is one more compilation.
    """
    cap = tets.shape[0]
    new_cap = cap + cap // 2 + 64
    t2 = np.empty((new_cap, 4), dtype=np.int64)
    n2 = np.empty((new_cap, 4), dtype=np.int64)
    l2 = np.empty((new_cap, 4), dtype=np.bool_)
    for s in range(new_cap):
        old = s < cap
        for k in range(4):
            t2[s, k] = tets[s, k] if old else 0
            n2[s, k] = nbr[s, k] if old else -1
            l2[s, k] = lk[s, k] if old else False
    return (
        t2,
        n2,
        l2,
        _grown_ints(parent, new_cap, _I64(-1)),
        _grown_bools(alive, new_cap),
        _grown_ints(free, new_cap, _I64(0)),
    )


@numba.njit(cache=True)
def _grown_ints(a: IndexArray, new_cap: int, fill: int) -> IndexArray:
    out = np.empty(new_cap, dtype=np.int64)
    for s in range(new_cap):
        out[s] = a[s] if s < a.shape[0] else fill
    return out


@numba.njit(cache=True)
def _grown_bools(a: BoolArray, new_cap: int) -> BoolArray:
    out = np.empty(new_cap, dtype=np.bool_)
    for s in range(new_cap):
        out[s] = a[s] if s < a.shape[0] else False
    return out


@numba.njit(cache=True)
def _grown_floats(a: FloatArray, new_cap: int) -> FloatArray:
    out = np.empty(new_cap, dtype=np.float64)
    for s in range(new_cap):
        out[s] = a[s] if s < a.shape[0] else 0.0
    return out


@numba.njit(cache=True)
def _grown_pairs(a: IndexArray, n: int) -> IndexArray:
    """A ``(2 * len + 16, 2)`` copy of the first ``n`` rows of ``a``."""
    out = np.empty((2 * a.shape[0] + 16, 2), dtype=np.int64)
    for s in range(n):
        out[s, 0] = a[s, 0]
        out[s, 1] = a[s, 1]
    return out


@numba.njit(cache=True)
def _push(stack: IndexArray, sp: int, t: int, k: int) -> IndexArray:
    """Push ``(t, k)`` at ``stack[sp]``, growing the stack when full."""
    if sp >= stack.shape[0]:
        stack = _grown_pairs(stack, sp)
    stack[sp, 0] = t
    stack[sp, 1] = k
    return stack


@numba.njit(cache=True)
def _kind_of_ring(n: int) -> int:
    """Counter index in :data:`FLIP_KINDS` of removing an edge with ``n`` tets."""
    if n == 3:
        return 1
    if n == 4:
        return 2
    return n - 1  # 5 -> "5-6", 6 -> "6-8", 7 -> "7-10"


# --------------------------------------------------------------------------------
# numba kernels: drivers


@numba.njit(cache=True)
def _opposite_apex(tets: IndexArray, t: int, k: int, o: int) -> int:
    """Vertex of ``o`` not on the face of ``t`` omitting local ``k``, or -1."""
    fa = tets[t, (k + 1) % 4]
    fb = tets[t, (k + 2) % 4]
    fc = tets[t, (k + 3) % 4]
    e = -1
    for s in range(4):
        q = tets[o, s]
        if q != fa and q != fb and q != fc:
            e = q
    if e == tets[t, k]:
        return -1  # a duplicated tet: nothing to flip
    return e


@numba.njit(cache=True)
def _violating_apex(
    points: FloatArray, tets: IndexArray, t: int, k: int, o: int
) -> int:
    """Apex ``e`` of neighbour ``o`` if strictly inside the circumsphere of ``t``."""
    e = _opposite_apex(tets, t, k, o)
    if e < 0:
        return -1
    ins = _insphere_scaled(points, tets[t, 0], tets[t, 1], tets[t, 2], tets[t, 3], e)
    return e if ins > INSPHERE_EPS else -1


@numba.njit(cache=True, parallel=True)
def _violating_faces(
    points: FloatArray, tets: IndexArray, nbr: IndexArray, lk: BoolArray, m: int
) -> BoolArray:
    """Unlocked faces ``(t, k)`` (``t`` the lower-numbered side) whose other apex is
    strictly inside the circumsphere of ``t``: the Delaunay loop's first stack,
    found on both cores (the flip loop itself is serial)."""
    out = np.zeros((m, 4), dtype=np.bool_)
    for t in numba.prange(m):
        for k in range(4):
            o = nbr[t, k]
            if o > t and not lk[t, k] and _violating_apex(points, tets, t, k, o) >= 0:
                out[t, k] = True
    return out


@numba.njit(cache=True)
def _delaunay_kernel(
    points: FloatArray,
    tets: IndexArray,
    nbr: IndexArray,
    lk: BoolArray,
    parent: IndexArray,
    alive: BoolArray,
    free: IndexArray,
    ctr: IndexArray,
    violating: BoolArray,
    max_flips: int,
    guard: int,
    guard_floor: float,
) -> tuple[IndexArray, IndexArray, BoolArray, IndexArray, BoolArray, IndexArray]:
    """Joe's flip loop; ``guard`` >= 0 also vetoes flips lowering that metric.

    ``violating``: :func:`_violating_faces` of the input, the faces the stack
    starts with (in tet order, as a serial scan would push them)."""
    counts = np.zeros(_N_KINDS, dtype=np.int64)
    m = ctr[0]
    stack = np.empty((2 * m + 16, 2), dtype=np.int64)
    # _I64(...), not literals: a literal argument compiles a callee once more
    sp = _I64(0)
    for t in range(m):
        for k in range(4):
            if violating[t, k]:
                stack = _push(stack, sp, t, k)
                sp += 1
    # non-Delaunay faces that admitted no flip; retried after other flips
    waiting = np.empty((64, 2), dtype=np.int64)
    n_wait = _I64(0)
    flips_at_retry = -1
    old = np.empty(MAX_RING, dtype=np.int64)
    newv = np.empty((_MAX_NEW, 4), dtype=np.int64)
    ids = np.empty(_MAX_NEW, dtype=np.int64)
    outer = np.empty((4 * MAX_RING, 5), dtype=np.int64)
    match = np.empty((_MAX_NEW, 4), dtype=np.int64)
    ring_t = np.empty(MAX_RING + 1, dtype=np.int64)
    ring_p = np.empty(MAX_RING + 2, dtype=np.int64)
    tris = np.empty((MAX_RING - 2, 3), dtype=np.int64)
    no_seen = np.zeros(0, dtype=np.bool_)
    n_flips = 0
    n_new = 0
    while n_flips < max_flips:
        if sp == 0:
            if n_wait == 0 or n_flips == flips_at_retry:
                break
            # something changed since these faces were found stuck: try again
            for s in range(n_wait):
                stack = _push(stack, sp, waiting[s, 0], waiting[s, 1])
                sp += 1
            n_wait = 0
            flips_at_retry = n_flips
        sp -= 1
        t = stack[sp, 0]
        k = stack[sp, 1]
        if not alive[t] or lk[t, k]:
            continue
        o = nbr[t, k]
        if o < 0:
            continue
        d = tets[t, k]
        e = _violating_apex(points, tets, t, k, o)
        if e < 0:
            continue
        if ctr[0] + _MAX_NEW >= tets.shape[0]:
            tets, nbr, lk, parent, alive, free = _grow(
                tets, nbr, lk, parent, alive, free
            )
        # 2-3: tet t with one face vertex x replaced by e, for each x
        bad = -1
        n_bad = 0
        worst = np.inf
        for s in range(3):
            x = (k + 1 + s) % 4
            for r in range(4):
                newv[s, r] = tets[t, r]
            newv[s, x] = e
            ori = _orient_scaled(points, newv[s, 0], newv[s, 1], newv[s, 2], newv[s, 3])
            if not ori > VOLUME_EPS:
                n_bad += 1
                bad = x
                worst = ori
        n_old = 0
        n_new = 0
        kind = -1
        if n_bad == 0:
            old[0] = t
            old[1] = o
            n_old = 2
            n_new = 3
            kind = 0
        elif n_bad == 1:
            # de passes across the edge of abc opposite local vertex `bad`
            ei = _I64(-1)
            ej = _I64(-1)
            for s in range(4):
                if s != k and s != bad:
                    if ei < 0:
                        ei = s
                    else:
                        ej = s
            n = _edge_ring(tets, nbr, lk, t, ei, ej, ring_t, ring_p, no_seen, _I64(0))
            u = tets[t, ei]
            v = tets[t, ej]
            if n == 3:
                tris[0, 0] = 0
                tris[0, 1] = 1
                tris[0, 2] = 2
                n_new = _ring_tets(u, v, ring_p, tris, _I64(1), newv)
            elif n == 4 and worst > -COPLANAR_EPS:
                # d is ring_p[0] or ring_p[1]; e must sit opposite to it
                pd = 0 if ring_p[0] == d else 1
                if ring_p[(pd + 2) % 4] == e:
                    for s in range(3):
                        tris[0, s] = (pd + s) % 4
                        tris[1, s] = (pd + 2 + s) % 4
                    n_new = _ring_tets(u, v, ring_p, tris, _I64(2), newv)
            if n_new > 0 and _all_positive(points, newv, n_new):
                for s in range(n):
                    old[s] = ring_t[s]
                n_old = n
                kind = _kind_of_ring(n)
            else:
                n_new = 0
        flipped = False
        if n_new > 0 and guard >= 0:
            # never lower the minimum quality of the tets being replaced (below
            # guard_floor)
            q_old = np.inf
            for s in range(n_old):
                r = old[s]
                q_old = min(
                    q_old,
                    _quality(
                        points, guard, tets[r, 0], tets[r, 1], tets[r, 2], tets[r, 3]
                    ),
                )
            for s in range(n_new):
                q = _quality(
                    points, guard, newv[s, 0], newv[s, 1], newv[s, 2], newv[s, 3]
                )
                if q < min(q_old, guard_floor):
                    n_new = 0
                    break
        if n_new > 0 and _apply_flip(
            old,
            n_old,
            newv,
            n_new,
            tets,
            nbr,
            lk,
            parent,
            alive,
            free,
            ctr,
            ids,
            outer,
            match,
        ):
            counts[kind] += 1
            flipped = True
        if flipped:
            n_flips += 1
            # only the cavity's outer faces: the new inner faces are locally
            # Delaunay, the flip having made the lower hull of the lifted points
            for s in range(n_new):
                slot = ids[s]
                for r in range(4):
                    if match[s, r] >= 0 and nbr[slot, r] >= 0 and not lk[slot, r]:
                        stack = _push(stack, sp, slot, r)
                        sp += 1
        else:
            if n_wait >= waiting.shape[0]:
                waiting = _grown_pairs(waiting, n_wait)
            waiting[n_wait, 0] = t
            waiting[n_wait, 1] = k
            n_wait += 1
    return tets, nbr, lk, parent, alive, counts


@numba.njit(cache=True)
def _best_ring(
    points: FloatArray,
    metric: int,
    u: int,
    v: int,
    ring_p: IndexArray,
    n: int,
    by_sum: bool,
    lo: float,
    mu: float,
    target: float,
    best: FloatArray,
    arg: IndexArray,
    tris: IndexArray,
    todo: IndexArray,
) -> float:
    """Triangulate the ring polygon ``p_0 .. p_{n-1}`` best, by Klincsek's DP.

    Each triangle ``(i, k, j)`` is coned to ``v`` and ``u``, giving two tets;
    ``best[i, j]`` is the best value over the sub-polygon ``p_i .. p_j``.  Only
    safely positive tets count.

    ``by_sum`` False: maximise the minimum quality over triangulations whose
    every tet scores ``> lo``; ``best`` prunes every triangle that cannot beat
    what is known.  Returns that minimum, or ``-inf`` if no triangulation beats
    ``lo`` (``mu`` and ``target`` are unused).

    ``by_sum`` True: maximise ``sum(q - mu)`` over triangulations whose every tet
    scores ``>= lo``.  Only whether some triangulation scores more than
    ``target`` matters, so a sub-polygon's candidate is dropped when even with
    every other tet perfect (``q = 1``) it could not reach ``target``: this bound
    prunes most quality evaluations and never changes the answer.  Returns the
    score (``> target``), or ``-inf``.

    ``best`` and ``arg`` are ``(MAX_RING, MAX_RING)`` scratch, ``todo`` is
    ``(MAX_RING, 2)``.  On success writes the ``n - 2`` triangles to ``tris``.
    """
    room = 2.0 * (_QMAX - mu)  # the most one triangle (two tets) adds to a sum
    edge = 0.0 if by_sum else np.inf  # value of a polygon edge (no triangle)
    for i in range(n - 1):
        best[i, i + 1] = edge
    for span in range(2, n):
        # the sub-polygon p_i .. p_j holds span - 1 triangles, the rest n - 1 - span
        need = target - (n - 1 - span) * room
        for i in range(n - span):
            j = i + span
            b = _NO_QUALITY
            bk = -1
            pi = ring_p[i]
            pj = ring_p[j]
            for k in range(i + 1, j):
                if by_sum:
                    val = best[i, k] + best[k, j]
                    if not val + room > max(b, need):
                        continue  # -inf parts, or cannot matter
                else:
                    val = min(best[i, k], best[k, j])
                    if not val > max(b, lo):
                        continue  # cannot beat what we have
                pk = ring_p[k]
                q = _tet_quality(points, metric, pi, pk, pj, v)
                if by_sum:
                    if not q >= lo:
                        continue
                    val += q - mu
                    if not val + 0.5 * room > max(b, need):
                        continue
                else:
                    val = min(val, q if q > lo else _NO_QUALITY)
                    if not val > b:
                        continue
                q = _tet_quality(points, metric, pk, pi, pj, u)
                if by_sum:
                    if not q >= lo:
                        continue
                    val += q - mu
                else:
                    val = min(val, q if q > lo else _NO_QUALITY)
                if val > b:
                    b = val
                    bk = k
            if by_sum and not b > need:
                b = _NO_QUALITY
                bk = -1
            best[i, j] = b
            arg[i, j] = bk
    if arg[0, n - 1] < 0:
        return _NO_QUALITY
    _read_triangles(arg, n, tris, todo)
    return best[0, n - 1]


@numba.njit(cache=True)
def _read_triangles(
    arg: IndexArray, n: int, tris: IndexArray, todo: IndexArray
) -> None:
    """Read the ``n - 2`` triangles of a ring triangulation out of ``arg``."""
    todo[0, 0] = 0
    todo[0, 1] = n - 1
    n_todo = 1
    n_tris = 0
    while n_todo > 0:
        n_todo -= 1
        i = todo[n_todo, 0]
        j = todo[n_todo, 1]
        if j - i < 2:
            continue
        k = arg[i, j]
        tris[n_tris, 0] = i
        tris[n_tris, 1] = k
        tris[n_tris, 2] = j
        n_tris += 1
        todo[n_todo, 0] = i
        todo[n_todo, 1] = k
        todo[n_todo + 1, 0] = k
        todo[n_todo + 1, 1] = j
        n_todo += 2


@numba.njit(cache=True, parallel=True)
def _initial_qualities(
    points: FloatArray, tets: IndexArray, m: int, metric: int
) -> FloatArray:
    """:func:`_quality` of the first ``m`` tets, zeros up to the capacity: the
    quality loop's starting values, measured on both cores."""
    qual = np.zeros(tets.shape[0], dtype=np.float64)
    for t in numba.prange(m):
        qual[t] = _quality(
            points, metric, tets[t, 0], tets[t, 1], tets[t, 2], tets[t, 3]
        )
    return qual


@numba.njit(cache=True)
def _quality_kernel(
    points: FloatArray,
    tets: IndexArray,
    nbr: IndexArray,
    lk: BoolArray,
    parent: IndexArray,
    alive: BoolArray,
    free: IndexArray,
    ctr: IndexArray,
    cand: BoolArray,
    initial: FloatArray,
    metric: int,
    objective: int,
    min_gain: float,
    floor: float,
    skip_above: float,
    max_passes: int,
    max_flips: int,
    guard: int,
    guard_floor: float,
) -> tuple[IndexArray, IndexArray, BoolArray, IndexArray, BoolArray, IndexArray]:
    """Quality flips; ``objective`` indexes :data:`OBJECTIVES`.

    ``floor`` NaN means the input's minimum quality; ``skip_above`` +inf means
    no tet is too good to start from.  The visits run in :func:`_quality_sweep`,
    which returns when the arrays need to grow: reassigning arrays inside the hot
    loop would cost numba reference counting on every iteration.
    """
    counts = np.zeros(_N_KINDS, dtype=np.int64)
    cap = tets.shape[0]
    qual = initial
    if floor != floor:
        floor = np.inf if ctr[0] > 0 else 0.0
        for t in range(ctr[0]):
            floor = min(floor, qual[t])
    # start[t]: t is visited in this pass; nxt[t]: in the next (created by this)
    start = np.zeros(cap, dtype=np.bool_)
    nxt = np.zeros(cap, dtype=np.bool_)
    by_sum = objective == 1
    n_flips = _I64(0)
    for _pass in range(max_passes):
        flips_before = n_flips
        # the mesh's total quality and tet count: mu = total / count is kept
        # exact as flips are applied, and rebuilt every pass (no drift)
        total = 0.0
        count = _I64(0)
        for s in range(ctr[0]):
            start[s] = cand[s] and alive[s] and not qual[s] >= skip_above
            if alive[s]:
                total += qual[s]
                count += 1
        t = _I64(0)
        while True:
            t, n_flips, total, count = _quality_sweep(
                points,
                tets,
                nbr,
                lk,
                parent,
                alive,
                free,
                ctr,
                start,
                nxt,
                qual,
                counts,
                t,
                n_flips,
                total,
                count,
                metric,
                by_sum,
                min_gain,
                floor,
                max_flips,
                guard,
                guard_floor,
            )
            if t >= ctr[0] or n_flips >= max_flips:
                break
            tets, nbr, lk, parent, alive, free = _grow(
                tets, nbr, lk, parent, alive, free
            )
            new_cap = tets.shape[0]
            cand = _grown_bools(cand, new_cap)
            start = _grown_bools(start, new_cap)
            nxt = _grown_bools(nxt, new_cap)
            qual = _grown_floats(qual, new_cap)
        if n_flips == flips_before or n_flips >= max_flips:
            break
        # next pass: only tets created by this one can offer new flips
        for s in range(ctr[0]):
            cand[s] = nxt[s]
            nxt[s] = False
    return tets, nbr, lk, parent, alive, counts


@numba.njit(cache=True)
def _guard_holds(
    points: FloatArray,
    tets: IndexArray,
    old: IndexArray,
    n_old: int,
    newv: IndexArray,
    n_new: int,
    guard: int,
    guard_floor: float,
) -> bool:
    """Whether every new tet scores at least ``min(worst old tet, guard_floor)``
    in measure ``guard``."""
    lo = guard_floor
    for s in range(n_old):
        r = old[s]
        lo = min(
            lo, _quality(points, guard, tets[r, 0], tets[r, 1], tets[r, 2], tets[r, 3])
        )
    for s in range(n_new):
        q = _quality(points, guard, newv[s, 0], newv[s, 1], newv[s, 2], newv[s, 3])
        if q < lo:
            return False
    return True


@numba.njit(cache=True, inline="always")
def _new_tets_pass(
    points: FloatArray,
    metric: int,
    newv: IndexArray,
    n_new: int,
    by_sum: bool,
    lo: float,
    shift: float,
    target: float,
    q_new: FloatArray,
) -> bool:
    """Score the ``n_new`` tets of ``newv`` into ``q_new``; whether a quality
    flip may make them, stopping at the first that rules it out.

    "min": every new tet above ``lo``.  "sum": every one at least ``lo``, and
    the sum of ``q - shift`` above ``target`` (each tet not scored yet counted at
    its best, ``_QMAX``), so a flip that cannot reach it is dropped early.
    """
    acc = 0.0
    for s in range(n_new):
        q = _tet_quality(points, metric, newv[s, 0], newv[s, 1], newv[s, 2], newv[s, 3])
        q_new[s] = q
        acc += q - shift
        if by_sum:
            ok = q >= lo and acc + (n_new - 1 - s) * (_QMAX - shift) > target
        else:
            ok = q > lo
        if not ok:
            return False
    return True


@numba.njit(cache=True)
def _quality_sweep(
    points: FloatArray,
    tets: IndexArray,
    nbr: IndexArray,
    lk: BoolArray,
    parent: IndexArray,
    alive: BoolArray,
    free: IndexArray,
    ctr: IndexArray,
    start: BoolArray,
    nxt: BoolArray,
    qual: FloatArray,
    counts: IndexArray,
    t: int,
    n_flips: int,
    total: float,
    count: int,
    metric: int,
    by_sum: bool,
    min_gain: float,
    floor: float,
    max_flips: int,
    guard: int,
    guard_floor: float,
) -> tuple[int, int, float, int]:
    """Visit the starting tets from ``t`` on, flipping where the objective gains.

    With ``guard >= 0`` a flip is also refused when a new tet scores below
    ``min(worst replaced tet, guard_floor)`` in that measure.

    Each visit tries the tet's 4 faces (2-3) and then its 6 edges (edge
    removal), in that order.  ``total`` and ``count`` (the mesh's total quality
    and tet count) are kept up to date.  Returns ``(t, n_flips, total, count)``;
    ``t < ctr[0]`` and ``n_flips < max_flips`` means the arrays must grow before
    tet ``t`` can be visited.
    """
    old = np.empty(_MAX_NEW, dtype=np.int64)
    newv = np.empty((_MAX_NEW, 4), dtype=np.int64)
    su = np.empty(MAX_SANDWICH, dtype=np.int64)
    sw = np.empty(MAX_SANDWICH, dtype=np.int64)
    tri = np.empty((MAX_SANDWICH, 3), dtype=np.int64)
    q_new = np.empty(_MAX_NEW, dtype=np.float64)
    ids = np.empty(_MAX_NEW, dtype=np.int64)
    outer = np.empty((4 * MAX_RING, 5), dtype=np.int64)
    match = np.empty((_MAX_NEW, 4), dtype=np.int64)
    ring_t = np.empty(MAX_RING + 1, dtype=np.int64)
    ring_p = np.empty(MAX_RING + 2, dtype=np.int64)
    tris = np.empty((MAX_RING - 2, 3), dtype=np.int64)
    best = np.empty((MAX_RING, MAX_RING), dtype=np.float64)
    arg = np.empty((MAX_RING, MAX_RING), dtype=np.int64)
    todo = np.empty((MAX_RING, 2), dtype=np.int64)
    while t < ctr[0] and n_flips < max_flips:
        if not (alive[t] and start[t]):
            t += 1
            continue
        if ctr[0] + _SLOTS_PER_VISIT >= tets.shape[0]:
            return t, n_flips, total, count
        # moves 0..3: 2-3 flip of face k; 4..9: removal of edge (i, j);
        # 10..13: multi-face removal around face k
        for move in range(14):
            if not alive[t] or n_flips >= max_flips:
                break
            if move < 4:
                k = move
                o = nbr[t, k]
                if o < 0 or lk[t, k] or (start[o] and o < t and alive[o]):
                    continue  # o < t: tried from o already
                e = _opposite_apex(tets, t, k, o)
                if e < 0:
                    continue
                q_t = qual[t]
                q_o = qual[o]
                s_old = q_t + q_o
                # "min": every new tet > lim; "sum": every one >= lo and
                # (s_new - 3 mu) - (s_old - 2 mu) > min_gain, i.e. s_new > need
                lim = min(q_t, q_o) + min_gain
                lo = min(min(q_t, q_o), floor)
                need = s_old + total / count + min_gain
                for s in range(3):
                    x = (k + 1 + s) % 4
                    for r in range(4):
                        newv[s, r] = tets[t, r]
                    newv[s, x] = e
                if not _new_tets_pass(
                    points,
                    metric,
                    newv,
                    3,
                    by_sum,
                    lo if by_sum else lim,
                    0.0,
                    need,
                    q_new,
                ):
                    continue
                old[0] = t
                old[1] = o
                n_old = 2
                n_new = 3
                kind = 0
            elif move >= 10:
                k = move - 10
                o = nbr[t, k]
                if o < 0 or lk[t, k] or (start[o] and o < t and alive[o]):
                    continue
                n = _sandwich(tets, nbr, lk, t, k, su, sw, tri, newv)
                if n == 0:
                    continue
                # skip it if a smaller starting tet of the sandwich tried it
                tried = False
                q_old = np.inf
                s_old = 0.0
                for s in range(n):
                    ra = su[s]
                    rb = sw[s]
                    if (ra < t and start[ra]) or (rb < t and start[rb]):
                        tried = True
                    q_old = min(q_old, min(qual[ra], qual[rb]))
                    s_old += qual[ra] + qual[rb]
                if tried:
                    continue
                n_new = n + 2
                if by_sum:
                    mu = total / count
                    lo = min(q_old, floor)
                    target = s_old - 2 * n * mu + min_gain
                else:
                    mu = 0.0
                    lo = q_old + min_gain
                    target = 0.0
                if not _new_tets_pass(
                    points, metric, newv, n_new, by_sum, lo, mu, target, q_new
                ):
                    continue
                for s in range(n):
                    old[2 * s] = su[s]
                    old[2 * s + 1] = sw[s]
                n_old = 2 * n
                kind = n + 4  # 3 -> "6-5", 4 -> "8-6", 5 -> "10-7"
            else:
                i = _EDGE_I[move - 4]
                j = _EDGE_J[move - 4]
                # skip the edge if a ring tet r < t was a starting point: tried
                # from r earlier in this pass.  The two ring tets next to t
                # (across its faces at the edge) first, without a call
                o = nbr[t, _EDGE_X[move - 4]]
                if 0 <= o < t and start[o]:
                    continue
                o = nbr[t, _EDGE_Y[move - 4]]
                if 0 <= o < t and start[o]:
                    continue
                n = _edge_ring(tets, nbr, lk, t, i, j, ring_t, ring_p, start, t)
                if n == 0:
                    continue
                q_old = qual[t]
                s_old = qual[t]
                for s in range(1, n):
                    r = ring_t[s]
                    q_old = min(q_old, qual[r])
                    s_old += qual[r]
                u = tets[t, i]
                v = tets[t, j]
                if by_sum:
                    mu = total / count
                    lo = min(q_old, floor)
                    target = s_old - n * mu + min_gain
                else:
                    mu = 0.0
                    lo = q_old + min_gain
                    target = lo
                got = _best_ring(
                    points,
                    metric,
                    u,
                    v,
                    ring_p,
                    n,
                    by_sum,
                    lo,
                    mu,
                    target,
                    best,
                    arg,
                    tris,
                    todo,
                )
                if not got > target:
                    continue
                n_new = _ring_tets(u, v, ring_p, tris, n - 2, newv)
                for s in range(n_new):
                    q_new[s] = _tet_quality(
                        points, metric, newv[s, 0], newv[s, 1], newv[s, 2], newv[s, 3]
                    )
                for s in range(n):
                    old[s] = ring_t[s]
                n_old = n
                kind = _kind_of_ring(n)
            if guard >= 0 and not _guard_holds(
                points, tets, old, n_old, newv, n_new, guard, guard_floor
            ):
                continue
            if _apply_flip(
                old,
                n_old,
                newv,
                n_new,
                tets,
                nbr,
                lk,
                parent,
                alive,
                free,
                ctr,
                ids,
                outer,
                match,
            ):
                counts[kind] += 1
                n_flips += 1
                total -= s_old
                count += n_new - n_old
                for s in range(n_new):
                    slot = ids[s]
                    qual[slot] = q_new[s]
                    total += q_new[s]
                    nxt[slot] = True
                    start[slot] = False
        t += 1
    return t, n_flips, total, count
