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

The flip loops run in the compiled core (``csrc/flip_loops.cpp``, ``flips.cpp``,
``removal.cpp``) on C++-owned slots with spare capacity (a free list recycles the
slots of removed tets, the storage grows when a flip could run out); neighbour
links are maintained incrementally and the result is compacted there.  The
whole-mesh scans (the first faces to test, the starting qualities, the copy in
and out) use :func:`~odt_cli.engine.core.threads` threads; the flip loops are
serial, so the result does not depend on the thread count.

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

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from . import core
from .kernels import Angles, angle_args
from .topology import tet_neighbors

_core = core.load()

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
METRICS = ("radius_ratio", "mean_ratio", "min_sine", "min_sine_rho")

# "min_sine_rho" is min(min_sine, SINE_RHO_WEIGHT * radius_ratio): a tet scores as
# well as one whose smallest dihedral angle is 30 degrees only if its radius ratio
# is at least 0.45 too, so maximising it raises small angles without trading the
# radius ratio below that.
SINE_RHO_WEIGHT = float(np.sin(np.radians(30.0)) / (2.0 * np.sqrt(2.0) / 3.0) / 0.45)
# What flip_to_quality maximises: the minimum quality of the tets a flip touches,
# or the mesh's mean quality (subject to a floor on the minimum).
OBJECTIVES = ("min", "sum")

