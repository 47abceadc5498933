#!/usr/bin/env python
"""Run peer tetrahedral mesh optimisers and compare their results.

The peers are used the way a user would use them from Python:

* **Gmsh** (``run_gmsh``): open the mesh file, call the default 3D optimiser
  ``gmsh.model.mesh.optimize("", force=True)`` and write the result.  The
  "Netgen" optimiser is not used: it segfaults on a mesh loaded from file.
* **MMG3D** (``run_mmg``): read with meshio, hand points, tetrahedra (with
  material references) and boundary triangles to ``mmgpy.MmgMesh3D`` and run
  ``remesh(optim=1, nosurf=1)`` (the ``mmg3d -optim -nosurf`` mode: keep the
  local size of the input, do not touch the surface).  Note that ``-optim``
  still inserts and collapses *interior* vertices, so the vertex count changes.
* **TetGen** (``run_tetgen``): ``tetgen -rq100YQo/150`` on ``.node``/``.ele``
  files, if a ``tetgen`` executable is on ``PATH`` (skipped otherwise).
* **CGAL** (``run_cgal``): ``cgal_remesh.cpp``, compiled on first use where g++
  and CGAL's headers are installed: tetrahedral isotropic remeshing, 5
  iterations at the input's mean edge length, the boundary kept.

Command line (from the repository root)::

    python benchmarks/peers.py gmsh IN.msh OUT.msh
    python benchmarks/peers.py mmg IN.msh OUT.vtu
    python benchmarks/peers.py compare IN.msh [IN.msh ...] [--json FILE]

``compare`` runs every peer in its own subprocess, measures whole-process wall
time and peak resident memory (``os.wait4`` resource usage of that child, started
by a small launcher process so that this script's own memory does not count), and
evaluates the outputs with the quality measures defined here: radius ratio
``rho = 3 r_in / R_circ``, dihedral angles, inverted elements and whether the
boundary (and material interface) triangulation is unchanged.

Other scripts in ``benchmarks/`` can use the functions after
``sys.path.insert(0, str(Path(__file__).parent))`` and ``import peers``.
"""

from __future__ import annotations

import argparse
import json
import shutil
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

RESULT_PREFIX = "PEER_RESULT "
RHO_SLIVER = 0.01
PEERS = ("gmsh", "mmg", "tetgen", "cgal")
REF_KEYS = ("gmsh:physical", "medit:ref", "ref")
GMSH_READABLE = (".msh", ".mesh")

# Local tetrahedron faces (opposite vertex 0, 1, 2, 3) and the six edges
# expressed as pairs of faces: the dihedral angle at an edge is the angle
# between the two faces that do *not* contain the opposite vertices.
_FACES = np.array([[1, 2, 3], [0, 2, 3], [0, 1, 3], [0, 1, 2]])
_FACE_PAIRS = np.array([[0, 1], [0, 2], [0, 3], [1, 2], [1, 3], [2, 3]])


# ---------------------------------------------------------------------------
# Mesh container and I/O
# ---------------------------------------------------------------------------


@dataclass
class TetMesh:
    """A tetrahedral mesh with optional material and boundary references.

    Attributes
    ----------
    points : ndarray of float64, shape (n, 3)
        Vertex coordinates.
    tets : ndarray of int32, shape (m, 4)
        Tetrahedra as 0-based vertex indices.
    tet_refs : ndarray of int32, shape (m,)
        Material reference per tetrahedron (0 when unknown).
    triangles : ndarray of int32, shape (k, 3)
        Boundary (and possibly interface) triangles; may be empty.
    tri_refs : ndarray of int32, shape (k,)
        Reference per triangle.
    """

    points: NDArray[np.float64]
    tets: NDArray[np.int32]
    tet_refs: NDArray[np.int32]
    triangles: NDArray[np.int32] = field(
        default_factory=lambda: np.zeros((0, 3), dtype=np.int32)
    )
    tri_refs: NDArray[np.int32] = field(
        default_factory=lambda: np.zeros(0, dtype=np.int32)
    )


def _cell_refs(mesh: Any, block: int) -> NDArray[np.int32] | None:
    """Return the integer reference array of a meshio cell block, if any.

    Parameters
    ----------
    mesh : meshio.Mesh
        Mesh read by meshio.
    block : int
        Index of the cell block.

    Returns
    -------
    ndarray of int32 or None
        The first of ``gmsh:physical``, ``medit:ref``, ``ref`` (or any other
        integer cell data) found for that block.
    """
    keys = [k for k in REF_KEYS if k in mesh.cell_data]
    keys += [
        k
        for k, v in mesh.cell_data.items()
        if k not in keys and np.issubdtype(np.asarray(v[block]).dtype, np.integer)
    ]
    for key in keys:
        data = np.asarray(mesh.cell_data[key][block])
        if data.ndim == 1:
            return data.astype(np.int32)
    return None


