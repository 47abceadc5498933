#!/usr/bin/env python
"""Generate unoptimised Gmsh Delaunay tetrahedral meshes for the benchmarks.

Every mesh is produced with the Gmsh OpenCASCADE kernel, the default 3D
Delaunay algorithm and *all* Gmsh mesh optimisation switched off, so the
output is the raw Delaunay mesh that still contains slivers.  Files are
written as Gmsh 2.2 ASCII ``.msh`` with physical groups:

* one physical surface (tag 1, ``"boundary"``) holding every triangle of the
  outer boundary of the domain;
* one physical volume per geometric volume (tags 1, 2, ...), so every
  tetrahedron carries a ``gmsh:physical`` tag.

Material interfaces (``two_materials.msh``) are conformal because the
geometry is built with OCC ``fragment``.  Interface triangles are *not*
written as a physical surface; they are implied by the change of physical
volume tag across a face.

Usage
-----
::

    python benchmarks/make_meshes.py                      # medium set
    python benchmarks/make_meshes.py --sizes small,medium,large
    python benchmarks/make_meshes.py --out /tmp/meshes --format vtu,mesh
    python benchmarks/make_meshes.py --scales 0.85,0.9,1.1,1.25 --out /tmp/remeshed
"""

from __future__ import annotations

import argparse
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import gmsh
import numpy as np

DEFAULT_OUT = Path(__file__).resolve().parent / "meshes"
SIZE_CLASSES = ("small", "medium", "large")
EXTRA_FORMATS = ("vtu", "mesh")
BAD_TRIANGLE_GAMMA = 0.2


# ---------------------------------------------------------------------------
# Geometry builders.  Each returns the list of (name, volume tags) that become
# physical volumes, in the order of their physical tag (1, 2, ...).
# ---------------------------------------------------------------------------

VolumeGroups = list[tuple[str, list[int]]]


def _build_cube() -> VolumeGroups:
    """Build the unit cube ``[0, 1]^3``.

    Returns
    -------
    list of tuple of (str, list of int)
        Physical volume groups (name, OCC volume tags).
    """
    tag = gmsh.model.occ.addBox(0.0, 0.0, 0.0, 1.0, 1.0, 1.0)
    return [("domain", [tag])]


def _build_sphere() -> VolumeGroups:
    """Build the unit-radius ball centred at the origin.

    Returns
    -------
    list of tuple of (str, list of int)
        Physical volume groups (name, OCC volume tags).
    """
    tag = gmsh.model.occ.addSphere(0.0, 0.0, 0.0, 1.0)
    return [("domain", [tag])]


def _build_plate_holes() -> VolumeGroups:
    """Build a 4 x 2 x 0.5 plate with two cylindrical through-holes.

    The result is non-convex and has genus 2.

    Returns
    -------
    list of tuple of (str, list of int)
        Physical volume groups (name, OCC volume tags).
    """
    occ = gmsh.model.occ
    thickness = 0.5
    plate = occ.addBox(0.0, 0.0, 0.0, 4.0, 2.0, thickness)
    hole_a = occ.addCylinder(1.0, 1.0, 0.0, 0.0, 0.0, thickness, 0.4)
    hole_b = occ.addCylinder(3.0, 1.0, 0.0, 0.0, 0.0, thickness, 0.4)
    out, _ = occ.cut([(3, plate)], [(3, hole_a), (3, hole_b)])
    return [("domain", [tag for dim, tag in out if dim == 3])]


def _build_torus() -> VolumeGroups:
    """Build a solid torus with major radius 1 and minor radius 0.35.

    Returns
    -------
    list of tuple of (str, list of int)
        Physical volume groups (name, OCC volume tags).
    """
    tag = gmsh.model.occ.addTorus(0.0, 0.0, 0.0, 1.0, 0.35)
    return [("domain", [tag])]


