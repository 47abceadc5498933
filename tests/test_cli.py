"""The command line, driven through click's CliRunner with stdout and stderr apart."""

from __future__ import annotations

import json

import numpy as np
import pytest
from click.testing import CliRunner

from odt_cli import cli
from odt_cli.io import read_mesh, write_mesh

from .conftest import SAMPLES, carved_two_region, random_cube
from .independent import dihedral_by_acos, radius_ratio_by_solve


def invoke(*args: str):
    return CliRunner().invoke(cli.main, list(args), catch_exceptions=False)


@pytest.fixture
def small_msh(tmp_path):
    path = tmp_path / "small.msh"
    write_mesh(carved_two_region(300, seed=7), path)
    return path


def test_stats_json_matches_independent_computation(tmp_path):
    import meshio

    points, tets = random_cube(400, seed=11)
    path = tmp_path / "raw.vtu"
    meshio.write(path, meshio.Mesh(points, [("tetra", tets)]))
    result = invoke("stats", str(path), "--json")
    assert result.exit_code == 0, result.stderr
    assert result.stderr == ""
    got = json.loads(result.stdout)
    tp = points[tets]
    vol = np.linalg.det(tp[:, 1:] - tp[:, :1]) / 6.0
    rho = radius_ratio_by_solve(tp)
    dih = dihedral_by_acos(tp)
    assert got["points"] == len(points) and got["tets"] == len(tets)
    assert got["inverted"] == int((vol < 0).sum())
    assert got["volume"] == pytest.approx(np.abs(vol).sum(), rel=1e-9)
    assert got["volume"] == pytest.approx(1.0, rel=1e-9)  # the cube's volume
    assert got["radius_ratio"]["min"] == pytest.approx(rho.min(), rel=1e-6)
    assert got["radius_ratio"]["mean"] == pytest.approx(rho.mean(), rel=1e-9)
    assert got["radius_ratio"]["max"] == pytest.approx(rho.max(), rel=1e-9)
    assert got["below"] == {"threshold": 0.01, "count": int((rho < 0.01).sum())}
    assert got["dihedral_deg"]["min"] == pytest.approx(dih.min(), rel=1e-5, abs=1e-6)
    assert got["dihedral_deg"]["max"] == pytest.approx(dih.max(), rel=1e-6)
    # the convex hull of a cube's random points has 2 triangles on each of 6 faces
    # plus one per hull point; count faces used once, independently
    faces = np.sort(
        tets[:, [[0, 1, 2], [0, 1, 3], [0, 2, 3], [1, 2, 3]]].reshape(-1, 3), 1
    )
    _, counts = np.unique(faces, axis=0, return_counts=True)
    assert got["boundary_faces"] == int((counts == 1).sum())
    l2 = sum(
        ((tp[:, i] - tp[:, j]) ** 2).sum(axis=1)
        for i, j in ((0, 1), (0, 2), (0, 3), (1, 2), (1, 3), (2, 3))
    )
    assert got["odt_energy"] == pytest.approx((np.abs(vol) * l2 / 20).sum(), rel=1e-9)


def test_stats_threshold_and_many_files(small_msh, tmp_path):
    junk = tmp_path / "junk.vtu"
    junk.write_text("this is not a mesh")
    result = invoke(
        "stats",
        str(small_msh),
        str(junk),
        str(small_msh),
        "--json",
        "--threshold",
        "0.5",
    )
    assert result.exit_code == 2
    lines = [json.loads(x) for x in result.stdout.splitlines()]
    assert len(lines) == 3
    assert "error" in lines[1] and lines[1]["file"] == str(junk)
    assert lines[0] == lines[2] and lines[0]["below"]["threshold"] == 0.5
    errors = [x for x in result.stderr.splitlines() if x.strip()]
    assert len(errors) == 1 and errors[0].startswith("Error: ")


def test_stats_table_goes_to_stderr(small_msh):
    result = invoke("stats", str(small_msh))
    assert result.exit_code == 0
    assert result.stdout == ""
    assert "small.msh" in result.stderr and "0.9-1.0" in result.stderr


def test_stats_fail_below(small_msh):
    assert invoke("stats", str(small_msh), "--fail-below", "0.99").exit_code == 3
    assert invoke("stats", str(small_msh), "--fail-below", "0.0").exit_code == 0