def read_tet_mesh(path: str | Path) -> TetMesh:
    """Read a tetrahedral mesh (any meshio format; ``.msh`` as Gmsh).

    Parameters
    ----------
    path : str or Path
        Mesh file.

    Returns
    -------
    TetMesh
        All ``tetra`` blocks and all ``triangle`` blocks, concatenated.
    """
    import meshio

    path = Path(path)
    fmt = "gmsh" if path.suffix == ".msh" else None
    raw = meshio.read(path, file_format=fmt)
    parts: dict[str, list[tuple[NDArray[np.int32], NDArray[np.int32]]]] = {
        "tetra": [],
        "triangle": [],
    }
    for i, block in enumerate(raw.cells):
        if block.type in parts:
            data = np.asarray(block.data, dtype=np.int32)
            refs = _cell_refs(raw, i)
            if refs is None:
                refs = np.zeros(len(data), dtype=np.int32)
            parts[block.type].append((data, refs))
    if not parts["tetra"]:
        raise ValueError(f"{path}: no tetrahedra found")

    def _join(items: list, width: int) -> tuple[NDArray[np.int32], NDArray[np.int32]]:
        if not items:
            return np.zeros((0, width), dtype=np.int32), np.zeros(0, dtype=np.int32)
        return (
            np.concatenate([c for c, _ in items]).astype(np.int32),
            np.concatenate([r for _, r in items]).astype(np.int32),
        )

    tets, tet_refs = _join(parts["tetra"], 4)
    tris, tri_refs = _join(parts["triangle"], 3)
    points = np.ascontiguousarray(raw.points[:, :3], dtype=np.float64)
    return TetMesh(points, tets, tet_refs, tris, tri_refs)


def write_tet_mesh(path: str | Path, mesh: TetMesh) -> None:
    """Write a tetrahedral mesh with meshio.

    ``.msh`` is written as Gmsh 2.2 ASCII with the references as
    ``gmsh:physical`` (and ``gmsh:geometrical``); other formats store them as
    ``gmsh:physical`` cell data (the Medit writer uses it as the reference).

    Parameters
    ----------
    path : str or Path
        Output file; the format follows the extension.
    mesh : TetMesh
        Mesh to write.
    """
    import meshio

    path = Path(path)
    cells = [("tetra", mesh.tets)]
    refs = [mesh.tet_refs]
    if len(mesh.triangles):
        cells.append(("triangle", mesh.triangles))
        refs.append(mesh.tri_refs)
    cell_data: dict[str, list[NDArray[np.int32]]] = {"gmsh:physical": refs}
    if path.suffix == ".msh":
        cell_data["gmsh:geometrical"] = refs
        out = meshio.Mesh(mesh.points, cells, cell_data=cell_data)
        meshio.write(path, out, file_format="gmsh22", binary=False)
    else:
        meshio.write(path, meshio.Mesh(mesh.points, cells, cell_data=cell_data))


# ---------------------------------------------------------------------------
# Peer runners
# ---------------------------------------------------------------------------


@dataclass
class PeerRun:
    """Outcome of one in-process peer run.

    Attributes
    ----------
    peer : str
        Peer name.
    in_path, out_path : str
        Input and output files.
    points_in, points_out : int
        Vertex counts before and after.
    tets_in, tets_out : int
        Tetrahedron counts before and after.
    read_seconds, optimise_seconds, write_seconds : float
        Wall time of the three stages inside the process.
    notes : list of str
        Free-form remarks (e.g. peer statistics).
    """

    peer: str
    in_path: str
    out_path: str
    points_in: int = 0
    points_out: int = 0
    tets_in: int = 0
    tets_out: int = 0
    read_seconds: float = 0.0
    optimise_seconds: float = 0.0
    write_seconds: float = 0.0
    notes: list[str] = field(default_factory=list)


def _gmsh_counts() -> tuple[int, int]:
    """Return (nodes, tetrahedra) of the current Gmsh model.

    Returns
    -------
    tuple of int
        Number of nodes and of 3D elements.
    """
    import gmsh

    nodes, _, _ = gmsh.model.mesh.getNodes()
    _, elems, _ = gmsh.model.mesh.getElements(3)
    return len(nodes), int(sum(len(e) for e in elems))


def run_gmsh(in_path: str | Path, out_path: str | Path) -> PeerRun:
    """Optimise a mesh with Gmsh's default tetrahedral optimiser.

    Parameters
    ----------
    in_path : str or Path
        Input mesh.  ``.msh`` and ``.mesh`` are opened by Gmsh directly; other
        formats (e.g. ``.vtu``) are converted to a temporary ``.msh`` with
        meshio first (counted as read time).
    out_path : str or Path
        Output mesh.  ``.msh`` (written as MSH 2.2 ASCII), ``.mesh`` and
        ``.vtk`` are written by Gmsh; anything else via a temporary ``.msh``
        and meshio.

    Returns
    -------
    PeerRun
        Counts and stage timings.
    """
    import gmsh

    in_path, out_path = Path(in_path), Path(out_path)
    run = PeerRun("gmsh", str(in_path), str(out_path))
    gmsh.initialize(interruptible=False)
    try:
        gmsh.option.setNumber("General.Terminal", 0)
        start = time.perf_counter()
        if in_path.suffix in GMSH_READABLE:
            gmsh.open(str(in_path))
        else:
            with tempfile.TemporaryDirectory() as tmp:
                tmp_msh = Path(tmp) / "in.msh"
                write_tet_mesh(tmp_msh, read_tet_mesh(in_path))
                gmsh.open(str(tmp_msh))
        run.read_seconds = time.perf_counter() - start
        run.points_in, run.tets_in = _gmsh_counts()

        start = time.perf_counter()
        # "" = default optimiser; "Netgen" segfaults on meshes loaded from file.
        gmsh.model.mesh.optimize("", force=True)
        run.optimise_seconds = time.perf_counter() - start
        run.points_out, run.tets_out = _gmsh_counts()

        start = time.perf_counter()
        gmsh.option.setNumber("Mesh.MshFileVersion", 2.2)
        gmsh.option.setNumber("Mesh.Binary", 0)
        gmsh.option.setNumber("Mesh.SaveAll", 0)
        if out_path.suffix in (".msh", ".mesh", ".vtk"):
            gmsh.write(str(out_path))
        else:
            with tempfile.TemporaryDirectory() as tmp:
                tmp_msh = Path(tmp) / "out.msh"
                gmsh.write(str(tmp_msh))
                write_tet_mesh(out_path, read_tet_mesh(tmp_msh))
        run.write_seconds = time.perf_counter() - start
    finally:
        gmsh.finalize()
    return run


