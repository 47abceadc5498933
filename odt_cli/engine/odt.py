"""ODT vertex smoothing: the paper's formula (5) with the legality check of step 2.

For a free vertex ``x_i`` with star ``Omega_i`` (the tets around it) formula (5) is

    x_i* = x_i - 1 / (2 |Omega_i|)
                 * sum_j grad_{x_i}|T_j| * sum_{k in T_j, k != i} |x_i - x_k|^2

(Alliez et al. 2005; Chen & Xu 2004): the minimiser of the local ODT energy (4)
when the star's outer faces stay put.  Everything is vectorised over the stars of a
batch of vertices with ``np.bincount`` scatter-adds.

Moves are applied in a sweep by default: a compiled loop visits the free vertices
and moves each at once (Gauss-Seidel, the paper's "point by point"), so each
vertex's legality check sees the current positions of its neighbours and is
exact. The sweep goes colour class by colour class (no two vertices of a class share
a tet) and moves a class in parallel, which gives the same result as one vertex
after the other in that order. ``mode="jacobi"`` computes every target from the old
positions with vectorised scatter-adds, moves all legal ones together and then
undoes moves until no tet is inverted (neighbours moved together can invert a tet
that each alone would not). Vertices where formula (5) is illegal go to the
constrained fallback in colour classes (no two of a class share a tet), so each
class is an exact, independent batch.
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from . import core
from .kernels import Angles, angle_args, keeps_window, window_excess
from .quality import radius_ratios
from .topology import (
    TET_EDGES,
    TET_FACES,
    color_class_arrays,
    color_classes,
    vertex_tets,
)

FloatArray = npt.NDArray[np.float64]
IndexArray = npt.NDArray[np.int64]
BoolArray = npt.NDArray[np.bool_]

logger = logging.getLogger(__name__)

_core = core.load()

# Edges of TET_EDGES that touch local vertex v, for s_v = sum |x_v - x_k|^2.
_VERTEX_EDGES = np.array([[0, 1, 2], [0, 3, 4], [1, 3, 5], [2, 4, 5]])

# A move is legal when every tet of the star keeps at least this fraction of the
# cube of its longest edge as volume (scale-free "strictly positive").
VOLUME_EPS = 1e-12


@dataclass(frozen=True)
class StarEntries:
    """The (tet, local slot) pairs of the stars of a batch of vertices.

    ``vertex_pos[e]`` is the position of the centre vertex in the batch.
    """

    tet_idx: IndexArray
    slot: IndexArray
    vertex_pos: IndexArray


def star_entries(
    indptr: IndexArray, indices: IndexArray, tets: IndexArray, vertex_idx: IndexArray
) -> StarEntries:
    """Gather the star entries of ``vertex_idx`` from a ``vertex_tets`` CSR pair."""
    starts = indptr[vertex_idx]
    counts = indptr[vertex_idx + 1] - starts
    total = int(counts.sum())
    vertex_pos = np.repeat(np.arange(len(vertex_idx), dtype=np.int64), counts)
    offsets = np.arange(total, dtype=np.int64) - np.repeat(
        np.cumsum(counts) - counts, counts
    )
    tet_idx = indices[np.repeat(starts, counts) + offsets]
    centre = vertex_idx[vertex_pos]
    slot = np.argmax(tets[tet_idx] == centre[:, None], axis=1).astype(np.int64)
    return StarEntries(tet_idx, slot, vertex_pos)


def _volume_gradients(tet_points: FloatArray) -> FloatArray:
    """(m, 4, 3): gradient of the signed volume with respect to each corner.

    Moving a corner away from its opposite face increases the volume at the rate of
    a third of that face's area, so the gradient is minus one sixth of the face's
    outward normal of length twice its area.
    """
    f = tet_points[:, TET_FACES]
    return -np.cross(f[:, :, 1] - f[:, :, 0], f[:, :, 2] - f[:, :, 0]) / 6.0


def _edge_sums(tet_points: FloatArray) -> FloatArray:
    """(m, 4): ``s_v = sum over the other corners k of |x_v - x_k|^2``."""
    d = tet_points[:, TET_EDGES[:, 1]] - tet_points[:, TET_EDGES[:, 0]]
    l2 = np.einsum("mei,mei->me", d, d)
    return l2[:, _VERTEX_EDGES].sum(axis=2)


def odt_targets(
    points: FloatArray, tets: IndexArray, vertex_idx: IndexArray, entries: StarEntries
) -> FloatArray:
    """Return formula (5)'s position ``x*`` of every vertex of ``vertex_idx``.

    Parameters
    ----------
    points : (n, 3) float64
    tets : (m, 4) int64
    vertex_idx : (p,) int64
    entries : StarEntries
        From :func:`star_entries` for ``vertex_idx``.

    Returns
    -------
    targets : (p, 3) float64
    """
    tp = points[tets[entries.tet_idx]]
    e = np.arange(len(entries.tet_idx))
    grad = _volume_gradients(tp)[e, entries.slot]
    s = _edge_sums(tp)[e, entries.slot]
    vol = np.linalg.det(tp[:, 1:] - tp[:, :1]) / 6.0
    p = len(vertex_idx)
    omega = np.bincount(entries.vertex_pos, weights=vol, minlength=p)
    weighted = grad * s[:, None]
    g = np.stack(
        [
            np.bincount(entries.vertex_pos, weights=weighted[:, c], minlength=p)
            for c in range(3)
        ],
        axis=1,
    )
    with np.errstate(divide="ignore", invalid="ignore"):
        targets = points[vertex_idx] - g / (2.0 * omega[:, None])
    bad = ~(omega > 0) | ~np.isfinite(targets).all(axis=1)
    targets[bad] = points[vertex_idx][bad]
    return targets


def container_mask(
    points: FloatArray, tets: IndexArray, entries: StarEntries, targets: FloatArray
) -> BoolArray:
    """Step 2's cheap test: is each target inside its star's bounding box?

    A target outside the box of its star is outside the star, so some tet would
    invert; inside the box the signed volumes decide.
    """
    p = len(targets)
    corners = points[tets[entries.tet_idx]]  # (E, 4, 3)
    lo = np.full((p, 3), np.inf)
    hi = np.full((p, 3), -np.inf)
    np.minimum.at(lo, entries.vertex_pos, corners.min(axis=1))
    np.maximum.at(hi, entries.vertex_pos, corners.max(axis=1))
    return np.asarray(((targets >= lo) & (targets <= hi)).all(axis=1), dtype=bool)


@dataclass(frozen=True)
class MoveCheck:
    """Per vertex of a batch: would the move be legal, and the star quality."""

    legal: BoolArray
    min_quality_before: FloatArray
    min_quality_after: FloatArray


def check_moves(
    points: FloatArray,
    tets: IndexArray,
    entries: StarEntries,
    targets: FloatArray,
    *,
    quality: Callable[[FloatArray], FloatArray] = radius_ratios,
) -> MoveCheck:
    """Signed volumes and quality of every star tet with its centre at the target."""
    p = len(targets)
    e = np.arange(len(entries.tet_idx))
    before = points[tets[entries.tet_idx]]
    after = before.copy()
    after[e, entries.slot] = targets[entries.vertex_pos]
    vol = np.linalg.det(after[:, 1:] - after[:, :1]) / 6.0
    d = before[:, TET_EDGES[:, 1]] - before[:, TET_EDGES[:, 0]]
    scale = np.einsum("mei,mei->me", d, d).max(axis=1) ** 1.5
    ok = vol > VOLUME_EPS * scale
    legal = np.bincount(entries.vertex_pos, weights=~ok, minlength=p) == 0
    q_before = np.full(p, np.inf)
    q_after = np.full(p, np.inf)
    np.minimum.at(q_before, entries.vertex_pos, quality(before))
    np.minimum.at(q_after, entries.vertex_pos, np.where(ok, quality(after), -1.0))
    return MoveCheck(legal, q_before, q_after)


# With the guard on, a refused move is retried at 1/2, 1/4, ... of its step this
# many times (an anisotropic mesh's ODT steps overshoot: the first guarded sweep
# of cylinder_plate_gmsh refused 692 of 1,216 moves at the whole step, 42 with
# the shorter steps).
GUARD_SHORTENINGS = 3

# Outcome codes of the compiled sweep, per vertex (csrc/sweep.hpp).
_MOVED, _ILLEGAL, _GUARDED, _STAYED = 0, 1, 2, 3

_NO_DENSITY = np.empty(0, dtype=np.float64)


def _density_arg(density: FloatArray | None, n_tets: int) -> FloatArray:
    if density is None:
        return _NO_DENSITY
    rho = np.ascontiguousarray(density, dtype=np.float64)
    if rho.shape != (n_tets,):
        raise ValueError(f"density needs one value per tet ({n_tets}), got {rho.shape}")
    return rho


def weighted_targets(
    points: FloatArray,
    tets: IndexArray,
    vertex_idx: IndexArray,
    density: FloatArray | None,
    stars: tuple[IndexArray, IndexArray] | None = None,
) -> FloatArray:
    """Return the ODT position of every vertex of ``vertex_idx`` (compiled).

    With ``density`` None this is formula (5) (as :func:`odt_targets`); with one
    density per tet it is the minimiser of the density-weighted energy
    ``sum_j rho_j |T_j| L_j / 20`` (see ``csrc/sweep.cpp`` and docs/method.md).
    """
    indptr, indices = stars if stars is not None else vertex_tets(tets, len(points))
    return _core.odt_targets(
        np.ascontiguousarray(points, dtype=np.float64),
        np.ascontiguousarray(tets, dtype=np.int64),
        indptr,
        indices,
        _density_arg(density, len(tets)),
        np.ascontiguousarray(vertex_idx, dtype=np.int64),
        core.threads(),
    )


@dataclass(frozen=True)
class SmoothResult:
    """What one smoothing pass did.

    Attributes
    ----------
    points : (n, 3) float64
        The new coordinates (only free vertices differ).
    moved : int
        Vertices that moved (formula (5) or fallback).
    illegal : int
        Vertices whose formula-(5) position would make an illegal element.
    fallback : int
        Illegal vertices that the constrained optimisation placed.
    kept : int
        Illegal vertices left where they were.
    guarded : int
        Legal moves refused because they would lower the star's minimum quality
        below ``min_quality`` (0 when the guard is off).
    """

    points: FloatArray
    moved: int
    illegal: int
    fallback: int
    kept: int
    guarded: int


def smooth_odt(
    points: FloatArray,
    tets: IndexArray,
    movable_mask: BoolArray,
    *,
    mode: str = "sweep",
    fallback: str = "chaos-bfgs",
    min_quality: float | None = None,
    rng: np.random.Generator | int | None = None,
    density: FloatArray | None = None,
    angles: Angles = None,
) -> SmoothResult:
    """Move every movable vertex to its ODT position (5), legally.

    Parameters
    ----------
    points : (n, 3) float64
    tets : (m, 4) int64
        Positively oriented.
    movable_mask : (n,) bool
        Vertices that may move (interior, off every constrained face).
    mode : {"sweep", "jacobi"}
        A compiled Gauss-Seidel sweep (exact legality), or all at once with undo.
    fallback : {"chaos-bfgs", "reject"}
        What to do where formula (5) is illegal: the paper's constrained model
        (eqs. 8-11, chaos search then BFGS) or its "simplest strategy", staying put.
    min_quality : float, optional
        Guard: refuse a move that leaves the star's minimum radius ratio below
        both its old value and ``min_quality`` (the sweep first tries 1/2, 1/4
        and 1/8 of the step; Jacobi mode refuses it).  ``None`` accepts every
        legal move, as the paper does.
    rng : numpy Generator, int or None
        Seeds the chaos search.
    density : (m,) float64, optional
        A density per tet: the moves minimise the density-weighted energy
        instead of (4) (see :func:`weighted_targets`); ``None`` is the paper's
        formula (5).  The legality check and the fallback are the same.
    angles : (lo, hi), optional
        A dihedral-angle window in radians: a move (a fallback position too) is
        refused when it takes a star's angles out of it, or farther out; the
        sweep first tries shorter steps, as for ``min_quality``.

    Returns
    -------
    SmoothResult
    """
    if mode not in ("sweep", "jacobi"):
        raise ValueError(f"mode must be 'sweep' or 'jacobi', got {mode!r}")
    if fallback not in ("chaos-bfgs", "reject"):
        raise ValueError(f"fallback must be 'chaos-bfgs' or 'reject', got {fallback!r}")
    gen = np.random.default_rng(rng)
    pts = np.array(points, dtype=np.float64)
    vertex_idx = np.flatnonzero(movable_mask).astype(np.int64)
    totals = np.zeros(5, dtype=np.int64)
    if len(vertex_idx) == 0:
        return SmoothResult(pts, 0, 0, 0, 0, 0)
    indptr, indices = vertex_tets(tets, len(pts))
    if mode == "sweep":
        class_ptr, class_idx = color_class_arrays(
            tets, len(pts), vertex_idx, (indptr, indices)
        )
        outcome = _core.odt_sweep(
            pts,
            np.ascontiguousarray(tets, dtype=np.int64),
            indptr,
            indices,
            class_ptr,
            class_idx,
            _density_arg(density, len(tets)),
            min_quality is not None,
            min_quality or 0.0,
            core.threads(),
            **angle_args(angles),
        )
        illegal_idx = np.sort(class_idx[outcome == _ILLEGAL])
        totals[0] = np.count_nonzero(outcome == _MOVED)
        totals[1] = len(illegal_idx)
        totals[4] = np.count_nonzero(outcome == _GUARDED)
        if len(illegal_idx) and fallback == "chaos-bfgs":
            # illegal vertices may be neighbours: place one colour class at a time
            for batch in color_classes(tets, len(pts), illegal_idx, (indptr, indices)):
                pts, placed = _place_by_fallback(
                    pts, tets, indptr, indices, batch, min_quality, gen, angles
                )
                totals[2] += placed
        totals[0] += totals[2]
        totals[3] = totals[1] - totals[2]
    else:
        entries = star_entries(indptr, indices, tets, vertex_idx)
        new, counts = _move_batch(
            pts,
            tets,
            indptr,
            indices,
            vertex_idx,
            entries,
            fallback,
            min_quality,
            gen,
            density,
            angles,
        )
        new = _undo_inversions(pts, new, tets, vertex_idx, angles)
        counts[0] = int(
            np.count_nonzero((new[vertex_idx] != pts[vertex_idx]).any(axis=1))
        )
        pts = new
        totals += counts
    moved, illegal, placed, kept, guarded = (int(x) for x in totals)
    return SmoothResult(pts, moved, illegal, placed, kept, guarded)


def _accept(check: MoveCheck, min_quality: float | None) -> BoolArray:
    if min_quality is None:
        return check.legal
    no_worse = check.min_quality_after >= np.minimum(
        check.min_quality_before, min_quality
    )
    return check.legal & no_worse


def _move_batch(
    pts: FloatArray,
    tets: IndexArray,
    indptr: IndexArray,
    indices: IndexArray,
    batch: IndexArray,
    entries: StarEntries,
    fallback: str,
    min_quality: float | None,
    gen: np.random.Generator,
    density: FloatArray | None = None,
    angles: Angles = None,
) -> tuple[FloatArray, npt.NDArray[np.int64]]:
    if density is None:
        targets = odt_targets(pts, tets, batch, entries)
    else:
        targets = weighted_targets(pts, tets, batch, density, (indptr, indices))
    inside = container_mask(pts, tets, entries, targets)
    check = check_moves(pts, tets, entries, targets)
    legal = inside & check.legal
    accept = _accept(check, min_quality) & legal
    accept &= _keeps_window(pts, tets, entries, targets, angles)
    guarded = int(np.count_nonzero(legal & ~accept))
    new = pts.copy()
    new[batch[accept]] = targets[accept]
    illegal_pos = np.flatnonzero(~legal)
    placed = 0
    if len(illegal_pos) and fallback == "chaos-bfgs":
        new, placed = _place_by_fallback(
            new, tets, indptr, indices, batch[illegal_pos], min_quality, gen, angles
        )
    moved = int(np.count_nonzero(accept)) + placed
    illegal = len(illegal_pos)
    counts = np.array(
        [moved, illegal, placed, illegal - placed, guarded], dtype=np.int64
    )
    return new, counts


def _place_by_fallback(
    pts: FloatArray,
    tets: IndexArray,
    indptr: IndexArray,
    indices: IndexArray,
    batch: IndexArray,
    min_quality: float | None,
    gen: np.random.Generator,
    angles: Angles = None,
) -> tuple[FloatArray, int]:
    """Solve the constrained model (8) for an independent set and apply what passes.

    Every returned position is checked again (signed volumes, the guard and the
    angle window) against the current coordinates before it is applied.
    """
    from .fallback import solve_fallback

    res = solve_fallback(pts, tets, indptr, indices, batch, rng=gen)
    ok_pos = np.flatnonzero(res.success_mask)
    if len(ok_pos) == 0:
        return pts, 0
    sub = batch[ok_pos]
    entries = star_entries(indptr, indices, tets, sub)
    check = check_moves(pts, tets, entries, res.positions[ok_pos])
    good = _accept(check, min_quality)
    good &= _keeps_window(pts, tets, entries, res.positions[ok_pos], angles)
    out = pts.copy()
    out[sub[good]] = res.positions[ok_pos][good]
    return out, int(np.count_nonzero(good))


def _keeps_window(
    points: FloatArray,
    tets: IndexArray,
    entries: StarEntries,
    targets: FloatArray,
    angles: Angles,
) -> BoolArray:
    """Whether each move of a batch keeps the angle window, by the kernels' rule
    (:func:`kernels.keeps_window`): its star's new worst excess against its old."""
    p = len(targets)
    if angles is None:
        return np.ones(p, dtype=bool)
    rows = tets[entries.tet_idx]
    moved = rows.copy()
    # the targets as extra points, so the kernel measures the moved stars
    moved[np.arange(len(rows)), entries.slot] = len(points) + entries.vertex_pos
    ext = np.concatenate([points, targets])
    old = np.full(p, -np.inf)
    new = np.full(p, -np.inf)
    np.maximum.at(old, entries.vertex_pos, window_excess(points, rows, angles))
    np.maximum.at(new, entries.vertex_pos, window_excess(ext, moved, angles))
    return keeps_window(old, new)


