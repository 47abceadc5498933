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
The core is a ``numba`` kernel looping over the batch: serially for batches
below 256 vertices, with ``prange`` threads above.
"""

from __future__ import annotations

from dataclasses import dataclass

import numba
import numpy as np
import numpy.typing as npt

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

# For local vertex a of a positively oriented tet (p0, p1, p2, p3), the other
# three vertices (b, c, d) in an order with det(b - x, c - x, d - x) = 6 V(x).
_OPP = np.array([[1, 2, 3], [0, 3, 2], [3, 0, 1], [2, 1, 0]], dtype=np.int64)

_MAX_ROUNDS = 3  # alpha, 10 alpha, 100 alpha
# Batches at least this large use the multi-threaded kernel (thread start-up and
# contention cost more than they save on small batches).
_PARALLEL_MIN_BATCH = 256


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


# --------------------------------------------------------------------------- kernel


@numba.njit(cache=True, inline="always")
def _psi_grad(
    y0: float,
    y1: float,
    y2: float,
    nrm: FloatArray,
    cst: FloatArray,
    ssum: FloatArray,
    qsum: FloatArray,
    alpha: float,
    q: float,
    gbuf: FloatArray,
    dgbuf: FloatArray,
    grad: FloatArray,
) -> tuple[float, float]:
    """Return ``(psi, E)`` at ``y`` and write ``grad psi`` into ``grad``."""
    nt = nrm.shape[0]
    yy = y0 * y0 + y1 * y1 + y2 * y2
    energy = 0.0
    gmax = 0.0  # max(0, max_j q g_j): the ln(1 + ...) has an implicit exp(0) term
    for j in range(nt):
        n0 = nrm[j, 0]
        n1 = nrm[j, 1]
        n2 = nrm[j, 2]
        s0 = ssum[j, 0]
        s1 = ssum[j, 1]
        s2 = ssum[j, 2]
        v = n0 * y0 + n1 * y1 + n2 * y2 + cst[j]
        d = 3.0 * yy - 2.0 * (s0 * y0 + s1 * y1 + s2 * y2) + qsum[j]
        g = -0.25 * v * d
        energy -= g
        qg = q * g
        gbuf[j] = qg
        if qg > gmax:
            gmax = qg
        # grad g_j = -1/4 (d grad V + V grad d), grad d = 6 y - 2 S_j
        dgbuf[j, 0] = -0.25 * (n0 * d + v * (6.0 * y0 - 2.0 * s0))
        dgbuf[j, 1] = -0.25 * (n1 * d + v * (6.0 * y1 - 2.0 * s1))
        dgbuf[j, 2] = -0.25 * (n2 * d + v * (6.0 * y2 - 2.0 * s2))
    denom = np.exp(-gmax)
    for j in range(nt):
        w = np.exp(gbuf[j] - gmax)
        gbuf[j] = w
        denom += w
    lse = gmax + np.log(denom)
    scale = alpha / denom
    gr0 = 0.0
    gr1 = 0.0
    gr2 = 0.0
    for j in range(nt):
        c = scale * gbuf[j] - 1.0  # d psi / d g_j
        gr0 += c * dgbuf[j, 0]
        gr1 += c * dgbuf[j, 1]
        gr2 += c * dgbuf[j, 2]
    grad[0] = gr0
    grad[1] = gr1
    grad[2] = gr2
    return energy + alpha / q * lse, energy


@numba.njit(cache=True, inline="always")
def _energy_if_feasible(
    y0: float,
    y1: float,
    y2: float,
    nrm: FloatArray,
    cst: FloatArray,
    ssum: FloatArray,
    qsum: FloatArray,
    veps: float,
) -> float:
    """Return ``E`` at ``y``, or ``inf`` if some star volume is ``<= veps``."""
    nt = nrm.shape[0]
    for j in range(nt):
        if nrm[j, 0] * y0 + nrm[j, 1] * y1 + nrm[j, 2] * y2 + cst[j] <= veps:
            return np.inf
    yy = y0 * y0 + y1 * y1 + y2 * y2
    energy = 0.0
    for j in range(nt):
        v = nrm[j, 0] * y0 + nrm[j, 1] * y1 + nrm[j, 2] * y2 + cst[j]
        d = (
            3.0 * yy
            - 2.0 * (ssum[j, 0] * y0 + ssum[j, 1] * y1 + ssum[j, 2] * y2)
            + qsum[j]
        )
        energy += 0.25 * v * d
    return energy


@numba.njit(cache=True, inline="always")
def _min_volume(y: FloatArray, nrm: FloatArray, cst: FloatArray) -> float:
    vmin = np.inf
    for j in range(nrm.shape[0]):
        v = nrm[j, 0] * y[0] + nrm[j, 1] * y[1] + nrm[j, 2] * y[2] + cst[j]
        if v < vmin:
            vmin = v
    return vmin


@numba.njit(cache=True)
def _bfgs(
    y: FloatArray,
    h0: float,
    maxit: int,
    nrm: FloatArray,
    cst: FloatArray,
    ssum: FloatArray,
    qsum: FloatArray,
    alpha: float,
    q: float,
    gbuf: FloatArray,
    dgbuf: FloatArray,
) -> float:
    """Minimise ``psi`` from ``y`` (overwritten with the result); return ``psi``."""
    g = np.empty(3)
    gn = np.empty(3)
    hinv = np.zeros((3, 3))
    p = np.empty(3)
    hy = np.empty(3)
    inv_h0 = 1.0 / h0
    for a in range(3):
        hinv[a, a] = inv_h0
    f, _ = _psi_grad(y[0], y[1], y[2], nrm, cst, ssum, qsum, alpha, q, gbuf, dgbuf, g)
    gtol = 1e-10 * h0
    for _it in range(maxit):
        if max(abs(g[0]), abs(g[1]), abs(g[2])) <= gtol:
            break
        for a in range(3):
            p[a] = -(hinv[a, 0] * g[0] + hinv[a, 1] * g[1] + hinv[a, 2] * g[2])
        slope = p[0] * g[0] + p[1] * g[1] + p[2] * g[2]
        if not slope < 0.0:  # lost descent: restart from the scaled identity
            for a in range(3):
                for b in range(3):
                    hinv[a, b] = 0.0
                hinv[a, a] = inv_h0
                p[a] = -inv_h0 * g[a]
            slope = -inv_h0 * (g[0] * g[0] + g[1] * g[1] + g[2] * g[2])
        # Armijo backtracking with safeguarded quadratic interpolation.
        t = 1.0
        accepted = False
        fn = f
        for _ls in range(40):
            fn, _ = _psi_grad(
                y[0] + t * p[0],
                y[1] + t * p[1],
                y[2] + t * p[2],
                nrm,
                cst,
                ssum,
                qsum,
                alpha,
                q,
                gbuf,
                dgbuf,
                gn,
            )
            if fn <= f + 1e-4 * t * slope:
                accepted = True
                break
            if np.isfinite(fn):
                tq = -slope * t * t / (2.0 * (fn - f - slope * t))
                t = min(max(tq, 0.1 * t), 0.5 * t)
            else:
                t *= 0.1
        if not accepted:
            break
        s0 = t * p[0]
        s1 = t * p[1]
        s2 = t * p[2]
        y[0] += s0
        y[1] += s1
        y[2] += s2
        y0_ = gn[0] - g[0]
        y1_ = gn[1] - g[1]
        y2_ = gn[2] - g[2]
        g[0] = gn[0]
        g[1] = gn[1]
        g[2] = gn[2]
        fold = f
        f = fn
        snorm = max(abs(s0), abs(s1), abs(s2))
        sy = s0 * y0_ + s1 * y1_ + s2 * y2_
        if sy > 1e-12 * np.sqrt(
            (s0 * s0 + s1 * s1 + s2 * s2) * (y0_ * y0_ + y1_ * y1_ + y2_ * y2_)
        ):
            # H <- (I - r s y^T) H (I - r y s^T) + r s s^T, written with Hy.
            rho = 1.0 / sy
            for a in range(3):
                hy[a] = hinv[a, 0] * y0_ + hinv[a, 1] * y1_ + hinv[a, 2] * y2_
            yhy = y0_ * hy[0] + y1_ * hy[1] + y2_ * hy[2]
            sv = (s0, s1, s2)
            for a in range(3):
                for b in range(3):
                    hinv[a, b] += (
                        rho * rho * yhy * sv[a] * sv[b]
                        + rho * sv[a] * sv[b]
                        - rho * (hy[a] * sv[b] + sv[a] * hy[b])
                    )
        if snorm < 1e-13 or fold - f <= 1e-15 * abs(f):
            break
    return f


@numba.njit(cache=True)
def _solve_one(
    iv: int,
    points: FloatArray,
    tets: IndexArray,
    indptr: IndexArray,
    indices: IndexArray,
    vidx: IndexArray,
    z0: FloatArray,
    chaos_iters: int,
    bfgs_iters: int,
    alpha_in: float,
    alpha_per_tet: float,
    q: float,
    vol_eps: float,
    require_decrease: bool,
    out_pos: FloatArray,
    out_ok: BoolArray,
    out_e0: FloatArray,
    out_e1: FloatArray,
) -> None:
    """Solve vertex ``vidx[iv]``; write row ``iv`` of the outputs."""
    nstarts = z0.shape[1]
    v = vidx[iv]
    x_old = points[v]
    out_pos[iv, 0] = x_old[0]
    out_pos[iv, 1] = x_old[1]
    out_pos[iv, 2] = x_old[2]
    out_ok[iv] = False
    out_e0[iv] = np.nan
    out_e1[iv] = np.nan
    lo = indptr[v]
    nt = indptr[v + 1] - lo
    if lo < 0 or lo + nt > indices.shape[0]:
        return  # inconsistent CSR data: energies stay NaN
    if nt <= 0:
        out_e0[iv] = 0.0  # empty star: E is an empty sum; nothing to optimise
        out_e1[iv] = 0.0
        return
    # ---- star setup: link triangles in original coordinates
    tri = np.empty((nt, 3, 3))
    c0 = 0.0
    c1 = 0.0
    c2 = 0.0
    valid = True
    for j in range(nt):
        t = indices[lo + j]
        if t < 0 or t >= tets.shape[0]:
            valid = False
            break
        a = -1
        for k in range(4):
            w = tets[t, k]
            if w == v:
                a = k
            if w < 0 or w >= points.shape[0]:
                a = -2
                break
        if a < 0:
            valid = False
            break
        for r in range(3):
            w = tets[t, _OPP[a, r]]
            for d in range(3):
                tri[j, r, d] = points[w, d]
            c0 += points[w, 0]
            c1 += points[w, 1]
            c2 += points[w, 2]
    if not valid:
        return
    c0 /= 3.0 * nt
    c1 /= 3.0 * nt
    c2 /= 3.0 * nt
    elen = 0.0
    for j in range(nt):
        for r in range(3):
            r2 = (r + 1) % 3
            dx = tri[j, r, 0] - tri[j, r2, 0]
            dy = tri[j, r, 1] - tri[j, r2, 1]
            dz = tri[j, r, 2] - tri[j, r2, 2]
            elen += np.sqrt(dx * dx + dy * dy + dz * dz)
    L = elen / (3.0 * nt)
    if not (L > 0.0 and np.isfinite(L)):
        return
    inv_l = 1.0 / L
    # ---- per-tet affine data in normalised coordinates
    nrm = np.empty((nt, 3))
    cst = np.empty(nt)
    ssum = np.empty((nt, 3))
    qsum = np.empty(nt)
    bmin = np.full(3, np.inf)
    bmax = np.full(3, -np.inf)
    omega = 0.0
    for j in range(nt):
        b0 = (tri[j, 0, 0] - c0) * inv_l
        b1 = (tri[j, 0, 1] - c1) * inv_l
        b2 = (tri[j, 0, 2] - c2) * inv_l
        u0 = (tri[j, 1, 0] - c0) * inv_l
        u1 = (tri[j, 1, 1] - c1) * inv_l
        u2 = (tri[j, 1, 2] - c2) * inv_l
        w0 = (tri[j, 2, 0] - c0) * inv_l
        w1 = (tri[j, 2, 1] - c1) * inv_l
        w2 = (tri[j, 2, 2] - c2) * inv_l
        e1x = u0 - b0
        e1y = u1 - b1
        e1z = u2 - b2
        e2x = w0 - b0
        e2y = w1 - b1
        e2z = w2 - b2
        # V(x) = -((c - b) x (d - b)) . (x - b) / 6
        nx = -(e1y * e2z - e1z * e2y) / 6.0
        ny = -(e1z * e2x - e1x * e2z) / 6.0
        nz = -(e1x * e2y - e1y * e2x) / 6.0
        nrm[j, 0] = nx
        nrm[j, 1] = ny
        nrm[j, 2] = nz
        cst[j] = -(nx * b0 + ny * b1 + nz * b2)
        ssum[j, 0] = b0 + u0 + w0
        ssum[j, 1] = b1 + u1 + w1
        ssum[j, 2] = b2 + u2 + w2
        qs = b0 * b0 + b1 * b1 + b2 * b2 + u0 * u0 + u1 * u1 + u2 * u2
        qs += w0 * w0 + w1 * w1 + w2 * w2
        bmin[0] = min(bmin[0], b0, u0, w0)
        bmin[1] = min(bmin[1], b1, u1, w1)
        bmin[2] = min(bmin[2], b2, u2, w2)
        bmax[0] = max(bmax[0], b0, u0, w0)
        bmax[1] = max(bmax[1], b1, u1, w1)
        bmax[2] = max(bmax[2], b2, u2, w2)
        qsum[j] = qs
        omega += cst[j]  # sum_j V_j(x) evaluated at x = 0 (constant for closed links)
    l5 = L * L * L * L * L
    gbuf = np.empty(nt)
    dgbuf = np.empty((nt, 3))
    gscr = np.empty(3)
    yold = np.empty(3)
    yold[0] = (x_old[0] - c0) * inv_l
    yold[1] = (x_old[1] - c1) * inv_l
    yold[2] = (x_old[2] - c2) * inv_l
    _, e_old = _psi_grad(
        yold[0], yold[1], yold[2], nrm, cst, ssum, qsum, 0.0, 1.0, gbuf, dgbuf, gscr
    )
    out_e0[iv] = e_old * l5
    out_e1[iv] = e_old * l5
    if not omega > 0.0:  # not a valid closed star: leave the vertex alone
        return
    h0 = 2.5 * omega  # exact Hessian of E: 5/2 |Omega| I
    # q is relative to g_ref = 3/4 * (mean star tet volume) * L^2, the size of
    # |g_j| for a tet of average volume whose vertices are ~L from x.
    qeff = q / (0.75 * omega / nt)
    alpha0 = alpha_in if alpha_in > 0.0 else alpha_per_tet * nt

    # ---- starts: chaos search (one logistic sequence per start and axis) + x_i
    starts = np.empty((nstarts + 1, 3))
    nst = 0
    for s in range(nstarts):
        z_0 = z0[iv, s, 0]
        z_1 = z0[iv, s, 1]
        z_2 = z0[iv, s, 2]
        best = np.inf
        bx0 = 0.0
        bx1 = 0.0
        bx2 = 0.0
        for _k in range(chaos_iters):
            z_0 = 4.0 * z_0 * (1.0 - z_0)
            z_1 = 4.0 * z_1 * (1.0 - z_1)
            z_2 = 4.0 * z_2 * (1.0 - z_2)
            px = bmin[0] + z_0 * (bmax[0] - bmin[0])
            py = bmin[1] + z_1 * (bmax[1] - bmin[1])
            pz = bmin[2] + z_2 * (bmax[2] - bmin[2])
            e = _energy_if_feasible(px, py, pz, nrm, cst, ssum, qsum, vol_eps)
            if e < best:
                best = e
                bx0 = px
                bx1 = py
                bx2 = pz
        if best < np.inf:
            starts[nst, 0] = bx0
            starts[nst, 1] = bx1
            starts[nst, 2] = bx2
            nst += 1
    if _min_volume(yold, nrm, cst) > vol_eps:
        starts[nst, 0] = yold[0]
        starts[nst, 1] = yold[1]
        starts[nst, 2] = yold[2]
        nst += 1
    if nst == 0:
        return

    # ---- BFGS on psi from every start; best strictly feasible psi wins
    e_cap = e_old + 1e-12 * abs(e_old) if require_decrease else np.inf
    ybest = np.empty(3)
    ytry = np.empty(3)
    found = False
    alpha = alpha0
    for _round in range(_MAX_ROUNDS):
        fbest = np.inf
        any_feasible = False
        for s in range(nst):
            ytry[0] = starts[s, 0]
            ytry[1] = starts[s, 1]
            ytry[2] = starts[s, 2]
            f = _bfgs(
                ytry, h0, bfgs_iters, nrm, cst, ssum, qsum, alpha, qeff, gbuf, dgbuf
            )
            if _min_volume(ytry, nrm, cst) > vol_eps:
                any_feasible = True
                if f < fbest:
                    _, e = _psi_grad(
                        ytry[0],
                        ytry[1],
                        ytry[2],
                        nrm,
                        cst,
                        ssum,
                        qsum,
                        alpha,
                        qeff,
                        gbuf,
                        dgbuf,
                        gscr,
                    )
                    if e <= e_cap:
                        fbest = f
                        ybest[0] = ytry[0]
                        ybest[1] = ytry[1]
                        ybest[2] = ytry[2]
                        found = True
        if found or any_feasible:
            break
        # No refined point is feasible: alpha is below the exact-penalty threshold.
        alpha *= 10.0
    if not found:  # best start (all starts are strictly feasible)
        fbest = np.inf
        for s in range(nst):
            f, e = _psi_grad(
                starts[s, 0],
                starts[s, 1],
                starts[s, 2],
                nrm,
                cst,
                ssum,
                qsum,
                alpha0,
                qeff,
                gbuf,
                dgbuf,
                gscr,
            )
            if f < fbest and e <= e_cap:
                fbest = f
                ybest[0] = starts[s, 0]
                ybest[1] = starts[s, 1]
                ybest[2] = starts[s, 2]
                found = True
    if not found:
        return
    if ybest[0] == yold[0] and ybest[1] == yold[1] and ybest[2] == yold[2]:
        return  # the old position won (compared before rounding back)
    xn0 = c0 + L * ybest[0]
    xn1 = c1 + L * ybest[1]
    xn2 = c2 + L * ybest[2]
    if xn0 == x_old[0] and xn1 == x_old[1] and xn2 == x_old[2]:
        return
    _, e_new = _psi_grad(
        ybest[0],
        ybest[1],
        ybest[2],
        nrm,
        cst,
        ssum,
        qsum,
        alpha0,
        qeff,
        gbuf,
        dgbuf,
        gscr,
    )
    out_pos[iv, 0] = xn0
    out_pos[iv, 1] = xn1
    out_pos[iv, 2] = xn2
    out_ok[iv] = True
    out_e1[iv] = e_new * l5


@numba.njit(cache=True)
def _solve_batch_serial(
    points: FloatArray,
    tets: IndexArray,
    indptr: IndexArray,
    indices: IndexArray,
    vidx: IndexArray,
    z0: FloatArray,
    chaos_iters: int,
    bfgs_iters: int,
    alpha_in: float,
    alpha_per_tet: float,
    q: float,
    vol_eps: float,
    require_decrease: bool,
    out_pos: FloatArray,
    out_ok: BoolArray,
    out_e0: FloatArray,
    out_e1: FloatArray,
) -> None:
    for iv in range(vidx.shape[0]):
        _solve_one(
            iv,
            points,
            tets,
            indptr,
            indices,
            vidx,
            z0,
            chaos_iters,
            bfgs_iters,
            alpha_in,
            alpha_per_tet,
            q,
            vol_eps,
            require_decrease,
            out_pos,
            out_ok,
            out_e0,
            out_e1,
        )


@numba.njit(cache=True, parallel=True)
def _solve_batch_parallel(
    points: FloatArray,
    tets: IndexArray,
    indptr: IndexArray,
    indices: IndexArray,
    vidx: IndexArray,
    z0: FloatArray,
    chaos_iters: int,
    bfgs_iters: int,
    alpha_in: float,
    alpha_per_tet: float,
    q: float,
    vol_eps: float,
    require_decrease: bool,
    out_pos: FloatArray,
    out_ok: BoolArray,
    out_e0: FloatArray,
    out_e1: FloatArray,
) -> None:
    for iv in numba.prange(vidx.shape[0]):
        _solve_one(
            iv,
            points,
            tets,
            indptr,
            indices,
            vidx,
            z0,
            chaos_iters,
            bfgs_iters,
            alpha_in,
            alpha_per_tet,
            q,
            vol_eps,
            require_decrease,
            out_pos,
            out_ok,
            out_e0,
            out_e1,
        )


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
    positions = np.empty((p, 3))
    ok = np.zeros(p, dtype=np.bool_)
    e0 = np.empty(p)
    e1 = np.empty(p)
    if p:
        kernel = (
            _solve_batch_parallel if p >= _PARALLEL_MIN_BATCH else _solve_batch_serial
        )
        kernel(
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
            positions,
            ok,
            e0,
            e1,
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