def run_mmg(
    in_path: str | Path,
    out_path: str | Path,
    *,
    noinsert: bool = False,
    verbose: int = -1,
) -> PeerRun:
    """Optimise a mesh with MMG3D (``-optim -nosurf``) through mmgpy.

    The tetrahedra are passed with their material references, so MMG keeps
    material interfaces as internal boundaries; boundary triangles from the
    file are passed too when present.  MMG adds the missing interface
    triangles itself, so the output may contain more triangles than the input.

    Parameters
    ----------
    in_path : str or Path
        Input mesh (any meshio format).
    out_path : str or Path
        Output mesh (any meshio format; ``.vtu`` recommended).
    noinsert : bool, optional
        Also pass ``noinsert=1`` (no vertex insertion/collapse; keeps the
        vertex count).  Default ``False`` (plain ``-optim -nosurf``).
    verbose : int, optional
        MMG verbosity (``-1`` silent).

    Returns
    -------
    PeerRun
        Counts and stage timings; ``notes`` holds MMG's own statistics.
    """
    import mmgpy

    run = PeerRun("mmg", str(in_path), str(out_path))
    start = time.perf_counter()
    src = read_tet_mesh(in_path)
    run.read_seconds = time.perf_counter() - start
    run.points_in, run.tets_in = len(src.points), len(src.tets)

    start = time.perf_counter()
    mmg = mmgpy.MmgMesh3D()
    # set_triangles() fails unless the sizes were declared first.
    mmg.set_mesh_size(
        vertices=len(src.points), tetrahedra=len(src.tets), triangles=len(src.triangles)
    )
    mmg.set_vertices(src.points)
    # The .pyi stub says int64 refs; the binding converts either way.
    mmg.set_tetrahedra(src.tets, src.tet_refs.astype(np.int64))
    if len(src.triangles):
        mmg.set_triangles(src.triangles, src.tri_refs.astype(np.int64))
    stats = mmg.remesh(optim=1, nosurf=1, noinsert=int(noinsert), verbose=verbose)
    points = np.asarray(mmg.get_vertices(), dtype=np.float64)
    tets, tet_refs = mmg.get_tetrahedra_with_refs()
    tris, tri_refs = mmg.get_triangles_with_refs()
    run.optimise_seconds = time.perf_counter() - start
    run.points_out, run.tets_out = len(points), len(tets)
    run.notes.append(
        "mmg: "
        + ", ".join(
            f"{k}={stats[k]:.4g}" if isinstance(stats[k], float) else f"{k}={stats[k]}"
            for k in (
                "vertices_before",
                "vertices_after",
                "triangles_before",
                "triangles_after",
                "quality_min_after",
                "return_code",
            )
            if k in stats
        )
    )

    start = time.perf_counter()
    out = TetMesh(
        points,
        np.asarray(tets, dtype=np.int32),
        np.asarray(tet_refs, dtype=np.int32),
        np.asarray(tris, dtype=np.int32).reshape(-1, 3),
        np.asarray(tri_refs, dtype=np.int32),
    )
    write_tet_mesh(out_path, out)
    run.write_seconds = time.perf_counter() - start
    return run


def tetgen_executable() -> str | None:
    """Return the path of the ``tetgen`` executable, or ``None``.

    Returns
    -------
    str or None
        Result of ``shutil.which("tetgen")``.
    """
    return shutil.which("tetgen")


def _write_tetgen(stem: Path, mesh: TetMesh) -> None:
    """Write ``stem.node`` and ``stem.ele`` (0-based, with region attribute).

    Parameters
    ----------
    stem : Path
        File name without extension.
    mesh : TetMesh
        Mesh to write.
    """
    n = len(mesh.points)
    node_rows = np.column_stack([np.arange(n), mesh.points])
    np.savetxt(
        f"{stem}.node",
        node_rows,
        fmt=["%d", "%.17g", "%.17g", "%.17g"],
        header=f"{n} 3 0 0",
        comments="",
    )
    m = len(mesh.tets)
    ele_rows = np.column_stack([np.arange(m), mesh.tets, mesh.tet_refs])
    np.savetxt(f"{stem}.ele", ele_rows, fmt="%d", header=f"{m} 4 1", comments="")


def _read_tetgen(stem: Path) -> TetMesh:
    """Read ``stem.node`` and ``stem.ele`` written by TetGen.

    Parameters
    ----------
    stem : Path
        File name without extension.

    Returns
    -------
    TetMesh
        The mesh (region attribute, if any, as tetrahedron reference).
    """
    nodes = np.loadtxt(f"{stem}.node", skiprows=1, comments="#", ndmin=2)
    eles = np.loadtxt(f"{stem}.ele", skiprows=1, comments="#", ndmin=2)
    first = int(nodes[0, 0])
    points = nodes[:, 1:4].astype(np.float64)
    tets = eles[:, 1:5].astype(np.int32) - first
    refs = (
        eles[:, 5].astype(np.int32)
        if eles.shape[1] > 5
        else np.zeros(len(tets), np.int32)
    )
    return TetMesh(points, tets, refs)


