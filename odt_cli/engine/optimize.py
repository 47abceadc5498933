"""Optimisation-based smoothing of the vertices of the worst tets.

Beyond the paper: ODT smoothing raises the mean quality but ignores the worst
element, so the vertices of the worst tets are moved to *maximise the minimum
quality of their star*, a non-smooth problem.  Each step takes the tets of the
star whose quality is within ``active_gap`` of the worst (the active set), finds
the steepest ascent direction of their minimum (the min-norm point of the convex
hull of their gradients, Gilbert's algorithm; Freitag & Ollivier-Gooch 1997),
and line-searches along it, accepting only a strict gain of the star's minimum.
Qualities are signed (negative when inverted), so every accepted move keeps the
star valid.  Gradients: the radius ratio's analytic one, else central
differences of one tet's quality.  The kernels are C++ (csrc/optimize.cpp for
the worst vertices, csrc/polish.cpp for the mean polish); this module prepares
their arrays.

References
----------
Freitag, L. A., Ollivier-Gooch, C. (1997). Tetrahedral mesh improvement using
swapping and smoothing. IJNME 40, 3979-4002.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from . import core
from .kernels import METRIC_IDS, Angles, angle_args
from .topology import color_class_arrays, vertex_tets

FloatArray = npt.NDArray[np.float64]
IndexArray = npt.NDArray[np.int64]

_core = core.load()


@dataclass(frozen=True)
class SlideConstraints:
    """How boundary vertices may move under ``--boundary slide``.

    ``mode[v]``: 0 moves freely (interior), 1 slides in the plane of unit normal
    ``direction[v]``, 2 slides along the line of unit direction ``direction[v]``,
    3 (a curved surface, only with a tolerance) moves in the tangent plane of unit
    normal ``direction[v]`` but never farther than ``cap[v]`` from ``anchor[v]``
    (its input position).  ``cap`` is ``inf`` for every other vertex.
    """

    mode: npt.NDArray[np.int8]
    direction: FloatArray
    anchor: FloatArray
    cap: FloatArray

    def permuted(self, perm: npt.NDArray[np.int64]) -> SlideConstraints:
        """The constraints of a renumbered mesh (``perm[i]``: old index of ``i``)."""
        return SlideConstraints(
            self.mode[perm], self.direction[perm], self.anchor[perm], self.cap[perm]
        )


def _slide_arrays(
    slide: SlideConstraints | None, n: int
) -> tuple[npt.NDArray[np.int8], FloatArray, FloatArray, FloatArray]:
    if slide is None:
        return (
            np.zeros(n, dtype=np.int8),
            np.zeros((n, 3)),
            np.zeros((n, 3)),
            np.full(n, np.inf),
        )
    return (
        np.ascontiguousarray(slide.mode, dtype=np.int8),
        np.ascontiguousarray(slide.direction, dtype=np.float64),
        np.ascontiguousarray(slide.anchor, dtype=np.float64),
        np.ascontiguousarray(slide.cap, dtype=np.float64),
    )


@dataclass(frozen=True)
class OptimizeResult:
    """New coordinates and how many vertices moved."""

    points: FloatArray
    moved: int


def optimize_vertices(
    points: FloatArray,
    tets: IndexArray,
    vertex_idx: IndexArray,
    *,
    metric: str = "radius_ratio",
    max_steps: int = 20,
    active_gap: float = 0.02,
    guard: str | None = None,
    guard_floor: float = 0.0,
    slide: SlideConstraints | None = None,
    angles: Angles = None,
) -> OptimizeResult:
    """Move each listed vertex to raise the minimum quality of its star.

    Vertices are visited in colour classes (no two members of a class share a
    tet; greedy in the given order, so the first vertices come first), a class
    at a time, its members in parallel (:func:`core.threads` threads, the same
    result for any count); each move strictly raises its star's minimum
    quality, so no tet inverts and the mesh's minimum never drops.

    Parameters
    ----------
    points : (n, 3) float64
    tets : (m, 4) int64
        Positively oriented.
    vertex_idx : (p,) int64
        Free vertices to optimise, e.g. those of the worst tets.
    metric : {"radius_ratio", "dihedral", "mean_ratio"}
        What to maximise ("dihedral" is the smallest dihedral sine).
    max_steps : int
        Ascent steps per vertex.
    active_gap : float
        Tets within this of the star's worst quality form the active set.
    guard : {None, "radius_ratio", "dihedral", "mean_ratio", "combined"}
        A second measure no step may lower the star's minimum of below
        ``min(its old value, guard_floor)``; e.g. raise the dihedral angles
        without letting the radius ratio fall below 0.4.
    guard_floor : float
    slide : SlideConstraints, optional
        Boundary vertices that may slide: within their plane (mode 1) or along
        their line (mode 2); every other listed vertex moves freely.
    angles : (lo, hi), optional
        A dihedral-angle window in radians no step takes a star's angles out of
        (or farther out, where one already is).

    Returns
    -------
    OptimizeResult
    """
    for name in (metric, guard or metric):
        if name not in METRIC_IDS:
            raise ValueError(
                f"metric must be one of {sorted(METRIC_IDS)}, got {name!r}"
            )
    pts = np.array(points, dtype=np.float64, order="C")
    if len(vertex_idx) == 0:
        return OptimizeResult(pts, 0)
    tets64 = np.ascontiguousarray(tets, dtype=np.int64)
    indptr, indices = vertex_tets(tets64, len(pts))
    class_ptr, class_idx = color_class_arrays(
        tets64, len(pts), vertex_idx, (indptr, indices)
    )
    moved = _core.optimize_vertices(
        pts,
        tets64,
        indptr,
        indices,
        class_ptr,
        class_idx,
        METRIC_IDS[metric],
        int(max_steps),
        float(active_gap),
        -1 if guard is None else METRIC_IDS[guard],
        float(guard_floor),
        *_slide_arrays(slide, len(pts)),
        core.threads(),
        **angle_args(angles),
    )
    return OptimizeResult(pts, int(moved))


def smooth_mean_quality(
    points: FloatArray,
    tets: IndexArray,
    vertex_idx: IndexArray,
    *,
    metric: str = "radius_ratio",
    max_steps: int = 5,
    floor: float = 0.3,
    guard: str = "dihedral",
    guard_floor: float = 0.0,
    slide: SlideConstraints | None = None,
    angles: Angles = None,
) -> OptimizeResult:
    """Move each listed vertex to raise the total quality of its star.

    Gauss-Seidel gradient ascent (forward differences) of the sum of ``metric``
    over each star.  A step is taken only if the star's minimum ``metric`` stays
    at least ``min(old, floor)`` and its minimum ``guard`` at least
    ``min(old, guard_floor)``: with the floors at the mesh's current minima,
    neither worst figure can drop.

    Parameters
    ----------
    points : (n, 3) float64
    tets : (m, 4) int64
    vertex_idx : (p,) int64
    metric, guard : {"radius_ratio", "dihedral", "mean_ratio", "combined"}
    max_steps : int
    floor, guard_floor : float
    slide, angles
        As in :func:`optimize_vertices`.

    Returns
    -------
    OptimizeResult
    """
    for name in (metric, guard):
        if name not in METRIC_IDS:
            raise ValueError(
                f"metric must be one of {sorted(METRIC_IDS)}, got {name!r}"
            )
    pts = np.array(points, dtype=np.float64, order="C")
    if len(vertex_idx) == 0:
        return OptimizeResult(pts, 0)
    indptr, indices = vertex_tets(tets, len(pts))
    if metric == "radius_ratio" and guard == "dihedral":
        tets64 = np.ascontiguousarray(tets, dtype=np.int64)
        class_ptr, class_idx = color_class_arrays(
            tets64, len(pts), vertex_idx, (indptr, indices)
        )
        moved = _core.polish_rho(
            pts,
            tets64,
            indptr,
            indices,
            class_ptr,
            class_idx,
            int(max_steps),
            float(floor),
            float(guard_floor),
            *_slide_arrays(slide, len(pts)),
            core.threads(),
            **angle_args(angles),
        )
        return OptimizeResult(pts, int(moved))
    moved = _core.polish_mean(
        pts,
        np.ascontiguousarray(tets, dtype=np.int64),
        indptr,
        indices,
        np.ascontiguousarray(vertex_idx, dtype=np.int64),
        METRIC_IDS[metric],
        int(max_steps),
        float(floor),
        METRIC_IDS[guard],
        float(guard_floor),
        *_slide_arrays(slide, len(pts)),
        **angle_args(angles),
    )
    return OptimizeResult(pts, int(moved))
