"""The engine's per-tet helpers and whole-array kernels.

The whole-array kernels (``tet_qualities``, ``inverted_and_flat``,
``tet_measures``, ``face_rho_bounds``, ``vertex_min``, ``fill_stars``,
``greedy_colors``) are thin wrappers over the compiled core (``csrc/measures.cpp``,
``csrc/stars.cpp``), threaded with :func:`core.threads`.  The numba per-tet
helpers below (``corner_*``, ``others_of``, ``rho_and_gradient``,
``largest_star``) stay for the engine modules whose own numba kernels call them
until those are ported; ``csrc/tet.hpp`` has the same helpers in C++.  Each
works on one tet given by four point indices, so kernels can evaluate a star
without allocating; the vectorised numpy versions in :mod:`quality` are the
reference they are tested against.
"""

from __future__ import annotations

import numba
import numpy as np
import numpy.typing as npt

from . import core

_core = core.load()

FloatArray = npt.NDArray[np.float64]
IndexArray = npt.NDArray[np.int64]


@numba.njit(cache=True, inline="always")
def corner_volume6(
    p0: np.ndarray, p1: np.ndarray, p2: np.ndarray, p3: np.ndarray
) -> float:  # pragma: no cover - compiled
    """Six times the signed volume of (p0, p1, p2, p3)."""
    ax, ay, az = p1[0] - p0[0], p1[1] - p0[1], p1[2] - p0[2]
    bx, by, bz = p2[0] - p0[0], p2[1] - p0[1], p2[2] - p0[2]
    cx, cy, cz = p3[0] - p0[0], p3[1] - p0[1], p3[2] - p0[2]
    return (
        ax * (by * cz - bz * cy) - ay * (bx * cz - bz * cx) + az * (bx * cy - by * cx)
    )


@numba.njit(cache=True)
def corner_radius_ratio(
    p0: np.ndarray, p1: np.ndarray, p2: np.ndarray, p3: np.ndarray
) -> float:  # pragma: no cover - compiled
    """``rho = 3 D^2 / (S |N|)`` as in :func:`quality.radius_ratios`; 0 if flat."""
    ax, ay, az = p1[0] - p0[0], p1[1] - p0[1], p1[2] - p0[2]
    bx, by, bz = p2[0] - p0[0], p2[1] - p0[1], p2[2] - p0[2]
    cx, cy, cz = p3[0] - p0[0], p3[1] - p0[1], p3[2] - p0[2]
    bcx, bcy, bcz = by * cz - bz * cy, bz * cx - bx * cz, bx * cy - by * cx
    cax, cay, caz = cy * az - cz * ay, cz * ax - cx * az, cx * ay - cy * ax
    abx, aby, abz = ay * bz - az * by, az * bx - ax * bz, ax * by - ay * bx
    d = ax * bcx + ay * bcy + az * bcz
    la, lb, lc = (
        ax * ax + ay * ay + az * az,
        bx * bx + by * by + bz * bz,
        cx * cx + cy * cy + cz * cz,
    )
    nx = la * bcx + lb * cax + lc * abx
    ny = la * bcy + lb * cay + lc * aby
    nz = la * bcz + lb * caz + lc * abz
    # face areas (doubled): the three at p0 are |ab|, |bc|, |ca|; the far one from p1
    ux, uy, uz = p2[0] - p1[0], p2[1] - p1[1], p2[2] - p1[2]
    vx, vy, vz = p3[0] - p1[0], p3[1] - p1[1], p3[2] - p1[2]
    fx, fy, fz = uy * vz - uz * vy, uz * vx - ux * vz, ux * vy - uy * vx
    s = 0.5 * (
        np.sqrt(abx * abx + aby * aby + abz * abz)
        + np.sqrt(bcx * bcx + bcy * bcy + bcz * bcz)
        + np.sqrt(cax * cax + cay * cay + caz * caz)
        + np.sqrt(fx * fx + fy * fy + fz * fz)
    )
    denom = s * np.sqrt(nx * nx + ny * ny + nz * nz)
    if denom <= 0.0:
        return 0.0
    rho = 3.0 * d * d / denom
    return min(rho, 1.0)


@numba.njit(cache=True, inline="always")
def longest_edge2(
    p0: np.ndarray, p1: np.ndarray, p2: np.ndarray, p3: np.ndarray
) -> float:  # pragma: no cover - compiled
    """Square of the longest edge."""
    best = 0.0
    for a, b in ((p0, p1), (p0, p2), (p0, p3), (p1, p2), (p1, p3), (p2, p3)):
        d = (a[0] - b[0]) ** 2 + (a[1] - b[1]) ** 2 + (a[2] - b[2]) ** 2
        if d > best:
            best = d
    return best