def run_tetgen(
    in_path: str | Path, out_path: str | Path, *, switches: str = "-rq100YQo/150"
) -> PeerRun:
    """Optimise a mesh with the TetGen command-line program (Debian's 1.5.0).

    Raises ``FileNotFoundError`` if the executable is missing.

    Parameters
    ----------
    in_path : str or Path
        Input mesh (any meshio format).
    out_path : str or Path
        Output mesh (any meshio format).
    switches : str, optional
        TetGen switches, one argument: ``-r`` reconstruct the given mesh,
        ``-q100`` a radius-edge bound so loose that it adds almost no vertex
        (its mesh optimisation, flips and smoothing, is what runs), ``-Y``
        keep the boundary, ``-Q`` quiet, ``-o/150`` optimise toward dihedral
        angles below 150 degrees.

    Returns
    -------
    PeerRun
        Counts and stage timings (optimise time includes TetGen's file I/O).
    """
    exe = tetgen_executable()
    if exe is None:
        raise FileNotFoundError("tetgen executable not found on PATH")

    def command(src: TetMesh, tmp: Path) -> tuple[list[str], Path]:
        _write_tetgen(tmp / "mesh.1", src)
        return [exe, switches, str(tmp / "mesh.1")], tmp / "mesh.2"

    return _run_program("tetgen", in_path, out_path, command, _read_tetgen)


def _run_program(
    name: str,
    in_path: str | Path,
    out_path: str | Path,
    command: Callable[[TetMesh, Path], tuple[list[str], Path]],
    read_result: Callable[[Path], TetMesh],
) -> PeerRun:
    """Run a peer program on files in a temporary folder, timed by stage.

    ``command(mesh, folder)`` writes the program's input there and returns its
    argument list and the path ``read_result(path)`` reads the result from.
    """
    run = PeerRun(name, str(in_path), str(out_path))
    start = time.perf_counter()
    src = read_tet_mesh(in_path)
    run.read_seconds = time.perf_counter() - start
    run.points_in, run.tets_in = len(src.points), len(src.tets)
    with tempfile.TemporaryDirectory() as tmp:
        cmd, result_path = command(src, Path(tmp))
        start = time.perf_counter()
        subprocess.run(cmd, check=True, capture_output=True)
        run.optimise_seconds = time.perf_counter() - start
        result = read_result(result_path)
    run.points_out, run.tets_out = len(result.points), len(result.tets)
    start = time.perf_counter()
    write_tet_mesh(out_path, result)
    run.write_seconds = time.perf_counter() - start
    return run


CGAL_SOURCE = Path(__file__).resolve().with_name("cgal_remesh.cpp")
CGAL_BINARY = CGAL_SOURCE.parent / ".build" / "cgal_remesh"
CGAL_HEADER = Path("/usr/include/CGAL/tetrahedral_remeshing.h")
CGAL_ITERATIONS = 5


def cgal_executable() -> str | None:
    """Return the CGAL remeshing driver, compiling it first if needed, or ``None``.

    Needs ``g++`` and CGAL's headers (Debian: ``apt-get install libcgal-dev``);
    the binary goes to ``benchmarks/.build/`` and is rebuilt when the source is
    newer.

    Returns
    -------
    str or None
        Path of the executable, ``None`` where it cannot be built.
    """
    compiler = shutil.which("g++")
    if compiler is None or not CGAL_HEADER.exists():
        return None
    if (
        not CGAL_BINARY.exists()
        or CGAL_BINARY.stat().st_mtime < CGAL_SOURCE.stat().st_mtime
    ):
        CGAL_BINARY.parent.mkdir(exist_ok=True)
        cmd = [compiler, "-O2", "-std=c++17", "-DNDEBUG", str(CGAL_SOURCE)]
        cmd += ["-o", str(CGAL_BINARY), "-lgmp", "-lmpfr"]
        if subprocess.run(cmd, capture_output=True).returncode != 0:
            return None
    return str(CGAL_BINARY)


def _write_medit(path: Path, mesh: TetMesh) -> None:
    """Medit ASCII with the boundary and interface triangles, regions from 1."""
    bnd, ifc = surface_faces(mesh)
    tris = np.vstack([bnd, ifc]) if len(ifc) else bnd
    refs = np.asarray(mesh.tet_refs, dtype=np.int64)
    refs = refs - refs.min() + 1  # CGAL: subdomain 0 is the outside
    with open(path, "w") as f:
        f.write(f"MeshVersionFormatted 1\nDimension 3\nVertices\n{len(mesh.points)}\n")
        rows = np.column_stack([mesh.points, np.zeros(len(mesh.points))])
        np.savetxt(f, rows, fmt="%.17g %.17g %.17g %d")
        f.write(f"Triangles\n{len(tris)}\n")
        np.savetxt(f, np.column_stack([tris + 1, np.ones(len(tris), int)]), fmt="%d")
        f.write(f"Tetrahedra\n{len(mesh.tets)}\n")
        np.savetxt(f, np.column_stack([mesh.tets + 1, refs]), fmt="%d")
        f.write("End\n")


def _read_medit(path: Path) -> TetMesh:
    """Vertices and tetrahedra of a Medit ASCII file, in double precision.

    (meshio reads a ``MeshVersionFormatted 1`` file, which CGAL writes, in
    single precision, as the format says: every vertex would seem moved.)
    """
    words = Path(path).read_text().split()
    at = {w: i for i, w in enumerate(words) if w in ("Vertices", "Tetrahedra")}
    i = at["Vertices"]
    n = int(words[i + 1])
    nodes = np.array(words[i + 2 : i + 2 + 4 * n], dtype=np.float64).reshape(n, 4)
    i = at["Tetrahedra"]
    m = int(words[i + 1])
    eles = np.array(words[i + 2 : i + 2 + 5 * m], dtype=np.int64).reshape(m, 5)
    return TetMesh(nodes[:, :3], (eles[:, :4] - 1).astype(np.int32), eles[:, 4])


