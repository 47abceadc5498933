"""Boundary vertices that may slide without changing the geometry (slide mode).

A boundary vertex whose boundary faces all lie in one plane may move within that
plane; one on a straight feature edge (the boundary's crease between two planes)
may move along it; every other constrained vertex (corners, curved surfaces,
material interfaces, embedded surfaces) stays.  As long as every tet of its star
stays positive, a sliding vertex keeps the boundary triangles around it inside
the same planar polygon, so the domain, its boundary faces (as vertex triples) and
every volume are unchanged.

With a tolerance ``tol > 0`` a vertex of a curved part of the boundary (no
feature edge at it: its faces' normals within ``FEATURE_ANGLE`` of each other
across every edge) may also move, in its tangent plane and never farther than
``tol`` from where it was.  The boundary faces keep their vertex triples, so each
point ``sum l_i x_i'`` of a moved face lies within ``max |x_i' - x_i| <= tol`` of
the point ``sum l_i x_i`` of the same face before: the Hausdorff distance between
the old and new boundary is at most ``tol`` (and each volume changes by at most
``tol`` times its boundary area).
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from .mesh import TetMesh
from .optimize import SlideConstraints
from .topology import TET_FACES

FloatArray = npt.NDArray[np.float64]
BoolArray = npt.NDArray[np.bool_]

# Faces count as coplanar, and edges as collinear, within this angle (radians).
ANGLE_TOL = 1e-6
# Boundary edges whose faces' normals differ by more are features: with a
# tolerance, curved-surface vertices slide, vertices on a feature stay.
FEATURE_ANGLE = float(np.radians(30.0))


def slide_constraints(
    mesh: TetMesh, *, angle_tol: float = ANGLE_TOL, tolerance: float = 0.0
) -> SlideConstraints:
    """Classify the boundary vertices of ``mesh`` as planar, linear, curved or fixed.

    Parameters
    ----------
    mesh : TetMesh
    angle_tol : float
        Radians within which faces count as coplanar and edges as collinear.
    tolerance : float
        Distance a curved-surface vertex may move (0: curved vertices stay).

    Returns
    -------
    SlideConstraints
        ``mode`` 1 (plane, ``direction`` = unit normal), 2 (line, ``direction`` =
        unit tangent), 3 (curved, ``direction`` = unit vertex normal, ``cap`` =
        ``tolerance``), 0 for every other vertex (interior ones included: the
        caller decides which vertices move at all).
    """
    n = mesh.n_points
    cos_tol = float(np.cos(angle_tol))
    faces = mesh.boundary_faces
    mode = np.zeros(n, dtype=np.int8)
    direction = np.zeros((n, 3))
    anchor = np.array(mesh.points, dtype=np.float64)
    cap = np.full(n, np.inf)
    if len(faces) == 0:
        return SlideConstraints(mode, direction, anchor, cap)
    p = mesh.points
    raw = np.cross(p[faces[:, 1]] - p[faces[:, 0]], p[faces[:, 2]] - p[faces[:, 0]])
    length = np.linalg.norm(raw, axis=1)
    good_face = length > 0
    normals = raw / np.where(good_face, length, 1.0)[:, None]
    # vertices on a locked face that is not boundary (interface, embedded) stay
    pinned = np.zeros(n, dtype=bool)
    t, k = np.nonzero(mesh.locked_faces & (mesh.neighbors >= 0))
    pinned[mesh.tets[t[:, None], TET_FACES[k]].reshape(-1)] = True
    pinned[faces[~good_face].reshape(-1)] = True
    # per (vertex, face) incidence: the vertex's reference normal is its first face's
    inc_v = faces.reshape(-1)
    inc_f = np.repeat(np.arange(len(faces)), 3)
    order = np.argsort(inc_v, kind="stable")
    inc_v, inc_f = inc_v[order], inc_f[order]
    first = np.full(n, -1)
    first[inc_v[::-1]] = inc_f[::-1]
    ref = normals[first[inc_v]]
    dots = np.einsum("ij,ij->i", normals[inc_f], ref)
    min_dot = np.full(n, np.inf)
    np.minimum.at(min_dot, inc_v, dots)
    on_boundary = first >= 0
    planar = on_boundary & (min_dot >= cos_tol) & ~pinned
    mode[planar] = 1
    direction[planar] = normals[first[planar]]
    # feature edges: boundary edges whose two faces are not coplanar
    edges = np.sort(faces[:, [[0, 1], [1, 2], [2, 0]]].reshape(-1, 2), axis=1)
    edge_face = np.repeat(np.arange(len(faces)), 3)
    key = edges[:, 0] * n + edges[:, 1]
    eorder = np.argsort(key, kind="stable")
    key, edges, edge_face = key[eorder], edges[eorder], edge_face[eorder]
    starts = np.flatnonzero(np.r_[True, key[1:] != key[:-1]])
    counts = np.diff(np.r_[starts, len(key)])
    manifold = counts == 2
    uniq = edges[starts]
    f1 = edge_face[starts]
    f2 = edge_face[np.minimum(starts + 1, len(key) - 1)]
    crease = ~manifold | (np.einsum("ij,ij->i", normals[f1], normals[f2]) < cos_tol)
    feature = uniq[crease]
    # a vertex on exactly two collinear feature edges, between exactly two planes
    count = np.bincount(feature.reshape(-1), minlength=n)
    cand = np.flatnonzero((count == 2) & on_boundary & ~pinned & ~planar)
    if len(cand):
        ends = np.concatenate([feature, feature[:, ::-1]])
        ends = ends[np.argsort(ends[:, 0], kind="stable")]
        pos = np.searchsorted(ends[:, 0], cand)
        a, b = ends[pos, 1], ends[pos + 1, 1]
        u1 = p[a] - p[cand]
        u2 = p[b] - p[cand]
        cosang = np.einsum("ij,ij->i", u1, u2) / (
            np.linalg.norm(u1, axis=1) * np.linalg.norm(u2, axis=1)
        )
        straight = cosang <= -cos_tol
        # the faces around must lie in two planes: each matches n0 or the farthest
        far = np.full(n, np.inf)
        np.minimum.at(far, inc_v, dots)
        pick = np.full(n, -1)
        is_far = dots <= far[inc_v]
        pick[inc_v[is_far]] = inc_f[is_far]
        second = normals[np.maximum(pick[inc_v], 0)]
        fits = (dots >= cos_tol) | (
            np.einsum("ij,ij->i", normals[inc_f], second) >= cos_tol
        )
        all_fit = np.ones(n, dtype=bool)
        np.logical_and.at(all_fit, inc_v, fits)
        ok = straight & all_fit[cand]
        line_v = cand[ok]
        tangent = (p[b] - p[a])[ok]
        mode[line_v] = 2
        direction[line_v] = tangent / np.linalg.norm(tangent, axis=1, keepdims=True)
    if tolerance > 0:
        # curved: on the boundary, free to slide, at no feature edge
        sharp = ~manifold | (
            np.einsum("ij,ij->i", normals[f1], normals[f2]) < np.cos(FEATURE_ANGLE)
        )
        at_feature = np.zeros(n, dtype=bool)
        at_feature[uniq[sharp].reshape(-1)] = True
        vn = np.zeros((n, 3))
        np.add.at(vn, inc_v, raw[inc_f])  # area-weighted vertex normals
        length_v = np.linalg.norm(vn, axis=1)
        curved = on_boundary & ~pinned & (mode == 0) & ~at_feature & (length_v > 0)
        mode[curved] = 3
        direction[curved] = vn[curved] / length_v[curved, None]
        cap[curved] = tolerance
    return SlideConstraints(mode, direction, anchor, cap)


def slide_violations(
    before: TetMesh,
    after_points: FloatArray,
    slide: SlideConstraints,
    *,
    rtol: float = 1e-9,
) -> list[str]:
    """Constrained vertices that moved off their plane or line (or moved at all
    when they may not slide)."""
    fixed = ~before.free_vertex_mask
    moved = fixed & (after_points != before.points).any(axis=1)
    if not moved.any():
        return []
    scale = float(np.ptp(before.points, axis=0).max()) or 1.0
    d = after_points - before.points
    off = np.zeros(len(d))
    plane = moved & (slide.mode == 1)
    line = moved & (slide.mode == 2)
    curved = moved & (slide.mode == 3)
    off[plane] = np.abs(np.einsum("ij,ij->i", d[plane], slide.direction[plane]))
    off[line] = np.linalg.norm(np.cross(d[line], slide.direction[line]), axis=1)
    problems = []
    pinned = moved & (slide.mode == 0)
    if pinned.any():
        problems.append(f"{int(pinned.sum())} fixed boundary vertices moved")
    strayed = (plane | line) & (off > rtol * scale)
    if strayed.any():
        problems.append(
            f"{int(strayed.sum())} sliding vertices left their plane or line"
        )
    far = curved & (np.linalg.norm(d, axis=1) > slide.cap * (1.0 + rtol))
    if far.any():
        problems.append(
            f"{int(far.sum())} curved-surface vertices moved farther than the tolerance"
        )
    return problems