# The kernels' tolerances and bounds (csrc/flip_predicates.hpp), read from the
# core so that the two never disagree.
# A new tet is accepted only if 6 V > VOLUME_EPS * (its longest edge)^3.  A regular
# tet has 6 V / l^3 = 0.707; round-off in 6 V is below 1e-15 l^3.
VOLUME_EPS: float = _core.FLIP_VOLUME_EPS
# e is "strictly inside" the circumsphere of abcd only if the insphere determinant
# exceeds INSPHERE_EPS * L^5 (L = largest distance from e to a, b, c, d).  The
# determinant's round-off is about 1e-15 L^5, so co-spherical points never flip.
INSPHERE_EPS: float = _core.FLIP_INSPHERE_EPS
# d, e and the edge ab count as coplanar (4-4 flip) when 6 V(abde) / l_max^3 lies in
# (-COPLANAR_EPS, VOLUME_EPS]: far above round-off, far below any real tet.
COPLANAR_EPS: float = _core.FLIP_COPLANAR_EPS
# Largest ring of tets around an edge that edge removal considers.
MAX_RING: int = _core.FLIP_MAX_RING
# Largest number of sandwiched triangles multi-face removal considers: 10 tets
# become 7 around the new edge (the inverse of the largest edge removal).
MAX_SANDWICH: int = _core.FLIP_MAX_SANDWICH
# Initial spare slots: a Delaunay pass after smoothing adds a few percent of tets
# (the kernels grow the storage when needed; results do not depend on it).
_SPARE_FRACTION = 0.25
_SPARE_MIN = 64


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
    kept : (m',) bool
        The tet is an input tet no flip rewrote: ``tets[t]`` is the input row
        ``parent[t]``, so what was measured of that input tet still holds.
    survived : (m,) bool
        Per *input* tet: it is one of the kept tets.  The kept tets come out in
        input order, so ``x[survived]`` of any per-input-tet array ``x`` is
        ``x[parent[kept]]`` (without an index array).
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
    kept: BoolArray
    survived: BoolArray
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
    angles: Angles = None,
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
    angles : (lo, hi), optional
        A dihedral-angle window in radians: a flip is also vetoed when a new tet
        has an angle outside it (or farther outside than the worst tet replaced).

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
    guard = _guard_id(guard_metric)
    pts, t, nbr, lk = _prepare(points, tets, locked, neighbors)
    out = _core.flip_delaunay(
        pts,
        t,
        nbr,
        lk,
        cap=_capacity(len(t)),
        max_flips=_flip_budget(max_flips, len(t)),
        guard=guard,
        guard_floor=float(guard_floor),
        threads=core.threads(),
        **angle_args(angles),
    )
    return _result(*out)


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
    angles: Angles = None,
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
    guard_metric, guard_floor, angles
        As in :func:`flip_to_delaunay`.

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
    pts, t, nbr, lk = _prepare(points, tets, locked, neighbors)
    m = len(t)
    max_flips = _flip_budget(max_flips, m)
    if candidate_mask is None:
        cand = np.ones(m, dtype=np.bool_)
    else:
        cand = np.ascontiguousarray(candidate_mask, dtype=np.bool_)
        if cand.shape != (m,):
            raise ValueError(f"candidate_mask must have shape ({m},), got {cand.shape}")
    out = _core.flip_quality(
        pts,
        t,
        nbr,
        lk,
        cap=_capacity(m),
        cand=cand,
        metric=METRICS.index(metric),
        objective=OBJECTIVES.index(objective),
        min_gain=float(min_gain),
        floor=np.nan if floor is None else float(floor),
        skip_above=np.inf if skip_above is None else float(skip_above),
        max_passes=int(max_passes),
        max_flips=max_flips,
        guard=guard,
        guard_floor=float(guard_floor),
        threads=core.threads(),
        **angle_args(angles),
    )
    return _result(*out)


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


def _capacity(m: int) -> int:
    """Slots the kernels start with for ``m`` tets (they grow them if needed)."""
    return m + int(_SPARE_FRACTION * m) + _SPARE_MIN


def _prepare(
    points: npt.ArrayLike,
    tets: npt.ArrayLike,
    locked: npt.ArrayLike,
    neighbors: npt.ArrayLike | None,
) -> tuple[FloatArray, IndexArray, IndexArray, BoolArray]:
    """Cast and validate the inputs; compute neighbours if needed."""
    pts = np.ascontiguousarray(points, dtype=np.float64)
    t = np.ascontiguousarray(tets, dtype=np.int64)
    lk = np.ascontiguousarray(locked, dtype=np.bool_)
    if pts.ndim != 2 or pts.shape[1] != 3:
        raise ValueError(f"points must have shape (n, 3), got {pts.shape}")
    if t.ndim != 2 or t.shape[1] != 4:
        raise ValueError(f"tets must have shape (m, 4), got {t.shape}")
    if lk.shape != t.shape:
        raise ValueError(f"locked must have shape {t.shape}, got {lk.shape}")
    if neighbors is None:
        if t.size and not 0 <= t.min() <= t.max() < len(pts):
            raise ValueError(
                f"tets use point indices {t.min()}..{t.max()}, "
                f"but there are {len(pts)} points"
            )
        nbr = tet_neighbors(t, len(pts))
    else:
        # the kernels check the index ranges of both in one pass (1M tets: four
        # numpy reductions here cost 8 ms a call, 31 calls a run)
        nbr = np.ascontiguousarray(neighbors, dtype=np.int64)
        if nbr.shape != t.shape:
            raise ValueError(f"neighbors must have shape {t.shape}, got {nbr.shape}")
    return pts, t, nbr, lk


def _result(
    tets: IndexArray,
    neighbors: IndexArray,
    locked: BoolArray,
    parent: IndexArray,
    counts: IndexArray,
    kept: BoolArray,
    survived: BoolArray,
) -> FlipResult:
    """The kernels' compacted arrays and per-kind counts as a :class:`FlipResult`."""
    by_kind = {kind: int(c) for kind, c in zip(FLIP_KINDS, counts, strict=True)}
    return FlipResult(
        tets=tets,
        parent=parent,
        locked=locked,
        neighbors=neighbors,
        kept=kept,
        survived=survived,
        n_flips=int(counts.sum()),
        n_flips_by_kind=by_kind,
    )


# --------------------------------------------------------------------------------
# the kernels' scores, for the tests


def _quality(points: npt.ArrayLike, metric: int, *corners: int) -> float:
    """The kernels' signed quality of the tet on ``corners`` (four point indices);
    ``metric`` indexes :data:`METRICS`."""
    i0, i1, i2, i3 = (int(c) for c in corners)
    pts = np.ascontiguousarray(points, dtype=np.float64)
    return float(_core.flip_tet_quality(pts, int(metric), i0, i1, i2, i3))


def _best_ring(
    points: npt.ArrayLike,
    metric: int,
    u: int,
    v: int,
    ring_p: npt.ArrayLike,
    n: int,
    by_sum: bool,
    lo: float,
    mu: float,
    target: float,
    tris: IndexArray,
) -> float:
    """The kernels' best triangulation of the ring ``ring_p[:n]`` around ``uv``
    (Klincsek's programme, see ``csrc/removal.hpp``): its value or ``-inf``; the
    ``n - 2`` triangles (indices into ``ring_p``) go to ``tris``."""
    return float(
        _core.flip_best_ring(
            np.ascontiguousarray(points, dtype=np.float64),
            int(metric),
            int(u),
            int(v),
            np.ascontiguousarray(ring_p, dtype=np.int64),
            int(n),
            bool(by_sum),
            float(lo),
            float(mu),
            float(target),
            tris,
        )
    )