def run_cgal(in_path: str | Path, out_path: str | Path) -> PeerRun:
    """CGAL's tetrahedral isotropic remeshing, ``CGAL_ITERATIONS`` iterations.

    The target edge length is the input's mean edge; boundary and interface
    triangles are given to CGAL and not remeshed (``remesh_boundaries(false)``).
    The vertex count changes (CGAL splits and collapses edges).

    Parameters
    ----------
    in_path : str or Path
        Input mesh (any meshio format).
    out_path : str or Path
        Output mesh (any meshio format).

    Returns
    -------
    PeerRun
        Counts and stage timings (optimise time includes the file I/O).
    """
    exe = cgal_executable()
    if exe is None:
        raise FileNotFoundError("CGAL remeshing driver unavailable (g++, libcgal-dev)")

    def command(src: TetMesh, tmp: Path) -> tuple[list[str], Path]:
        edges = src.points[src.tets[:, _FACE_PAIRS[:, 0]]]
        edges = edges - src.points[src.tets[:, _FACE_PAIRS[:, 1]]]
        target = float(np.linalg.norm(edges, axis=2).mean())
        _write_medit(tmp / "in.mesh", src)
        cmd = [exe, str(tmp / "in.mesh"), str(tmp / "out.mesh"), repr(target)]
        return [*cmd, str(CGAL_ITERATIONS)], tmp / "out.mesh"

    return _run_program("cgal", in_path, out_path, command, _read_medit)


RUNNERS = {"gmsh": run_gmsh, "mmg": run_mmg, "tetgen": run_tetgen, "cgal": run_cgal}
DEFAULT_SUFFIX = {
    "gmsh": ".msh",
    "mmg": ".vtu",
    "mmg-noinsert": ".vtu",
    "tetgen": ".vtu",
    "cgal": ".vtu",
}


# ---------------------------------------------------------------------------
# Quality measures (vectorised numpy; stand-alone on purpose)
# ---------------------------------------------------------------------------


def _tet_vectors(
    points: NDArray[np.float64], tets: NDArray[np.integer]
) -> tuple[NDArray[np.float64], ...]:
    """Edge vectors from vertex 0 and the four face area vectors.

    Parameters
    ----------
    points : ndarray, shape (n, 3)
        Vertex coordinates.
    tets : ndarray, shape (m, 4)
        Tetrahedra.

    Returns
    -------
    a, b, c : ndarray, shape (m, 3)
        ``p1 - p0``, ``p2 - p0``, ``p3 - p0``.
    areas : ndarray, shape (m, 4, 3)
        Twice the area vector of the face opposite each vertex, pointing
        towards that vertex for positively oriented tetrahedra.
    """
    p = points[tets]
    a, b, c = p[:, 1] - p[:, 0], p[:, 2] - p[:, 0], p[:, 3] - p[:, 0]
    m1, m2, m3 = np.cross(b, c), np.cross(c, a), np.cross(a, b)
    m0 = -(m1 + m2 + m3)
    return a, b, c, np.stack([m0, m1, m2, m3], axis=1)


def tet_quality(
    points: NDArray[np.float64], tets: NDArray[np.integer]
) -> dict[str, NDArray[np.float64]]:
    """Per-tetrahedron quality measures.

    The radius ratio uses the closed form ``rho = 3 D^2 / (S |N|)`` with
    ``a, b, c = p1 - p0, p2 - p0, p3 - p0``, ``D = a . (b x c)``,
    ``N = |a|^2 (b x c) + |b|^2 (c x a) + |c|^2 (a x b)`` and ``S`` the sum of
    the four face areas; ``rho = 1`` for the regular tetrahedron and ``0``
    for degenerate ones.  Dihedral angles come from the face normals:
    ``cos(theta_kl) = -n_k . n_l`` for the faces opposite vertices k and l.

    Parameters
    ----------
    points : ndarray, shape (n, 3)
        Vertex coordinates.
    tets : ndarray, shape (m, 4)
        Tetrahedra.

    Returns
    -------
    dict of str to ndarray, each shape (m,)
        ``det`` (six times the signed volume), ``rho`` (radius ratio, 0 for
        degenerate elements), ``min_dihedral`` and ``max_dihedral`` (degrees).
    """
    a, b, c, areas = _tet_vectors(
        np.asarray(points, dtype=np.float64), np.asarray(tets)
    )
    det = np.einsum("ij,ij->i", a, areas[:, 1])
    n_vec = (
        np.einsum("ij,ij->i", a, a)[:, None] * areas[:, 1]
        + np.einsum("ij,ij->i", b, b)[:, None] * areas[:, 2]
        + np.einsum("ij,ij->i", c, c)[:, None] * areas[:, 3]
    )
    face_norm = np.linalg.norm(areas, axis=2)  # (m, 4): twice the face areas
    surface = 0.5 * face_norm.sum(axis=1)
    denom = surface * np.linalg.norm(n_vec, axis=1)
    with np.errstate(divide="ignore", invalid="ignore"):
        rho = np.where(denom > 0, 3.0 * det**2 / denom, 0.0)
        unit = areas / face_norm[:, :, None]
        cosines = -np.einsum(
            "ijk,ijk->ij", unit[:, _FACE_PAIRS[:, 0]], unit[:, _FACE_PAIRS[:, 1]]
        )
    angles = np.degrees(np.arccos(np.clip(cosines, -1.0, 1.0)))
    # Elements with a zero-area face have undefined angles: report 0 / 180.
    finite = np.isfinite(angles).all(axis=1)
    min_dih = np.zeros(len(det))
    max_dih = np.full(len(det), 180.0)
    min_dih[finite] = angles[finite].min(axis=1)
    max_dih[finite] = angles[finite].max(axis=1)
    return {
        "det": det,
        "rho": np.clip(rho, 0.0, 1.0),
        "min_dihedral": min_dih,
        "max_dihedral": max_dih,
    }


