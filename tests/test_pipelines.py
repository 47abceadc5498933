"""Pipelines: surfaces in, batches out, JSON lines, CSV, plots, Dask, the API.

The CLI is driven through click's CliRunner with stdout and stderr apart; outputs
are checked with meshio and numpy directly, not through the code under test.
Test surfaces are tiny unions of unit voxels (64 triangles for the ring), so
fTetWild takes about a second at a coarse ``--edge-length``.
"""

from __future__ import annotations

import csv
import io
import json
import sys
from pathlib import Path

import meshio
import numpy as np
import pytest
from click.testing import CliRunner

from odt_cli import cli, tetwild
from odt_cli.errors import InvalidMeshError
from odt_cli.io import write_mesh

from .conftest import carved_two_region, random_cube, shared_mesh

RING = [(i, j, 0) for i in range(3) for j in range(3) if (i, j) != (1, 1)]
EDGE = "0.5"  # coarse: the ring is 3 x 3 x 1


def invoke(*args: str, env: dict[str, str] | None = None):
    return CliRunner().invoke(cli.main, list(args), catch_exceptions=False, env=env)


def error_lines(stderr: str) -> list[str]:
    return [x for x in stderr.splitlines() if x.startswith("Error: ")]


def voxel_surface(cells) -> tuple[np.ndarray, np.ndarray]:
    """The outward boundary of a union of unit voxels, as points and triangles.

    A face between a voxel and an empty neighbour becomes two triangles, ordered
    so that the normal ``e_u x e_v = e_axis`` points away from the voxel.
    """
    cells = set(cells)
    index: dict[tuple[int, ...], int] = {}
    faces = []
    for c in sorted(cells):
        for axis in range(3):
            u, v = (axis + 1) % 3, (axis + 2) % 3
            for side in (0, 1):
                nb = list(c)
                nb[axis] += 1 if side else -1
                if tuple(nb) in cells:
                    continue
                base = np.array(c)
                base[axis] += side
                eu, ev = np.eye(3, dtype=int)[u], np.eye(3, dtype=int)[v]
                q = [
                    index.setdefault(tuple(p), len(index))
                    for p in (base, base + eu, base + eu + ev, base + ev)
                ]
                tris = [[q[0], q[1], q[2]], [q[0], q[2], q[3]]]
                faces += tris if side else [t[::-1] for t in tris]
    points = np.array(sorted(index, key=index.get), dtype=float)
    return points, np.array(faces, dtype=np.int64)


def write_stl(path: Path, points: np.ndarray, faces: np.ndarray) -> Path:
    # ASCII STL stores every facet's corners again: the reader must weld them
    meshio.write(path, meshio.Mesh(points, [("triangle", faces)]), file_format="stl")
    return path


def enclosed_volume(points: np.ndarray, faces: np.ndarray) -> float:
    p = points[faces]
    return float(np.einsum("ij,ij->i", p[:, 0], np.cross(p[:, 1], p[:, 2])).sum() / 6)


def raw_tets(path: Path) -> tuple[np.ndarray, np.ndarray]:
    raw = meshio.read(path)
    tets = np.concatenate([b.data for b in raw.cells if b.type == "tetra"])
    return np.asarray(raw.points, dtype=float), tets.astype(np.int64)


def volumes(points: np.ndarray, tets: np.ndarray) -> np.ndarray:
    tp = points[tets]
    return np.linalg.det(tp[:, 1:] - tp[:, :1]) / 6.0


@pytest.fixture
def ring_stl(tmp_path) -> Path:
    points, faces = voxel_surface(RING)
    return write_stl(tmp_path / "ring.stl", points, faces)


@pytest.fixture
def batch_inputs(tmp_path) -> list[Path]:
    a, b, junk = tmp_path / "a.msh", tmp_path / "b.msh", tmp_path / "junk.msh"
    write_mesh(carved_two_region(200, seed=5), a)
    write_mesh(carved_two_region(250, seed=6), b)
    junk.write_text("this is not a mesh")
    return [a, junk, b]


