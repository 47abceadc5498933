"""The engine's whole-array kernels, over the compiled core.

``tet_qualities``, ``inverted_and_flat``, ``tet_measures``, ``face_rho_bounds``,
``vertex_min``, ``fill_stars`` and ``greedy_colors`` are thin wrappers over
``csrc/measures.cpp`` and ``csrc/stars.cpp``, threaded with :func:`core.threads`;
the per-tet figures they are built from are the inline helpers of
``csrc/tet.hpp``.  The vectorised numpy versions in :mod:`quality` are the
reference they are tested against.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from . import core

_core = core.load()

FloatArray = npt.NDArray[np.float64]
IndexArray = npt.NDArray[np.int64]

# Metric names as the CLI spells them, to the ids the kernels take.
METRIC_IDS = {"radius_ratio": 0, "dihedral": 1, "mean_ratio": 2, "combined": 3}


# The dihedral-angle window (smallest, largest angle allowed, radians) that the
# moves and flips keep (csrc/angle_window.hpp), or None for no window.
Angles = tuple[float, float] | None


def angle_args(angles: Angles) -> dict[str, float]:
    """The ``angle_lo`` / ``angle_hi`` keywords of the kernels (NaN: no window)."""
    if angles is None:
        return {"angle_lo": np.nan, "angle_hi": np.nan}
    return {"angle_lo": float(angles[0]), "angle_hi": float(angles[1])}


def window_excess(points: FloatArray, tets: IndexArray, angles: Angles) -> FloatArray:
    """How far each tet's dihedral angles leave the window ``angles``: at most 0
    inside, on the sine scale of the kernels' guard (csrc/angle_window.hpp)."""
    if angles is None:
        return np.full(len(tets), -np.inf)
    return _core.window_excess(points, tets, *angles, core.threads())


def keeps_window(
    old_excess: FloatArray, new_excess: FloatArray
) -> npt.NDArray[np.bool_]:
    """The kernels' rule for a move or flip (csrc/angle_window.hpp): the new tets'
    worst excess at most ``max(old worst, 0) - WINDOW_MARGIN``."""
    limit = np.maximum(old_excess, 0.0) - _core.WINDOW_MARGIN
    return np.asarray(new_excess <= limit)


def tet_qualities(points: FloatArray, tets: IndexArray, metric: int) -> FloatArray:
    """Signed quality of every tet by metric id (see ``METRIC_IDS``)."""
    return _core.tet_qualities(points, tets, metric, core.threads())


def carried_qualities(
    points: FloatArray,
    tets: IndexArray,
    metric: int,
    old: FloatArray,
    kept: npt.NDArray[np.bool_],
    survived: npt.NDArray[np.bool_],
) -> FloatArray:
    """:func:`tet_qualities` of the tets a flip call returned (a
    ``retriangulate.FlipResult``'s ``tets``, ``kept``, ``survived``) from ``old``,
    those of its input tets on the same points: the kept tets take the survived
    input tets' values, in order; only the others are measured (the same kernel,
    so bit for bit the whole mesh's figures)."""
    return _core.carried_qualities(
        points, tets, metric, old, kept, survived, core.threads()
    )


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

    Gradient ascent (the analytic gradient of ``rho_and_gradient`` in csrc/tet.hpp) from
    several heights above the centroid, on the side where (x, pa, pb, pc) is
    positive (the mirror apex gives the same ratio); the best end point.  A
    lower bound of the true maximum, tight to the ascent's tolerance.
    """
    return _core.face_rho_bounds(points, faces, core.threads())