@numba.njit(cache=True, inline="always")
def _doubled_area(a: np.ndarray, b: np.ndarray, c: np.ndarray) -> float:
    ux, uy, uz = b[0] - a[0], b[1] - a[1], b[2] - a[2]
    wx, wy, wz = c[0] - a[0], c[1] - a[1], c[2] - a[2]
    cx, cy, cz = uy * wz - uz * wy, uz * wx - ux * wz, ux * wy - uy * wx
    return np.sqrt(cx * cx + cy * cy + cz * cz)


@numba.njit(cache=True, inline="always")
def _edge_length(a: np.ndarray, b: np.ndarray) -> float:
    return np.sqrt((a[0] - b[0]) ** 2 + (a[1] - b[1]) ** 2 + (a[2] - b[2]) ** 2)


@numba.njit(cache=True)
def corner_min_sine(
    p0: np.ndarray, p1: np.ndarray, p2: np.ndarray, p3: np.ndarray
) -> float:  # pragma: no cover - compiled
    """Smallest sine of the six dihedral angles over that of the regular tet.

    ``sin(theta_e) = 3 |V| l_e / (2 A_i A_j)`` for edge e shared by faces i, j;
    1 for the regular tet, 0 for a flat one.  Signed: negative when inverted.
    Scalars only (no scratch array: this runs once per tet per trial step).
    """
    vol6 = corner_volume6(p0, p1, p2, p3)
    # doubled face areas, face k omits vertex k
    a0 = _doubled_area(p1, p2, p3)
    a1 = _doubled_area(p0, p2, p3)
    a2 = _doubled_area(p0, p1, p3)
    a3 = _doubled_area(p0, p1, p2)
    if a0 <= 0.0 or a1 <= 0.0 or a2 <= 0.0 or a3 <= 0.0:
        return 0.0
    # V = vol6 / 6, A = areas / 2: sin = 3 V l / (2 A_i A_j) = vol6 l / denom;
    # faces i, j share the edge of the two other vertices
    v = abs(vol6)
    best = v * _edge_length(p2, p3) / (a0 * a1)
    best = min(best, v * _edge_length(p1, p3) / (a0 * a2))
    best = min(best, v * _edge_length(p1, p2) / (a0 * a3))
    best = min(best, v * _edge_length(p0, p3) / (a1 * a2))
    best = min(best, v * _edge_length(p0, p2) / (a1 * a3))
    best = min(best, v * _edge_length(p0, p1) / (a2 * a3))
    best /= 2.0 * np.sqrt(2.0) / 3.0
    return best if vol6 > 0 else -best


@numba.njit(cache=True)
def corner_mean_ratio(
    p0: np.ndarray, p1: np.ndarray, p2: np.ndarray, p3: np.ndarray
) -> float:  # pragma: no cover - compiled
    """``12 (3 V)^(2/3) / sum l^2``, signed: negative when inverted."""
    vol = corner_volume6(p0, p1, p2, p3) / 6.0
    l2 = 0.0
    for a, b in ((p0, p1), (p0, p2), (p0, p3), (p1, p2), (p1, p3), (p2, p3)):
        l2 += (a[0] - b[0]) ** 2 + (a[1] - b[1]) ** 2 + (a[2] - b[2]) ** 2
    if l2 <= 0.0:
        return 0.0
    q = 12.0 * np.cbrt(3.0 * abs(vol)) ** 2 / l2
    return q if vol > 0 else -q


@numba.njit(cache=True)
def corner_quality(
    metric: int, p0: np.ndarray, p1: np.ndarray, p2: np.ndarray, p3: np.ndarray
) -> float:  # pragma: no cover - compiled
    """Quality by metric id (see ``METRIC_IDS``), negative when inverted."""
    if metric == 1:
        return corner_min_sine(p0, p1, p2, p3)
    if metric == 2:
        return corner_mean_ratio(p0, p1, p2, p3)
    if metric == 3:
        return min(corner_min_sine(p0, p1, p2, p3), _signed_rho(p0, p1, p2, p3))
    return _signed_rho(p0, p1, p2, p3)


@numba.njit(cache=True, inline="always")
def _signed_rho(
    p0: np.ndarray, p1: np.ndarray, p2: np.ndarray, p3: np.ndarray
) -> float:  # pragma: no cover - compiled
    q = corner_radius_ratio(p0, p1, p2, p3)
    return q if corner_volume6(p0, p1, p2, p3) > 0 else -q