def quality_summary(
    points: NDArray[np.float64], tets: NDArray[np.integer]
) -> dict[str, float]:
    """Summarise the quality of a tetrahedral mesh.

    Parameters
    ----------
    points : ndarray, shape (n, 3)
        Vertex coordinates.
    tets : ndarray, shape (m, 4)
        Tetrahedra.

    Returns
    -------
    dict of str to float
        ``points`` (vertices referenced by tetrahedra), ``tets``, ``rho_min``,
        ``rho_mean``, ``rho_below`` (count of ``rho < 0.01``),
        ``dihedral_min``, ``dihedral_max`` (degrees) and ``inverted``
        (count of tetrahedra with negative signed volume).
    """
    q = tet_quality(points, tets)
    return {
        "points": int(len(np.unique(tets))),
        "tets": int(len(tets)),
        "rho_min": float(q["rho"].min()),
        "rho_mean": float(q["rho"].mean()),
        "rho_below": int(np.count_nonzero(q["rho"] < RHO_SLIVER)),
        "dihedral_min": float(q["min_dihedral"].min()),
        "dihedral_max": float(q["max_dihedral"].max()),
        "inverted": int(np.count_nonzero(q["det"] < 0)),
    }


# ---------------------------------------------------------------------------
# Boundary / interface preservation checks
# ---------------------------------------------------------------------------


def _face_table(
    tets: NDArray[np.integer],
) -> tuple[NDArray[np.int64], NDArray[np.int64]]:
    """Unique faces of a tetrahedral mesh and, per face, its incident tets.

    Parameters
    ----------
    tets : ndarray, shape (m, 4)
        Tetrahedra.

    Returns
    -------
    faces : ndarray of int64, shape (f, 3)
        Sorted vertex triples of all distinct faces.
    owners : ndarray of int64, shape (f, 2)
        Indices of the one or two incident tetrahedra (``-1`` if only one).
    """
    all_faces = np.sort(
        np.asarray(tets, dtype=np.int64)[:, _FACES].reshape(-1, 3), axis=1
    )
    faces, inverse = np.unique(all_faces, axis=0, return_inverse=True)
    inverse = inverse.reshape(-1)
    order = np.argsort(inverse, kind="stable")
    sorted_ids = inverse[order]
    tet_of = order // 4
    first = np.searchsorted(sorted_ids, np.arange(len(faces)), side="left")
    last = np.searchsorted(sorted_ids, np.arange(len(faces)), side="right") - 1
    owners = np.column_stack([tet_of[first], np.where(last > first, tet_of[last], -1)])
    return faces, owners


def surface_faces(mesh: TetMesh) -> tuple[NDArray[np.int64], NDArray[np.int64]]:
    """Boundary faces and material-interface faces of a tetrahedral mesh.

    Parameters
    ----------
    mesh : TetMesh
        Mesh with tetrahedron references.

    Returns
    -------
    boundary : ndarray of int64, shape (b, 3)
        Faces with exactly one incident tetrahedron.
    interface : ndarray of int64, shape (i, 3)
        Faces whose two tetrahedra have different references.
    """
    faces, owners = _face_table(mesh.tets)
    single = owners[:, 1] < 0
    refs = mesh.tet_refs
    inner = ~single
    differ = np.zeros(len(faces), dtype=bool)
    differ[inner] = refs[owners[inner, 0]] != refs[owners[inner, 1]]
    return faces[single], faces[differ]


def _faces_as_coordinates(
    points: NDArray[np.float64], faces: NDArray[np.int64], decimals: int
) -> set[tuple[float, ...]]:
    """Represent faces by their rounded, sorted vertex coordinates.

    Parameters
    ----------
    points : ndarray, shape (n, 3)
        Vertex coordinates.
    faces : ndarray, shape (f, 3)
        Faces as vertex indices.
    decimals : int
        Rounding of the coordinates (tolerates ASCII round trips).

    Returns
    -------
    set of tuple of float
        One 9-tuple per face, independent of vertex numbering and order.
    """
    coords = np.round(points[faces], decimals)  # (f, 3, 3)
    order = np.lexsort((coords[:, :, 2], coords[:, :, 1], coords[:, :, 0]), axis=1)
    coords = np.take_along_axis(coords, order[:, :, None], axis=1)
    return set(map(tuple, coords.reshape(len(faces), 9).tolist()))


def surface_check(
    reference: TetMesh, result: TetMesh, decimals: int = 10
) -> dict[str, Any]:
    """Check that boundary and interface triangulations are unchanged.

    Parameters
    ----------
    reference : TetMesh
        Input mesh.
    result : TetMesh
        Optimised mesh.
    decimals : int, optional
        Coordinate rounding used for matching vertices.

    Returns
    -------
    dict
        ``boundary_same`` / ``interface_same`` (bool), the face counts
        ``boundary_faces`` / ``interface_faces`` of the result, and
        ``boundary_vertices_moved`` (input boundary vertices not found at the
        same position in the result).
    """
    ref_bnd, ref_ifc = surface_faces(reference)
    res_bnd, res_ifc = surface_faces(result)
    ref_bnd_set = _faces_as_coordinates(reference.points, ref_bnd, decimals)
    res_bnd_set = _faces_as_coordinates(result.points, res_bnd, decimals)
    ref_ifc_set = _faces_as_coordinates(reference.points, ref_ifc, decimals)
    res_ifc_set = _faces_as_coordinates(result.points, res_ifc, decimals)
    ref_vertices = np.round(reference.points[np.unique(ref_bnd)], decimals)
    res_vertices = set(map(tuple, np.round(result.points, decimals).tolist()))
    moved = sum(tuple(v) not in res_vertices for v in ref_vertices.tolist())
    return {
        "boundary_same": ref_bnd_set == res_bnd_set,
        "interface_same": ref_ifc_set == res_ifc_set,
        "boundary_faces": len(res_bnd),
        "interface_faces": len(res_ifc),
        "boundary_vertices_moved": int(moved),
    }


