"""Ctrl-C: a real SIGINT to a real ``odt`` process (and its workers, as a terminal
sends it to the whole process group).

Whatever it interrupts, the process exits 130 with ``Error: interrupted`` and no
traceback, leaves no partial or temporary file, and an interrupted batch keeps
the JSON lines and CSV rows of every input that finished and names the ones
that did not.
"""

from __future__ import annotations

import csv
import json
import os
import signal
import subprocess
import sys
import textwrap
import threading
import time
from pathlib import Path

import pytest

from odt_cli.io import write_mesh

from .conftest import carved_two_region

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def meshes(tmp_path_factory) -> dict[str, Path]:
    folder = tmp_path_factory.mktemp("interrupt")
    paths = {}
    # "big" runs for minutes at --cycles 200; the small ones in seconds
    for name, n, seed in (("small", 250, 5), ("big", 4000, 1), ("small2", 300, 6)):
        paths[name] = folder / f"{name}.msh"
        write_mesh(carved_two_region(n, seed=seed), paths[name])
    return paths


class Odt:
    """``odt`` in its own process group, its stderr collected as it comes."""

    def __init__(self, *args: str, code: str | None = None, cwd: Path) -> None:
        cmd = [sys.executable, "-m", "odt_cli", *args]
        if code is not None:
            cmd = [sys.executable, "-c", textwrap.dedent(code), *args]
        self.proc = subprocess.Popen(
            cmd,
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
            cwd=cwd,
            start_new_session=True,  # a group of its own, as a shell job has
        )
        self.lines: list[str] = []
        self.reader = threading.Thread(target=self._read, daemon=True)
        self.reader.start()

    def _read(self) -> None:
        assert self.proc.stderr is not None
        with self.proc.stderr:
            for line in self.proc.stderr:
                self.lines.append(line.rstrip("\n"))

    def wait_for(self, test, timeout: float = 240) -> None:
        end = time.monotonic() + timeout
        while not test(list(self.lines)):
            assert self.proc.poll() is None, "\n".join(self.lines)
            assert time.monotonic() < end, "\n".join(self.lines)
            time.sleep(0.05)

    def interrupt(self) -> tuple[int, float]:
        """Ctrl-C to the whole group; the status and how long the exit took."""
        start = time.monotonic()
        os.killpg(self.proc.pid, signal.SIGINT)
        code = self.proc.wait(timeout=60)
        took = time.monotonic() - start
        self.reader.join(timeout=10)
        assert self.proc.stdout is not None
        with self.proc.stdout:
            self.stdout = self.proc.stdout.read()
        return code, took


def finished(n: int):
    return lambda lines: sum(x.startswith("[") and "] " in x for x in lines) >= n


def assert_interrupted(run: Odt) -> None:
    text = "\n".join(run.lines)
    assert "Traceback" not in text and "internal error" not in text
    assert [x for x in run.lines if x.strip()][-1] == "Error: interrupted"


def test_interrupted_batch_in_two_processes_keeps_what_finished(meshes, tmp_path):
    names = ["small", "big", "small2"]
    run = Odt(
        "improve", *(str(meshes[n]) for n in names), "--out-dir", "D", "--jobs", "2",
        "--cycles", "200", "--json", "runs.jsonl", "--csv", "runs.csv",
        cwd=tmp_path,
    )  # fmt: skip
    run.wait_for(finished(2))  # the two small ones; big is still running
    code, took = run.interrupt()
    assert code == 130, "\n".join(run.lines)
    assert took < 15  # the workers are ended, not waited for
    assert_interrupted(run)
    summary = [x for x in run.lines if x.startswith("interrupted: ")]
    assert summary == [
        "interrupted: 2 of 3 inputs finished (reported in runs.jsonl and runs.csv); "
        f"not finished: {meshes['big']}"
    ]
    # small2 finished after big started: its line was held back for input order,
    # and is written all the same
    lines = [json.loads(x) for x in (tmp_path / "runs.jsonl").read_text().splitlines()]
    assert [x["file"] for x in lines] == [str(meshes["small"]), str(meshes["small2"])]
    assert all("error" not in x for x in lines)
    with (tmp_path / "runs.csv").open() as fh:
        rows = list(csv.DictReader(fh))
    assert [(r["file"], r["cycles"]) for r in rows] == [
        (str(meshes["small"]), "0"),
        (str(meshes["small"]), "200"),
        (str(meshes["small2"]), "0"),
        (str(meshes["small2"]), "200"),
    ]
    # no output of the interrupted input, no temporary file
    assert sorted(p.name for p in (tmp_path / "D").iterdir()) == [
        "small.vtu",
        "small2.vtu",
    ]