# ------------------------------------------------------------------ surfaces
def test_voxel_ring_is_closed_and_outward():
    points, faces = voxel_surface(RING)
    assert len(faces) == 64
    assert enclosed_volume(points, faces) == pytest.approx(8.0)
    tetwild.check_closed(faces)  # does not raise


def test_prepare_surface_welds_and_orients():
    points, faces = voxel_surface(RING)
    rng = np.random.default_rng(0)
    # every facet with its own corners, a little noise, half the facets reversed
    soup = points[faces].reshape(-1, 3) + rng.normal(0, 1e-13, (3 * len(faces), 3))
    soup_faces = np.arange(len(soup)).reshape(-1, 3)
    flip = rng.random(len(faces)) < 0.5
    soup_faces[flip] = soup_faces[flip][:, ::-1]
    surface = tetwild.prepare_surface(soup, soup_faces)
    assert len(surface.points) == len(points)
    assert surface.welded == len(soup) - len(points)
    assert surface.flipped == int(flip.sum())
    assert surface.shells == 1 and surface.degenerate == 0
    assert enclosed_volume(surface.points, surface.faces) == pytest.approx(8.0)
    # inside out as a whole: turned outward
    inside_out = tetwild.prepare_surface(points, faces[:, ::-1])
    assert inside_out.flipped == len(faces)
    assert enclosed_volume(inside_out.points, inside_out.faces) == pytest.approx(8.0)


def test_nested_shell_becomes_a_cavity():
    big = [(i, j, k) for i in range(5) for j in range(5) for k in range(5)]
    p_out, f_out = voxel_surface(big)
    p_in, f_in = voxel_surface([(2, 2, 2)])
    points = np.vstack([p_out, p_in])
    faces = np.vstack([f_out, f_in + len(p_out)])  # both shells outward
    surface = tetwild.prepare_surface(points, faces)
    assert surface.shells == 2 and surface.flipped == len(f_in)
    assert enclosed_volume(surface.points, surface.faces) == pytest.approx(124.0)


def test_open_and_non_manifold_surfaces_are_named():
    points, faces = voxel_surface(RING)
    with pytest.raises(InvalidMeshError, match=r"^open surface: 3 boundary edges"):
        tetwild.prepare_surface(points, faces[1:])
    p2, f2 = voxel_surface([(0, 0, 0), (1, 1, 0)])  # two cubes sharing one edge
    with pytest.raises(
        InvalidMeshError, match=r"^non-manifold: 1 edges shared by more than two"
    ):
        tetwild.prepare_surface(p2, f2)
    with pytest.raises(InvalidMeshError, match="listed twice"):
        tetwild.prepare_surface(points, np.vstack([faces, faces[:1]]))


def test_generate_writes_positive_tets_filling_the_surface(ring_stl, tmp_path):
    out = tmp_path / "ring.vtu"
    result = invoke("generate", str(ring_stl), str(out), "--edge-length", EDGE)
    assert result.exit_code == 0, result.stderr
    assert result.stdout == ""
    assert "fTetWild" in result.stderr
    points, tets = raw_tets(out)
    vol = volumes(points, tets)
    assert (vol > 0).all()
    # the tet boundary follows the surface to within the envelope (1e-3 of the
    # diagonal): the volume is the ring's 8 to well under a percent
    assert vol.sum() == pytest.approx(8.0, rel=1e-2)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["ring.stl", "ring.vtu"]