@pytest.mark.parametrize(
    "content",
    [
        b"",
        b"\x00\x01garbage",
        b"$MeshFormat\n2.2 0 8\n$EndMeshFormat\n$Nodes\n3\n1 0 0",
    ],
)
def test_bad_files_exit_2_with_one_line(tmp_path, content):
    bad = tmp_path / "bad.msh"
    bad.write_bytes(content)
    out = tmp_path / "out.vtu"
    for args in (("stats", str(bad)), ("improve", str(bad), str(out))):
        result = invoke(*args)
        assert result.exit_code == 2
        lines = [x for x in result.stderr.splitlines() if x.strip()]
        assert len(lines) == 1 and lines[0].startswith("Error: "), result.stderr
        assert "Traceback" not in result.stderr
    assert not out.exists()
    assert bad.read_bytes() == content


def test_improve_writes_valid_mesh_and_report(small_msh, tmp_path):
    out = tmp_path / "out.vtu"
    before = small_msh.read_bytes()
    result = invoke("improve", str(small_msh), str(out), "--cycles", "3", "--json", "-")
    assert result.exit_code == 0, result.stderr
    assert small_msh.read_bytes() == before
    report = json.loads(result.stdout)
    assert len(report["cycles"]) == 3
    assert {"moved", "illegal", "fallback", "kept", "flips", "seconds"} <= set(
        report["cycles"][0]
    )
    mesh_in, mesh_out = read_mesh(small_msh), read_mesh(out)
    assert mesh_out.n_points == mesh_in.n_points
    assert mesh_out.n_reoriented == 0
    tp = mesh_out.points[mesh_out.tets]
    assert (np.linalg.det(tp[:, 1:] - tp[:, :1]) > 0).all()
    assert (
        report["output"]["radius_ratio"]["min"]
        >= report["input"]["radius_ratio"]["min"]
    )
    assert np.array_equal(mesh_out.constrained_faces, mesh_in.constrained_faces)
    assert {"radius_ratio", "min_dihedral", "gmsh:physical"} <= set(mesh_out.cell_data)
    assert np.allclose(
        mesh_out.cell_data["radius_ratio"], radius_ratio_by_solve(tp), atol=1e-9
    )


def test_improve_refuses_own_input_and_bad_output(small_msh, tmp_path):
    before = small_msh.read_bytes()
    result = invoke("improve", str(small_msh), str(small_msh))
    assert result.exit_code == 2 and "--overwrite" in result.stderr
    result = invoke("improve", str(small_msh), str(tmp_path / "x.unknown"))
    assert result.exit_code == 2 and "use one of" in result.stderr
    result = invoke("improve", str(small_msh), str(tmp_path / "no" / "dir.vtu"))
    assert result.exit_code == 2 and "does not exist" in result.stderr
    out = tmp_path / "slid.vtu"
    result = invoke("improve", str(small_msh), str(out), "--slide-tolerance", "0.1")
    assert result.exit_code == 2
    assert result.stderr.strip() == "Error: --slide-tolerance needs --boundary slide"
    assert not out.exists()
    assert small_msh.read_bytes() == before


def test_failed_run_leaves_existing_output_untouched(small_msh, tmp_path, monkeypatch):
    out = tmp_path / "out.vtu"
    out.write_bytes(b"precious")

    def boom(*args, **kwargs):
        raise RuntimeError("simulated crash")

    monkeypatch.setattr("odt_cli.engine.improve.improve", boom)
    monkeypatch.setattr("sys.argv", ["odt", "improve", str(small_msh), str(out)])
    with pytest.raises(SystemExit) as exc:
        cli.run()
    assert exc.value.code == 1
    assert out.read_bytes() == b"precious"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out.vtu", "small.msh"]


def test_version_and_help():
    result = invoke("--version")
    assert result.exit_code == 0 and "odt" in result.stdout
    result = invoke("improve", "--help")
    assert result.exit_code == 0 and "Examples" in result.stdout


def test_sample_meshes_are_readable():
    for path in sorted(SAMPLES.glob("*.*")):
        if path.suffix in (".msh", ".vtu", ".vtk"):
            mesh = read_mesh(path)
            assert mesh.n_tets > 1000
            tp = mesh.points[mesh.tets]
            assert (np.linalg.det(tp[:, 1:] - tp[:, :1]) >= 0).all()


def test_no_run_compiles_anything(small_msh, tmp_path):
    # the kernels are compiled at install: a run says nothing of compiling and
    # loads no JIT compiler
    import sys

    out = tmp_path / "out.vtu"
    result = invoke("improve", str(small_msh), str(out), "--cycles", "1")
    assert result.exit_code == 0, result.stderr
    assert "compil" not in result.stderr
    assert "numba" not in sys.modules and "llvmlite" not in sys.modules
