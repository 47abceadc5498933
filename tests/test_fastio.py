"""The fast readers and writers against meshio: the same meshes, the same errors.

Every comparison reads a file twice through :func:`odt_cli.io.read_mesh`, once on
the fast path and once with ``FAST_IO`` off (meshio alone, as before), and asserts
that the engine sees identical meshes: points, tets, regions, every cell and point
array with its name, order and dtype, embedded faces and carried cell blocks.
"""

from __future__ import annotations

import base64
import filecmp
import importlib.util
import os
import subprocess
import sys
import textwrap
from pathlib import Path
from typing import Any

import meshio
import numpy as np
import pytest

from odt_cli import fastio
from odt_cli import io as odt_io
from odt_cli.engine.mesh import TetMesh
from odt_cli.errors import MeshWriteError, OdtError
from odt_cli.io import mesh_format, read_mesh, write_mesh

from .conftest import ROOT, SAMPLES, SHARED, carved_two_region
from .corpus import AWKWARD, BAD, build_corpus

IS_ROOT = hasattr(os, "geteuid") and os.geteuid() == 0
SHARED_VOLUMES = [
    "screw_polyfem.msh",
    "bunny_hull_igl.mesh",
    "knight_igl.mesh",
    "dinosaur_polyfem.msh",
    "cylinder_plate_gmsh.vtk",
    "extras/cube_mmg.vtu",
    "extras/gargoyle_polyfem.msh",
    "extras/tinyBoxt_mmg.mesh",
]


# ------------------------------------------------------------------- helpers
def fields(mesh: TetMesh) -> dict[str, Any]:
    """Everything of a mesh the engine and the writers use."""
    return {
        "points": mesh.points,
        "tets": mesh.tets,
        "regions": mesh.regions,
        "cell_data": dict(mesh.cell_data),
        "embedded_faces": mesh.embedded_faces,
        "extra_cells": [
            (b.cell_type, np.asarray(b.data), dict(b.cell_data))
            for b in mesh.extra_cells
        ],
        "point_data": dict(mesh.point_data),
        "n_reoriented": mesh.n_reoriented,
    }


def assert_same(a: Any, b: Any, where: str = "mesh") -> None:
    """Equal values, shapes, dtypes, key order; NaN equal to NaN."""
    assert type(a) is type(b), where
    if isinstance(a, np.ndarray):
        assert (a.dtype, a.shape) == (b.dtype, b.shape), where
        assert np.array_equal(a, b, equal_nan=a.dtype.kind in "fc"), where
    elif isinstance(a, dict):
        assert list(a) == list(b), where
        for key in a:
            assert_same(a[key], b[key], f"{where}[{key!r}]")
    elif isinstance(a, (list, tuple)):
        assert len(a) == len(b), where
        for i, (x, y) in enumerate(zip(a, b, strict=True)):
            assert_same(x, y, f"{where}[{i}]")
    else:
        assert a == b, where


def read_with_meshio(path: Path, monkeypatch: pytest.MonkeyPatch) -> TetMesh:
    with monkeypatch.context() as mp:
        mp.setattr(odt_io, "FAST_IO", False)
        return read_mesh(path)


def check_same_as_meshio(
    path: Path, monkeypatch: pytest.MonkeyPatch, *, fast: bool = True
) -> None:
    """Fast and meshio reads agree; ``fast``: the fast reader takes the file."""
    if fast:
        fastio.read(path, mesh_format(path))  # raises if it would leave it to meshio
    else:
        with pytest.raises(Exception):  # noqa: B017 (any refusal means meshio)
            fastio.read(path, mesh_format(path))
    assert_same(fields(read_mesh(path)), fields(read_with_meshio(path, monkeypatch)))


def raw_fields(raw: Any) -> dict[str, Any]:
    return {
        "points": np.asarray(raw.points),
        "cells": [(b.type, np.asarray(b.data)) for b in raw.cells],
        "cell_data": {k: [np.asarray(x) for x in v] for k, v in raw.cell_data.items()},
        "point_data": {k: np.asarray(v) for k, v in raw.point_data.items()},
    }


# ----------------------------------------------------------- real-world files
@pytest.mark.shared
@pytest.mark.parametrize("name", SHARED_VOLUMES)
def test_shared_meshes_read_as_meshio_reads_them(name, monkeypatch):
    path = SHARED / name
    if not path.exists():
        pytest.skip(f"{path} not present")
    # legacy VTK has no fast reader; VTK's own .vtu has appended raw data
    fast = path.suffix not in (".vtk",) and name != "extras/cube_mmg.vtu"
    check_same_as_meshio(path, monkeypatch, fast=fast)


