#!/usr/bin/env python
"""Graded tetrahedral meshes for the sizing benchmark (``sizing.py``).

Each case is a Gmsh OpenCASCADE solid meshed with a size field that makes the
elements 8-10 times smaller near a *feature* (a point, a plane, an axis or a
segment) than far from it, with the 3D Delaunay mesher and every Gmsh
optimiser off (``Mesh.Optimize 0``, ``Mesh.OptimizeNetgen 0``): the raw mesh a
user gets before any optimisation, slivers included.  The writing (MSH 2.2
ASCII, a "boundary" physical surface, one physical volume) is
``make_meshes.generate``'s.

Sizes follow the threshold law ``h(d) = h_min`` for ``d <= r0``, growing
linearly to ``h_max`` at ``d = r1`` and constant beyond, where ``d`` is the
distance to the feature; ``r0`` is the case's *fine-zone radius*.  Two cases
build it from Gmsh's ``Distance`` + ``Threshold`` fields (to a geometric point
and to a geometric curve), two from a ``MathEval`` expression of ``x, y, z``.

    python benchmarks/graded.py [--out DIR] [--small]

prints the cases' counts (the meshes are made by ``sizing.py`` itself too).
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable
from dataclasses import dataclass
from functools import partial
from pathlib import Path

import gmsh
import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

import make_meshes  # noqa: E402
from feature import Feature  # noqa: E402

# --small multiplies every element size by this (about 5x fewer tetrahedra);
# the geometry, the feature and the fine-zone radius stay.
SMALL_SCALE = 1.7


@dataclass(frozen=True)
class GradedCase:
    """One graded benchmark mesh.

    Attributes
    ----------
    name : str
        Short name; the mesh is written as ``NAME.msh``.
    build : callable
        ``build(h_min, h_max)`` makes the OCC solid and the size field in the
        current Gmsh model and returns ``make_meshes``'s volume groups.
    h_max : float
        Element size far from the feature.
    ratio : float
        ``h_max / h_min``.
    feature : Feature
        The refined feature, for the benchmark's distances.
    fine_radius : float
        ``r0``: within it the target size is ``h_min``.
    grow_to : float
        ``r1``: beyond it the target size is ``h_max``.
    note : str
        What the case stands for.
    """

    name: str
    build: Callable[[float, float], make_meshes.VolumeGroups]
    h_max: float
    ratio: float
    feature: Feature
    fine_radius: float
    grow_to: float
    note: str = ""


def _field_options() -> None:
    """Let the background field alone set the sizes (no boundary or curvature
    sizes mixed in), as Gmsh's manual advises for size fields."""
    opt = gmsh.option.setNumber
    opt("Mesh.MeshSizeExtendFromBoundary", 0)
    opt("Mesh.MeshSizeFromPoints", 0)
    opt("Mesh.MeshSizeFromCurvature", 0)


def _threshold(dist_field: int, h_min: float, h_max: float, r0: float, r1: float):
    """Gmsh ``Threshold`` field on ``dist_field``, set as the background field."""
    field = gmsh.model.mesh.field
    tag = field.add("Threshold")
    field.setNumber(tag, "InField", dist_field)
    field.setNumber(tag, "SizeMin", h_min)
    field.setNumber(tag, "SizeMax", h_max)
    field.setNumber(tag, "DistMin", r0)
    field.setNumber(tag, "DistMax", r1)
    field.setAsBackgroundMesh(tag)


def _math_eval(distance: str, h_min: float, h_max: float, r0: float, r1: float):
    """Gmsh ``MathEval`` field of the threshold law on a distance expression."""
    law = (
        f"{h_min!r} + {h_max - h_min!r} * "
        f"Min(1, Max(0, (({distance}) - {r0!r}) / {r1 - r0!r}))"
    )
    field = gmsh.model.mesh.field
    tag = field.add("MathEval")
    field.setString(tag, "F", law)
    field.setAsBackgroundMesh(tag)


def _entity_at(dim: int, lo: tuple[float, ...], hi: tuple[float, ...]) -> int:
    """The one entity of dimension ``dim`` inside the box ``lo``-``hi``."""
    found = gmsh.model.getEntitiesInBoundingBox(*lo, *hi, dim)
    if len(found) != 1:
        raise RuntimeError(f"expected one entity of dim {dim} there, got {found}")
    return found[0][1]


# Geometry and fields.  Each builder takes (h_min, h_max) and the case's
# r0 / r1 (bound with functools.partial below).


def _corner_box(h_min: float, h_max: float, *, r0: float, r1: float):
    """Box 1.2 x 1 x 0.8, refined at its corner (0, 0, 0): Distance to the
    corner's geometric point + Threshold."""
    occ = gmsh.model.occ
    tag = occ.addBox(0.0, 0.0, 0.0, 1.2, 1.0, 0.8)
    occ.synchronize()
    _field_options()
    corner = _entity_at(0, (-1e-6,) * 3, (1e-6,) * 3)
    dist = gmsh.model.mesh.field.add("Distance")
    gmsh.model.mesh.field.setNumbers(dist, "PointsList", [corner])
    _threshold(dist, h_min, h_max, r0, r1)
    return [("domain", [tag])]


BAND_ORIGIN = (1.2, 0.6, 0.4)
BAND_NORMAL = tuple(float(x) for x in np.array([1.0, 0.4, 0.0]) / np.hypot(1.0, 0.4))


