"""Optimisation-based smoothing of the vertices of the worst tets.

Beyond the paper: ODT smoothing raises the mean quality but ignores the worst
element, so the vertices of the worst tets are moved to *maximise the minimum
quality of their star*, a non-smooth problem.  Each step takes the tets of the
star whose quality is within ``active_gap`` of the worst (the active set), finds
the steepest ascent direction of their minimum (the min-norm point of the convex
hull of their gradients, Gilbert's algorithm; Freitag & Ollivier-Gooch 1997),
and line-searches along it, accepting only a strict gain of the star's minimum.
Qualities are signed (negative when inverted), so every accepted move keeps the
star valid.  Gradients are central differences of one tet's quality, cheap in a
compiled kernel.

References
----------
Freitag, L. A., Ollivier-Gooch, C. (1997). Tetrahedral mesh improvement using
swapping and smoothing. IJNME 40, 3979-4002.
"""

from __future__ import annotations

from dataclasses import dataclass

import numba
import numpy as np
import numpy.typing as npt

from .kernels import (
    METRIC_IDS,
    corner_min_sine,
    corner_quality,
    corner_radius_ratio,
    corner_volume6,
    largest_star,
    others_of,
    rho_and_gradient,
)
from .topology import color_class_arrays, vertex_tets

FloatArray = npt.NDArray[np.float64]
IndexArray = npt.NDArray[np.int64]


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


@numba.njit(cache=True, inline="always")
def _within_cap(
    anchor: np.ndarray, cap: np.ndarray, v: int, x: np.ndarray
) -> bool:  # pragma: no cover - compiled
    """Whether ``x`` lies within ``cap[v]`` of ``anchor[v]``."""
    if cap[v] == np.inf:
        return True
    d = (
        (x[0] - anchor[v, 0]) ** 2
        + (x[1] - anchor[v, 1]) ** 2
        + (x[2] - anchor[v, 2]) ** 2
    )
    return d <= cap[v] * cap[v]


@dataclass(frozen=True)
class OptimizeResult:
    """New coordinates and how many vertices moved."""

    points: FloatArray
    moved: int


@numba.njit(cache=True, inline="always")
def _project(
    mode: int, d: np.ndarray, x: float, y: float, z: float
) -> tuple[float, float, float]:  # pragma: no cover - compiled
    """Project a step on what a vertex may do: 0 any, 1 and 3 the plane of normal
    d, 2 the line d."""
    if mode == 1 or mode == 3:
        s = x * d[0] + y * d[1] + z * d[2]
        return x - s * d[0], y - s * d[1], z - s * d[2]
    if mode == 2:
        s = x * d[0] + y * d[1] + z * d[2]
        return s * d[0], s * d[1], s * d[2]
    return x, y, z


@numba.njit(cache=True, inline="always")
def _star_scale(
    points: np.ndarray,
    tets: np.ndarray,
    indices: np.ndarray,
    start: int,
    stop: int,
    v: int,
) -> float:  # pragma: no cover - compiled
    """Length scale of a star: the mean distance from ``v`` to the other corners."""
    total = 0.0
    count = 0
    for j in range(start, stop):
        t = indices[j]
        for k in range(4):
            w = tets[t, k]
            if w != v:
                total += np.sqrt(
                    (points[w, 0] - points[v, 0]) ** 2
                    + (points[w, 1] - points[v, 1]) ** 2
                    + (points[w, 2] - points[v, 2]) ** 2
                )
                count += 1
    return total / count


@numba.njit(cache=True, inline="always")
def _tet_quality_at(
    points: np.ndarray, tets: np.ndarray, t: int, v: int, x: np.ndarray, metric: int
) -> float:  # pragma: no cover - compiled
    a, b, c, d = tets[t, 0], tets[t, 1], tets[t, 2], tets[t, 3]
    p0 = x if a == v else points[a]
    p1 = x if b == v else points[b]
    p2 = x if c == v else points[c]
    p3 = x if d == v else points[d]
    return corner_quality(metric, p0, p1, p2, p3)


@numba.njit(cache=True)
def _star_min(
    points: np.ndarray,
    tets: np.ndarray,
    indices: np.ndarray,
    start: int,
    stop: int,
    v: int,
    x: np.ndarray,
    metric: int,
    qual: np.ndarray,
) -> float:  # pragma: no cover - compiled
    worst = np.inf
    for j in range(start, stop):
        q = _tet_quality_at(points, tets, indices[j], v, x, metric)
        qual[j - start] = q
        if q < worst:
            worst = q
    return worst