@pytest.mark.parametrize(
    "name", sorted(p.name for p in SAMPLES.iterdir() if p.suffix in odt_io.FORMATS)
)
def test_samples_read_as_meshio_reads_them(name, monkeypatch):
    path = SAMPLES / name
    check_same_as_meshio(path, monkeypatch, fast=path.suffix != ".vtk")


@pytest.fixture(scope="module")
def benchmark_meshes(tmp_path_factory) -> list[Path]:
    if importlib.util.find_spec("gmsh") is None:
        pytest.skip("gmsh is not installed")
    out = tmp_path_factory.mktemp("bench")
    script = ROOT / "benchmarks" / "make_meshes.py"
    cmd = [sys.executable, str(script), "--sizes", "small", "--out", str(out)]
    subprocess.run([*cmd, "--format", "vtu,mesh"], check=True, capture_output=True)
    return sorted(out.iterdir())


def test_benchmark_meshes_read_as_meshio_reads_them(benchmark_meshes, monkeypatch):
    assert {p.suffix for p in benchmark_meshes} == {".msh", ".vtu", ".mesh"}
    for path in benchmark_meshes:
        check_same_as_meshio(path, monkeypatch)


# ------------------------------------------------------- files meshio writes
def _two_region_cells() -> tuple[np.ndarray, list, dict, TetMesh]:
    """Tets of two materials, the interface as triangles, some lines and vertices."""
    mesh = carved_two_region(200, seed=4)
    tets, regions = np.asarray(mesh.tets), np.asarray(mesh.regions)
    faces = np.sort(tets[:, [[1, 2, 3], [0, 2, 3], [0, 1, 3], [0, 1, 2]]], axis=2)
    tris = np.unique(faces.reshape(-1, 3), axis=0)[::7]
    lines = tris[:5, :2]
    verts = tris[:3, :1]
    cells = [("tetra", tets), ("triangle", tris), ("line", lines), ("vertex", verts)]
    sizes = [len(c) for _, c in cells]
    tags = [regions + 1, *(np.full(n, 9) for n in sizes[1:])]
    cell_data = {"gmsh:physical": tags, "gmsh:geometrical": [t + 10 for t in tags]}
    return np.asarray(mesh.points), cells, cell_data, mesh


FLAVOURS = {
    "msh22": ("gmsh22", ".msh", {"binary": False}),
    "msh22b": ("gmsh22", ".msh", {"binary": True}),
    "msh41": ("gmsh", ".msh", {"binary": False}),
    "msh41b": ("gmsh", ".msh", {"binary": True}),
    "medit": ("medit", ".mesh", {}),
    "vtu": ("vtu", ".vtu", {}),
    "vtu_raw": ("vtu", ".vtu", {"compression": None}),
    "vtu_ascii": ("vtu", ".vtu", {"binary": False}),
}


@pytest.mark.parametrize("flavour", sorted(FLAVOURS))
@pytest.mark.parametrize("content", ["tets", "tagged", "mixed", "data"])
def test_meshio_written_files_read_as_meshio_reads_them(
    tmp_path, monkeypatch, flavour, content
):
    writer, suffix, kwargs = FLAVOURS[flavour]
    points, cells, cell_data, mesh = _two_region_cells()
    point_data: dict[str, np.ndarray] = {}
    if content == "tets":
        cells, cell_data = cells[:1], {}
    elif content == "tagged":
        cells = cells[:1]
        cell_data = {k: v[:1] for k, v in cell_data.items()}
        if writer == "gmsh":  # 4.1 takes physical tags from entities
            point_data = {"gmsh:dim_tags": np.tile([3, 1], (len(points), 1))}
            cell_data["gmsh:geometrical"] = [np.ones(mesh.n_tets, dtype=int)]
    elif content == "data":
        cells = cells[:1]
        rng = np.random.default_rng(3)
        cell_data = {
            "quality": [rng.random(mesh.n_tets)],
            "material": [np.asarray(mesh.regions, dtype=np.int32)],
            "vector": [rng.random((mesh.n_tets, 3))],
        }
        point_data = {"temperature": rng.random(len(points))}
    if writer.startswith("gmsh") and not kwargs["binary"]:
        # meshio writes ASCII data value by value, by repr: give it Python floats
        point_data = {k: _plain(v) for k, v in point_data.items()}
        cell_data = {
            k: v if k.startswith("gmsh:") else [_plain(x) for x in v]
            for k, v in cell_data.items()
        }
    if writer == "medit":
        cell_data = {"medit:ref": cell_data.get("gmsh:physical", [])}
        if not cell_data["medit:ref"]:
            cell_data = {}
    if writer == "gmsh" and content == "mixed":
        pytest.skip("meshio's 4.1 writer refuses tets plus triangles")
    path = tmp_path / f"m{suffix}"
    out = meshio.Mesh(points, cells, cell_data=cell_data, point_data=point_data)
    meshio.write(path, out, file_format=writer, **kwargs)
    check_same_as_meshio(path, monkeypatch)


