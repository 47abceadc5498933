"""Progress on stderr: plain lines off a terminal, a live display on one, -v and -q.

Off a terminal (CliRunner, a log, a pipe) every finished stage and every cycle
is one line naming its input; the figures in the cycle lines are checked against
the ``--json`` report of the same run, and the ``stages`` seconds against the
wall clock.  The terminal case runs ``odt`` in a real pseudo-terminal.
"""

from __future__ import annotations

import json
import os
import pty
import re
import subprocess
import sys
import time

import pytest
from click.testing import CliRunner

from odt_cli import cli, progress
from odt_cli.io import write_mesh
from odt_cli.schema import STAGES

from .conftest import carved_two_region
from .test_pipelines import EDGE, RING, voxel_surface, write_stl

CYCLE_LINE = re.compile(
    r"^(?P<name>\S+): cycle (?P<k>\d+)/(?P<n>\d+) \((?P<s>[\d.]+) s\): "
    r"min (?P<min>[\d.e-]+), mean (?P<mean>[\d.]+)(?P<rest>.*)$"
)
STAGE_LINE = re.compile(r"^(?P<name>\S+): (?P<stage>[a-z][a-z0-9 :]*) \([\d.]+ s\)$")
POLISH = (
    "quality flips",
    "dihedral repair",
    "dihedral finish",
    "polish round 1",
    "polish round 2",
    "polish round 3",
    "polish round 4",
    "final dihedral repair",
    "final dihedral finish",
    "last resort",
)


def invoke(*args: str, env: dict[str, str] | None = None):
    return CliRunner().invoke(cli.main, list(args), catch_exceptions=False, env=env)


@pytest.fixture
def small(tmp_path):
    path = tmp_path / "small.msh"
    write_mesh(carved_two_region(300, seed=7), path)
    return path


def stage_names(stderr: str, name: str) -> list[str]:
    """The stages and cycles named by the plain lines of input ``name``, in order."""
    out = []
    for line in stderr.splitlines():
        if m := CYCLE_LINE.match(line):
            if m["name"] == name:
                out.append(f"cycle {m['k']}")
        elif (m := STAGE_LINE.match(line)) and m["name"] == name:
            out.append(m["stage"])
    return out


def test_plain_lines_for_every_stage_and_cycle(small, tmp_path):
    out = tmp_path / "out.vtu"
    start = time.perf_counter()
    result = invoke("improve", str(small), str(out), "--cycles", "3", "--json", "-")
    wall = time.perf_counter() - start
    assert result.exit_code == 0, result.stderr
    report = json.loads(result.stdout)
    names = stage_names(result.stderr, "small.msh")
    phase = [f"quality phase: {step}" for step in POLISH]
    assert names == ["read", "cycle 1", "cycle 2", "cycle 3", *phase, "write"]
    # the cycle lines carry the report's figures
    lines = [m for x in result.stderr.splitlines() if (m := CYCLE_LINE.match(x))]
    for m, cycle in zip(lines, report["cycles"], strict=True):
        assert int(m["k"]) == cycle["cycle"] and int(m["n"]) == 3
        assert float(m["min"]) == pytest.approx(cycle["radius_ratio"]["min"], rel=1e-3)
        assert float(m["mean"]) == pytest.approx(
            cycle["radius_ratio"]["mean"], abs=6e-5
        )
        assert float(m["s"]) == pytest.approx(cycle["seconds"], abs=6e-3)
        assert m["rest"] == ""  # the counts are -v's
    # stages: the documented keys, each measured, adding up to no more than the
    # wall clock and to no less than the engine's own time
    stages = report["stages"]
    assert list(stages) == list(STAGES["improve"])
    assert all(v >= 0 for v in stages.values()) and stages["cycles"] > 0
    assert sum(stages.values()) <= wall
    engine = sum(stages[k] for k in ("setup", "cycles", "quality_phase", "checks"))
    assert engine >= report["seconds"] - 1e-3
    assert stages["cycles"] >= sum(c["seconds"] for c in report["cycles"]) - 1e-3


def test_verbose_adds_counts_and_stage_times(small, tmp_path):
    out = tmp_path / "out.vtu"
    result = invoke(
        "improve", str(small), str(out), "--cycles", "2", "-v", "--json", "-"
    )
    assert result.exit_code == 0, result.stderr
    report = json.loads(result.stdout)
    names = stage_names(result.stderr, "small.msh")
    assert names[:5] == ["read", "setup", "cycle 1", "cycle 2", "cycles"]
    assert names[-2:] == ["checks", "write"]
    lines = [m for x in result.stderr.splitlines() if (m := CYCLE_LINE.match(x))]
    for m, cycle in zip(lines, report["cycles"], strict=True):
        below = cycle["below"]
        assert m["rest"].startswith(
            f", {below['count']:,} below {below['threshold']:g};"
        )
        for key in ("moved", "flips", "quality flips", "optimized"):
            value = cycle[key.replace(" ", "_")]
            assert re.search(rf"(^|[ (]){key} {value:,}(,|$)", m["rest"]), key
    summary = [x for x in result.stderr.splitlines() if ": stages: " in x]
    assert len(summary) == 1
    for key, seconds in report["stages"].items():
        label = progress.GROUP_LABELS.get(key, key)
        assert f"{label} {seconds:.2f} s" in summary[0]