# ---------------------------------------------------------------------------
# Comparison driver
# ---------------------------------------------------------------------------


@dataclass
class ProcessStats:
    """Whole-process measurements of one peer subprocess.

    Attributes
    ----------
    wall_seconds : float
        Wall time from spawn to exit.
    peak_rss_mb : float
        Peak resident set size of the child (``ru_maxrss``), MiB.
    returncode : int
        Exit code.
    run : dict or None
        The ``PeerRun`` the child reported, as a dict.
    log : str
        Combined stdout/stderr of the child.
    cpu_seconds : float
        User + system CPU time of the child (``ru_utime + ru_stime``): unlike
        the wall time, it does not grow when other processes share the cores.
    """

    wall_seconds: float
    peak_rss_mb: float
    returncode: int
    run: dict[str, Any] | None
    log: str
    cpu_seconds: float = 0.0


# A small process that starts the measured one and reports its wall time, peak
# memory and CPU time.  Linux carries a process's memory high-water mark across
# exec, so a child forked from this script would report this script's own
# resident memory (the meshes it read) as its peak if that is larger; forked
# from this launcher it starts from a few MB.
_LAUNCHER = """
import os, subprocess, sys, time
start = time.perf_counter()
proc = subprocess.Popen(sys.argv[2:])
_, status, usage = os.wait4(proc.pid, 0)
wall = time.perf_counter() - start
with open(sys.argv[1], "w") as out:
    out.write(f"{wall} {usage.ru_maxrss} {usage.ru_utime + usage.ru_stime}")
sys.exit(os.waitstatus_to_exitcode(status))
"""


def _measured(cmd: list[str], **popen: Any) -> tuple[int, float, float, float]:
    """Run ``cmd`` through the launcher: (exit code, wall s, peak RSS MB, CPU s)."""
    with tempfile.TemporaryDirectory() as tmp:
        figures = Path(tmp) / "figures"
        code = subprocess.call(
            [sys.executable, "-S", "-c", _LAUNCHER, str(figures), *cmd], **popen
        )
        wall, rss_kb, cpu = figures.read_text().split()
    return code, float(wall), float(rss_kb) / 1024.0, float(cpu)


def run_peer_process(peer: str, in_path: Path, out_path: Path) -> ProcessStats:
    """Run ``peers.py PEER IN OUT`` in a fresh Python process and measure it.

    Parameters
    ----------
    peer : str
        Peer name (``gmsh``, ``mmg`` or ``tetgen``); ``mmg-noinsert`` runs MMG
        without vertex insertion or collapse (the same vertex count, as odt).
    in_path, out_path : Path
        Input and output mesh files.

    Returns
    -------
    ProcessStats
        Wall time, peak memory, exit code, reported run and log.
    """
    base, _, variant = peer.partition("-")
    cmd = [
        sys.executable,
        str(Path(__file__).resolve()),
        base,
        str(in_path),
        str(out_path),
    ]
    if variant == "noinsert":
        cmd.append("--noinsert")
    with tempfile.TemporaryFile(mode="w+") as log:
        code, wall, rss, cpu = _measured(cmd, stdout=log, stderr=subprocess.STDOUT)
        log.seek(0)
        text = log.read()
    run = None
    for line in text.splitlines():
        if line.startswith(RESULT_PREFIX):
            run = json.loads(line[len(RESULT_PREFIX) :])
    return ProcessStats(wall, rss, code, run, text, cpu)


def run_odt_process(args: list[str], in_path: Path, out_path: Path) -> dict[str, Any]:
    """One whole ``odt improve IN OUT --quiet --json ... ARGS`` process.

    Returns ``{"wall_seconds", "peak_rss_mb", "cpu_seconds", "report"}`` (the
    JSON report; CPU time is user + system), or
    ``{"error": ...}`` with the end of its stderr when it fails.
    """
    with tempfile.TemporaryDirectory() as tmp:
        report = Path(tmp) / "report.json"
        cmd = [
            sys.executable,
            "-m",
            "odt_cli",
            "improve",
            str(in_path),
            str(out_path),
            "--quiet",
            "--json",
            str(report),
            *args,
        ]
        with tempfile.TemporaryFile(mode="w+") as log:
            code, wall, rss, cpu = _measured(cmd, stdout=subprocess.DEVNULL, stderr=log)
            log.seek(0)
            err = log.read()
        if code != 0:
            return {"error": f"exit {code}: {err.strip()[-200:]}"}
        data = json.loads(report.read_text())
    return {
        "wall_seconds": wall,
        "peak_rss_mb": rss,
        "cpu_seconds": cpu,
        "report": data,
    }


