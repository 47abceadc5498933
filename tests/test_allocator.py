"""The CLI fixes glibc's mmap threshold for a steadier peak memory
(:func:`odt_cli.engine.core.settle_allocator`); a library caller is left alone."""

from __future__ import annotations

import platform

import pytest
from click.testing import CliRunner

from odt_cli import cli
from odt_cli.engine import core

from .conftest import SAMPLES


@pytest.mark.skipif(platform.libc_ver()[0] != "glibc", reason="glibc's mallopt")
def test_settle_allocator_takes_on_glibc() -> None:
    assert core.settle_allocator() is True


def test_improve_settles_it_once_per_input(tmp_path, monkeypatch) -> None:
    calls: list[int] = []
    monkeypatch.setattr(core, "settle_allocator", lambda: calls.append(1) or True)
    src = SAMPLES / "lshape_poor.msh"
    copy = tmp_path / "copy.msh"
    copy.write_bytes(src.read_bytes())
    result = CliRunner().invoke(
        cli.main,
        ["improve", str(src), str(copy), "--out-dir", str(tmp_path / "out"), "-q",
         "--cycles", "1", "--no-quality-phase"],
    )  # fmt: skip
    assert result.exit_code == 0, result.output
    assert len(calls) == 2  # two inputs, each set before it is read


def test_the_api_leaves_the_allocator_alone(monkeypatch) -> None:
    import meshio

    import odt_cli

    calls: list[int] = []
    monkeypatch.setattr(core, "settle_allocator", lambda: calls.append(1) or True)
    mesh = meshio.read(SAMPLES / "lshape_poor.msh")
    odt_cli.improve(mesh, cycles=1, quality_phase=False)
    assert calls == []