@numba.njit(cache=True)
def _optimize_vertex(
    points: np.ndarray,
    tets: np.ndarray,
    indptr: np.ndarray,
    indices: np.ndarray,
    v: int,
    metric: int,
    max_steps: int,
    active_gap: float,
    guard: int,
    guard_floor: float,
    slide_mode: np.ndarray,
    slide_dir: np.ndarray,
    slide_anchor: np.ndarray,
    slide_cap: np.ndarray,
    qual: np.ndarray,
    grads: np.ndarray,
) -> bool:  # pragma: no cover - compiled
    """Raise the minimum quality of ``v``'s star; ``qual``, ``grads`` are scratch
    of at least the star's size.  With ``guard >= 0`` a step is taken only if the
    star's minimum of that metric stays at least ``min(its old value,
    guard_floor)``.  Returns whether ``v`` moved."""
    x = np.empty(3)
    xt = np.empty(3)
    g = np.empty(3)
    start, stop = indptr[v], indptr[v + 1]
    if stop == start:
        return False
    x[:] = points[v]
    scale = _star_scale(points, tets, indices, start, stop, v)
    fd = 1e-6 * scale
    step = 0.05 * scale
    q0 = _star_min(points, tets, indices, start, stop, v, x, metric, qual)
    if q0 <= 0.0:
        return False  # an inverted or flat star is not ours to repair here
    guard_limit = -np.inf
    if guard >= 0:
        guard_limit = min(
            _star_min(points, tets, indices, start, stop, v, x, guard, grads[:, 0]),
            guard_floor,
        )
    improved_any = False
    for _ in range(max_steps):
        # gradients of the active tets (within active_gap of the worst)
        n_act = 0
        for j in range(start, stop):
            if qual[j - start] <= q0 + active_gap:
                t = indices[j]
                if metric == 0:
                    # the radius ratio's analytic gradient (one pass, not six)
                    k = 0
                    while tets[t, k] != v:
                        k += 1
                    a, b, c = others_of(tets, t, k)
                    rho_and_gradient(x, points[a], points[b], points[c], g)
                    grads[n_act, 0], grads[n_act, 1], grads[n_act, 2] = g[0], g[1], g[2]
                else:
                    for c in range(3):
                        xt[:] = x
                        xt[c] = x[c] + fd
                        qp = _tet_quality_at(points, tets, t, v, xt, metric)
                        xt[c] = x[c] - fd
                        qm = _tet_quality_at(points, tets, t, v, xt, metric)
                        grads[n_act, c] = (qp - qm) / (2.0 * fd)
                grads[n_act, 0], grads[n_act, 1], grads[n_act, 2] = _project(
                    slide_mode[v],
                    slide_dir[v],
                    grads[n_act, 0],
                    grads[n_act, 1],
                    grads[n_act, 2],
                )
                n_act += 1
        # min-norm point of the convex hull of the gradients (Gilbert)
        z0, z1, z2 = grads[0, 0], grads[0, 1], grads[0, 2]
        for _it in range(50):
            best_j = 0
            best_dot = np.inf
            for j in range(n_act):
                dot = z0 * grads[j, 0] + z1 * grads[j, 1] + z2 * grads[j, 2]
                if dot < best_dot:
                    best_dot, best_j = dot, j
            zz = z0 * z0 + z1 * z1 + z2 * z2
            if zz - best_dot <= 1e-12 * zz:
                break
            d0 = grads[best_j, 0] - z0
            d1 = grads[best_j, 1] - z1
            d2 = grads[best_j, 2] - z2
            dd = d0 * d0 + d1 * d1 + d2 * d2
            if dd <= 0.0:
                break
            lam = min(max((zz - best_dot) / dd, 0.0), 1.0)
            z0, z1, z2 = z0 + lam * d0, z1 + lam * d1, z2 + lam * d2
        norm = np.sqrt(z0 * z0 + z1 * z1 + z2 * z2)
        if norm * scale < 1e-9:
            break  # stationary: no direction raises every active tet
        z0, z1, z2 = z0 / norm, z1 / norm, z2 / norm
        # backtracking line search on the star's minimum
        accepted = False
        trial = step
        while trial > 1e-5 * scale:
            xt[0] = x[0] + trial * z0
            xt[1] = x[1] + trial * z1
            xt[2] = x[2] + trial * z2
            qn = _star_min(points, tets, indices, start, stop, v, xt, metric, qual)
            if (
                qn > q0 + 1e-12
                and _within_cap(slide_anchor, slide_cap, v, xt)
                and (
                    guard < 0
                    or _star_min(
                        points, tets, indices, start, stop, v, xt, guard, grads[:, 0]
                    )
                    >= guard_limit
                )
            ):
                x[:] = xt
                q0 = qn
                accepted = True
                break
            trial *= 0.5
        if not accepted:
            break
        improved_any = True
        step = min(2.0 * trial, 0.2 * scale)
        # qual must hold the accepted position's values for the next active set
        q0 = _star_min(points, tets, indices, start, stop, v, x, metric, qual)
    if improved_any:
        points[v, 0], points[v, 1], points[v, 2] = x[0], x[1], x[2]
    return improved_any