def _undo_inversions(
    old: FloatArray,
    new: FloatArray,
    tets: IndexArray,
    batch: IndexArray,
    angles: Angles = None,
) -> FloatArray:
    """Undo simultaneous moves until no tet is inverted or flat (Jacobi mode).

    Each move was legal with its neighbours fixed; moved together, neighbours can
    still invert a shared tet (or, with ``angles``, take it out of the window).
    Every round puts back the moved corners of the bad tets; with all moves undone
    the old, valid mesh returns, so this terminates.
    """
    pts = new.copy()
    moved = np.zeros(len(pts), dtype=bool)
    moved[batch] = (new[batch] != old[batch]).any(axis=1)
    old_excess = window_excess(old, tets, angles) if angles is not None else None
    while True:
        tp = pts[tets]
        vol = np.linalg.det(tp[:, 1:] - tp[:, :1]) / 6.0
        d = tp[:, TET_EDGES[:, 1]] - tp[:, TET_EDGES[:, 0]]
        scale = np.einsum("mei,mei->me", d, d).max(axis=1) ** 1.5
        bad = vol <= VOLUME_EPS * scale
        if old_excess is not None:
            touched = moved[tets].any(axis=1)
            bad |= touched & ~keeps_window(old_excess, window_excess(pts, tets, angles))
        if not bad.any():
            return pts
        corners = tets[bad].reshape(-1)
        corners = corners[moved[corners]]
        if len(corners) == 0:  # bad tets that were bad before: nothing to undo
            return pts
        pts[corners] = old[corners]
        moved[corners] = False