def _build_two_materials() -> VolumeGroups:
    """Build the unit cube with an embedded ball (radius 0.3) at its centre.

    OCC ``fragment`` makes the sphere surface shared by both volumes, so the
    two materials are meshed conformally.

    Returns
    -------
    list of tuple of (str, list of int)
        ``[("matrix", ...), ("inclusion", ...)]``: physical tag 1 is the cube
        minus the ball, tag 2 is the ball.
    """
    occ = gmsh.model.occ
    box = occ.addBox(0.0, 0.0, 0.0, 1.0, 1.0, 1.0)
    ball = occ.addSphere(0.5, 0.5, 0.5, 0.3)
    _, out_map = occ.fragment([(3, box)], [(3, ball)])
    inclusion = sorted({tag for dim, tag in out_map[1] if dim == 3})
    matrix = sorted({tag for dim, tag in out_map[0] if dim == 3} - set(inclusion))
    return [("matrix", matrix), ("inclusion", inclusion)]


@dataclass(frozen=True)
class MeshSpec:
    """Description of one benchmark mesh.

    Attributes
    ----------
    filename : str
        Output file name (``.msh``).
    build : callable
        Geometry builder returning the physical volume groups.
    size_max : float
        Value of ``Mesh.MeshSizeMax`` (uniform target edge length).
    size_class : str
        One of ``"small"``, ``"medium"``, ``"large"``.
    note : str
        Expected tetrahedron count, for the user's orientation.
    """

    filename: str
    build: Callable[[], VolumeGroups] = field(compare=False)
    size_max: float
    size_class: str
    note: str = ""


# Sizes were tuned with Gmsh 4.15 (tet count scales like size_max**-3).
# two_materials uses 0.045 rather than 0.044: at 0.044 the OCC sphere pole gets
# a needle triangle (gamma 0.04) that caps every optimiser's min quality.
SPECS: tuple[MeshSpec, ...] = (
    MeshSpec("cube_small.msh", _build_cube, 0.10, "small", "~5k tets"),
    MeshSpec(
        "two_materials_small.msh", _build_two_materials, 0.10, "small", "~5k tets"
    ),
    MeshSpec("cube.msh", _build_cube, 0.0437, "medium", "~57k tets"),
    MeshSpec("sphere.msh", _build_sphere, 0.074, "medium", "~49k tets"),
    MeshSpec("plate_holes.msh", _build_plate_holes, 0.072, "medium", "~46k tets"),
    MeshSpec("torus.msh", _build_torus, 0.061, "medium", "~52k tets"),
    MeshSpec("two_materials.msh", _build_two_materials, 0.045, "medium", "~54k tets"),
    MeshSpec("cube_200k.msh", _build_cube, 0.0287, "large", "~197k tets"),
    MeshSpec("cube_445k.msh", _build_cube, 0.0220, "large", "~445k tets"),
    MeshSpec("cube_1m.msh", _build_cube, 0.0168, "large", "~983k tets"),
)


@dataclass
class MeshStats:
    """Counts and timing of one generated mesh.

    Attributes
    ----------
    path : Path
        Written ``.msh`` file.
    points : int
        Number of mesh nodes.
    tets : int
        Number of tetrahedra.
    boundary_triangles : int
        Number of triangles in the boundary physical surface.
    min_triangle_gamma : float
        Smallest radius ratio ``2 r_in / R_circ`` over all surface triangles
        (boundary and interfaces).  Surfaces are fixed for the optimisers,
        so a bad triangle here bounds the achievable tetrahedron quality.
    seconds : float
        Wall time of geometry construction plus meshing (without writing).
    """

    path: Path
    points: int
    tets: int
    boundary_triangles: int
    min_triangle_gamma: float
    seconds: float


def _set_options(size_max: float) -> None:
    """Set the Gmsh options shared by all benchmark meshes.

    Parameters
    ----------
    size_max : float
        Uniform maximum element size.
    """
    opt = gmsh.option.setNumber
    opt("General.Terminal", 0)
    opt("Mesh.Algorithm3D", 1)  # 1 = Delaunay (the Gmsh default)
    opt("Mesh.Optimize", 0)
    opt("Mesh.OptimizeNetgen", 0)
    opt("Mesh.MeshSizeMax", size_max)
    opt("Mesh.MeshSizeFactor", 1.0)
    opt("Mesh.MshFileVersion", 2.2)
    opt("Mesh.Binary", 0)
    opt("Mesh.SaveAll", 0)