@numba.njit(cache=True, parallel=True)
def _optimize_kernel(
    points: np.ndarray,
    tets: np.ndarray,
    indptr: np.ndarray,
    indices: np.ndarray,
    class_ptr: np.ndarray,
    class_idx: np.ndarray,
    metric: int,
    max_steps: int,
    active_gap: float,
    guard: int,
    guard_floor: float,
    slide_mode: np.ndarray,
    slide_dir: np.ndarray,
    slide_anchor: np.ndarray,
    slide_cap: np.ndarray,
) -> int:  # pragma: no cover - compiled
    """Optimise colour class after colour class; within a class no two vertices
    share a tet, so they move in parallel without seeing each other."""
    max_star = largest_star(indptr, class_idx)
    moved = np.zeros(len(class_idx), dtype=np.bool_)
    for c in range(len(class_ptr) - 1):
        for i in numba.prange(class_ptr[c], class_ptr[c + 1]):
            qual = np.empty(max_star)
            grads = np.empty((max_star, 3))
            moved[i] = _optimize_vertex(
                points,
                tets,
                indptr,
                indices,
                class_idx[i],
                metric,
                max_steps,
                active_gap,
                guard,
                guard_floor,
                slide_mode,
                slide_dir,
                slide_anchor,
                slide_cap,
                qual,
                grads,
            )
    return int(moved.sum())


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
) -> OptimizeResult:
    """Move each listed vertex to raise the minimum quality of its star.

    Vertices are visited in colour classes (no two members of a class share a
    tet; greedy in the given order, so the first vertices come first), a class
    at a time, its members in parallel; each move strictly raises its star's
    minimum quality, so no tet inverts and the mesh's minimum never drops.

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

    Returns
    -------
    OptimizeResult
    """
    for name in (metric, guard or metric):
        if name not in METRIC_IDS:
            raise ValueError(
                f"metric must be one of {sorted(METRIC_IDS)}, got {name!r}"
            )
    pts = np.array(points, dtype=np.float64)
    if len(vertex_idx) == 0:
        return OptimizeResult(pts, 0)
    tets64 = np.ascontiguousarray(tets, dtype=np.int64)
    indptr, indices = vertex_tets(tets64, len(pts))
    class_ptr, class_idx = color_class_arrays(
        tets64, len(pts), vertex_idx, (indptr, indices)
    )
    moved = _optimize_kernel(
        pts,
        tets64,
        indptr,
        indices,
        class_ptr,
        class_idx,
        METRIC_IDS[metric],
        max_steps,
        active_gap,
        -1 if guard is None else METRIC_IDS[guard],
        float(guard_floor),
        *_slide_arrays(slide, len(pts)),
    )
    return OptimizeResult(pts, int(moved))


@numba.njit(cache=True)
def _star_sum(
    points: np.ndarray,
    tets: np.ndarray,
    indices: np.ndarray,
    start: int,
    stop: int,
    v: int,
    x: np.ndarray,
    metric: int,
    guard: int,
    with_guard: bool,
) -> tuple[float, float, float]:  # pragma: no cover - compiled
    """Total and minimum of ``metric`` over the star, and minimum of ``guard``."""
    total = 0.0
    worst = np.inf
    worst_guard = np.inf
    for j in range(start, stop):
        t = indices[j]
        q = _tet_quality_at(points, tets, t, v, x, metric)
        total += q
        if q < worst:
            worst = q
        if with_guard:
            qg = _tet_quality_at(points, tets, t, v, x, guard)
            if qg < worst_guard:
                worst_guard = qg
    return total, worst, worst_guard