def test_generate_json_and_bad_surfaces(ring_stl, tmp_path):
    out = tmp_path / "ring.msh"
    result = invoke(
        "generate", str(ring_stl), str(out), "--edge-length", EDGE, "--json", "-"
    )
    assert result.exit_code == 0, result.stderr
    report = json.loads(result.stdout)
    assert report["surface"]["triangles"] == 64
    assert report["surface"]["welded"] == 0  # the reader welds STL's exact copies
    assert report["output"]["inverted"] == 0 and report["output"]["file"] == str(out)
    # where odt improve puts them: under "surface"
    assert report["surface"]["edge_length"] == pytest.approx(0.5)
    assert report["surface"]["seconds"] > 0
    assert "edge_length" not in report and "seconds" not in report

    points, faces = voxel_surface(RING)
    cases = {
        "open.stl": (faces[1:], "open surface: 3 boundary edges"),
        "bowtie.obj": (None, "non-manifold: 1 edges shared by more than two"),
    }
    for name, (tri, fragment) in cases.items():
        path = tmp_path / name
        if tri is None:
            p2, f2 = voxel_surface([(0, 0, 0), (1, 1, 0)])
            meshio.write(path, meshio.Mesh(p2, [("triangle", f2)]))
        else:
            write_stl(path, points, tri)
        target = tmp_path / "bad.vtu"
        for command in ("generate", "improve"):
            result = invoke(command, str(path), str(target))
            assert result.exit_code == 2, result.stderr
            lines = [x for x in result.stderr.splitlines() if x.strip()]
            assert len(lines) == 1 and lines[0].startswith("Error: "), result.stderr
            assert name in lines[0] and fragment in lines[0]
            assert not target.exists()


def test_generate_refuses_a_volume_mesh(tmp_path):
    src = tmp_path / "in.msh"
    write_mesh(carved_two_region(200, seed=5), src)
    result = invoke("generate", str(src), str(tmp_path / "out.vtu"))
    assert result.exit_code == 2
    assert "needs a triangle surface" in result.stderr


def test_improve_a_surface(ring_stl, tmp_path):
    out = tmp_path / "ring.vtu"
    result = invoke(
        "improve", str(ring_stl), str(out), "--edge-length", EDGE, "--json", "-"
    )
    assert result.exit_code == 0, result.stderr
    report = json.loads(result.stdout)
    assert report["surface"]["triangles"] == 64
    assert report["input"]["file"] == str(ring_stl)
    points, tets = raw_tets(out)
    vol = volumes(points, tets)
    assert (vol > 0).all() and vol.sum() == pytest.approx(8.0, rel=1e-2)
    assert report["output"]["radius_ratio"]["min"] > 0.1
    assert (
        report["output"]["radius_ratio"]["min"]
        >= (report["input"]["radius_ratio"]["min"])
    )


@pytest.mark.shared
@pytest.mark.slow
def test_improve_cad_part_with_a_hole(tmp_path):
    # the done-when: a closed CAD surface made elsewhere (420 triangles,
    # a gear with a bore; its STL corners differ in the last digits)
    src = shared_mesh("gear8_thingi52863.stl")
    out = tmp_path / "gear.vtu"
    result = invoke("improve", str(src), str(out), "--json", "-", "-q")
    assert result.exit_code == 0, result.stderr
    report = json.loads(result.stdout)
    assert report["surface"]["welded"] > 0 and report["surface"]["shells"] == 1
    points, tets = raw_tets(out)
    assert (volumes(points, tets) > 0).all()
    from .independent import radius_ratio_by_solve

    assert radius_ratio_by_solve(points[tets]).min() > 0.1


# ------------------------------------------------------------------ batches
def test_batch_one_bad_file_fails_alone(batch_inputs, tmp_path):
    out_dir = tmp_path / "D"
    args = [str(p) for p in batch_inputs]
    result = invoke("improve", *args, "--out-dir", str(out_dir), "--json", "-")
    assert result.exit_code == 2
    assert sorted(p.name for p in out_dir.iterdir()) == ["a.vtu", "b.vtu"]
    lines = [json.loads(x) for x in result.stdout.splitlines()]
    assert [x["file"] for x in lines] == args  # input order
    assert "error" in lines[1] and "junk.msh" in lines[1]["error"]
    assert "error" not in lines[0] and "error" not in lines[2]
    assert lines[0]["output"]["file"] == str(out_dir / "a.vtu")
    assert len(lines[0]["cycles"]) == 10
    errors = error_lines(result.stderr)
    assert len(errors) == 1 and "junk.msh" in errors[0]
    assert "3 inputs, 2 written, 1 failed" in result.stderr  # the summary table
    for name in ("a", "b"):
        points, tets = raw_tets(out_dir / f"{name}.vtu")
        assert (volumes(points, tets) > 0).all()


