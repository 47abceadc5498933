"""Messages that point the right way: surfaces, missing files, --plot, --fail-below,
a missing compiled core.

Each failure is one line on stderr (``Error: ...`` unless it is the --fail-below
verdict), with the exit status the README documents, and nothing written.
"""

from __future__ import annotations

import json
import re
import sys

import meshio
import numpy as np
import pytest
from click.testing import CliRunner

from odt_cli import cli
from odt_cli.errors import CoreMissingError
from odt_cli.io import write_mesh

from .conftest import carved_two_region
from .independent import radius_ratio_by_solve
from .test_pipelines import RING, voxel_surface


def invoke(*args: str):
    return CliRunner().invoke(cli.main, list(args), catch_exceptions=False)


def lines_of(stderr: str) -> list[str]:
    return [x for x in stderr.splitlines() if x.strip()]


@pytest.fixture
def mesh_file(tmp_path):
    path = tmp_path / "m.msh"
    write_mesh(carved_two_region(250, seed=4), path)
    return path


def test_stats_of_a_surface_points_to_generate_and_improve(tmp_path):
    points, faces = voxel_surface(RING)
    surface = tmp_path / "fandisk.off"
    meshio.write(surface, meshio.Mesh(points, [("triangle", faces)]))
    result = invoke("stats", str(surface))
    assert result.exit_code == 2
    (line,) = lines_of(result.stderr)
    assert line.startswith(f"Error: {surface}: is a triangle surface")
    assert "odt generate" in line and "odt improve" in line
    # and improve takes it indeed (a test of the advice)
    result = invoke("improve", str(surface), str(tmp_path / "o.vtu"), "--cycles", "0")
    assert result.exit_code == 0, result.stderr


@pytest.mark.parametrize("name", ["x.off.missing", "y.msh", "z.stl", "noext"])
def test_a_missing_file_is_no_such_file(tmp_path, name):
    missing = tmp_path / name
    for args in (
        ("stats", str(missing)),
        ("improve", str(missing), str(tmp_path / "o.vtu")),
    ):
        result = invoke(*args)
        assert result.exit_code == 2
        (line,) = lines_of(result.stderr)
        assert line == f"Error: {missing}: no such file; check the path"
    assert sorted(p.name for p in tmp_path.iterdir()) == []


@pytest.mark.parametrize(
    ("suffix", "magic"),
    [
        (".jpg", b"\xff\xd8\xff"),
        (".jpeg", b"\xff\xd8\xff"),
        (".png", b"\x89PNG\r\n\x1a\n"),
        (".pdf", b"%PDF"),
        (".svg", b"<?xml"),
    ],
)
def test_plot_writes_the_format_its_suffix_names(mesh_file, tmp_path, suffix, magic):
    pytest.importorskip("matplotlib")
    image = tmp_path / f"hist{suffix}"
    result = invoke("improve", str(mesh_file), str(tmp_path / "o.vtu"), "--cycles",
                    "1", "-q", "--plot", str(image))  # fmt: skip
    assert result.exit_code == 0, result.stderr
    assert image.read_bytes().startswith(magic)


def test_plot_refuses_an_unknown_suffix_before_any_work(mesh_file, tmp_path):
    pytest.importorskip("matplotlib")
    out = tmp_path / "o.vtu"
    for image in ("hist.xyz", "hist"):
        result = invoke("improve", str(mesh_file), str(out), "--plot",
                        str(tmp_path / image))  # fmt: skip
        assert result.exit_code == 2
        (line,) = lines_of(result.stderr)
        assert line.startswith(f"Error: --plot {tmp_path / image}: cannot draw")
        assert "png, jpg" in line
    assert sorted(p.name for p in tmp_path.iterdir()) == ["m.msh"]


def worst_rho(path) -> float:
    raw = meshio.read(path)
    tets = raw.get_cells_type("tetra")
    return float(radius_ratio_by_solve(np.asarray(raw.points)[tets]).min())


FAIL_LINE = re.compile(
    r"^(?P<file>\S+): minimum radius ratio (?P<value>[\d.e-]+) is below "
    r"--fail-below (?P<limit>[\d.]+)$"
)


