"""Reports: one JSON shape per command, tables that fit 80 columns, one threshold,
the thread budget.

Every JSON line of a mixed batch (good and bad inputs) is checked against the
machine-readable schema in :mod:`odt_cli.schema`, and that schema against its own
prose; figures in tables and closing lines are recomputed from the written mesh.
"""

from __future__ import annotations

import json
import re

import meshio
import numpy as np
import pytest
from click.testing import CliRunner

from odt_cli import cli, schema
from odt_cli.engine import core
from odt_cli.io import write_mesh

from .conftest import carved_two_region
from .independent import radius_ratio_by_solve
from .test_pipelines import EDGE, RING, voxel_surface, write_stl


def invoke(*args: str, env: dict[str, str] | None = None):
    return CliRunner().invoke(cli.main, list(args), catch_exceptions=False, env=env)


@pytest.fixture
def inputs(tmp_path):
    good, bad = tmp_path / "good.msh", tmp_path / "bad.msh"
    write_mesh(carved_two_region(250, seed=5), good)
    bad.write_text("this is not a mesh")
    return good, bad


def check_line(command: str, line: dict, *, surface: bool = False) -> None:
    """``line`` has the documented keys, each of the documented type."""
    keys = schema.KEYS[command]
    assert set(line) <= set(keys), set(line) - set(keys)
    failed = "error" in line
    for key, (kind, when) in keys.items():
        wanted = (
            when == "always"
            or (when == "ok" and not failed)
            or (when == "error" and failed)
            or (when == "surface" and surface and not failed)
        )
        assert (key in line) == wanted, key
        if key in line:
            assert type(line[key]) is kind, (key, type(line[key]))
    assert line["schema"] == schema.SCHEMA and line["command"] == command
    if failed:
        return
    for key in ("input", "output"):
        if key in line:
            check_object(line[key], schema.STATS_OBJECT)
    if "surface" in line:
        check_object(line["surface"], schema.SURFACE_OBJECT)
    if "stages" in line:
        expected = set(schema.STAGES[command]) | (
            {"tetrahedralise"} if surface else set()
        )
        assert set(line["stages"]) == expected
        assert all(type(v) is float for v in line["stages"].values())


def check_object(obj: dict, spec: dict) -> None:
    assert set(obj) == set(spec)
    for key, kind in spec.items():
        assert type(obj[key]) is kind, key


def test_mixed_improve_batch_has_one_shape(inputs, tmp_path):
    good, bad = inputs
    out_dir = tmp_path / "D"
    args = [str(good), str(bad), str(good.with_name("missing.msh"))]
    result = invoke(
        "improve", *args, "--out-dir", str(out_dir), "--json", "-", "--cycles", "1",
        "-q",
    )  # fmt: skip
    assert result.exit_code == 2
    lines = [json.loads(x) for x in result.stdout.splitlines()]
    assert [x["file"] for x in lines] == args
    for line in lines:
        check_line("improve", line)
    assert ["error" in x for x in lines] == [False, True, True]
    assert [x["output_file"] for x in lines] == [
        str(out_dir / f"{n}.vtu") for n in ("good", "bad", "missing")
    ]
    # what `jq .output.radius_ratio.min` reads: the written mesh's worst tet
    raw = meshio.read(out_dir / "good.vtu")
    tets = raw.get_cells_type("tetra")
    rho = radius_ratio_by_solve(np.asarray(raw.points)[tets])
    assert lines[0]["output"]["radius_ratio"]["min"] == pytest.approx(
        rho.min(), rel=1e-6
    )
    assert lines[0]["output"]["file"] == lines[0]["output_file"]
    # a single IN OUT run writes the same shape
    one = invoke("improve", str(good), str(tmp_path / "one.vtu"), "--json", "-", "-q")
    check_line("improve", json.loads(one.stdout))


def test_mixed_stats_batch_has_one_shape(inputs):
    good, bad = inputs
    result = invoke("stats", str(good), str(bad), "--json")
    assert result.exit_code == 2
    lines = [json.loads(x) for x in result.stdout.splitlines()]
    for line in lines:
        check_line("stats", line)
    assert ["error" in x for x in lines] == [False, True]


