"""Element sizes: the sizing field a run keeps, and how far a mesh is from it.

Formula (5) is ODT with a uniform density, whose optimum is a mesh of uniform
size: on a graded mesh every cycle moves vertices out of the fine zones.  The
density-weighted ODT of :func:`odt.smooth_odt` keeps a grading instead.  It needs
a target size ``h`` per vertex, which this module estimates from the input
(:func:`input_sizes`) or takes from the user (:func:`check_sizes`), and turns
into one density per tet (:func:`tet_density`).

Choices, each measured (docs/method.md, "Sizes"):

* ``h`` of a vertex is the mean length of its edges, then smoothed by
  :data:`SMOOTH_ROUNDS` rounds of averaging ``log h`` over each vertex and its
  neighbours: an unoptimised mesh's sizes vary by tens of percent from vertex to
  vertex even where it is meant to be uniform, and a field that kept that noise
  would stop ODT from regularising it; a deliberate grading, which changes over
  many edges, is kept.
* The size travels with its vertex (no interpolation at a moved point): a tet's
  density comes from its own four vertices' sizes, so a flip or a move never
  looks a size up elsewhere.
* ``rho_T = h_T ** -SIZE_EXPONENT`` with ``h_T`` the mean size of the tet's
  vertices.  With the density attached to the elements, the energy
  ``sum rho_T |T| L_T`` is balanced between two neighbouring tets when
  ``rho h^5 / h^3`` is the same on both sides (moving a vertex trades volume
  between them), so ``rho ~ h^-2`` keeps the sizes ``h``.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np
import numpy.typing as npt

from ..errors import OdtError

FloatArray = npt.NDArray[np.float64]
IndexArray = npt.NDArray[np.int64]

# Rounds of neighbour averaging of log h (see the module docstring).
SMOOTH_ROUNDS = 3

# rho = h ** -SIZE_EXPONENT (see the module docstring).
SIZE_EXPONENT = 2.75

# A vertex "moved in size" when h_after / h_target leaves [1/(1+x), 1+x].
SIZE_MOVED = 0.10

SIZING_CHOICES = ("input", "uniform")


class SizeFieldError(OdtError, ValueError):
    """A size field does not fit the mesh (length, sign, finiteness)."""


def unique_edges(tets: IndexArray) -> IndexArray:
    """(k, 2) int64: every edge of ``tets`` once, lower index first."""
    t = np.asarray(tets, dtype=np.int64)
    a = t[:, [0, 0, 0, 1, 1, 2]].ravel()
    b = t[:, [1, 2, 3, 2, 3, 3]].ravel()
    lo, hi = np.minimum(a, b), np.maximum(a, b)
    n = int(hi.max()) + 1 if len(hi) else 1
    keys = np.unique(lo * n + hi)  # one int64 sort, far cheaper than axis=0
    return np.stack([keys // n, keys % n], axis=1)


def vertex_sizes(points: FloatArray, edges: IndexArray) -> FloatArray:
    """Mean length of each vertex's edges (``edges`` from :func:`unique_edges`)."""
    n = len(points)
    lengths = np.linalg.norm(points[edges[:, 1]] - points[edges[:, 0]], axis=1)
    total = np.bincount(edges.ravel(), weights=np.repeat(lengths, 2), minlength=n)
    count = np.bincount(edges.ravel(), minlength=n)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.asarray(total / count, dtype=np.float64)


def smooth_sizes(
    sizes: FloatArray, edges: IndexArray, rounds: int = SMOOTH_ROUNDS
) -> FloatArray:
    """Average ``log h`` over each vertex and its neighbours, ``rounds`` times.

    Geometric means keep a grading that is linear in ``log h`` (a constant
    ratio per edge) exactly in the interior, and damp vertex-to-vertex noise.
    """
    n = len(sizes)
    degree = np.bincount(edges.ravel(), minlength=n).astype(np.float64) + 1.0
    log_h = np.log(np.maximum(sizes, np.finfo(np.float64).tiny))
    for _ in range(rounds):
        total = log_h.copy()
        total += np.bincount(edges[:, 0], weights=log_h[edges[:, 1]], minlength=n)
        total += np.bincount(edges[:, 1], weights=log_h[edges[:, 0]], minlength=n)
        log_h = total / degree
    return np.asarray(np.exp(log_h), dtype=np.float64)


def input_sizes(
    points: FloatArray, tets: IndexArray, rounds: int = SMOOTH_ROUNDS
) -> FloatArray:
    """The sizing field of a mesh: smoothed mean edge length per vertex."""
    edges = unique_edges(tets)
    return smooth_sizes(vertex_sizes(points, edges), edges, rounds)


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

    ``ratio_*`` are quantiles of ``h_after / h_target`` (``h_after`` estimated on
    the output as :func:`input_sizes` does on the input); ``moved_share`` is the
    share of vertices whose ratio left ``[1/1.1, 1.1]``.
    """

    sizing: str
    ratio_median: float
    ratio_p5: float
    ratio_p95: float
    moved_share: float
    moved_above: float = SIZE_MOVED

    def as_dict(self) -> dict[str, object]:
        """Return the ``size`` object of the ``--json`` report."""
        return asdict(self)


def size_report(
    points: FloatArray, tets: IndexArray, target: FloatArray, sizing: str
) -> SizeReport:
    """Compare the sizes of (points, tets) with ``target`` (one per vertex)."""
    ratio = input_sizes(points, tets) / target
    lo, med, hi = np.quantile(ratio, [0.05, 0.5, 0.95])
    moved = (ratio > 1.0 + SIZE_MOVED) | (ratio < 1.0 / (1.0 + SIZE_MOVED))
    return SizeReport(
        sizing=sizing,
        ratio_median=float(med),
        ratio_p5=float(lo),
        ratio_p95=float(hi),
        moved_share=float(np.count_nonzero(moved) / max(1, len(ratio))),
    )
