"""The README against the code: option and environment lists, commands, links.

The lists in the README are checked against click's own introspection of
``odt_cli.cli.main``, so an option added to the code and not to the README (or
the other way round) fails here, with the synopsis line to paste.
"""

from __future__ import annotations

import re

import click
import meshio
import numpy as np
import pytest
from click.testing import CliRunner

from odt_cli.cli import main

from .conftest import ROOT, SAMPLES, oriented, random_cube, shared_folder

README = (ROOT / "README.md").read_text(encoding="utf-8")


def section(text: str, heading: str) -> str:
    """The body of the Markdown section ``heading`` (up to the next heading)."""
    match = re.search(rf"^#+ {re.escape(heading)}\n(.*?)(?=^#+ |\Z)", text, re.M | re.S)
    assert match, f"no section {heading!r}"
    return match.group(1)


def code_blocks(text: str) -> list[str]:
    return re.findall(r"^```[a-z]*\n(.*?)^```", text, re.M | re.S)


def long_names(params: list[click.Parameter]) -> set[str]:
    """Every ``--name`` of the options (both names of an on/off flag)."""
    names: set[str] = set()
    for p in params:
        if isinstance(p, click.Option):
            names |= {n for n in (*p.opts, *p.secondary_opts) if n.startswith("--")}
    return names - {"--help"}


def envvars(cmd: click.Command, prefix: str, path: str) -> set[str]:
    """The environment variables an option of ``cmd`` reads, as click resolves
    them: its ``envvar``, else (``allow_from_autoenv``) the automatic name."""
    out: set[str] = set()
    for p in cmd.params:
        if not isinstance(p, click.Option):
            continue
        if p.envvar:
            out |= {p.envvar} if isinstance(p.envvar, str) else set(p.envvar)
        elif p.allow_from_autoenv and p.name:
            out.add(f"{prefix}_{path}{p.name}".upper())
    return out


def click_envvars() -> set[str]:
    prefix = main.context_settings["auto_envvar_prefix"]
    names = envvars(main, prefix, "")
    for name, cmd in main.commands.items():
        names |= envvars(cmd, prefix, f"{name}_")
    return names


def synopsis_hint(name: str, cmd: click.Command) -> str:
    """What the README's synopsis of ``cmd`` should list (for the failure text)."""
    return f"odt {name}: " + " ".join(sorted(long_names(cmd.params)))


def readme_synopses() -> dict[str, set[str]]:
    """Command -> the ``--options`` its synopsis in "Every option" lists."""
    (block,) = code_blocks(section(README, "Every option"))
    out: dict[str, set[str]] = {}
    for chunk in re.split(r"\n(?=odt )", block.strip()):
        words = chunk.split()
        command = words[1] if not words[1].startswith("[") else ""
        out[command] = set(re.findall(r"--[a-z][a-z-]*", chunk))
    return out


def test_every_command_and_option_is_in_the_readme():
    listed = readme_synopses()
    assert set(listed) == set(main.commands) | {""}
    assert listed[""] == long_names(main.params), "odt [--debug] [--version] ..."
    for name, cmd in main.commands.items():
        assert listed[name] == long_names(cmd.params), synopsis_hint(name, cmd)


def test_environment_list_is_the_codes():
    body = section(README, "Every option")
    paragraphs = [p for p in body.split("\n\n") if "ODT_" in p and "`ODT_" in p]
    listed = set(re.findall(r"`(ODT_[A-Z_]+)`", paragraphs[0]))
    want = click_envvars()
    missing, extra = sorted(want - listed), sorted(listed - want)
    assert listed == want, f"missing {missing}, extra {extra}"
    # the ones that say what gets written are never read from the environment
    never = re.search(r"never\s+read from the environment", body)
    assert never is not None
    said = body[: never.start()].rsplit("\n\n", 1)[-1]
    for name, cmd in main.commands.items():
        for p in cmd.params:
            if isinstance(p, click.Option) and not p.allow_from_autoenv:
                assert p.envvar is None
                assert max(p.opts, key=len) in said, (name, p.opts)