@numba.njit(cache=True)
def _mean_kernel(
    points: np.ndarray,
    tets: np.ndarray,
    indptr: np.ndarray,
    indices: np.ndarray,
    vertex_idx: np.ndarray,
    metric: int,
    max_steps: int,
    floor: float,
    guard: int,
    guard_floor: float,
    slide_mode: np.ndarray,
    slide_dir: np.ndarray,
    slide_anchor: np.ndarray,
    slide_cap: np.ndarray,
) -> int:  # pragma: no cover - compiled
    """Gradient ascent of the star's total quality under two floors.

    A step is taken only if the star's minimum of ``metric`` stays at least
    ``min(its old value, floor)`` and its minimum of ``guard`` at least
    ``min(its old value, guard_floor)``.
    """
    moved = 0
    x = np.empty(3)
    xt = np.empty(3)
    g = np.empty(3)
    for v in vertex_idx:
        start, stop = indptr[v], indptr[v + 1]
        if stop == start:
            continue
        x[:] = points[v]
        scale = _star_scale(points, tets, indices, start, stop, v)
        fd = 1e-6 * scale
        s0, w0, g0 = _star_sum(
            points, tets, indices, start, stop, v, x, metric, guard, True
        )
        if w0 <= 0.0:
            continue
        limit = min(w0, floor)
        guard_limit = min(g0, guard_floor)
        step = 0.05 * scale
        improved = False
        for _ in range(max_steps):
            for c in range(3):
                xt[:] = x
                xt[c] = x[c] + fd
                sp, _w, _g = _star_sum(
                    points, tets, indices, start, stop, v, xt, metric, guard, False
                )
                g[c] = (sp - s0) / fd
            g[0], g[1], g[2] = _project(slide_mode[v], slide_dir[v], g[0], g[1], g[2])
            norm = np.sqrt(g[0] ** 2 + g[1] ** 2 + g[2] ** 2)
            if norm * scale < 1e-9:
                break
            trial = step
            accepted = False
            while trial > 1e-4 * scale:
                for c in range(3):
                    xt[c] = x[c] + trial * g[c] / norm
                sn, wn, gn = _star_sum(
                    points, tets, indices, start, stop, v, xt, metric, guard, True
                )
                if (
                    sn > s0 + 1e-12
                    and wn >= limit
                    and gn >= guard_limit
                    and _within_cap(slide_anchor, slide_cap, v, xt)
                ):
                    x[:] = xt
                    s0 = sn
                    accepted = True
                    break
                trial *= 0.5
            if not accepted:
                break
            improved = True
            step = min(2.0 * trial, 0.2 * scale)
        if improved:
            points[v, 0], points[v, 1], points[v, 2] = x[0], x[1], x[2]
            moved += 1
    return moved


@numba.njit(cache=True)
def _polish_vertex(
    points: np.ndarray,
    tets: np.ndarray,
    indptr: np.ndarray,
    indices: np.ndarray,
    v: int,
    max_steps: int,
    floor: float,
    guard_floor: float,
    slide_mode: np.ndarray,
    slide_dir: np.ndarray,
    slide_anchor: np.ndarray,
    slide_cap: np.ndarray,
    link: np.ndarray,
) -> bool:  # pragma: no cover - compiled
    """One vertex of the polish: the radius-ratio case of ``_mean_kernel``, with
    the analytic gradient of :func:`rho_and_gradient` (one pass per step instead of
    three), the dihedral-sine guard evaluated only for a step that passes the rest.
    ``link`` is scratch of at least the star's size."""
    x = np.empty(3)
    xt = np.empty(3)
    g = np.empty(3)
    gt = np.empty(3)
    start, stop = indptr[v], indptr[v + 1]
    n = stop - start
    if n == 0:
        return False
    scale = 0.0
    for j in range(n):
        t = indices[start + j]
        k = 0
        while tets[t, k] != v:
            k += 1
        a, b, c = others_of(tets, t, k)
        link[j, 0], link[j, 1], link[j, 2] = a, b, c
        for w in (a, b, c):
            scale += np.sqrt(
                (points[w, 0] - points[v, 0]) ** 2
                + (points[w, 1] - points[v, 1]) ** 2
                + (points[w, 2] - points[v, 2]) ** 2
            )
    scale /= 3 * n
    x[:] = points[v]
    total = 0.0
    worst = np.inf
    worst_guard = np.inf
    g[:] = 0.0
    for j in range(n):
        pa, pb, pc = points[link[j, 0]], points[link[j, 1]], points[link[j, 2]]
        q = rho_and_gradient(x, pa, pb, pc, gt)
        total += q
        worst = min(worst, q)
        g += gt
        worst_guard = min(worst_guard, corner_min_sine(x, pa, pb, pc))
    if worst <= 0.0:
        return False
    limit = min(worst, floor)
    guard_limit = min(worst_guard, guard_floor)
    step = 0.05 * scale
    improved = False
    for _ in range(max_steps):
        g[0], g[1], g[2] = _project(slide_mode[v], slide_dir[v], g[0], g[1], g[2])
        norm = np.sqrt(g[0] ** 2 + g[1] ** 2 + g[2] ** 2)
        if norm * scale < 1e-9:
            break
        trial = step
        accepted = False
        while trial > 1e-4 * scale:
            for c in range(3):
                xt[c] = x[c] + trial * g[c] / norm
            new_total = 0.0
            new_worst = np.inf
            for j in range(n):
                q = corner_radius_ratio(
                    xt, points[link[j, 0]], points[link[j, 1]], points[link[j, 2]]
                )
                if (
                    corner_volume6(
                        xt,
                        points[link[j, 0]],
                        points[link[j, 1]],
                        points[link[j, 2]],
                    )
                    <= 0.0
                ):
                    q = -1.0
                new_total += q
                new_worst = min(new_worst, q)
            ok = (
                new_total > total + 1e-12
                and new_worst >= limit
                and _within_cap(slide_anchor, slide_cap, v, xt)
            )
            if ok:
                for j in range(n):
                    sn = corner_min_sine(
                        xt,
                        points[link[j, 0]],
                        points[link[j, 1]],
                        points[link[j, 2]],
                    )
                    if sn < guard_limit:
                        ok = False
                        break
            if ok:
                x[:] = xt
                accepted = True
                break
            trial *= 0.5
        if not accepted:
            break
        improved = True
        step = min(2.0 * trial, 0.2 * scale)
        total = 0.0
        g[:] = 0.0
        for j in range(n):
            total += rho_and_gradient(
                x, points[link[j, 0]], points[link[j, 1]], points[link[j, 2]], gt
            )
            g += gt
    if improved:
        points[v, 0], points[v, 1], points[v, 2] = x[0], x[1], x[2]
    return improved