def test_mixed_generate_batch_has_one_shape(tmp_path):
    points, faces = voxel_surface(RING)
    ring = write_stl(tmp_path / "ring.stl", points, faces)
    open_surface = write_stl(tmp_path / "open.stl", points, faces[1:])
    out_dir = tmp_path / "V"
    result = invoke(
        "generate", str(ring), str(open_surface), "--out-dir", str(out_dir),
        "--edge-length", EDGE, "--json", "-", "-q",
    )  # fmt: skip
    assert result.exit_code == 2
    lines = [json.loads(x) for x in result.stdout.splitlines()]
    for line in lines:
        check_line("generate", line, surface=True)
    assert ["error" in x for x in lines] == [False, True]
    assert "open surface" in lines[1]["error"]
    assert lines[0]["surface"]["triangles"] == len(faces)


def test_improve_of_a_surface_has_the_surface_object(tmp_path):
    points, faces = voxel_surface(RING)
    ring = write_stl(tmp_path / "ring.stl", points, faces)
    result = invoke(
        "improve", str(ring), str(tmp_path / "r.vtu"), "--edge-length", EDGE,
        "--cycles", "1", "--json", "-", "-q",
    )  # fmt: skip
    assert result.exit_code == 0, result.stderr
    check_line("improve", json.loads(result.stdout), surface=True)


def test_schema_text_names_every_key():
    text = schema.__doc__ or ""
    names = set(schema.STATS_OBJECT) | set(schema.SURFACE_OBJECT)
    for keys in schema.KEYS.values():
        names |= set(keys)
    for stages in schema.STAGES.values():
        names |= set(stages)
    missing = sorted(n for n in names if f"``{n}``" not in text)
    assert not missing


def test_histogram_edges_are_round(inputs):
    result = invoke("stats", str(inputs[0]), "--json")
    assert result.exit_code == 0
    edges = json.loads(result.stdout)["histogram"]["radius_ratio_edges"]
    # the decimal tenths, as typed: 0.3, not 0.30000000000000004
    assert edges == [float(f"0.{i}") for i in range(10)] + [1.0]
    assert "0.30000000000000004" not in result.stdout


# -------------------------------------------------------------------- tables
LONG = "screw_polyfem_a_rather_long_name_from_a_benchmark_suite_part_0042.msh"


def check_name_cell(cell: str) -> None:
    """The cell shows LONG whole, or its start and end around "..."."""
    if "..." not in cell:
        assert cell == LONG
        return
    head, tail = cell.split("...")
    assert LONG.startswith(head) and LONG.endswith(tail)
    assert len(head) >= 8 and tail.endswith("0042.msh")


def table_lines(stderr: str) -> list[str]:
    return [x for x in stderr.splitlines() if x[:1] in "┏┃┡│└"]


@pytest.mark.parametrize("columns", [80, 60])
def test_stats_table_fits_without_wrapping_a_name(inputs, tmp_path, columns):
    src = tmp_path / LONG
    src.write_bytes(inputs[0].read_bytes())
    result = invoke("stats", str(src), str(inputs[0]), env={"COLUMNS": str(columns)})
    assert result.exit_code == 0, result.stderr
    rows = table_lines(result.stderr)
    assert rows and all(len(x) <= columns for x in rows)
    # one row per file, each name on one line: its start and its end kept
    named = [x for x in rows if "0042.msh" in x]
    assert len(named) == 1
    check_name_cell(named[0].split("│")[1].strip())
    assert sum("good.msh" in x for x in rows) == 1
    # the figures that matter stay: tets, worst and mean radius ratio
    header = rows[1]
    assert all(col in header for col in ("tets", "min", "mean", "< 0.01"))


