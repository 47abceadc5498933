"""Element quality measures, vectorised over all tets.

Every measure takes corner coordinates ``tet_points`` of shape ``(m, 4, 3)``
(usually ``points[tets]``) and returns one value per tet, so each is testable on a
hand-written ``(1, 4, 3)`` array.  Orientation-free measures (``radius_ratios``,
``dihedral_angles``, ``mean_ratios``, ``min_sines``) give the same value for a tet and
its mirror image; ``signed_volumes`` is the only one that sees the vertex order.
"""

from __future__ import annotations

import weakref
from collections.abc import Callable
from dataclasses import asdict, dataclass

import numpy as np
import numpy.typing as npt

from . import core
from .mesh import TetMesh
from .topology import FACE_BOUNDARY, TET_EDGES, TET_FACES, unique_edges

_core = core.load()

FloatArray = npt.NDArray[np.float64]

# Edge e = (i, j) of TET_EDGES is shared by the faces that omit the other two
# vertices; DIHEDRAL_FACES[e] lists those two local faces.
DIHEDRAL_FACES = np.array([[2, 3], [1, 3], [1, 2], [0, 3], [0, 2], [0, 1]])


def signed_volumes(tet_points: FloatArray) -> FloatArray:
    """Return the signed volume of each tetrahedron.

    Parameters
    ----------
    tet_points : (m, 4, 3) float64

    Returns
    -------
    volumes : (m,) float64
        ``det(p1 - p0, p2 - p0, p3 - p0) / 6``; negative where the tet is inverted.
    """
    e = tet_points[:, 1:] - tet_points[:, :1]
    return _triple(e[:, 0], e[:, 1], e[:, 2]) / 6.0


def _triple(a: FloatArray, b: FloatArray, c: FloatArray) -> FloatArray:
    return np.einsum("ij,ij->i", a, np.cross(b, c))


def face_areas(tet_points: FloatArray) -> FloatArray:
    """Return the area of each local face (face k omits vertex k).

    Returns
    -------
    areas : (m, 4) float64
    """
    return 0.5 * np.linalg.norm(_face_normals(tet_points), axis=-1)


def _face_normals(tet_points: FloatArray) -> FloatArray:
    """(m, 4, 3) normals of length twice the face area, outward for positive tets."""
    f = tet_points[:, TET_FACES]  # (m, 4, 3, 3)
    return np.cross(f[:, :, 1] - f[:, :, 0], f[:, :, 2] - f[:, :, 0])


def radius_ratios(tet_points: FloatArray) -> FloatArray:
    """Return the radius ratio ``rho = 3 r_in / R_circ`` of each tet.

    1 for the regular tetrahedron, 0 for a flat one; the measure of the paper's
    Table 1.  With ``a, b, c`` the edges from corner 0, ``D = a . (b x c)`` (six
    times the signed volume) and ``N = |a|^2 (b x c) + |b|^2 (c x a) + |c|^2 (a x b)``
    the circumcentre is ``p0 + N / (2 D)``, so ``R = |N| / (2 |D|)``; the inradius is
    ``r = 3 V / S`` with ``S`` the total face area; hence ``rho = 3 D^2 / (S |N|)``.

    Parameters
    ----------
    tet_points : (m, 4, 3) float64

    Returns
    -------
    rho : (m,) float64
        In ``[0, 1]``; orientation-free.
    """
    e = tet_points[:, 1:] - tet_points[:, :1]
    a, b, c = e[:, 0], e[:, 1], e[:, 2]
    bc, ca, ab = np.cross(b, c), np.cross(c, a), np.cross(a, b)
    d = np.einsum("ij,ij->i", a, bc)
    sq = np.einsum("mki,mki->mk", e, e)
    n = sq[:, 0, None] * bc + sq[:, 1, None] * ca + sq[:, 2, None] * ab
    s = face_areas(tet_points).sum(axis=1)
    denom = s * np.linalg.norm(n, axis=1)
    with np.errstate(divide="ignore", invalid="ignore"):
        rho = 3.0 * d * d / denom
    # a degenerate tet has D = 0 exactly or a vanishing denominator: score 0
    return np.where(denom > 0, np.clip(rho, 0.0, 1.0), 0.0)