def test_batch_format_quiet_and_all_good(batch_inputs, tmp_path):
    out_dir = tmp_path / "new" / "D"  # created
    a, _, b = batch_inputs
    result = invoke(
        "improve", str(a), str(b), "--out-dir", str(out_dir), "--format", "msh",
        "-q", "--cycles", "1",
    )  # fmt: skip
    assert result.exit_code == 0, result.stderr
    assert result.stdout == "" and result.stderr == ""
    assert sorted(p.name for p in out_dir.iterdir()) == ["a.msh", "b.msh"]


def test_batch_in_parallel_processes(batch_inputs, tmp_path):
    out_dir = tmp_path / "D"
    args = [str(p) for p in batch_inputs]
    result = invoke(
        "improve", *args, "--out-dir", str(out_dir), "--jobs", "2", "--json", "-",
        "--cycles", "2", "-q",
    )  # fmt: skip
    assert result.exit_code == 2
    lines = [json.loads(x) for x in result.stdout.splitlines()]
    assert [x["file"] for x in lines] == args
    assert ["error" in x for x in lines] == [False, True, False]
    assert sorted(p.name for p in out_dir.iterdir()) == ["a.vtu", "b.vtu"]
    assert len(error_lines(result.stderr)) == 1


def test_batch_on_a_local_dask_cluster(batch_inputs, tmp_path, monkeypatch):
    distributed = pytest.importorskip("distributed")
    out_dir = tmp_path / "D"
    args = [str(p) for p in batch_inputs]
    # relative paths, run from their folder: the tasks must carry absolute ones
    monkeypatch.chdir(tmp_path)
    rel = [Path(a).name for a in args]
    with distributed.LocalCluster(
        n_workers=1, threads_per_worker=2, processes=True, dashboard_address=None
    ) as cluster:
        result = invoke(
            "improve", *rel, "--out-dir", "D", "--json", "-", "--cycles", "2",
            "-q", "--scheduler", cluster.scheduler_address,
        )  # fmt: skip
    assert result.exit_code == 2, result.stderr
    lines = [json.loads(x) for x in result.stdout.splitlines()]
    assert [x["file"] for x in lines] == rel
    assert lines[0]["output"]["file"] == str(Path("D") / "a.vtu")
    assert lines[1]["error"].startswith("junk.msh: ")  # named as given
    assert sorted(p.name for p in out_dir.iterdir()) == ["a.vtu", "b.vtu"]


def test_scheduler_needs_dask(batch_inputs, tmp_path, monkeypatch):
    monkeypatch.setitem(sys.modules, "distributed", None)  # import fails
    out_dir = tmp_path / "D"
    result = invoke(
        "improve", str(batch_inputs[0]), "--out-dir", str(out_dir),
        "--scheduler", "tcp://127.0.0.1:1",
    )  # fmt: skip
    assert result.exit_code == 2
    assert len(error_lines(result.stderr)) == 1 and "odt[dask]" in result.stderr
    assert not out_dir.exists()


@pytest.mark.parametrize(
    "args, fragment",
    [
        (["a.msh", "b.msh", "c.msh"], "expected IN OUT"),
        (["a.msh"], "expected IN OUT"),
        (["a.msh", "b.vtu", "--format", "msh"], "--format applies"),
        (["a.msh", "sub/a.msh", "--out-dir", "D"], "would both be written"),
        (["a.msh", "--out-dir", "D", "--format", "xyz"], "not a tetrahedral mesh"),
        (["a.msh", "b.vtu", "--json", "-", "--csv", "-"], "cannot both write"),
    ],
)
def test_usage_errors_are_one_line(tmp_path, monkeypatch, args, fragment):
    monkeypatch.chdir(tmp_path)
    write_mesh(carved_two_region(200, seed=5), tmp_path / "a.msh")
    before = sorted(p.name for p in tmp_path.iterdir())
    result = invoke("improve", *args)
    assert result.exit_code == 2
    lines = [x for x in result.stderr.splitlines() if x.strip()]
    assert len(lines) == 1 and lines[0].startswith("Error: ") and fragment in lines[0]
    assert result.stdout == ""
    assert sorted(p.name for p in tmp_path.iterdir()) == before