@pytest.mark.parametrize("quiet", [(), ("-q",)])
def test_fail_below_says_what_and_how_much(mesh_file, tmp_path, quiet):
    out = tmp_path / "o.vtu"
    result = invoke("improve", str(mesh_file), str(out), "--cycles", "1",
                    "--fail-below", "0.99", *quiet)  # fmt: skip
    assert result.exit_code == 3
    verdict = [m for x in lines_of(result.stderr) if (m := FAIL_LINE.match(x))]
    assert len(verdict) == 1
    assert verdict[0]["file"] == str(out) and verdict[0]["limit"] == "0.99"
    assert float(verdict[0]["value"]) == pytest.approx(worst_rho(out), rel=1e-5)
    if quiet:
        assert len(lines_of(result.stderr)) == 1
    result = invoke("stats", str(mesh_file), "--fail-below", "0.5", "-q")
    assert result.exit_code == 3
    (line,) = lines_of(result.stderr)
    m = FAIL_LINE.match(line)
    assert m and m["file"] == str(mesh_file) and m["limit"] == "0.5"
    assert float(m["value"]) == pytest.approx(worst_rho(mesh_file), rel=1e-5)
    # above the threshold: silent, exit 0
    result = invoke("stats", str(mesh_file), "--fail-below", "0.0", "-q")
    assert result.exit_code == 0 and result.stderr == ""


MISSING = (
    "odt's compiled core is missing or was built for another Python (simulated); "
    "reinstall with `pip install .` from odt's source folder"
)


def test_missing_core_is_one_line_and_exit_1(mesh_file, tmp_path, monkeypatch, capsys):
    def missing(*args, **kwargs):
        raise CoreMissingError(MISSING)

    monkeypatch.setattr("odt_cli.engine.improve.improve", missing)
    out = tmp_path / "o.vtu"
    monkeypatch.setattr(sys, "argv", ["odt", "improve", str(mesh_file), str(out)])
    with pytest.raises(SystemExit) as exc:
        cli.run()
    assert exc.value.code == 1
    assert not out.exists()
    errors = [x for x in lines_of(capsys.readouterr().err) if x.startswith("Error")]
    assert errors == [f"Error: {MISSING}"]
    # in a batch: that input's line, the batch's status 1
    out_dir = tmp_path / "D"
    result = invoke("improve", str(mesh_file), "--out-dir", str(out_dir), "--json",
                    "-", "-q")  # fmt: skip
    assert result.exit_code == 1
    (line,) = lines_of(result.stderr)
    assert line == f"Error: {MISSING}" and "Traceback" not in result.stderr
    assert json.loads(result.stdout)["error"] == MISSING


def test_missing_core_through_run_prints_one_line(mesh_file, tmp_path):
    import subprocess

    code = f"""
import sys
import odt_cli.engine.improve as engine
from odt_cli.errors import CoreMissingError

def missing(*args, **kwargs):
    raise CoreMissingError({MISSING!r})

engine.improve = missing
sys.argv = ["odt", "improve", {str(mesh_file)!r}, {str(tmp_path / "o.vtu")!r}]
from odt_cli.cli import run
run()
"""
    proc = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, timeout=300
    )
    assert proc.returncode == 1
    assert [x for x in lines_of(proc.stderr) if x.startswith("Error:")] == [
        f"Error: {MISSING}"
    ]
    assert "Traceback" not in proc.stderr and proc.stdout == ""


def test_source_folder_without_core_says_so(tmp_path):
    """Python run in a source checkout imports odt_cli from there: without a
    built core, the one line says so and how to get the installed odt; an
    installed package without its core says to reinstall."""
    from odt_cli.engine.core import missing_core_message

    err = ImportError("cannot import name '_core'")
    checkout = tmp_path / "checkout"
    (checkout / "odt_cli" / "engine").mkdir(parents=True)
    (checkout / "csrc").mkdir()
    (checkout / "pyproject.toml").write_text("[project]\nname = 'odt'\n")
    line = missing_core_message(err, checkout / "odt_cli" / "engine")
    assert line.startswith(f"odt_cli was imported from its source folder {checkout}")
    assert "tools/build_inplace.sh" in line and "\n" not in line
    site = tmp_path / "site-packages"
    (site / "odt_cli" / "engine").mkdir(parents=True)
    line = missing_core_message(err, site / "odt_cli" / "engine")
    assert line.startswith("odt's compiled core is missing") and "pip install ." in line
