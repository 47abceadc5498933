"""Element sizes: the sizing field a run keeps, and how far a mesh is from it.

Formula (5) is ODT with a uniform density, whose optimum is a mesh of uniform
size: on a graded mesh every cycle moves vertices out of the fine zones.  The
density-weighted ODT of :func:`odt.smooth_odt` keeps a grading instead.  It needs
a target size ``h`` per vertex, which this module estimates from the input
(:func:`input_sizes`) or takes from the user (:func:`check_sizes`), and turns
into one density per tet (:func:`tet_density`).  docs/sizes.md derives the
update and gives the measurements behind each choice:

* ``h`` of a vertex is the edge of the regular tet whose volume is the mean of
  its tets' (:func:`star_sizes`: a vertex-density measure that does not shrink
  when the same vertices form better tets, as mean edge lengths do), smoothed by
  :data:`SMOOTH_ROUNDS` rounds of averaging ``log h`` over each vertex's tets: an
  unoptimised mesh's sizes vary by tens of percent from vertex to vertex even
  where it is meant to be uniform, and a field that kept that noise would stop
  ODT from regularising it; a deliberate grading, spread over many edges, stays.
  Mean edge lengths gave the same results.
* The size travels with its vertex: a tet's density comes from its own four
  vertices (a nearest-input-vertex look-up at the moved point gave the same
  size ratios within 0.01 over 10 cycles, at the cost of a search per cycle).
* ``rho_T = h_T ** -SIZE_EXPONENT`` with ``h_T`` the mean size of the tet's
  vertices.
* The weighted energy's equilibrium with a fixed density still depends on the
  element shapes (100 cycles at a refined corner drifted the finest zone by 10 %),
  so after each cycle the density's sizes are corrected by
  ``(target / current) ** CONTROL_RATE`` (:func:`corrected_sizes`): the target
  sizes are the cycles' fixed point.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np
import numpy.typing as npt

from odt_cli.errors import OdtError

from . import core

_core = core.load()

FloatArray = npt.NDArray[np.float64]
IndexArray = npt.NDArray[np.int64]

# Rounds of neighbour averaging of log h (see the module docstring).
SMOOTH_ROUNDS = 3

# rho = h ** -SIZE_EXPONENT (see the module docstring): with the correction on,
# the largest size-ratio deviation over six graded meshes was 2.2-3.3 % at 2.5,
# 3.9-5.2 % at 2.25 and 3.4-7 % at 2.75.
SIZE_EXPONENT = 2.5

# How hard each cycle corrects the density toward the target sizes (the power of
# target / current in :func:`corrected_sizes`).
CONTROL_RATE = 3.0

# Differences of current from target sizes up to this (in log) are left alone:
# smaller ones are the smoothed field's residual noise, which ODT should be free
# to even out (plate with holes, uniform: worst tet 0.5327 with no dead band,
# 0.5420 with this one, 0.5452 with --sizing uniform; graded meshes' worst bin
# 0.969-1.031 -> 0.960-1.033).
DEAD_BAND = 0.015

# A field whose sizes vary by less than this across the mesh (95th over 5th
# percentile of the smoothed sizes) has no grading to keep: its weights would
# carry only the residual noise of the estimate, so the run takes formula (5)
# itself.  Uniform Gmsh meshes measure 1.05-1.12, the graded test meshes 2.9-10
# and the shared real meshes 2.0-2.3 (tinyBoxt 1.05).
GRADED_ABOVE = 1.25

# A vertex "moved in size" when h_after / h_target leaves [1/(1+x), 1+x].
SIZE_MOVED = 0.10

SIZING_CHOICES = ("input", "uniform")


class SizeFieldError(OdtError, ValueError):
    """A size field does not fit the mesh (length, sign, finiteness)."""


def vertex_sizes(points: FloatArray, edges: IndexArray) -> FloatArray:
    """Mean length of each vertex's edges (``edges`` from ``topology.unique_edges``)."""
    lengths = np.linalg.norm(points[edges[:, 1]] - points[edges[:, 0]], axis=1)
    return edge_means(edges, lengths, len(points))


def edge_means(edges: IndexArray, values: FloatArray, n: int) -> FloatArray:
    """Mean of ``values`` (one per edge) over each vertex's edges (NaN: none)."""
    total = np.bincount(edges.ravel(), weights=np.repeat(values, 2), minlength=n)
    count = np.bincount(edges.ravel(), minlength=n)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.asarray(total / count, dtype=np.float64)


def star_sizes(points: FloatArray, tets: IndexArray) -> FloatArray:
    """Edge of the regular tet whose volume is the mean of each vertex's tets.

    A measure of vertex density (the vertices per unit volume go as ``h^-3``)
    that, unlike edge lengths, does not shrink when the same vertices form
    better-shaped tets.  NaN for a vertex in no tet.  Compiled
    (``csrc/sizes.cpp``): it runs every cycle.
    """
    return _core.star_sizes(  # type: ignore[no-any-return]
        np.ascontiguousarray(points, dtype=np.float64),
        np.ascontiguousarray(tets, dtype=np.int64),
    )


def smooth_over_tets(
    sizes: FloatArray, tets: IndexArray, rounds: int = SMOOTH_ROUNDS
) -> FloatArray:
    """Average ``log h`` over the vertices of each vertex's tets, ``rounds`` times.

    A vertex and its neighbours, weighted by the tets they share; geometric
    means keep a grading that is linear in ``log h`` exactly in the interior
    and damp vertex-to-vertex noise.  Compiled (``csrc/sizes.cpp``).
    """
    return _core.smooth_over_tets(  # type: ignore[no-any-return]
        np.ascontiguousarray(sizes, dtype=np.float64),
        np.ascontiguousarray(tets, dtype=np.int64),
        int(rounds),
    )