def compare(
    inputs: list[Path], peers: list[str], out_dir: Path
) -> list[dict[str, Any]]:
    """Run every peer on every input and evaluate all meshes.

    Parameters
    ----------
    inputs : list of Path
        Input meshes.
    peers : list of str
        Peers to run; ``tetgen`` is skipped when not installed.
    out_dir : Path
        Directory for the peer outputs.

    Returns
    -------
    list of dict
        One row per (input, peer) plus one ``raw`` row per input.
    """
    rows: list[dict[str, Any]] = []
    for in_path in inputs:
        reference = read_tet_mesh(in_path)
        raw: dict[str, Any] = {"mesh": in_path.name, "peer": "raw"}
        raw.update(quality_summary(reference.points, reference.tets))
        rows.append(raw)
        print_row(raw, header=not rows[:-1])
        for peer in peers:
            row: dict[str, Any] = {"mesh": in_path.name, "peer": peer}
            if peer == "tetgen" and tetgen_executable() is None:
                row["error"] = "tetgen not installed (skipped)"
                rows.append(row)
                print_row(row)
                continue
            out_path = out_dir / f"{in_path.stem}.{peer}{DEFAULT_SUFFIX[peer]}"
            proc = run_peer_process(peer, in_path, out_path)
            row.update(
                wall_seconds=proc.wall_seconds,
                peak_rss_mb=proc.peak_rss_mb,
                out_path=str(out_path),
            )
            if proc.returncode != 0 or proc.run is None:
                tail = " | ".join(proc.log.strip().splitlines()[-3:])
                row["error"] = f"exit code {proc.returncode}: {tail}"
            else:
                row["optimise_seconds"] = proc.run["optimise_seconds"]
                row["points_in"] = proc.run["points_in"]
                row["points_out"] = proc.run["points_out"]
                row["notes"] = proc.run["notes"]
                result = read_tet_mesh(out_path)
                row.update(quality_summary(result.points, result.tets))
                row.update(surface_check(reference, result))
            rows.append(row)
            print_row(row)
    return rows


_COLUMNS = (
    ("mesh", "{:<24}", 24),
    ("peer", "{:<6}", 6),
    ("points", "{:>7}", 7),
    ("tets", "{:>7}", 7),
    ("wall_seconds", "{:>6.2f}", 6),
    ("optimise_seconds", "{:>6.2f}", 6),
    ("peak_rss_mb", "{:>6.0f}", 6),
    ("rho_min", "{:>7.4f}", 7),
    ("rho_mean", "{:>6.4f}", 6),
    ("rho_below", "{:>5}", 5),
    ("dihedral_min", "{:>6.2f}", 6),
    ("dihedral_max", "{:>6.2f}", 6),
    ("inverted", "{:>4}", 4),
    ("boundary_same", "{:>4}", 4),
    ("interface_same", "{:>4}", 4),
)
_HEADERS = {
    "wall_seconds": "wall s",
    "optimise_seconds": "opt s",
    "peak_rss_mb": "RSS MB",
    "rho_min": "rho min",
    "rho_mean": "rho mu",
    "rho_below": "<0.01",
    "dihedral_min": "dih lo",
    "dihedral_max": "dih hi",
    "inverted": "inv",
    "boundary_same": "bnd=",
    "interface_same": "ifc=",
}


def print_row(row: dict[str, Any], header: bool = False) -> None:
    """Print one row of the comparison table (optionally with the header).

    Parameters
    ----------
    row : dict
        A row produced by :func:`compare`.
    header : bool, optional
        Print the column headers first.
    """
    if header:
        names = [f"{_HEADERS.get(key, key):>{width}}" for key, _, width in _COLUMNS]
        names[0], names[1] = f"{'mesh':<24}", f"{'peer':<6}"
        line = " ".join(names)
        print(line)
        print("-" * len(line))
    cells = []
    for key, fmt, width in _COLUMNS:
        value = row.get(key)
        if value is None:
            cells.append(f"{'-':>{width}}")
        elif isinstance(value, bool):
            cells.append(f"{'yes' if value else 'NO':>{width}}")
        else:
            cells.append(fmt.format(value))
    print(" ".join(cells), flush=True)
    if "error" in row:
        print(f"    ! {row['error']}", flush=True)
    elif row.get("points_in") is not None and row["points_in"] != row["points_out"]:
        print(
            f"    vertices {row['points_in']} -> {row['points_out']}; "
            f"boundary vertices moved: {row.get('boundary_vertices_moved')}",
            flush=True,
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
        description="Run and compare peer tet-mesh optimisers."
    )
    sub = parser.add_subparsers(dest="command", required=True)
    for peer in PEERS:
        one = sub.add_parser(peer, help=f"run {peer} on one mesh")
        one.add_argument("input", type=Path)
        one.add_argument("output", type=Path)
        if peer == "mmg":
            one.add_argument(
                "--noinsert", action="store_true", help="also disable vertex insertion"
            )
    cmp_parser = sub.add_parser("compare", help="run all peers on meshes and compare")
    cmp_parser.add_argument("inputs", type=Path, nargs="+")
    cmp_parser.add_argument(
        "--peers",
        default="gmsh,mmg,tetgen,cgal",
        help="comma-separated peers (default all)",
    )
    cmp_parser.add_argument(
        "--out-dir",
        type=Path,
        default=None,
        help="keep peer outputs here (default: temp dir)",
    )
    cmp_parser.add_argument(
        "--json", type=Path, default=None, help="write the rows as JSON"
    )
    args = parser.parse_args(argv)

    if args.command in PEERS:
        kwargs = {"noinsert": True} if getattr(args, "noinsert", False) else {}
        run = RUNNERS[args.command](args.input, args.output, **kwargs)
        print(RESULT_PREFIX + json.dumps(asdict(run)), flush=True)
        return 0

    peers = [p.strip() for p in args.peers.split(",") if p.strip()]
    unknown = sorted(set(peers) - set(PEERS))
    if unknown:
        parser.error(f"unknown peers: {', '.join(unknown)}")
    if args.out_dir is not None:
        args.out_dir.mkdir(parents=True, exist_ok=True)
        rows = compare(args.inputs, peers, args.out_dir)
    else:
        with tempfile.TemporaryDirectory(prefix="odt-peers-") as tmp:
            rows = compare(args.inputs, peers, Path(tmp))
    if args.json is not None:
        args.json.write_text(json.dumps(rows, indent=2) + "\n")
        print(f"wrote {args.json}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