def test_interrupted_batch_here_names_what_did_not_finish(meshes, tmp_path):
    names = ["small", "big", "small2"]
    run = Odt(
        "improve", *(str(meshes[n]) for n in names), "--out-dir", "D",
        "--cycles", "200", "--json", "-", cwd=tmp_path,
    )  # fmt: skip
    run.wait_for(lambda lines: any(x.startswith(f"{meshes['big'].name}: cycle 1/")
                                   for x in lines))  # fmt: skip
    code, _ = run.interrupt()
    assert code == 130, "\n".join(run.lines)
    assert_interrupted(run)
    assert [json.loads(x)["file"] for x in run.stdout.splitlines()] == [
        str(meshes["small"])
    ]
    assert (
        f"interrupted: 1 of 3 inputs finished; not finished: {meshes['big']}, "
        f"{meshes['small2']}"
    ) in run.lines
    assert sorted(p.name for p in (tmp_path / "D").iterdir()) == ["small.vtu"]


def test_interrupted_single_run_during_a_cycle(meshes, tmp_path):
    out = tmp_path / "out.vtu"
    out.write_bytes(b"precious")
    run = Odt("improve", str(meshes["big"]), str(out), "--cycles", "200",
              cwd=tmp_path)  # fmt: skip
    run.wait_for(lambda lines: any(": cycle 1/200" in x for x in lines))
    code, _ = run.interrupt()
    assert code == 130, "\n".join(run.lines)
    assert_interrupted(run)
    assert out.read_bytes() == b"precious"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out.vtu"]


# a signal sent by the process to itself at a chosen moment: while the arguments
# are checked (start-up, before any work), while reading, while writing
AT = """
    import os, signal, sys, time
    import odt_cli.{module} as target

    def interrupted(*args, **kwargs):
        os.kill(os.getpid(), signal.SIGINT)
        time.sleep(30)  # the signal arrives first

    target.{name} = interrupted
    sys.argv = ["odt", *sys.argv[1:]]
    from odt_cli.cli import run
    run()
"""


@pytest.mark.parametrize(
    ("module", "name"),
    [("paths", "pairs_of"), ("io", "read_mesh"), ("io", "write_mesh")],
)
def test_ctrl_c_at_any_moment_is_one_line(meshes, tmp_path, module, name):
    out = tmp_path / "out.vtu"
    run = Odt("improve", str(meshes["small"]), str(out), "--cycles", "1",
              code=AT.format(module=module, name=name), cwd=tmp_path)  # fmt: skip
    code = run.proc.wait(timeout=120)
    run.reader.join(timeout=10)
    assert run.proc.stdout is not None
    with run.proc.stdout:
        assert run.proc.stdout.read() == ""
    assert code == 130, run.lines
    assert_interrupted(run)
    assert [x for x in run.lines if x.startswith("Error")] == ["Error: interrupted"]
    assert not out.exists()


def _disguised(*args, **kwargs):
    # what CPython makes of a SIGINT that lands inside a compiled kernel
    try:
        raise KeyboardInterrupt
    except KeyboardInterrupt as err:
        raise SystemError("returned a result with an exception set") from err


def test_an_interrupt_inside_compiled_code_is_an_interrupt(
    meshes, tmp_path, monkeypatch, capsys
):
    from odt_cli import cli

    monkeypatch.setattr("odt_cli.engine.improve.improve", _disguised)
    out = tmp_path / "o.vtu"
    for args in (
        [str(meshes["small"]), str(out)],
        [str(meshes["small"]), str(meshes["small2"]), "--out-dir", str(tmp_path / "D")],
    ):
        monkeypatch.setattr(sys, "argv", ["odt", "improve", "-q", *args])
        with pytest.raises(SystemExit) as exc:
            cli.run()
        assert exc.value.code == 130
        err = capsys.readouterr().err
        assert "internal error" not in err and "Traceback" not in err
        assert [x for x in err.splitlines() if x.strip()][-1] == "Error: interrupted"
    assert not out.exists()
