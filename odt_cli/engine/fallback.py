"""Constrained fallback optimisation of a free vertex (paper section 4).

When the explicit ODT update (formula 5) of an interior vertex ``x_i`` would create
an inverted tet, the vertex is instead moved to the solution of

    min  E(x) = 1/4 * sum_j V_j(x) * sum_{k in T_j, k != i} ||x - x_k||^2   (eq. 7/8)
    s.t. V_j(x) > 0 for every tet T_j of the star of x_i,

where ``V_j(x)`` is the signed volume of star tet ``j`` with ``x_i`` replaced by
``x``.  Following eqs. (9)-(11) the constraints are written as
``g_j(x) = -1/4 * V_j(x) * sum_k ||x - x_k||^2 < 0`` and folded into the smooth
aggregate (log-sum-exp) L-infinity penalty

    psi(x) = E(x) + (alpha / q) * ln(1 + sum_j exp(q * g_j(x))).          (eq. 11)

Note that ``E = -sum_j g_j``, so ``psi`` and its gradient cost one pass over the
star.  The solution algorithm is the paper's (section 4.2): a chaos search (one
logistic map ``z <- 4 z (1 - z)`` per coordinate, mapped into the container =
the axis-aligned bounding box of the star's other vertices; samples violating a
volume constraint are skipped) yields up to ``starts`` feasible starting points,
each the best sample of its own logistic sequence by ``E``; the current position
``x_i`` is added as one more start.  Each start is refined by BFGS on ``psi``
(hand-written, analytic gradient, Armijo backtracking with safeguarded quadratic
interpolation).  The refined point with the lowest ``psi`` that is strictly
feasible (and, by default, does not raise ``E`` above its old value) wins;
failing any, the best such start; failing that, the vertex does not move.

Numerical design
----------------
*Normalised coordinates.*  Every star is solved in coordinates
``y = (x - c) / L`` where ``c`` is the mean of the star's other vertices (each
counted once per star tet) and ``L`` is the mean length of the edges of the
star's link faces (the faces opposite ``x_i``).  Neither depends on ``x_i``.
``alpha``, ``q`` and ``vol_eps`` are dimensionless, and the whole procedure
(container, chaos samples, penalty, stopping tests) is invariant under
translation and uniform scaling of the mesh: solving on ``s * points + t``
returns ``s * positions + t`` (up to rounding) and energies times ``s**5``.

*Structure of E.*  Because the signed star volumes sum to the constant
``|Omega_i|`` for any ``x`` (the link is a closed surface), eq. 7 is an
isotropic convex quadratic, ``E(x) = 5/4 |Omega_i| ||x - x_E||^2 + const`` with
``x_E = (x_5 + 4 C) / 5``, where ``x_5`` is the formula-(5) point and ``C`` the
volume centroid of the star (so eq. 7 is *not* minimised by formula 5 itself).
The constrained minimiser is the Euclidean projection of ``x_E`` onto the star's
kernel and lies on the kernel's boundary (a degenerate tet) whenever ``x_E`` is
outside the kernel.  BFGS starts from the exact inverse Hessian of ``E``,
``I / (5/2 |Omega_i|)``, so it needs a couple of iterations when the penalty is
inactive and typically 10-30 when a constraint is active.

*q is relative.*  ``g_j`` scales like a volume times a squared length and its
size depends on the tet shapes, so the kernel uses ``q_eff = q / g_ref`` with
``g_ref = 3/4 * (mean star tet volume) * L**2``, about ``|g_j|`` of an average
star tet.  Default ``q = 100``: an average tet has weight ``exp(-100)`` in the
aggregate, a tet at 5 % of ``g_ref`` only ``exp(-5)``, so the penalty does not
bias stars away from their boundary.  At an active constraint the minimiser of
``psi`` has ``sigmoid(q_eff g) ~ mu / alpha`` (``mu`` the KKT multiplier), i.e.
``g ~ -g_ref * ln(alpha / mu - 1) / q``: finite ``q`` leaves a deliberate
interior margin of a few percent of ``g_ref``, so the flattened tet keeps a
small positive volume instead of becoming exactly degenerate.  On random
Delaunay stars whose formula-(5) point is illegal this keeps the flattened tet
at a median ~4 % of the star's mean tet volume and reaches ~97 % (median) of the
energy decrease of the exact constrained optimum; where the unconstrained
optimum is inside the kernel it is hit to ~1e-5 L.  Larger ``q`` gives a
thinner margin (closer to the exact optimum, flatter tets) and a stiffer
problem (``q = 1000``: median margin ~0.4 %, 99.7 % of the decrease).

*Default alpha = 10 * N* (``N`` = number of star tets).  The exact-penalty
threshold ``alpha_0`` is the sum of the KKT multipliers.  With ``|grad E| = 5/2
|Omega_i| dist`` and ``|grad g_j| = 1/4 * sum_k ||x - x_k||^2 * |grad V_j|`` on
the boundary, near-unit faces give ``mu ~ 23 |Omega_i| dist <= 2.7 N dist``
(``dist`` = distance of ``x_E`` from the kernel in units of ``L``, usually
below 1; a regular tet has volume ``0.118 L**3``, real stars less).  The psi
minimiser is strictly feasible once ``alpha > 2 mu``, so ``10 N`` leaves a
safety factor of 2-4 even for perfect tets.  Should no refined point be
strictly feasible anyway, BFGS is rerun with ``alpha`` times 10 (at most twice).

*Strict feasibility* means ``V_j > vol_eps * L**3`` for every star tet
(``vol_eps = 1e-6`` by default).

*Energy guard.*  With ``require_decrease=True`` (default) a candidate is only
accepted if ``E`` does not exceed its value at the old position, so the
fallback never increases the ODT energy.  Because of the margin, a vertex that
already sits next to the constrained optimum (a sliver in its star) may then
stay where it is.

Every vertex of a batch is solved independently with all other points fixed
(the caller must pass an independent set if the results are applied together).
The core is the C++ kernel ``fallback_solve`` (``csrc/fallback.cpp``, BFGS and
the penalty in ``csrc/bfgs.cpp``) looping over the batch: serially for batches
below 256 vertices, split over :func:`core.threads` threads above.  The logistic
seeds are drawn here, from the caller's generator, so equal seeds give equal
results for any thread count.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from . import core

FloatArray = npt.NDArray[np.float64]
IndexArray = npt.NDArray[np.int64]
BoolArray = npt.NDArray[np.bool_]

__all__ = ["FallbackResult", "solve_fallback", "local_energy"]

#: Default ``q`` of eq. (11), relative to the star's ``g_ref`` (module docstring).
DEFAULT_Q = 100.0
#: Default ``alpha`` of eq. (11) is this factor times the number of star tets.
DEFAULT_ALPHA_PER_TET = 10.0
#: Default strict-feasibility threshold, in units of ``L**3``.
DEFAULT_VOL_EPS = 1e-6

# Batches at least this large are split over core.threads() threads (thread
# start-up and contention cost more than they save on small batches).
_PARALLEL_MIN_BATCH = 256

_core = core.load()


@dataclass(frozen=True)
class FallbackResult:
    """Outcome of :func:`solve_fallback` for a batch of ``p`` vertices.

    Attributes
    ----------
    positions : (p, 3) float64
        New position of each vertex; equal to the old position where
        ``success_mask`` is False.
    success_mask : (p,) bool
        True where a strictly feasible optimum was found and it differs from the
        old position.
    energy_before : (p,) float64
        Local energy ``E`` (eq. 7) at the old position (0 for an empty star, NaN
        when the star data are inconsistent (a listed tet without the vertex,
        indices out of range) or the link has no extent).
    energy_after : (p,) float64
        Local energy ``E`` at the returned position.
    """

    positions: FloatArray
    success_mask: BoolArray
    energy_before: FloatArray
    energy_after: FloatArray


# --------------------------------------------------------------------------- API


def _logistic_seeds(rng: np.random.Generator, shape: tuple[int, ...]) -> FloatArray:
    """Initial logistic-map values in (0, 1), away from 0, 1/4, 1/2, 3/4 and 1."""
    z = 0.02 + 0.96 * rng.random(shape)
    for bad in (0.25, 0.5, 0.75):
        near = np.abs(z - bad) < 0.01
        z[near] += 0.02
    return z


def solve_fallback(
    points: FloatArray,
    tets: IndexArray,
    star_indptr: IndexArray,
    star_indices: IndexArray,
    vertex_idx: IndexArray,
    *,
    starts: int = 5,
    chaos_iters: int = 40,
    bfgs_iters: int = 30,
    alpha: float | None = None,
    q: float | None = None,
    vol_eps: float = DEFAULT_VOL_EPS,
    require_decrease: bool = True,
    rng: np.random.Generator | int | None = None,
) -> FallbackResult:
    """Move each vertex to the constrained minimiser of its local ODT energy.

    Solves, independently for every vertex ``i`` of ``vertex_idx`` with all other
    points fixed, ``min E(x)`` (eq. 7) subject to positive volumes of the star
    tets, by chaos search followed by BFGS on the penalty function of eq. (11);
    see the module docstring for the method and the normalisation.

    Parameters
    ----------
    points : (n, 3) float64
        Vertex coordinates.
    tets : (m, 4) int64
        Positively oriented tets.
    star_indptr : (n + 1,) int64
        CSR row pointer of the vertex stars.
    star_indices : (nnz,) int64
        Tet indices; the star of ``v`` is
        ``star_indices[star_indptr[v]:star_indptr[v + 1]]``.
    vertex_idx : (p,) int64
        Vertices to move; interior (closed-star) vertices.
    starts : int, default 5
        Number of chaos sequences, each contributing at most one feasible start;
        the current position is an extra start when it is strictly feasible.
    chaos_iters : int, default 40
        Logistic-map samples per sequence.
    bfgs_iters : int, default 30
        Maximum BFGS iterations per start.
    alpha : float or None, default None
        Penalty factor of eq. (11), dimensionless (normalised coordinates), used for
        every vertex.  ``None`` means ``10 * N`` with ``N`` the vertex's star size.
    q : float or None, default None
        Aggregation parameter of eq. (11), relative to the star's ``g_ref`` (the
        kernel uses ``q / g_ref``); ``None`` means 100.  Larger values leave a
        thinner feasibility margin.
    vol_eps : float, default 1e-6
        A point is strictly feasible when every star volume exceeds
        ``vol_eps * L**3`` (``L`` the star's mean link edge length).
    require_decrease : bool, default True
        Accept only positions where ``E`` is not above its old value.
    rng : numpy.random.Generator or int or None
        Source of the logistic-map seeds (one draw of shape ``(p, starts, 3)``).
        Equal seeds give identical results.

    Returns
    -------
    FallbackResult
        New positions, success mask and energies before/after.

    Raises
    ------
    ValueError
        On arrays of the wrong shape, out-of-range vertex indices or bad options.
    """
    pts = np.ascontiguousarray(points, dtype=np.float64)
    tt = np.ascontiguousarray(tets, dtype=np.int64)
    indptr = np.ascontiguousarray(star_indptr, dtype=np.int64)
    indices = np.ascontiguousarray(star_indices, dtype=np.int64)
    vidx = np.ascontiguousarray(vertex_idx, dtype=np.int64).reshape(-1)
    if pts.ndim != 2 or pts.shape[1] != 3:
        raise ValueError(f"points must have shape (n, 3), got {pts.shape}")
    if tt.ndim != 2 or tt.shape[1] != 4:
        raise ValueError(f"tets must have shape (m, 4), got {tt.shape}")
    if indptr.shape != (len(pts) + 1,):
        raise ValueError(
            f"star_indptr must have shape ({len(pts) + 1},), got {indptr.shape}"
        )
    if len(vidx) and (vidx.min() < 0 or vidx.max() >= len(pts)):
        raise ValueError("vertex_idx contains indices outside [0, n)")
    if starts < 0 or chaos_iters < 0 or bfgs_iters < 0:
        raise ValueError("starts, chaos_iters and bfgs_iters must be non-negative")
    if alpha is not None and not alpha > 0:
        raise ValueError(f"alpha must be positive, got {alpha}")
    if q is not None and not q > 0:
        raise ValueError(f"q must be positive, got {q}")
    if not vol_eps >= 0:
        raise ValueError(f"vol_eps must be non-negative, got {vol_eps}")
    gen = rng if isinstance(rng, np.random.Generator) else np.random.default_rng(rng)
    p = len(vidx)
    z0 = _logistic_seeds(gen, (p, int(starts), 3))
    positions, ok, e0, e1 = _core.fallback_solve(
        pts,
        tt,
        indptr,
        indices,
        vidx,
        z0,
        int(chaos_iters),
        int(bfgs_iters),
        -1.0 if alpha is None else float(alpha),
        DEFAULT_ALPHA_PER_TET,
        DEFAULT_Q if q is None else float(q),
        float(vol_eps),
        bool(require_decrease),
        core.threads() if p >= _PARALLEL_MIN_BATCH else 1,
    )
    return FallbackResult(
        positions=positions, success_mask=ok, energy_before=e0, energy_after=e1
    )


def local_energy(
    points: FloatArray,
    tets: IndexArray,
    star_indptr: IndexArray,
    star_indices: IndexArray,
    vertex_idx: IndexArray,
    positions: FloatArray,
) -> FloatArray:
    """Return the local energy ``E`` of eq. (7) of each vertex at given positions.

    ``E(x) = 1/4 * sum_j V_j(x) * sum_{k in T_j, k != i} ||x - x_k||^2`` over the
    star of vertex ``i``, with ``V_j(x)`` the signed volume of star tet ``j`` with
    ``x_i`` replaced by ``x`` (all other points as in ``points``).

    Parameters
    ----------
    points : (n, 3) float64
    tets : (m, 4) int64
    star_indptr : (n + 1,) int64
    star_indices : (nnz,) int64
    vertex_idx : (p,) int64
    positions : (p, 3) float64
        Trial position of each vertex of ``vertex_idx``.

    Returns
    -------
    energy : (p,) float64
        ``0`` for a vertex with an empty star.
    """
    pts = np.asarray(points, dtype=np.float64)
    tt = np.asarray(tets, dtype=np.int64)
    indptr = np.asarray(star_indptr, dtype=np.int64)
    indices = np.asarray(star_indices, dtype=np.int64)
    vidx = np.asarray(vertex_idx, dtype=np.int64).reshape(-1)
    pos = np.asarray(positions, dtype=np.float64).reshape(-1, 3)
    if len(pos) != len(vidx):
        raise ValueError(f"positions must have shape ({len(vidx)}, 3), got {pos.shape}")
    counts = indptr[vidx + 1] - indptr[vidx]
    owner = np.repeat(np.arange(len(vidx)), counts)
    starts = np.repeat(indptr[vidx] - np.cumsum(counts) + counts, counts)
    tet_ids = indices[starts + np.arange(counts.sum())]
    corner = pts[tt[tet_ids]]  # (k, 4, 3)
    x = pos[owner]  # (k, 3)
    is_i = tt[tet_ids] == vidx[owner][:, None]
    corner = np.where(is_i[:, :, None], x[:, None, :], corner)
    e = corner[:, 1:] - corner[:, :1]
    vol = np.einsum("ki,ki->k", e[:, 0], np.cross(e[:, 1], e[:, 2])) / 6.0
    dist2 = np.sum((corner - x[:, None, :]) ** 2, axis=(1, 2))
    energy = np.bincount(owner, weights=0.25 * vol * dist2, minlength=len(vidx))
    return energy.astype(np.float64, copy=False)