def _count_elements(dim: int, tag: int = -1) -> int:
    """Count the mesh elements of dimension ``dim`` on entity ``tag``.

    Parameters
    ----------
    dim : int
        Entity dimension.
    tag : int, optional
        Entity tag; ``-1`` means all entities of that dimension.

    Returns
    -------
    int
        Number of elements.
    """
    _, elem_tags, _ = gmsh.model.mesh.getElements(dim, tag)
    return int(sum(len(t) for t in elem_tags))


def generate(spec: MeshSpec, out_dir: Path) -> MeshStats:
    """Generate one unoptimised Delaunay mesh and write it as MSH 2.2.

    Parameters
    ----------
    spec : MeshSpec
        What to mesh and how finely.
    out_dir : Path
        Directory for the output file (created if missing).

    Returns
    -------
    MeshStats
        Counts and timing of the generated mesh.
    """
    out_dir.mkdir(parents=True, exist_ok=True)
    path = out_dir / spec.filename
    gmsh.initialize(interruptible=False)
    try:
        _set_options(spec.size_max)
        gmsh.model.add(path.stem)
        start = time.perf_counter()
        groups = spec.build()
        gmsh.model.occ.synchronize()

        volumes = [(3, tag) for _, tags in groups for tag in tags]
        # combined=True drops the faces shared by two volumes (interfaces).
        boundary = gmsh.model.getBoundary(volumes, combined=True, oriented=False)
        boundary_surfaces = sorted({abs(tag) for _, tag in boundary})
        surf_group = gmsh.model.addPhysicalGroup(2, boundary_surfaces, tag=1)
        gmsh.model.setPhysicalName(2, surf_group, "boundary")
        for phys_tag, (name, tags) in enumerate(groups, start=1):
            gmsh.model.addPhysicalGroup(3, tags, tag=phys_tag)
            gmsh.model.setPhysicalName(3, phys_tag, name)

        gmsh.model.mesh.generate(3)
        seconds = time.perf_counter() - start

        node_tags, _, _ = gmsh.model.mesh.getNodes()
        _, tri_tags, _ = gmsh.model.mesh.getElements(2)
        gamma = gmsh.model.mesh.getElementQualities(np.concatenate(tri_tags), "gamma")
        stats = MeshStats(
            path=path,
            points=len(node_tags),
            tets=_count_elements(3),
            boundary_triangles=sum(_count_elements(2, s) for s in boundary_surfaces),
            min_triangle_gamma=float(np.min(gamma)),
            seconds=seconds,
        )
        gmsh.write(str(path))
    finally:
        gmsh.finalize()
    return stats


def write_copies(msh_path: Path, formats: list[str]) -> list[Path]:
    """Write additional copies of an MSH 2.2 file in other formats via meshio.

    Only tetrahedra and triangles are kept; the physical tag is stored as
    ``gmsh:physical`` (``.vtu``) or as the Medit reference (``.mesh``).

    Parameters
    ----------
    msh_path : Path
        Source ``.msh`` file (Gmsh 2.2 ASCII).
    formats : list of str
        Target extensions without the dot, e.g. ``["vtu", "mesh"]``.

    Returns
    -------
    list of Path
        Written files.
    """
    import meshio

    src = meshio.read(msh_path, file_format="gmsh")  # "gmsh22" is write-only
    cells = []
    refs = []
    physical = src.cell_data.get("gmsh:physical")
    for i, block in enumerate(src.cells):
        if block.type not in ("tetra", "triangle"):
            continue
        cells.append((block.type, block.data))
        if physical is not None:
            refs.append(np.asarray(physical[i], dtype=np.int32))
        else:
            refs.append(np.zeros(len(block.data), dtype=np.int32))
    written = []
    for fmt in formats:
        key = "medit:ref" if fmt == "mesh" else "gmsh:physical"
        mesh = meshio.Mesh(src.points, cells, cell_data={key: refs})
        target = msh_path.with_suffix("." + fmt)
        meshio.write(target, mesh)
        written.append(target)
    return written