def dihedral_angles(tet_points: FloatArray) -> FloatArray:
    """Return the six interior dihedral angles of each tet, in radians.

    Angle ``e`` is at edge ``TET_EDGES[e]``; a regular tet has all six equal to
    ``arccos(1/3)``.

    Returns
    -------
    angles : (m, 6) float64
        In ``[0, pi]``; orientation-free.
    """
    nrm = _face_normals(tet_points)
    n1 = nrm[:, DIHEDRAL_FACES[:, 0]]
    n2 = nrm[:, DIHEDRAL_FACES[:, 1]]
    # interior angle = pi - angle between outward normals; arctan2 keeps accuracy
    # near 0 and pi where arccos of a dot product does not
    sin = np.linalg.norm(np.cross(n1, n2), axis=-1)
    cos = -np.einsum("mei,mei->me", n1, n2)
    return np.arctan2(sin, cos)


def min_dihedral_angles(tet_points: FloatArray) -> FloatArray:
    """Return each tet's smallest dihedral angle, in radians, shape ``(m,)``."""
    return dihedral_angles(tet_points).min(axis=1)


def mean_ratios(tet_points: FloatArray) -> FloatArray:
    """Return the mean ratio ``12 (3 |V|)^(2/3) / sum(l^2)``: 1 regular, 0 flat."""
    diffs = tet_points[:, TET_EDGES[:, 1]] - tet_points[:, TET_EDGES[:, 0]]
    l2 = np.einsum("mei,mei->m", diffs, diffs)
    vol = np.abs(signed_volumes(tet_points))
    with np.errstate(divide="ignore", invalid="ignore"):
        q = 12.0 * np.cbrt(3.0 * vol) ** 2 / l2
    return np.where(l2 > 0, np.clip(q, 0.0, 1.0), 0.0)


def min_sines(tet_points: FloatArray) -> FloatArray:
    """Return the smallest sine of the six dihedral angles, scaled to 1 for regular.

    ``sin(arccos(1/3)) = 2 sqrt(2) / 3`` is the regular tet's value.
    """
    return np.sin(dihedral_angles(tet_points)).min(axis=1) / (2.0 * np.sqrt(2.0) / 3.0)


def odt_energies(tet_points: FloatArray) -> FloatArray:
    """Return each tet's share of the ODT energy ``Q(T, |x|^2, 1)`` (eq. 3).

    On a tet the linear interpolant of ``f = |x|^2`` exceeds ``f`` by
    ``sum_i lambda_i |x - x_i|^2``; integrating that quadratic exactly (vertex
    weights -1/20, edge-midpoint weights 1/5) gives ``|T| / 20 * sum(l_e^2)``.

    Notes
    -----
    The paper prints eq. (3) as ``1/(n+1) sum_i int_{Omega_i} |x - x_i|^2``; that
    expression exceeds the interpolation error by ``2 int |x - g|^2`` per tet, so
    the interpolation error (the quantity eqs. 4-5 minimise, Chen & Xu 2004) is
    what is reported.
    """
    diffs = tet_points[:, TET_EDGES[:, 1]] - tet_points[:, TET_EDGES[:, 0]]
    l2 = np.einsum("mei,mei->m", diffs, diffs)
    return np.abs(signed_volumes(tet_points)) * l2 / 20.0


METRICS: dict[str, Callable[[FloatArray], FloatArray]] = {
    "radius_ratio": radius_ratios,
    "mean_ratio": mean_ratios,
    "min_sine": min_sines,
}


def cell_quality_arrays(
    points: FloatArray,
    tets: npt.NDArray[np.int64],
    *,
    measures: FloatArray | None = None,
) -> dict[str, FloatArray]:
    """The per-tet arrays written with an improved mesh: ``radius_ratio`` and
    ``min_dihedral`` (degrees); ``measures`` are the :func:`tet_measure_columns`
    of these arrays when the caller has them."""
    if measures is None:
        measures = tet_measure_columns(points, tets)
    return {
        "radius_ratio": measures[:, 1].copy(),
        "min_dihedral": np.degrees(measures[:, 2]),
    }