# ------------------------------------------------------- machine-readable
def test_csv_rows_of_table_1(batch_inputs, tmp_path):
    out_dir = tmp_path / "D"
    args = [str(p) for p in batch_inputs]
    result = invoke(
        "improve", *args, "--out-dir", str(out_dir), "--csv", "-", "--cycles", "2"
    )
    assert result.exit_code == 2
    rows = list(csv.DictReader(io.StringIO(result.stdout)))
    assert [(r["file"], r["mesh"]) for r in rows] == [
        (args[0], "initial"),
        (args[0], "after 2 cycles"),
        (args[1], ""),
        (args[2], "initial"),
        (args[2], "after 2 cycles"),
    ]
    assert rows[2]["error"] and not rows[0]["error"]
    assert float(rows[1]["min_rho"]) >= float(rows[0]["min_rho"])
    # single IN OUT: the two rows to a file, stdout untouched
    out, table = tmp_path / "one.vtu", tmp_path / "t.csv"
    result = invoke("improve", args[0], str(out), "--csv", str(table), "-q")
    assert result.exit_code == 0 and result.stdout == ""
    assert [r["mesh"] for r in csv.DictReader(io.StringIO(table.read_text()))] == [
        "initial",
        "after 10 cycles",
    ]


def test_stats_many_files_csv_and_jobs(batch_inputs):
    args = [str(p) for p in batch_inputs]
    result = invoke("stats", *args, "--csv", "--jobs", "2")
    assert result.exit_code == 2
    rows = list(csv.DictReader(io.StringIO(result.stdout)))
    assert [r["file"] for r in rows] == args
    assert rows[1]["error"] and int(rows[0]["tets"]) > 0
    assert len(error_lines(result.stderr)) == 1
    result = invoke("stats", args[0], args[2], "--json", "--jobs", "2")
    assert result.exit_code == 0
    assert [json.loads(x)["file"] for x in result.stdout.splitlines()] == [
        args[0],
        args[2],
    ]


def test_json_report_file_in_a_batch(batch_inputs, tmp_path):
    out_dir = tmp_path / "D"
    a, _, b = batch_inputs
    report = out_dir / "runs.jsonl"  # inside the folder the batch creates
    result = invoke(
        "improve", str(a), str(b), "--out-dir", str(out_dir), "--json", str(report),
        "--cycles", "1",
    )  # fmt: skip
    assert result.exit_code == 0, result.stderr
    assert result.stdout == ""
    assert [json.loads(x)["file"] for x in report.read_text().splitlines()] == [
        str(a),
        str(b),
    ]


# -------------------------------------------------------------------- plots
def test_plot_before_after(tmp_path, batch_inputs):
    pytest.importorskip("matplotlib")
    a = batch_inputs[0]
    png = tmp_path / "hist.png"
    result = invoke("improve", str(a), str(tmp_path / "o.vtu"), "--plot", str(png))
    assert result.exit_code == 0, result.stderr
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert result.stdout == ""


def test_plot_without_matplotlib_is_a_usage_error(tmp_path, batch_inputs, monkeypatch):
    monkeypatch.setitem(sys.modules, "matplotlib", None)  # import fails
    out = tmp_path / "o.vtu"
    result = invoke(
        "improve", str(batch_inputs[0]), str(out), "--plot", str(tmp_path / "h.png")
    )
    assert result.exit_code == 2
    lines = [x for x in result.stderr.splitlines() if x.strip()]
    # commands that work from odt's source folder, where odt was installed from
    assert len(lines) == 1 and "pip install matplotlib" in lines[0]
    assert "pip install '.[plot]'" in lines[0]
    assert not out.exists()