# Metric names as the CLI spells them, to the ids the kernels take.
METRIC_IDS = {"radius_ratio": 0, "dihedral": 1, "mean_ratio": 2, "combined": 3}


@numba.njit(cache=True)
def largest_star(
    indptr: np.ndarray, vertex_idx: np.ndarray
) -> int:  # pragma: no cover - compiled
    """Most tets around any of ``vertex_idx`` (CSR ``indptr``), at least 1: the
    size of the per-vertex scratch of the colour-class drivers."""
    out = 1
    for v in vertex_idx:
        out = max(out, indptr[v + 1] - indptr[v])
    return out


@numba.njit(cache=True, inline="always")
def others_of(
    tets: np.ndarray, t: int, k: int
) -> tuple[int, int, int]:  # pragma: no cover - compiled
    """The corners of tet ``t`` other than local ``k``, ordered so that
    (corner k, a, b, c) is an even permutation (same orientation)."""
    if k == 0:
        return tets[t, 1], tets[t, 2], tets[t, 3]
    if k == 1:
        return tets[t, 0], tets[t, 3], tets[t, 2]
    if k == 2:
        return tets[t, 0], tets[t, 1], tets[t, 3]
    return tets[t, 0], tets[t, 2], tets[t, 1]


@numba.njit(cache=True)
def rho_and_gradient(
    x: np.ndarray, pa: np.ndarray, pb: np.ndarray, pc: np.ndarray, grad: np.ndarray
) -> float:  # pragma: no cover - compiled
    """Radius ratio of (x, pa, pb, pc) and, into ``grad``, its gradient in ``x``.

    With ``a, b, c`` the edges from ``x``, ``D = a . (b x c)`` and the far face's
    doubled normal ``G = (b - a) x (c - a)``: ``dD/dx = -G``; the circumcentre
    offset is ``u = N / (2 D)`` and implicit differentiation of the circumcentre
    equations gives ``dR/dx = u (2 w . u - 1) / R`` with ``w = G / (2 D)``; a face
    ``(x, p, q)`` of doubled normal ``m`` has ``dA/dx = (p - q) x m / (2 |m|)``.
    Then ``rho = 3 D / (2 S R)`` and ``grad rho = rho (D'/D - S'/S - R'/R)``.
    Returns -1 (and a zero gradient) when the tet is flat or inverted.
    """
    ax, ay, az = pa[0] - x[0], pa[1] - x[1], pa[2] - x[2]
    bx, by, bz = pb[0] - x[0], pb[1] - x[1], pb[2] - x[2]
    cx, cy, cz = pc[0] - x[0], pc[1] - x[1], pc[2] - x[2]
    bcx, bcy, bcz = by * cz - bz * cy, bz * cx - bx * cz, bx * cy - by * cx
    cax, cay, caz = cy * az - cz * ay, cz * ax - cx * az, cx * ay - cy * ax
    abx, aby, abz = ay * bz - az * by, az * bx - ax * bz, ax * by - ay * bx
    d = ax * bcx + ay * bcy + az * bcz
    grad[0] = grad[1] = grad[2] = 0.0
    if not d > 0.0:
        return -1.0
    gx, gy, gz = bcx + cax + abx, bcy + cay + aby, bcz + caz + abz
    la, lb, lc = (
        ax * ax + ay * ay + az * az,
        bx * bx + by * by + bz * bz,
        cx * cx + cy * cy + cz * cz,
    )
    ux = (la * bcx + lb * cax + lc * abx) / (2.0 * d)
    uy = (la * bcy + lb * cay + lc * aby) / (2.0 * d)
    uz = (la * bcz + lb * caz + lc * abz) / (2.0 * d)
    r = np.sqrt(ux * ux + uy * uy + uz * uz)
    nab = np.sqrt(abx * abx + aby * aby + abz * abz)
    nbc = np.sqrt(bcx * bcx + bcy * bcy + bcz * bcz)
    nca = np.sqrt(cax * cax + cay * cay + caz * caz)
    ng = np.sqrt(gx * gx + gy * gy + gz * gz)
    s = 0.5 * (nab + nbc + nca + ng)
    if r <= 0.0 or s <= 0.0 or nab <= 0.0 or nbc <= 0.0 or nca <= 0.0:
        return -1.0
    rho = min(3.0 * d / (2.0 * s * r), 1.0)
    wu = (gx * ux + gy * uy + gz * uz) / (2.0 * d)
    fr = (2.0 * wu - 1.0) / (r * r)  # dR/dx / R = u * fr
    # dS/dx: faces (x, pa, pb), (x, pb, pc), (x, pc, pa) with normals ab, bc, ca
    sx = ((ay - by) * abz - (az - bz) * aby) / nab
    sy = ((az - bz) * abx - (ax - bx) * abz) / nab
    sz = ((ax - bx) * aby - (ay - by) * abx) / nab
    sx += ((by - cy) * bcz - (bz - cz) * bcy) / nbc
    sy += ((bz - cz) * bcx - (bx - cx) * bcz) / nbc
    sz += ((bx - cx) * bcy - (by - cy) * bcx) / nbc
    sx += ((cy - ay) * caz - (cz - az) * cay) / nca
    sy += ((cz - az) * cax - (cx - ax) * caz) / nca
    sz += ((cx - ax) * cay - (cy - ay) * cax) / nca
    inv_s = 0.5 / s  # dA = (p - q) x m / (2 |m|)
    grad[0] = rho * (-gx / d - sx * inv_s - ux * fr)
    grad[1] = rho * (-gy / d - sy * inv_s - uy * fr)
    grad[2] = rho * (-gz / d - sz * inv_s - uz * fr)
    return rho