def test_quiet_says_nothing(small, tmp_path):
    result = invoke("improve", str(small), str(tmp_path / "o.vtu"), "-q")
    assert result.exit_code == 0 and result.stderr == "" and result.stdout == ""
    result = invoke("improve", str(small), str(tmp_path / "o.vtu"), "-q", "-v")
    assert result.exit_code == 2 and "contradict" in result.stderr
    # the command line wins over the environment
    result = invoke(
        "improve", str(small), str(tmp_path / "o.vtu"), "-q", "--cycles", "1",
        env={"ODT_VERBOSE": "1"},
    )  # fmt: skip
    assert result.exit_code == 0 and result.stderr == ""


def test_batch_in_processes_reports_each_input(small, tmp_path):
    other = tmp_path / "other.msh"
    write_mesh(carved_two_region(250, seed=6), other)
    out_dir = tmp_path / "D"
    result = invoke(
        "improve", str(small), str(other), "--out-dir", str(out_dir), "--jobs", "2",
        "--cycles", "2",
    )  # fmt: skip
    assert result.exit_code == 0, result.stderr
    # the workers' events reach this process's stderr, each line naming its input
    for name in ("small.msh", "other.msh"):
        names = stage_names(result.stderr, name)
        assert names[:3] == ["read", "cycle 1", "cycle 2"] and names[-1] == "write"
    done = [x for x in result.stderr.splitlines() if re.match(r"^\[\d/2\] ", x)]
    assert len(done) == 2


def test_generate_says_before_tetrahedralising(tmp_path):
    points, faces = voxel_surface(RING)
    src = write_stl(tmp_path / "ring.stl", points, faces)
    out = tmp_path / "ring.vtu"
    result = invoke(
        "generate", str(src), str(out), "--edge-length", EDGE, "--json", "-"
    )
    assert result.exit_code == 0, result.stderr
    lines = result.stderr.splitlines()
    announce = [i for i, x in enumerate(lines) if "tetrahedralising 64 triangles" in x]
    finished = [
        i for i, x in enumerate(lines) if x.startswith("ring.stl: tetrahedralise (")
    ]
    assert len(announce) == 1 and len(finished) == 1 and announce[0] < finished[0]
    assert "may take a while" in lines[announce[0]]
    assert stage_names(result.stderr, "ring.stl") == [
        "read", "tetrahedralise", "write",
    ]  # fmt: skip
    report = json.loads(result.stdout)
    assert list(report["stages"]) == list(STAGES["generate"])
    assert report["stages"]["tetrahedralise"] > 0
    # the surface's seconds: checking it (part of read) and tetrahedralising it
    assert report["surface"]["seconds"] >= report["stages"]["tetrahedralise"]


def test_improve_a_surface_has_a_tetrahedralise_stage(tmp_path):
    points, faces = voxel_surface(RING)
    src = write_stl(tmp_path / "ring.stl", points, faces)
    result = invoke(
        "improve", str(src), str(tmp_path / "r.vtu"), "--edge-length", EDGE,
        "--cycles", "1", "--json", "-", "-q",
    )  # fmt: skip
    assert result.exit_code == 0, result.stderr
    stages = json.loads(result.stdout)["stages"]
    assert set(stages) == {*STAGES["improve"], "tetrahedralise"}
    assert stages["tetrahedralise"] > 0


# ------------------------------------------------------------------ terminal
def run_on_a_terminal(*args: str) -> tuple[int, str, str]:
    """Run ``odt`` with stderr on a pseudo-terminal; (status, stdout, terminal)."""
    master, slave = pty.openpty()
    env = dict(os.environ, COLUMNS="100", TERM="xterm")
    env.pop("NO_COLOR", None)
    proc = subprocess.Popen(
        [sys.executable, "-m", "odt_cli", *args],
        stdin=subprocess.DEVNULL,
        stdout=subprocess.PIPE,
        stderr=slave,
        env=env,
    )
    os.close(slave)
    chunks = []
    while True:
        try:
            data = os.read(master, 65536)
        except OSError:  # the other side closed: EIO on Linux
            break
        if not data:
            break
        chunks.append(data)
    os.close(master)
    assert proc.stdout is not None
    with proc.stdout:
        stdout = proc.stdout.read().decode()
    proc.wait(timeout=300)
    return proc.returncode, stdout, b"".join(chunks).decode(errors="replace")


ANSI = re.compile(r"\x1b\[[0-9;?]*[A-Za-z]")


@pytest.mark.slow
def test_live_display_on_a_terminal(small, tmp_path):
    code, stdout, screen = run_on_a_terminal(
        "improve", str(small), str(tmp_path / "o.vtu"), "--cycles", "2"
    )
    assert code == 0, screen
    assert stdout == ""
    assert "\x1b[?25l" in screen  # the live display hides the cursor...
    assert "\r\x1b[2K" in screen  # ...and redraws its row in place
    plain = ANSI.sub("", screen).replace("\r", "\n")
    assert "small.msh: read" in plain
    assert "small.msh: cycle 2/2: min" in plain  # the row's text, with its bar
    assert "quality phase: polish round 1" in plain
    assert not [x for x in plain.splitlines() if STAGE_LINE.match(x.strip())]
    assert "Table 1" in plain  # the table stays when the live rows are gone


@pytest.mark.slow
def test_verbose_on_a_terminal_keeps_the_lines(small, tmp_path):
    code, _, screen = run_on_a_terminal(
        "improve", str(small), str(tmp_path / "o.vtu"), "--cycles", "1", "-v"
    )
    assert code == 0, screen
    plain = ANSI.sub("", screen).replace("\r", "\n")
    assert "\x1b[?25l" in screen
    kept = {m["stage"] for x in plain.splitlines() if (m := STAGE_LINE.match(x))}
    assert {"read", "setup", "cycles", "checks", "write"} <= kept
    assert any(CYCLE_LINE.match(x) for x in plain.splitlines())