def _plain(values: np.ndarray) -> np.ndarray:
    if values.dtype.kind in "iu" and values.ndim == 2:  # gmsh:dim_tags stays
        return values
    return np.asarray(values, dtype=np.float64).astype(object)


def test_medit_float32_and_skipped_keywords(tmp_path, monkeypatch):
    points, cells, _, _ = _two_region_cells()
    tets, tris = cells[0][1], cells[1][1]
    rows = ["MeshVersionFormatted 1", "# a comment", "", "Dimension", "3", "Vertices"]
    rows += [str(len(points))]
    rows += [f"{x!r} {y!r} {z!r} 0" for x, y, z in points.tolist()]
    rows += ["Corners", "2", "1", "2", "RequiredVertices", "1", "3"]
    rows += ["Normals", "1", "0 0 1", "Identifier", '"x"', "Triangles", str(len(tris))]
    rows += [" ".join(map(str, t + 1)) + " 3" for t in tris]
    rows += ["Tetrahedra", str(len(tets))]
    rows += [" ".join(map(str, t + 1)) + " 1" for t in tets]
    rows += ["End", ""]
    path = tmp_path / "m.mesh"
    path.write_text("\r\n".join(rows))
    check_same_as_meshio(path, monkeypatch)
    assert read_mesh(path).points[5, 0] == np.float32(points[5, 0])


def _msh22_text(points, blocks, *, node_ids=None, ntags=2, crlf=False) -> str:
    """Hand-written Gmsh 2.2 ASCII with comments, names and blank lines."""
    ids = np.arange(1, len(points) + 1) if node_ids is None else node_ids
    rows = ["$Comments", "made by hand", "$EndComments", "$MeshFormat", "2.2 0 8"]
    rows += ["$EndMeshFormat", "", "$PhysicalNames", "1", '3 1 "solid body"']
    rows += ["$EndPhysicalNames", "$Nodes", str(len(points))]
    coords = points.tolist()
    rows += [f"{i} {x!r} {y!r} {z!r}" for i, (x, y, z) in zip(ids, coords, strict=True)]
    rows += ["$EndNodes", "$Elements", str(sum(len(b) for _, b in blocks))]
    k = 1
    for code, cells in blocks:
        for c in cells:
            tags = " ".join(str(code * 10 + j) for j in range(ntags))
            rows.append(
                f"{k} {code} {ntags} {tags} " + " ".join(str(ids[v]) for v in c)
            )
            k += 1
    rows += ["$EndElements", ""]
    return ("\r\n" if crlf else "\n").join(rows)


@pytest.mark.parametrize(
    "case", ["plain", "crlf", "sparse_ids", "one_tag", "no_tags", "interleaved"]
)
def test_hand_written_msh22(tmp_path, monkeypatch, case):
    points, cells, _, _ = _two_region_cells()
    tets, tris, lines, verts = (c for _, c in cells)
    blocks = [(15, verts), (1, lines), (2, tris), (4, tets)]
    kwargs: dict[str, Any] = {}
    if case == "crlf":
        kwargs["crlf"] = True
    elif case == "sparse_ids":
        kwargs["node_ids"] = 3 * np.arange(len(points))[::-1] + 7
    elif case == "one_tag":
        kwargs["ntags"] = 1
    elif case == "no_tags":
        kwargs["ntags"] = 0
    elif case == "interleaved":  # runs of tets and triangles, as several entities
        blocks = [(4, tets[:100]), (2, tris[:10]), (4, tets[100:]), (2, tris[10:])]
    path = tmp_path / "m.msh"
    path.write_text(_msh22_text(points, blocks, **kwargs))
    check_same_as_meshio(path, monkeypatch)