@dataclass(frozen=True)
class QualitySummary:
    """The figures ``odt stats`` reports for one mesh."""

    points: int
    tets: int
    boundary_faces: int
    volume: float
    inverted: int
    zero_volume: int
    radius_ratio_min: float
    radius_ratio_mean: float
    radius_ratio_max: float
    threshold: float
    below: int
    dihedral_min_deg: float
    dihedral_max_deg: float
    mean_ratio_min: float
    mean_ratio_mean: float
    odt_energy: float
    regions: int
    interface_faces: int
    embedded_faces: int  # listed triangles inside the volume, not on an interface
    free_vertices: int
    histogram: tuple[int, ...]
    # edge lengths, and the spread of per-vertex size (mean edge length at each
    # vertex): its 95th over its 5th percentile (1 for a uniform mesh)
    edge_length_min: float = 0.0
    edge_length_median: float = 0.0
    edge_length_max: float = 0.0
    size_spread: float = 1.0

    def as_dict(self) -> dict[str, object]:
        """Return the plain fields (for tests and custom reports)."""
        return asdict(self)


HISTOGRAM_EDGES = np.linspace(0.0, 1.0, 11)


def tet_measure_columns(points: FloatArray, tets: npt.NDArray[np.int64]) -> FloatArray:
    """(m, 6) per-tet figures in the columns of ``kernels.MEASURE_COLUMNS``.

    Six times the signed volume, radius ratio, smallest and largest dihedral
    angle (radians), mean ratio, share of the ODT energy.  One compiled pass
    (``tet_measures`` of ``csrc/measures.cpp``) on :func:`core.threads` threads.
    """
    return _core.tet_measures(  # type: ignore[no-any-return]
        np.ascontiguousarray(points, dtype=np.float64),
        np.ascontiguousarray(tets, dtype=np.int64),
        core.threads(),
    )


# The measures of the one mesh last kept (:func:`mesh_measures` with ``keep``):
# improve keeps its output's, which its checks, its summary, the account of the
# bad tets and the cell arrays written with the mesh all read.  One entry, weak:
# it goes with the mesh (frozen, so the measures stay true).
_KEPT: weakref.WeakKeyDictionary[TetMesh, FloatArray] = weakref.WeakKeyDictionary()


def mesh_measures(mesh: TetMesh, *, keep: bool = False) -> FloatArray:
    """:func:`tet_measure_columns` of ``mesh``, measured once if kept.

    ``keep``: hold them (for this mesh only, replacing any other's) so later
    calls, and :func:`kept_measures`, read them instead of measuring again.
    """
    hit = _KEPT.get(mesh)
    if hit is not None:
        return hit
    measures = tet_measure_columns(mesh.points, mesh.tets)
    if keep:
        _KEPT.clear()
        measures.flags.writeable = False
        _KEPT[mesh] = measures
    return measures


def kept_measures(mesh: TetMesh, *, release: bool = False) -> FloatArray | None:
    """The measures :func:`mesh_measures` keeps for ``mesh``, or None.

    ``release``: stop keeping them (the caller's is then the last reference).
    """
    if release:
        return _KEPT.pop(mesh, None)
    return _KEPT.get(mesh)


def numpy_measure_columns(tet_points: FloatArray) -> FloatArray:
    """:func:`tet_measure_columns` by this module's numpy measures: the compiled
    kernel's reference in the tests."""
    dih = dihedral_angles(tet_points)
    return np.column_stack(
        [
            6.0 * signed_volumes(tet_points),
            radius_ratios(tet_points),
            dih.min(axis=1),
            dih.max(axis=1),
            mean_ratios(tet_points),
            odt_energies(tet_points),
        ]
    )


