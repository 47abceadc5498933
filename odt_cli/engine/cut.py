"""A plane cut through a tet mesh: the picture of where its bad tets are.

``odt ... --plot`` draws :func:`quality_cut` of the input (and of the result, by
the same plane) beside the histograms; :func:`mid_plane_cut` is the geometry.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import numpy.typing as npt

from .quality import radius_ratios

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]

# quality_cut counts the tets below this radius ratio (the "bad" tets of a
# run's report, improve.BAD_RHO).
CUT_BAD_RHO = 0.1


def mid_plane_cut(
    points: FloatArray,
    tets: IntArray,
    *,
    axis: int,
    offset: float,
) -> tuple[FloatArray, IntArray]:
    """Cut the tets by the plane ``x[axis] == offset``, as triangles.

    Each tet the plane crosses contributes its cross-section: a triangle where
    one corner is on the other side of the three, a quadrilateral (two
    triangles) where two are.  A corner exactly on the plane counts as on the
    ``>=`` side, so a face lying in the plane is drawn once, by the tet below it.

    Parameters
    ----------
    points : (n, 3) float64
    tets : (m, 4) int64
    axis : {0, 1, 2}
        The plane's normal.
    offset : float

    Returns
    -------
    triangles : (k, 3, 3) float64
        Corners of the cross-section triangles (``[..., axis] == offset`` up to
        round-off).
    tet_idx : (k,) int64
        The tet each triangle is a section of.
    """
    tet_points = points[tets]
    side = tet_points[:, :, axis] - offset
    below = side < 0
    n_below = below.sum(axis=1)
    parts_t: list[IntArray] = []
    parts_tri: list[FloatArray] = []

    def crossing(t: IntArray, i: IntArray, j: IntArray) -> FloatArray:
        # the edge i-j crosses the plane: its sides differ, so s_i != s_j
        si, sj = side[t, i], side[t, j]
        w = (si / (si - sj))[:, None]
        return tet_points[t, i] + w * (tet_points[t, j] - tet_points[t, i])

    # one corner alone on its side: the section is a triangle
    lone_t = np.nonzero((n_below == 1) | (n_below == 3))[0]
    if len(lone_t):
        minority = np.where(n_below[lone_t, None] == 1, below[lone_t], ~below[lone_t])
        order = np.argsort(~minority, axis=1, kind="stable")  # the lone corner first
        lone = order[:, 0]
        corners = [crossing(lone_t, lone, order[:, c]) for c in (1, 2, 3)]
        parts_t.append(lone_t)
        parts_tri.append(np.stack(corners, axis=1))
    # two and two: a quadrilateral a-c, a-d, b-d, b-c (a, b below; c, d not),
    # whose sides lie on the faces acd, abd, bcd, abc; split along ac-bd
    quad_t = np.nonzero(n_below == 2)[0]
    if len(quad_t):
        order = np.argsort(~below[quad_t], axis=1, kind="stable")
        a, b, c, d = order.T
        ac, ad = crossing(quad_t, a, c), crossing(quad_t, a, d)
        bd, bc = crossing(quad_t, b, d), crossing(quad_t, b, c)
        parts_t += [quad_t, quad_t]
        parts_tri += [np.stack([ac, ad, bd], axis=1), np.stack([ac, bd, bc], axis=1)]
    if not parts_t:
        return np.zeros((0, 3, 3)), np.zeros(0, dtype=np.int64)
    return np.concatenate(parts_tri), np.concatenate(parts_t).astype(np.int64)


def quality_cut(
    points: FloatArray,
    tets: npt.NDArray[np.int64],
    *,
    axis: int | None = None,
    offset: float | None = None,
) -> dict[str, Any]:
    """The mid-plane cut of a mesh, coloured by radius ratio, ready to draw.

    By default the plane is normal to the bounding box's shortest side, through
    its middle (a plate is cut through its face, a long part along its length);
    pass the ``axis`` and ``offset`` of another cut to draw the same plane.

    Returns
    -------
    dict
        ``axis`` and ``offset`` of the plane, ``triangles`` ((k, 3, 2) float32:
        the section triangles in the plane's two other coordinates, ``uv_axes``)
        and ``rho`` ((k,) float32: the radius ratio of each one's tet), and
        ``tets`` and ``below`` (how many tets the plane crosses, and how many of
        them are below ``CUT_BAD_RHO``).  Plain arrays and numbers: it travels
        between processes.
    """
    used = points[np.unique(tets)]
    lo, hi = used.min(axis=0), used.max(axis=0)
    if axis is None:
        axis = int(np.argmin(hi - lo))
    if offset is None:
        offset = float(0.5 * (lo[axis] + hi[axis]))
    triangles, tet_idx = mid_plane_cut(points, tets, axis=axis, offset=offset)
    uv = [i for i in range(3) if i != axis]
    crossed, first = np.unique(tet_idx, return_inverse=True)
    crossed_rho = radius_ratios(points[tets[crossed]]) if len(crossed) else np.zeros(0)
    return {
        "axis": axis,
        "offset": offset,
        "uv_axes": uv,
        "triangles": triangles[:, :, uv].astype(np.float32),
        "rho": crossed_rho[first.reshape(-1)].astype(np.float32),
        "tets": len(crossed),
        "below": int(np.count_nonzero(crossed_rho < CUT_BAD_RHO)),
    }