def test_msh22_partition_tags_are_left_to_meshio(tmp_path, monkeypatch):
    points, cells, _, _ = _two_region_cells()
    path = tmp_path / "m.msh"
    path.write_text(_msh22_text(points, [(4, cells[0][1])], ntags=4))
    check_same_as_meshio(path, monkeypatch, fast=False)


# --------------------------------------------------------- corpus and errors
@pytest.fixture(scope="module")
def corpus(tmp_path_factory) -> dict[str, Path]:
    return build_corpus(tmp_path_factory.mktemp("corpus"))


@pytest.mark.parametrize("name", sorted(AWKWARD))
def test_awkward_files_read_as_meshio_reads_them(corpus, monkeypatch, name):
    path = corpus[name]
    assert_same(fields(read_mesh(path)), fields(read_with_meshio(path, monkeypatch)))


def _error(path: Path) -> str:
    with pytest.raises(OdtError) as info:
        read_mesh(path)
    return f"{type(info.value).__name__}: {info.value}"


@pytest.mark.parametrize("name", sorted(BAD))
def test_bad_files_give_the_same_error_as_before(corpus, monkeypatch, name):
    path = corpus[name]
    if name == "unreadable" and IS_ROOT:
        pytest.skip("root can read a file with mode 000")
    fast = _error(path)
    with monkeypatch.context() as mp:
        mp.setattr(odt_io, "FAST_IO", False)
        assert _error(path) == fast


# ------------------------------------------------------------------- writers
def _meshes(tmp_path: Path) -> dict[str, TetMesh]:
    """Meshes as read from each kind of input: tags, triangles, point data."""
    points, cells, cell_data, mesh = _two_region_cells()
    out = {"engine": mesh}
    for flavour in ("msh22", "msh41b", "medit", "vtu"):
        writer, suffix, kwargs = FLAVOURS[flavour]
        path = tmp_path / f"in_{flavour}{suffix}"
        cd = dict(cell_data)
        if writer == "medit":
            cd = {"medit:ref": cell_data["gmsh:physical"]}
        cc = cells
        if writer == "gmsh":
            cc, cd = cells[:1], {}
        meshio.write(
            path,
            meshio.Mesh(points, cc, cell_data=cd),
            file_format=writer,
            **kwargs,
        )
        out[flavour] = read_mesh(path)
    return out


@pytest.mark.parametrize("with_quality", [False, True])
def test_msh_output_is_byte_identical_to_meshio(tmp_path, monkeypatch, with_quality):
    for name, mesh in _meshes(tmp_path).items():
        extra = {"quality": np.linspace(0, 1, mesh.n_tets)} if with_quality else None
        fast, ref = tmp_path / f"{name}_fast.msh", tmp_path / f"{name}_ref.msh"
        write_mesh(mesh, fast, extra_cell_data=extra)
        with monkeypatch.context() as mp:
            mp.setattr(odt_io, "FAST_IO", False)
            write_mesh(mesh, ref, extra_cell_data=extra)
        assert filecmp.cmp(fast, ref, shallow=False), name
        fastio.read(fast, "gmsh")  # the read-back check did not need meshio


@pytest.mark.parametrize("with_quality", [False, True])
def test_vtu_output_reads_back_in_meshio_as_meshio_output(
    tmp_path, monkeypatch, with_quality
):
    for name, mesh in _meshes(tmp_path).items():
        rng = np.random.default_rng(1)
        extra = (
            {"quality": rng.random(mesh.n_tets), "axes": rng.random((mesh.n_tets, 3))}
            if with_quality
            else None
        )
        fast, ref = tmp_path / f"{name}_fast.vtu", tmp_path / f"{name}_ref.vtu"
        write_mesh(mesh, fast, extra_cell_data=extra)
        with monkeypatch.context() as mp:
            mp.setattr(odt_io, "FAST_IO", False)
            write_mesh(mesh, ref, extra_cell_data=extra)
        ours, theirs = meshio.read(fast), meshio.read(ref)
        assert_same(raw_fields(ours), raw_fields(theirs), name)
        # our reader reads our file as meshio does
        assert_same(raw_fields(fastio.read(fast, "vtu")), raw_fields(ours), name)
        assert_same(fields(read_mesh(fast)), fields(read_mesh(ref)), name)