def tet_qualities(points: FloatArray, tets: IndexArray, metric: int) -> FloatArray:
    """Signed quality of every tet by metric id (see ``METRIC_IDS``)."""
    return _core.tet_qualities(points, tets, metric, core.threads())


def vertex_min(
    tets: IndexArray, q: FloatArray, mask: npt.NDArray[np.bool_], n: int
) -> FloatArray:
    """Smallest ``q`` over each vertex's tets with ``mask`` set (inf elsewhere).

    ``np.minimum.at(out, tets[mask].ravel(), np.repeat(q[mask], 4))`` without its
    temporaries, and ~30 times faster at 445k tets.
    """
    return _core.vertex_min(tets, q, mask, n)


def fill_stars(flat: IndexArray, indptr: IndexArray) -> IndexArray:
    """Tet of each (vertex, slot) entry, bucketed by vertex (counting sort)."""
    return _core.fill_stars(flat, indptr)


def inverted_and_flat(points: FloatArray, tets: IndexArray) -> tuple[int, int]:
    """Clearly inverted tets (``6 V < -floor``), flat or inverted ones (``<= floor``).

    ``floor = 6e-12 * longest edge**3``, as in :func:`invariants.volume_floor`; a
    tet within round-off of zero volume counts as flat, not inverted.
    """
    inverted, flat = _core.inverted_and_flat(points, tets, core.threads())
    return inverted, flat


def greedy_colors(
    indptr: IndexArray,
    indices: IndexArray,
    tets: IndexArray,
    vertex_idx: IndexArray,
    n: int,
) -> IndexArray:
    """Greedy colour of each of ``vertex_idx`` in that order (-1 for the other
    vertices): the smallest colour no vertex of its star (CSR ``indptr``,
    ``indices``) holds yet, so no two vertices of a colour share a tet."""
    return _core.greedy_colors(indptr, indices, tets, vertex_idx, n)


# Columns of :func:`tet_measures`.
MEASURE_COLUMNS = (
    "volume6",
    "radius_ratio",
    "dihedral_min",
    "dihedral_max",
    "mean_ratio",
    "odt_energy",
)


def tet_measures(points: FloatArray, tets: IndexArray) -> FloatArray:
    """Every figure ``odt stats`` needs of each tet, in one pass (``MEASURE_COLUMNS``).

    Six times the signed volume; the unsigned radius ratio (as
    :func:`quality.radius_ratios`); the smallest and largest dihedral angle in
    radians (``pi`` less the angle between outward face normals, by ``arctan2``
    as :func:`quality.dihedral_angles`); the unsigned mean ratio; the tet's share
    ``|V| sum(l^2) / 20`` of the ODT energy.
    """
    return _core.tet_measures(points, tets, core.threads())


def face_rho_bounds(points: FloatArray, faces: IndexArray) -> FloatArray:
    """The largest radius ratio any apex gives over each triangle ``faces[i]``
    (``best_apex_radius_ratio`` of ``csrc/measures.cpp``).

    Gradient ascent (the analytic gradient of :func:`rho_and_gradient`) from
    several heights above the centroid, on the side where (x, pa, pb, pc) is
    positive (the mirror apex gives the same ratio); the best end point.  A
    lower bound of the true maximum, tight to the ascent's tolerance.
    """
    return _core.face_rho_bounds(points, faces, core.threads())