@numba.njit(cache=True, parallel=True)
def _polish_rho_kernel(
    points: np.ndarray,
    tets: np.ndarray,
    indptr: np.ndarray,
    indices: np.ndarray,
    class_ptr: np.ndarray,
    class_idx: np.ndarray,
    max_steps: int,
    floor: float,
    guard_floor: float,
    slide_mode: np.ndarray,
    slide_dir: np.ndarray,
    slide_anchor: np.ndarray,
    slide_cap: np.ndarray,
) -> int:  # pragma: no cover - compiled
    """Polish colour class after colour class; within a class no two vertices share
    a tet, so they move in parallel without seeing each other."""
    max_star = largest_star(indptr, class_idx)
    moved = np.zeros(len(class_idx), dtype=np.bool_)
    for c in range(len(class_ptr) - 1):
        lo, hi = class_ptr[c], class_ptr[c + 1]
        for i in numba.prange(lo, hi):
            link = np.empty((max_star, 3), dtype=np.int64)
            moved[i] = _polish_vertex(
                points,
                tets,
                indptr,
                indices,
                class_idx[i],
                max_steps,
                floor,
                guard_floor,
                slide_mode,
                slide_dir,
                slide_anchor,
                slide_cap,
                link,
            )
    return int(moved.sum())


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

    Returns
    -------
    OptimizeResult
    """
    for name in (metric, guard):
        if name not in METRIC_IDS:
            raise ValueError(
                f"metric must be one of {sorted(METRIC_IDS)}, got {name!r}"
            )
    pts = np.array(points, dtype=np.float64)
    if len(vertex_idx) == 0:
        return OptimizeResult(pts, 0)
    indptr, indices = vertex_tets(tets, len(pts))
    if metric == "radius_ratio" and guard == "dihedral":
        tets64 = np.ascontiguousarray(tets, dtype=np.int64)
        class_ptr, class_idx = color_class_arrays(
            tets64, len(pts), vertex_idx, (indptr, indices)
        )
        moved = _polish_rho_kernel(
            pts,
            tets64,
            indptr,
            indices,
            class_ptr,
            class_idx,
            max_steps,
            floor,
            guard_floor,
            *_slide_arrays(slide, len(pts)),
        )
        return OptimizeResult(pts, int(moved))
    moved = _mean_kernel(
        pts,
        np.ascontiguousarray(tets, dtype=np.int64),
        indptr,
        indices,
        np.asarray(vertex_idx, dtype=np.int64),
        METRIC_IDS[metric],
        max_steps,
        floor,
        METRIC_IDS[guard],
        guard_floor,
        *_slide_arrays(slide, len(pts)),
    )
    return OptimizeResult(pts, int(moved))