def _parse_list(text: str, allowed: tuple[str, ...], what: str) -> list[str]:
    """Parse a comma-separated option value and validate its items.

    Parameters
    ----------
    text : str
        Comma-separated list (may be empty).
    allowed : tuple of str
        Accepted items.
    what : str
        Option name for the error message.

    Returns
    -------
    list of str
        The items, in the given order, without duplicates.
    """
    items = [s.strip().lower() for s in text.split(",") if s.strip()]
    bad = [s for s in items if s not in allowed]
    if bad:
        raise argparse.ArgumentTypeError(
            f"unknown {what} {', '.join(bad)}; choose from {', '.join(allowed)}"
        )
    return list(dict.fromkeys(items))


def _parse_scales(text: str) -> list[float]:
    """Parse ``--scales``: positive factors, in the given order, without duplicates."""
    try:
        factors = [float(x) for x in text.split(",") if x.strip()]
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"scales must be numbers, got {text!r}"
        ) from None
    if not factors or any(not 0.2 <= f <= 5.0 for f in factors):
        raise argparse.ArgumentTypeError(f"scales must lie in 0.2..5, got {text!r}")
    return list(dict.fromkeys(factors))


def scaled(spec: MeshSpec, factor: float) -> MeshSpec:
    """``spec`` with its element size times ``factor`` (the tet count goes like
    ``factor**-3``), written as ``NAME_FACTOR.msh`` unless ``factor`` is 1."""
    if factor == 1.0:
        return spec
    stem = spec.filename.removesuffix(".msh")
    return MeshSpec(
        f"{stem}_{factor:g}.msh",
        spec.build,
        spec.size_max * factor,
        spec.size_class,
        f"{spec.note}, element size x{factor:g}".lstrip(", "),
    )


def main(argv: list[str] | None = None) -> int:
    """Command-line entry point.

    Parameters
    ----------
    argv : list of str, optional
        Arguments (defaults to ``sys.argv[1:]``).

    Returns
    -------
    int
        Process exit code.
    """
    parser = argparse.ArgumentParser(
        description="Generate unoptimised Gmsh Delaunay tet meshes (MSH 2.2)."
    )
    parser.add_argument(
        "--out",
        type=Path,
        default=DEFAULT_OUT,
        help=f"output directory (default {DEFAULT_OUT})",
    )
    parser.add_argument(
        "--sizes",
        type=lambda s: _parse_list(s, SIZE_CLASSES, "size class"),
        default=["medium"],
        help="comma-separated size classes: small, medium, large (default medium)",
    )
    parser.add_argument(
        "--scales",
        type=_parse_scales,
        default=[1.0],
        help="comma-separated factors on each mesh's element size; a factor other "
        "than 1 writes NAME_FACTOR.msh, the same geometry re-meshed (default 1)",
    )
    parser.add_argument(
        "--format",
        type=lambda s: _parse_list(s, EXTRA_FORMATS, "format"),
        default=[],
        help="also write copies in these formats: vtu, mesh (default none)",
    )
    args = parser.parse_args(argv)

    specs = [
        scaled(s, f) for s in SPECS if s.size_class in args.sizes for f in args.scales
    ]
    header = (
        f"{'file':<26} {'points':>9} {'tets':>9} {'bnd tris':>9} "
        f"{'tri gamma':>9} {'seconds':>8}"
    )
    print(header)
    print("-" * len(header))
    for spec in specs:
        stats = generate(spec, args.out)
        print(
            f"{stats.path.name:<26} {stats.points:>9} {stats.tets:>9} "
            f"{stats.boundary_triangles:>9} {stats.min_triangle_gamma:>9.3f} "
            f"{stats.seconds:>8.2f}",
            flush=True,
        )
        if stats.min_triangle_gamma < BAD_TRIANGLE_GAMMA:
            print(
                f"  ! warning: a surface triangle has gamma "
                f"{stats.min_triangle_gamma:.3f}; it limits the reachable tet quality",
                flush=True,
            )
        if args.format:
            for extra in write_copies(stats.path, args.format):
                print(f"  + {extra.name}", flush=True)
    print(f"written to {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