def summarize_arrays(
    points: FloatArray,
    tets: npt.NDArray[np.int64],
    *,
    threshold: float = 0.01,
    inverted: int = 0,
    boundary_faces: int = 0,
    regions: int = 1,
    interface_faces: int = 0,
    embedded_faces: int = 0,
    free_vertices: int = 0,
    measures: FloatArray | None = None,
) -> QualitySummary:
    """Measure every figure of a mesh given as arrays (see :class:`QualitySummary`).

    One compiled pass (:func:`tet_measure_columns`; ``measures``: its result on
    these arrays when the caller has it); the numpy measures of this module are
    the reference it is tested against.
    """
    from .sizing import edge_means

    meas = tet_measure_columns(points, tets) if measures is None else measures
    vol6, rho = meas[:, 0], meas[:, 1]
    edges = unique_edges(tets)
    # np.linalg.norm(points[edges[:, 1]] - points[edges[:, 0]], axis=1), bit for
    # bit, without its (k, 3) temporaries
    pts = np.ascontiguousarray(points, dtype=np.float64)
    lengths = _core.edge_lengths(pts, edges, core.threads())
    per_vertex = edge_means(edges, lengths, len(points))  # sizing.vertex_sizes
    # vertices in no tet, or only at coincident points: no size to speak of
    per_vertex = per_vertex[np.isfinite(per_vertex) & (per_vertex > 0)]
    p5, p95 = np.quantile(per_vertex, [0.05, 0.95]) if len(per_vertex) else (1, 1)
    dih_min, dih_max, mr = meas[:, 2], meas[:, 3], meas[:, 4]
    hist, _ = np.histogram(rho, bins=HISTOGRAM_EDGES)
    return QualitySummary(
        points=len(points),
        tets=len(tets),
        boundary_faces=boundary_faces,
        volume=float(np.abs(vol6).sum() / 6.0),
        inverted=inverted,
        zero_volume=int(np.count_nonzero(vol6 == 0)),
        radius_ratio_min=float(rho.min()),
        radius_ratio_mean=float(rho.mean()),
        radius_ratio_max=float(rho.max()),
        threshold=threshold,
        below=int(np.count_nonzero(rho < threshold)),
        dihedral_min_deg=float(np.degrees(dih_min.min())),
        dihedral_max_deg=float(np.degrees(dih_max.max())),
        mean_ratio_min=float(mr.min()),
        mean_ratio_mean=float(mr.mean()),
        odt_energy=float(meas[:, 5].sum()),
        regions=regions,
        interface_faces=interface_faces,
        embedded_faces=embedded_faces,
        free_vertices=free_vertices,
        histogram=tuple(int(h) for h in hist),
        edge_length_min=float(lengths.min()) if len(lengths) else 0.0,
        edge_length_median=float(np.median(lengths)) if len(lengths) else 0.0,
        edge_length_max=float(lengths.max()) if len(lengths) else 0.0,
        size_spread=float(p95 / p5),  # p5 > 0: finite, valid JSON
    )


def _distinct(values: npt.NDArray[np.int64]) -> int:
    """``len(np.unique(values))``, without its sort when all are equal."""
    if len(values) == 0 or values.min() == values.max():
        return min(len(values), 1)
    return len(np.unique(values))


def summarize(mesh: TetMesh, *, threshold: float = 0.01) -> QualitySummary:
    """Measure a :class:`TetMesh`; ``inverted`` counts tets stored negatively.

    Its measures are read if :func:`mesh_measures` keeps them.
    """
    return summarize_arrays(
        mesh.points,
        mesh.tets,
        threshold=threshold,
        inverted=mesh.n_reoriented,
        boundary_faces=int(np.count_nonzero(mesh.face_kinds & FACE_BOUNDARY)),
        regions=_distinct(mesh.regions),
        interface_faces=mesh.interface_face_count,
        embedded_faces=mesh.embedded_face_count,
        free_vertices=int(np.count_nonzero(mesh.free_vertex_mask)),
        measures=kept_measures(mesh),
    )
