"""What a run of :func:`improve.improve` returns, and how it compares with its input.

:class:`ImproveResult` (with each cycle's :class:`CycleRecord` and the account of
the tets that stay bad, :class:`BadTets`), the one-line notes a report prints,
and the comparisons of a result's figures with the input's that decide whether
a run is redone with the input's dihedral range kept.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field

import numpy as np
import numpy.typing as npt

from .kernels import METRIC_IDS, face_rho_bounds, tet_qualities
from .mesh import TetMesh
from .quality import QualitySummary, kept_measures, mesh_measures
from .sizing import SizeReport
from .topology import TET_FACES

BoolArray = npt.NDArray[np.bool_]


@dataclass(frozen=True)
class CycleRecord:
    """The figures of one cycle, as ``--json`` reports them."""

    cycle: int
    moved: int
    illegal: int
    fallback: int
    kept: int
    guarded: int
    flips: int
    quality_flips: int
    optimized: int
    seconds: float
    rho_min: float
    rho_mean: float
    below: int
    threshold: float

    def as_dict(self) -> dict[str, object]:
        """Return the ``cycles[i]`` object of the ``--json`` report."""
        return {
            "cycle": self.cycle,
            "moved": self.moved,
            "illegal": self.illegal,
            "fallback": self.fallback,
            "kept": self.kept,
            "guarded": self.guarded,
            "flips": self.flips,
            "quality_flips": self.quality_flips,
            "optimized": self.optimized,
            "seconds": self.seconds,
            "radius_ratio": {"min": self.rho_min, "mean": self.rho_mean},
            "below": {"threshold": self.threshold, "count": self.below},
        }


# Tets below this radius ratio count as "bad" in the account of what remains.
BAD_RHO = 0.1


@dataclass(frozen=True)
class BadTets:
    """The tets that remain bad, and how many of them nothing here can touch.

    ``locked`` counts bad tets whose four vertices are all constrained (on the
    boundary, an interface or an embedded surface): smoothing cannot move them,
    and when two of their faces are constrained no flip can remove them either
    (``locked_two_faces``) without changing the boundary.  ``face_bound`` counts
    bad tets on a constrained face so poor that no apex over it reaches the
    threshold (``best_apex_radius_ratio`` in csrc/measures.cpp): while that face stays,
    nothing can make such a tet good.  ``embedded`` counts bad tets held by the
    input's list of triangles: a face or a vertex of theirs is fixed only because
    a listed triangle inside the volume is (``TetMesh.embedded_only_faces``,
    ``embedded_only_vertex_mask``; ``--embedded ignore`` releases them).
    """

    threshold: float
    count: int
    locked: int
    locked_two_faces: int
    face_bound: int = 0
    embedded: int = 0

    def as_dict(self) -> dict[str, object]:
        """Return the ``bad`` object of the ``--json`` report."""
        return asdict(self)


@dataclass(frozen=True)
class ImproveResult:
    """The improved mesh and how it was reached."""

    mesh: TetMesh
    before: QualitySummary
    after: QualitySummary
    history: list[CycleRecord] = field(default_factory=list)
    stop_reason: str = "cycles"
    seconds: float = 0.0
    rolled_back: list[str] = field(default_factory=list)
    bad: BadTets | None = None
    # the farthest a curved-surface vertex moved (0 without --slide-tolerance): a
    # bound on the Hausdorff distance between the input's boundary and the output's
    # (flat-facet and crease sliding keep the geometry exactly)
    boundary_shift: float = 0.0
    # one line each on what the user can do about the result, by topic
    # ("embedded": most bad tets are held by listed interior triangles)
    notes: dict[str, str] = field(default_factory=dict)
    # the output's sizes against the target (the input's own with "uniform")
    size: SizeReport | None = None


def result_notes(bad: BadTets) -> dict[str, str]:
    """One line per thing the user could change to get a better result.

    ``"embedded"``: the input's list of triangles holds more than half of the
    bad tets (``BadTets.embedded``; Medit exporters list every face, so a file
    can pin most of its interior this way).
    """
    notes = {}
    if bad.count and 2 * bad.embedded > bad.count:
        notes["embedded"] = (
            f"{bad.embedded:,} of the {bad.count:,} tets below {bad.threshold:g} "
            "are held by triangles the file lists inside the volume, which stay "
            "fixed; --embedded ignore releases them (embedded='ignore' in the API)"
        )
    return notes


def bad_tets(
    mesh: TetMesh, fixed_mask: BoolArray, threshold: float = BAD_RHO
) -> BadTets:
    """Count the tets below ``threshold`` and those of them that are locked.

    The radius ratios are the kept measures' (``quality.mesh_measures``) when
    there are any: the same values (``tet_measures`` and ``tet_qualities`` share
    ``radius_ratio_and_volume``)."""
    kept = kept_measures(mesh)
    if kept is not None:
        rho = kept[:, 1]
    else:
        rho = np.abs(tet_qualities(mesh.points, mesh.tets, METRIC_IDS["radius_ratio"]))
    bad = np.flatnonzero(rho < threshold)
    # the rows of the bad tets only (a handful; a pass over every tet each cost
    # more than the measure)
    tets, locked_faces = mesh.tets[bad], mesh.locked_faces[bad]
    locked = fixed_mask[tets].all(axis=1)
    two = locked & (locked_faces.sum(axis=1) >= 2)
    held = mesh.embedded_only_faces[bad].any(axis=1)
    held |= mesh.embedded_only_vertex_mask[tets].any(axis=1)
    t, k = np.nonzero(locked_faces)
    bound = np.zeros(len(bad), dtype=bool)
    if len(t):
        faces = np.ascontiguousarray(tets[t[:, None], TET_FACES[k]])
        ceiling = face_rho_bounds(np.ascontiguousarray(mesh.points), faces)
        bound[t[ceiling < threshold]] = True
    return BadTets(
        threshold=threshold,
        count=len(bad),
        locked=int(locked.sum()),
        locked_two_faces=int(two.sum()),
        face_bound=int(bound.sum()),
        embedded=int(held.sum()),
    )


def input_angles(before: QualitySummary) -> tuple[float, float]:
    """The dihedral window of ``keep_angles``: the input's smallest and largest
    dihedral angle, in radians."""
    return (
        float(np.radians(before.dihedral_min_deg)),
        float(np.radians(before.dihedral_max_deg)),
    )


def worse_figure(
    final: TetMesh,
    before: QualitySummary,
    in_min: float,
    angles: tuple[float, float] | None,
) -> str:
    """Which figure of the report ``final`` makes worse than the input's ("" if
    none): the worst radius ratio (below ``in_min``), and with ``angles`` the
    smallest and largest dihedral angle, measured as the report measures them.

    The measures are kept (``quality.mesh_measures``): the mesh that passes is
    returned, and its summary, its bad tets and its cell arrays read them.
    """
    if len(final.tets) == 0:
        return ""
    meas = mesh_measures(final, keep=True)
    rho = np.where(meas[:, 0] > 0, meas[:, 1], -meas[:, 1])  # signed, as tet_qualities
    if angles is None:
        return "the worst radius ratio" if float(rho.min()) < in_min else ""
    if float(rho.min()) < in_min:
        return "the worst radius ratio"
    smallest = float(np.degrees(meas[:, 2].min()))
    largest = float(np.degrees(meas[:, 3].max()))
    return widened_angles(before, smallest, largest)


def angle_range(summary: QualitySummary) -> str:
    return f"{summary.dihedral_min_deg:.1f}-{summary.dihedral_max_deg:.1f} degrees"


def widened_angles(before: QualitySummary, smallest: float, largest: float) -> str:
    """Which dihedral figure of the report (``smallest`` and ``largest`` angle, in
    degrees) is worse than ``before``'s ("" if neither)."""
    if smallest < before.dihedral_min_deg:
        return "the smallest dihedral angle"
    if largest > before.dihedral_max_deg:
        return "the largest dihedral angle"
    return ""