def test_vtu_output_is_vtk_xml_with_separate_base64_headers(tmp_path):
    mesh = carved_two_region(100, seed=2)
    path = tmp_path / "m.vtu"
    write_mesh(mesh, path)
    from xml.etree import ElementTree as ET

    root = ET.parse(path).getroot()  # well-formed XML
    assert root.attrib["header_type"] == "UInt64"
    arrays = {da.attrib["Name"]: da for da in root.iter("DataArray")}
    assert {"Points", "connectivity", "offsets", "types"} <= set(arrays)
    text = arrays["types"].text.strip()
    header = np.frombuffer(base64.b64decode(text[:12]), np.uint64)[0]
    types = np.frombuffer(base64.b64decode(text[12:]), np.uint8)
    assert header == mesh.n_tets and (types == 10).all()


def test_fast_path_never_imports_meshio(tmp_path):
    mesh = carved_two_region(200, seed=4)
    src = tmp_path / "in.msh"
    write_mesh(mesh, src)
    code = f"""
        import sys
        from odt_cli.io import read_mesh, write_mesh
        mesh = read_mesh({str(src)!r})
        for name in ("out.vtu", "out.msh"):
            write_mesh(mesh, {str(tmp_path)!r} + "/" + name)
        read_mesh({str(tmp_path)!r} + "/out.vtu")
        print("MESHIO", "meshio" in sys.modules)
    """
    proc = subprocess.run(
        [sys.executable, "-c", textwrap.dedent(code)], capture_output=True, text=True
    )
    assert "MESHIO False" in proc.stdout, proc.stderr


@pytest.mark.parametrize("suffix, writer", [(".msh", "gmsh22"), (".vtu", "vtu")])
def test_fast_writer_failure_leaves_existing_output(
    tmp_path, monkeypatch, suffix, writer
):
    mesh = carved_two_region(100, seed=4)
    out = tmp_path / f"out{suffix}"
    out.write_bytes(b"precious")

    def half_then_fail(filename, *args, **kwargs):
        Path(filename).write_bytes(b"$MeshFormat\n2.2 0 8\n")
        raise OSError(28, "No space left on device")

    monkeypatch.setitem(fastio.WRITERS, writer, half_then_fail)
    with pytest.raises(MeshWriteError, match="No space left on device"):
        write_mesh(mesh, out)
    assert out.read_bytes() == b"precious"

    def half_then_interrupt(filename, *args, **kwargs):
        Path(filename).write_bytes(b"<?xml")
        raise KeyboardInterrupt

    monkeypatch.setitem(fastio.WRITERS, writer, half_then_interrupt)
    with pytest.raises(KeyboardInterrupt):
        write_mesh(mesh, out)
    assert out.read_bytes() == b"precious"
    assert sorted(p.name for p in tmp_path.iterdir()) == [out.name]


def test_fast_written_file_that_does_not_read_back_is_refused(tmp_path, monkeypatch):
    mesh = carved_two_region(100, seed=4)
    out = tmp_path / "out.vtu"
    real = fastio.WRITERS["vtu"]

    def drop_cells(filename, points, cells, cell_data, point_data):
        cells = [(cells[0][0], cells[0][1][:5])]
        real(filename, points, cells, {}, point_data)

    monkeypatch.setitem(fastio.WRITERS, "vtu", drop_cells)
    with pytest.raises(MeshWriteError, match="did not read back whole"):
        write_mesh(mesh, out)
    assert list(tmp_path.iterdir()) == []


def test_unsupported_meshes_fall_back_to_meshio(tmp_path, monkeypatch):
    mesh = carved_two_region(100, seed=4)
    flags = {"flag": np.ones(mesh.n_tets, dtype=bool)}  # VTK has no bool type
    calls = []
    real_write = meshio.write

    def spy(*args, **kwargs):
        calls.append(args[0])
        return real_write(*args, **kwargs)

    monkeypatch.setattr(meshio, "write", spy)
    with pytest.raises(MeshWriteError, match="writer failed"):
        write_mesh(mesh, tmp_path / "out.vtu", extra_cell_data=flags)
    assert len(calls) == 1  # meshio wrote (and refused) it, as before
    write_mesh(mesh, tmp_path / "out.vtu")
    assert len(calls) == 1