def input_sizes(
    points: FloatArray, tets: IndexArray, rounds: int = SMOOTH_ROUNDS
) -> FloatArray:
    """The sizing field of a mesh: :func:`star_sizes`, smoothed."""
    return smooth_over_tets(star_sizes(points, tets), tets, rounds)


def corrected_sizes(
    target: FloatArray,
    current: FloatArray,
    gain: FloatArray,
    *,
    rate: float = CONTROL_RATE,
    limit: float = 4.0,
    dead_band: float = DEAD_BAND,
) -> FloatArray:
    """The next per-vertex correction of the density (an integral controller).

    Where the mesh has become finer than the target (``current < target``,
    both up to a common scale), the density's size is raised by
    ``(target / current) ** rate``, and lowered where it has become coarser,
    so the target is the fixed point of the cycles whatever the element
    shapes do to the weighted energy's equilibrium.  Differences within
    ``dead_band`` (in log) are left alone; the product is kept within
    ``[1 / limit, limit]`` and its median at 1.
    """
    log_r = np.log(target / current)
    log_r -= np.median(log_r)
    log_r = np.sign(log_r) * np.maximum(np.abs(log_r) - dead_band, 0.0)
    out = np.clip(gain * np.exp(rate * log_r), 1.0 / limit, limit)
    return np.asarray(out / np.median(out), dtype=np.float64)


def is_graded(sizes: FloatArray) -> bool:
    """Whether a size field carries a grading worth keeping (:data:`GRADED_ABOVE`)."""
    lo, hi = np.quantile(sizes, [0.05, 0.95])
    return bool(hi > GRADED_ABOVE * lo)


def check_sizes(sizes: npt.ArrayLike, n_points: int, source: str) -> FloatArray:
    """Return ``sizes`` as a (n,) float64 array, or raise :class:`SizeFieldError`.

    ``source`` names the field in the message (a file or point-data name).
    """
    h = np.asarray(sizes, dtype=np.float64)
    if h.ndim == 2 and h.shape[1] == 1:
        h = h[:, 0]
    if h.ndim != 1 or len(h) != n_points:
        raise SizeFieldError(
            f"size field {source}: expected one size per vertex ({n_points}), "
            f"got shape {tuple(h.shape)}"
        )
    bad = ~np.isfinite(h)
    if bad.any():
        raise SizeFieldError(
            f"size field {source}: {int(bad.sum())} values are NaN or infinite "
            f"(first at vertex {int(np.flatnonzero(bad)[0])})"
        )
    low = h <= 0
    if low.any():
        i = int(np.flatnonzero(low)[0])
        raise SizeFieldError(
            f"size field {source}: sizes must be > 0, found {int(low.sum())} "
            f"that are not (vertex {i}: {h[i]:g})"
        )
    return h


def tet_density(
    sizes: FloatArray, tets: IndexArray, exponent: float = SIZE_EXPONENT
) -> FloatArray:
    """``rho_T = (h_T / h_ref) ** -exponent``, ``h_T`` the mean of its vertices'.

    ``h_ref`` (the median size) only keeps the numbers near 1: a constant factor
    does not change the minimiser.
    """
    h_t = sizes[tets].mean(axis=1)
    ref = float(np.median(sizes))
    return np.asarray((h_t / ref) ** -exponent, dtype=np.float64)


@dataclass(frozen=True)
class SizeReport:
    """How the output's sizes compare with the target, per vertex.

    ``ratio_*`` are quantiles of ``h_after / h_target``, ``h_after`` measured on
    the output as :func:`input_sizes` measures the input; a user's field is
    first scaled to the input's sizes (its median ratio made 1: with the vertex
    count fixed only relative sizes can be followed).  ``moved_share`` is the
    share of vertices whose ratio left ``[1/1.1, 1.1]``.
    """

    sizing: str
    ratio_median: float
    ratio_p5: float
    ratio_p95: float
    moved_share: float
    moved_above: float = SIZE_MOVED
    # whether the moves were density-weighted (False: the field was not graded,
    # or sizing="uniform", and formula (5) ran as printed)
    weighted: bool = False

    def as_dict(self) -> dict[str, object]:
        """Return the ``size`` object of the ``--json`` report."""
        return asdict(self)


def size_report(
    before: tuple[FloatArray, IndexArray],
    after: tuple[FloatArray, IndexArray],
    target: FloatArray,
    sizing: str,
    weighted: bool = False,
) -> SizeReport:
    """Compare the sizes of ``after`` (points, tets) with ``target``.

    ``before`` is the input mesh, which fixes the scale of a user's field.
    """
    scale = 1.0
    if sizing == "field":
        scale = float(np.median(input_sizes(*before) / target))
    ratio = input_sizes(*after) / (target * scale)
    lo, med, hi = np.quantile(ratio, [0.05, 0.5, 0.95])
    moved = (ratio > 1.0 + SIZE_MOVED) | (ratio < 1.0 / (1.0 + SIZE_MOVED))
    return SizeReport(
        sizing=sizing,
        ratio_median=float(med),
        ratio_p5=float(lo),
        ratio_p95=float(hi),
        moved_share=float(np.count_nonzero(moved) / max(1, len(ratio))),
        weighted=weighted,
    )