# -------------------------------------------------------------- conventions
def test_defaults_from_environment(batch_inputs, tmp_path):
    a = str(batch_inputs[0])
    result = invoke(
        "improve", a, str(tmp_path / "o.vtu"), "--json", "-", env={"ODT_CYCLES": "1"}
    )
    assert result.exit_code == 0, result.stderr
    assert len(json.loads(result.stdout)["cycles"]) == 1
    # the command line wins over the environment
    result = invoke(
        "improve", a, str(tmp_path / "o.vtu"), "--json", "-", "--cycles", "2",
        env={"ODT_CYCLES": "1"},
    )  # fmt: skip
    assert len(json.loads(result.stdout)["cycles"]) == 2
    # an environment variable never turns IN OUT into a batch, nor allows overwrite
    env = {"ODT_IMPROVE_OUT_DIR": str(tmp_path), "ODT_IMPROVE_OVERWRITE": "1"}
    result = invoke("improve", a, a, env=env)
    assert result.exit_code == 2 and "--overwrite" in result.stderr
    help_text = invoke("improve", "--help").stdout
    assert "ODT_CYCLES" in help_text and "ODT_JOBS" in help_text


def test_version_help_and_completion():
    result = invoke("--version")
    assert result.exit_code == 0 and "odt" in result.stdout
    for command in ("improve", "stats", "generate"):
        result = invoke(command, "--help")
        assert result.exit_code == 0 and "Examples" in result.stdout
    result = CliRunner().invoke(
        cli.main, [], prog_name="odt", env={"_ODT_COMPLETE": "bash_source"}
    )
    assert result.exit_code == 0 and "_ODT_COMPLETE" in result.stdout


# ---------------------------------------------------------------------- API
def test_api_meshio_in_meshio_out():
    import odt_cli

    points, tets = random_cube(200, seed=3)
    mesh = meshio.Mesh(points, [("tetra", tets)])
    better = odt_cli.improve(mesh, cycles=2, seed=1)
    assert isinstance(better, meshio.Mesh)
    assert len(better.points) == len(points)
    out_tets = better.get_cells_type("tetra")
    assert (volumes(better.points, out_tets) > 0).all()
    assert set(better.cell_data) >= {"radius_ratio", "min_dihedral"}
    before, after = odt_cli.stats(mesh), odt_cli.stats(better)
    assert after["radius_ratio"]["min"] >= before["radius_ratio"]["min"]
    assert before["schema"] == 3 and before["tets"] == len(tets)
    with pytest.raises(TypeError):
        odt_cli.improve(mesh, odt_cli.ImproveOptions(), cycles=1)


def test_api_generate_from_meshio_and_arrays():
    import odt_cli

    points, faces = voxel_surface(RING)
    vol = odt_cli.generate(meshio.Mesh(points, [("triangle", faces)]), edge_length=0.5)
    assert isinstance(vol, meshio.Mesh)
    tets = vol.get_cells_type("tetra")
    assert volumes(vol.points, tets).sum() == pytest.approx(8.0, rel=1e-2)
    mesh = odt_cli.generate((points, faces), edge_length=0.5)
    assert isinstance(mesh, odt_cli.TetMesh) and mesh.n_reoriented == 0
    with pytest.raises(InvalidMeshError, match="open surface"):
        odt_cli.generate((points, faces[2:]), edge_length=0.5)


def test_api_pyvista_grids():
    pv = pytest.importorskip("pyvista")
    import odt_cli

    points, tets = random_cube(200, seed=4)
    grid = pv.from_meshio(meshio.Mesh(points, [("tetra", tets)]))
    better = odt_cli.improve(grid, cycles=1)
    assert isinstance(better, pv.UnstructuredGrid)
    assert better.n_points == len(points) and "radius_ratio" in better.cell_data
    assert odt_cli.stats(better)["inverted"] == 0
    surface = pv.Box(level=1).triangulate()  # a closed cube, 2 x 2 x 2
    vol = odt_cli.generate(surface, edge_length=0.8)
    assert isinstance(vol, pv.UnstructuredGrid)
    assert vol.volume == pytest.approx(8.0, rel=1e-2)