def test_batch_and_improve_tables_fit_80_columns(inputs, tmp_path):
    src = tmp_path / LONG
    src.write_bytes(inputs[0].read_bytes())
    result = invoke(
        "improve", str(src), str(inputs[1]), "--out-dir", str(tmp_path / "D"),
        "--cycles", "1", env={"COLUMNS": "80"},
    )  # fmt: skip
    assert result.exit_code == 2
    rows = table_lines(result.stderr)
    assert rows and all(len(x) <= 80 for x in rows)
    named = [x for x in rows if "0042.msh" in x]
    assert len(named) == 1
    check_name_cell(named[0].split("│")[1].strip())
    result = invoke(
        "improve", str(src), str(tmp_path / "o.vtu"), "--cycles", "10",
        env={"COLUMNS": "80"},
    )  # fmt: skip
    rows = table_lines(result.stderr)
    assert len(rows) == 6 and all(len(x) <= 80 for x in rows)


def test_one_threshold_in_table_and_closing_line(inputs, tmp_path):
    out = tmp_path / "o.vtu"
    result = invoke(
        "improve", str(inputs[0]), str(out), "--cycles", "1", "--threshold", "0.4",
        "--json", "-",
    )  # fmt: skip
    assert result.exit_code == 0, result.stderr
    report = json.loads(result.stdout)
    raw = meshio.read(out)
    rho = radius_ratio_by_solve(np.asarray(raw.points)[raw.get_cells_type("tetra")])
    below = int((rho < 0.4).sum())
    assert below > 0  # the case where the closing line is printed
    assert report["bad"]["threshold"] == 0.4 and report["bad"]["count"] == below
    assert report["output"]["below"] == {"threshold": 0.4, "count": below}
    header = next(x for x in table_lines(result.stderr) if "min rho" in x)
    assert "< 0.4" in header
    closing = [x for x in result.stderr.splitlines() if x.startswith("tets below")]
    assert len(closing) == 1 and closing[0].startswith(f"tets below 0.4: {below:,},")
    assert re.search(r"no apex over it reaches 0\.4$", closing[0])


# ------------------------------------------------------------------- threads
def test_threads_budget(inputs, tmp_path, monkeypatch):
    good = str(inputs[0])
    monkeypatch.delenv("ODT_THREADS", raising=False)
    seen = []
    import odt_cli.engine.improve as engine

    real = engine.improve

    def spy(*args, **kwargs):
        seen.append(core.threads())
        return real(*args, **kwargs)

    monkeypatch.setattr(engine, "improve", spy)
    runs = {}
    for name, extra, env in (
        ("default", (), None),
        ("flag", ("--threads", "1"), None),
        ("env", (), {"ODT_THREADS": "2"}),
    ):
        out = tmp_path / f"{name}.vtu"
        result = invoke(
            "improve", good, str(out), "--cycles", "2", "--json", "-", "-q", *extra,
            env=env,
        )  # fmt: skip
        assert result.exit_code == 0, result.stderr
        runs[name] = (json.loads(result.stdout)["threads"], out.read_bytes())
    cores = core.available_cores()
    assert seen == [cores, 1, 2]
    assert [runs[k][0] for k in ("default", "flag", "env")] == [cores, 1, 2]
    assert core.threads() == cores  # set for the run only
    # results do not depend on the thread count
    assert runs["default"][1] == runs["flag"][1] == runs["env"][1]


def test_a_jobs_batch_shares_the_cores(inputs, tmp_path, monkeypatch):
    monkeypatch.delenv("ODT_THREADS", raising=False)
    good = inputs[0]
    other = tmp_path / "other.msh"
    write_mesh(carved_two_region(200, seed=9), other)
    for extra, expected in (
        ((), max(1, core.available_cores() // 2)),
        (("--threads", "3"), 3),
    ):
        result = invoke(
            "improve", str(good), str(other), "--out-dir", str(tmp_path / "D"),
            "--jobs", "2", "--cycles", "1", "--json", "-", "-q", *extra,
        )  # fmt: skip
        assert result.exit_code == 0, result.stderr
        lines = [json.loads(x) for x in result.stdout.splitlines()]
        assert [x["threads"] for x in lines] == [expected, expected]