def _band_slab(h_min: float, h_max: float, *, r0: float, r1: float):
    """Slab 2.4 x 1.2 x 0.8 with a refined band around a slanted plane through
    it (as around a material interface): MathEval of the plane distance."""
    tag = gmsh.model.occ.addBox(0.0, 0.0, 0.0, 2.4, 1.2, 0.8)
    gmsh.model.occ.synchronize()
    _field_options()
    (ox, oy, oz), (nx, ny, nz) = BAND_ORIGIN, BAND_NORMAL
    plane = f"(x - {ox!r}) * {nx!r} + (y - {oy!r}) * {ny!r} + (z - {oz!r}) * {nz!r}"
    plane = f"Fabs({plane})"
    _math_eval(plane, h_min, h_max, r0, r1)
    return [("domain", [tag])]


ELLIPSOID_AXES = (1.0, 0.6, 0.5)


def _axis_ellipsoid(h_min: float, h_max: float, *, r0: float, r1: float):
    """Ellipsoid of semi-axes 1, 0.6, 0.5, refined along its long (x) axis:
    MathEval of the distance to the axis."""
    occ = gmsh.model.occ
    tag = occ.addSphere(0.0, 0.0, 0.0, 1.0)
    occ.dilate([(3, tag)], 0.0, 0.0, 0.0, *ELLIPSOID_AXES)
    occ.synchronize()
    _field_options()
    _math_eval("Sqrt(y * y + z * z)", h_min, h_max, r0, r1)
    return [("domain", [tag])]


def _l_block(h_min: float, h_max: float, *, r0: float, r1: float):
    """L-shaped block (unit square minus its [0.5, 1]^2 quarter, 0.6 high),
    refined along the re-entrant edge x = y = 0.5: Distance to that geometric
    curve (sampled) + Threshold."""
    occ = gmsh.model.occ
    block = occ.addBox(0.0, 0.0, 0.0, 1.0, 1.0, 0.6)
    notch = occ.addBox(0.5, 0.5, 0.0, 0.5, 0.5, 0.6)
    out, _ = occ.cut([(3, block)], [(3, notch)])
    occ.synchronize()
    _field_options()
    eps = 1e-6
    edge = _entity_at(1, (0.5 - eps, 0.5 - eps, -eps), (0.5 + eps,) * 2 + (0.6 + eps,))
    field = gmsh.model.mesh.field
    dist = field.add("Distance")
    field.setNumbers(dist, "CurvesList", [edge])
    field.setNumber(dist, "Sampling", 200)
    _threshold(dist, h_min, h_max, r0, r1)
    return [("domain", [tag for dim, tag in out if dim == 3])]


def _case(name, build, h_max, ratio, feature, r0, r1, note) -> GradedCase:
    return GradedCase(
        name, partial(build, r0=r0, r1=r1), h_max, ratio, feature, r0, r1, note
    )


# Sizes tuned with Gmsh 4.15 for 35k-55k tetrahedra each (an estimate
# tets ~ 4.8 * integral of h^-3 dV, checked against the meshes).
CASES: tuple[GradedCase, ...] = (
    _case(
        "corner_box",
        _corner_box,
        0.08,
        10.0,
        Feature("point", (0.0, 0.0, 0.0)),
        0.12,
        0.9,
        "box refined 10x at a corner",
    ),
    _case(
        "band_slab",
        _band_slab,
        0.18,
        8.0,
        Feature("plane", BAND_ORIGIN, BAND_NORMAL),
        0.04,
        0.44,
        "slab with an 8x refined band around a slanted plane",
    ),
    _case(
        "axis_ellipsoid",
        _axis_ellipsoid,
        0.15,
        9.0,
        Feature("axis", (0.0, 0.0, 0.0), (1.0, 0.0, 0.0)),
        0.05,
        0.4,
        "ellipsoid refined 9x along its long axis",
    ),
    _case(
        "l_block",
        _l_block,
        0.09,
        8.0,
        Feature("segment", (0.5, 0.5, 0.0), (0.0, 0.0, 0.6)),
        0.05,
        0.4,
        "L-shaped block refined 8x along its re-entrant edge",
    ),
)


def make(
    case: GradedCase, out_dir: Path, *, scale: float = 1.0
) -> make_meshes.MeshStats:
    """Mesh one case (raw Delaunay, optimisers off) into ``out_dir/NAME.msh``.

    Parameters
    ----------
    case : GradedCase
        What to mesh.
    out_dir : Path
        Output folder (created if missing).
    scale : float, optional
        Factor on both element sizes (the ratio stays); ``SMALL_SCALE`` for
        ``--small``.

    Returns
    -------
    make_meshes.MeshStats
        Path, counts and meshing time.
    """
    h_max = case.h_max * scale
    build = partial(case.build, h_max / case.ratio, h_max)
    spec = make_meshes.MeshSpec(f"{case.name}.msh", build, h_max, "graded", case.note)
    return make_meshes.generate(spec, out_dir)


def main(argv: list[str] | None = None) -> int:
    """Make every case and print its counts."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=HERE / "meshes" / "graded")
    parser.add_argument("--small", action="store_true", help="coarser, ~5x fewer tets")
    ns = parser.parse_args(argv)
    scale = SMALL_SCALE if ns.small else 1.0
    for case in CASES:
        stats = make(case, ns.out, scale=scale)
        print(
            f"{stats.path.name:<20} {stats.points:>7} points {stats.tets:>7} tets "
            f"{stats.seconds:6.1f} s  ({case.note})",
            flush=True,
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