def test_the_test_command_is_what_ci_runs():
    ci = (ROOT / ".ci" / "run").read_text().strip().splitlines()[-1]
    blocks = code_blocks(section(README, "Set up"))
    assert any(block.strip() == ci.strip() for block in blocks), ci


def test_the_install_command_improves_a_shipped_sample():
    install = code_blocks(section(README, "Set up"))[0].strip()
    assert "pip install ." in install
    sample = re.search(r"odt improve (sample_meshes/\S+)", install)
    assert sample is not None and (ROOT / sample.group(1)).is_file()


def test_links_and_pictures_exist():
    for target in re.findall(r"\]\(([^)#]+)(?:#[^)]*)?\)", README):
        if target.startswith(("http://", "https://")):
            continue
        assert (ROOT / target).is_file(), target
    (picture,) = re.findall(r"!\[[^]]*\]\(([^)]+)\)", README)
    assert picture.startswith("docs/") and picture.endswith(".png")
    assert (ROOT / picture).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    for doc in ("method.md", "benchmarks.md", "design.md"):
        assert f"(docs/{doc})" in README


def test_shared_meshes_folder_comes_from_the_environment(tmp_path):
    assert shared_folder({"ODT_SHARED_MESHES": str(tmp_path)}) == tmp_path
    default = ROOT.parent / "shared" / "meshes"
    assert shared_folder({}) == default
    assert shared_folder({"ODT_SHARED_MESHES": " "}) == default
    assert "ODT_SHARED_MESHES" in section(README, "Set up")


# ------------------------------------------- what the README promises a run does
def improve_no_op(src, dst):
    result = CliRunner().invoke(
        main,
        ["improve", str(src), str(dst), "--cycles", "0", "--no-quality-phase", "-q"],
        catch_exceptions=False,
    )
    assert result.exit_code == 0, result.output
    return meshio.read(src), meshio.read(dst)


def test_cycles_0_without_quality_phase_copies_a_positive_mesh(tmp_path):
    points, tets = random_cube(400, seed=9)
    tets = oriented(points, tets)
    material = np.arange(len(tets)) % 3
    src = tmp_path / "in.vtu"
    tris = tets[:5, :3]
    meshio.write(
        src,
        meshio.Mesh(
            points,
            [("tetra", tets), ("triangle", tris)],
            cell_data={"material": [material, np.zeros(len(tris), int)]},
            point_data={"temperature": points[:, 0] * 2.0},
        ),
    )
    before, after = improve_no_op(src, tmp_path / "out.vtu")
    assert np.array_equal(after.points, before.points)
    for cell_type in ("tetra", "triangle"):
        assert np.array_equal(
            after.get_cells_type(cell_type), before.get_cells_type(cell_type)
        )
    assert np.array_equal(after.cell_data_dict["material"]["tetra"], material)
    assert np.array_equal(after.point_data["temperature"], points[:, 0] * 2.0)
    assert "radius_ratio" in after.cell_data_dict


@pytest.mark.parametrize("name", ["lshape_poor.msh", "cube_random.vtk"])
def test_cycles_0_without_quality_phase_on_the_samples(tmp_path, name):
    # the samples store about half their tets negatively oriented: those come
    # out with two vertices swapped (every output is positively oriented), the
    # others and every point exactly as they were
    src = SAMPLES / name
    before, after = improve_no_op(src, tmp_path / ("out" + src.suffix))
    assert np.array_equal(after.points, before.points)
    tets_in, tets_out = before.get_cells_type("tetra"), after.get_cells_type("tetra")
    assert np.array_equal(np.sort(tets_out, axis=1), np.sort(tets_in, axis=1))
    p = before.points
    positive = np.linalg.det(p[tets_in][:, 1:] - p[tets_in][:, :1]) > 0
    assert 0 < positive.sum() < len(positive)
    assert np.array_equal(tets_out[positive], tets_in[positive])
    assert (np.linalg.det(p[tets_out][:, 1:] - p[tets_out][:, :1]) > 0).all()
