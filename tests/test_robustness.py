"""The robustness corpus through ``odt stats`` and ``odt improve``.

Bad files must give exit status 2 and one ``Error:`` line, write nothing and leave
the input (and an existing output) byte-identical; awkward but valid files must be
improved into a valid mesh with the same boundary, volume and vertices.  Checks on
the output read it with meshio directly, not through the code under test.
"""

from __future__ import annotations

import hashlib
import json
import os
import re
import subprocess
import sys
import textwrap
from pathlib import Path

import meshio
import numpy as np
import pytest
from click.testing import CliRunner

import odt_cli.fastio
from odt_cli import cli
from odt_cli.engine.improve import ImproveOptions, improve
from odt_cli.engine.mesh import TetMesh
from odt_cli.errors import InvalidMeshError
from odt_cli.io import mesh_format, read_mesh

from .corpus import AWKWARD, BAD, build_corpus, cube

IS_ROOT = hasattr(os, "geteuid") and os.geteuid() == 0
LOCAL_FACES = np.array([[1, 2, 3], [0, 2, 3], [0, 1, 3], [0, 1, 2]])


@pytest.fixture(scope="module")
def corpus(tmp_path_factory) -> dict[str, Path]:
    return build_corpus(tmp_path_factory.mktemp("corpus"))


def invoke(*args: str):
    return CliRunner().invoke(cli.main, list(args), catch_exceptions=False)


def digest(path: Path) -> str | None:
    if not path.is_file():
        return None
    return hashlib.sha256(path.read_bytes()).hexdigest()


def listing(folder: Path) -> list[str]:
    return sorted(p.name for p in folder.iterdir())


# the plain progress lines a run prints before it fails (stderr is not a TTY)
PROGRESS_LINE = re.compile(
    r"^.+: (read|tetrahedralise|setup|cycles|checks|measure|write|cycle \d+/\d+"
    r"|quality phase: [a-z0-9 ]+) \(\d+\.\d\d s\)"
)


def assert_one_error_line(stderr: str, fragment: str = "") -> str:
    """One ``Error:`` line, no traceback; progress lines of stages that finished
    before the failure may precede it."""
    lines = [x for x in stderr.splitlines() if x.strip() and not PROGRESS_LINE.match(x)]
    assert len(lines) == 1, stderr
    assert lines[0].startswith("Error: "), stderr
    assert "Traceback" not in stderr
    assert fragment in lines[0], lines[0]
    return lines[0]


# ------------------------------------------------------------- independent
def raw_mesh(path: Path) -> tuple[np.ndarray, np.ndarray]:
    """Points and tets as stored in the file, read by meshio alone."""
    raw = meshio.read(path, file_format=mesh_format(path))
    tets = [np.asarray(b.data) for b in raw.cells if b.type == "tetra"]
    return np.asarray(raw.points, dtype=np.float64), np.concatenate(tets).astype(
        np.int64
    )


def boundary(tets: np.ndarray) -> np.ndarray:
    """Faces used by one tet, as sorted vertex triples in sorted rows."""
    faces = np.sort(tets[:, LOCAL_FACES].reshape(-1, 3), axis=1)
    uniq, counts = np.unique(faces, axis=0, return_counts=True)
    return uniq[counts == 1]


def volumes6(points: np.ndarray, tets: np.ndarray) -> np.ndarray:
    tp = points[tets]
    return np.linalg.det(tp[:, 1:] - tp[:, :1])


def flat_count(points: np.ndarray, tets: np.ndarray) -> int:
    tp = points[tets]
    edges = tp[:, [1, 2, 3, 2, 3, 3]] - tp[:, [0, 0, 0, 1, 1, 2]]
    longest = np.sqrt((edges**2).sum(axis=-1).max(axis=1))
    return int(np.count_nonzero(np.abs(volumes6(points, tets)) <= 1e-12 * longest**3))


# --------------------------------------------------------------------- bad
@pytest.mark.parametrize("name", sorted(BAD))
def test_bad_input_exit_2_and_nothing_written(corpus, name, tmp_path):
    if name == "unreadable" and IS_ROOT:
        pytest.skip("root can read a file with mode 000")
    path = corpus[name]
    fragment = BAD[name][1]
    folder = path.parent
    before = listing(folder)
    digest_in = digest(path)

    result = invoke("stats", str(path))
    assert result.exit_code == 2, result.stderr
    assert result.stdout == ""
    line = assert_one_error_line(result.stderr, fragment)
    assert path.name in line  # where

    # an output beside the input, and one in another folder and format
    for out in (folder / "out.vtu", tmp_path / "out.msh"):
        result = invoke("improve", str(path), str(out))
        assert result.exit_code == 2, result.stderr
        assert_one_error_line(result.stderr, fragment)
        assert not out.exists()
    # a failed run onto an existing output leaves it byte-identical
    precious = tmp_path / "precious.vtu"
    precious.write_bytes(b"precious bytes")
    result = invoke("improve", "--cycles", "1", str(path), str(precious))
    assert result.exit_code == 2
    assert_one_error_line(result.stderr, fragment)
    assert precious.read_bytes() == b"precious bytes"
    assert listing(tmp_path) == ["precious.vtu"]

    assert listing(folder) == before
    assert digest(path) == digest_in


def test_bad_json_stats_reports_each_error(corpus):
    paths = [corpus["nan"], corpus["msh41_binary"], corpus["truncated_vtu"]]
    result = invoke("stats", "--json", *map(str, paths))
    assert result.exit_code == 2
    rows = [json.loads(x) for x in result.stdout.splitlines()]
    assert [("error" in r) for r in rows] == [True, False, True]
    assert len([x for x in result.stderr.splitlines() if x.strip()]) == 2


def test_unreadable_file_simulated_for_root(tmp_path):
    if not IS_ROOT:
        pytest.skip("covered by the corpus")
    # as root a mode-000 file stays readable, so simulate the refusal
    path = tmp_path / "locked.vtu"
    path.write_bytes(b"x")
    import builtins

    real_open = builtins.open

    def refuse(file, *args, **kwargs):
        if str(file) == str(path):
            raise PermissionError(13, "Permission denied", str(file))
        return real_open(file, *args, **kwargs)

    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(builtins, "open", refuse)
        result = invoke("stats", str(path))
    assert result.exit_code == 2
    assert_one_error_line(result.stderr, "Permission denied")


def test_too_many_points_is_bad_input_not_a_crash():
    # exact face keys need fewer than 2097151 points (topology.face_keys)
    points = np.zeros((2_100_000, 3))
    points[:4] = np.eye(4, 3, k=-1)
    with pytest.raises(InvalidMeshError, match="too large"):
        TetMesh.from_arrays(points, [[0, 1, 2, 3]])


# ------------------------------------------------------------------ output
@pytest.fixture
def good_input(tmp_path) -> Path:
    points, tets = cube(60, seed=2)
    path = tmp_path / "in.vtu"
    meshio.write(path, meshio.Mesh(points, [("tetra", tets)]))
    return path


@pytest.mark.parametrize(
    "target, fragment",
    [
        ("out.xyz", "use one of"),
        ("out", "use one of"),
        ("out.stl", "use one of"),
        ("missing/out.vtu", "does not exist"),
        ("in.vtu/out.vtu", "is a file, not a folder"),
        ("adir", "is a directory"),
        ("adir.vtu", "is a directory"),
        ("in.vtu", "--overwrite"),
        ("./in.vtu", "--overwrite"),
        ("link.vtu", "--overwrite"),
    ],
)
def test_bad_output_exit_2_and_nothing_written(good_input, target, fragment):
    folder = good_input.parent
    (folder / "adir").mkdir()
    (folder / "adir.vtu").mkdir()
    (folder / "link.vtu").symlink_to(good_input)
    before, digest_in = listing(folder), digest(good_input)
    result = invoke("improve", str(good_input), str(folder / target))
    assert result.exit_code == 2, result.stderr
    assert_one_error_line(result.stderr, fragment)
    assert listing(folder) == before
    assert digest(good_input) == digest_in


def test_unwritable_folder_as_root(good_input, tmp_path, monkeypatch):
    # root may write anywhere, so simulate the refusal the mode-555 test checks
    folder = tmp_path / "ro"
    folder.mkdir()
    real_access = os.access
    monkeypatch.setattr(
        os,
        "access",
        lambda p, mode: False if Path(p) == folder else real_access(p, mode),
    )
    result = invoke("improve", str(good_input), str(folder / "out.vtu"))
    assert result.exit_code == 2
    assert_one_error_line(result.stderr, "not writable")
    assert listing(folder) == []


def test_unwritable_folder(good_input, tmp_path):
    folder = tmp_path / "ro"
    folder.mkdir()
    folder.chmod(0o555)
    try:
        if IS_ROOT:
            pytest.skip("root can write into a mode-555 folder")
        result = invoke("improve", str(good_input), str(folder / "out.vtu"))
        assert result.exit_code == 2
        assert_one_error_line(result.stderr, "not writable")
        assert listing(folder) == []
    finally:
        folder.chmod(0o755)


def test_bad_json_report_path_writes_nothing(good_input, tmp_path):
    out = tmp_path / "out.vtu"
    result = invoke(
        "improve", str(good_input), str(out), "--json", str(tmp_path / "no" / "r.json")
    )
    assert result.exit_code == 2
    assert_one_error_line(result.stderr, "does not exist")
    assert not out.exists()


@pytest.mark.parametrize("report", ["in.vtu", "out.vtu"])
def test_json_report_onto_input_or_output_is_refused(good_input, report):
    folder = good_input.parent
    before, digest_in = listing(folder), digest(good_input)
    args = ["improve", str(good_input), str(folder / "out.vtu")]
    result = invoke(*args, "--overwrite", "--json", str(folder / report))
    assert result.exit_code == 2
    assert_one_error_line(result.stderr, "JSON report")
    assert listing(folder) == before and digest(good_input) == digest_in


def test_writer_failure_leaves_existing_output(good_input, tmp_path, monkeypatch):
    out = tmp_path / "out.msh"
    out.write_bytes(b"precious")

    def half_then_fail(filename, *args, **kwargs):
        Path(filename).write_bytes(b"$MeshFormat\n2.2 0 8\n")  # a partial file
        raise OSError(28, "No space left on device")

    # whichever writer runs (the fast one, or meshio's fallback) fails halfway
    monkeypatch.setattr(meshio, "write", half_then_fail)
    monkeypatch.setitem(odt_cli.fastio.WRITERS, "gmsh22", half_then_fail)
    result = invoke("improve", "--cycles", "1", str(good_input), str(out))
    assert result.exit_code == 2
    assert_one_error_line(result.stderr, "No space left on device")
    assert out.read_bytes() == b"precious"
    assert listing(tmp_path) == ["in.vtu", "out.msh"]


def test_interrupt_while_writing_leaves_existing_output(
    good_input, tmp_path, monkeypatch
):
    out = tmp_path / "out.vtu"
    out.write_bytes(b"precious")

    def half_then_interrupt(filename, *args, **kwargs):
        Path(filename).write_bytes(b"<?xml")
        raise KeyboardInterrupt

    monkeypatch.setattr(meshio, "write", half_then_interrupt)
    monkeypatch.setitem(odt_cli.fastio.WRITERS, "vtu", half_then_interrupt)
    monkeypatch.setattr(
        sys,
        "argv",
        ["odt", "improve", "-q", "--cycles", "1", str(good_input), str(out)],
    )
    with pytest.raises(SystemExit) as exc:
        cli.run()
    assert exc.value.code == 130
    assert out.read_bytes() == b"precious"
    assert listing(tmp_path) == ["in.vtu", "out.vtu"]


def test_output_that_does_not_read_back_is_not_renamed(
    good_input, tmp_path, monkeypatch
):
    out = tmp_path / "out.vtk"
    out.write_bytes(b"precious")
    real_write = meshio.write

    def drop_cells(filename, mesh, *args, **kwargs):
        mesh = meshio.Mesh(mesh.points, [("tetra", mesh.cells[0].data[:5])])
        real_write(filename, mesh, *args, **kwargs)

    monkeypatch.setattr(meshio, "write", drop_cells)
    result = invoke("improve", "--cycles", "1", str(good_input), str(out))
    assert result.exit_code == 2
    assert_one_error_line(result.stderr, "read back")
    assert out.read_bytes() == b"precious"
    assert listing(tmp_path) == ["in.vtu", "out.vtk"]


def test_overwrite_replaces_the_input(good_input):
    points, tets = raw_mesh(good_input)
    result = invoke(
        "improve",
        "--cycles",
        "1",
        "-q",
        "--overwrite",
        str(good_input),
        str(good_input),
    )
    assert result.exit_code == 0, result.stderr
    p2, t2 = raw_mesh(good_input)
    assert len(p2) == len(points)
    assert np.array_equal(
        boundary(np.sort(t2, axis=1)), boundary(np.sort(tets, axis=1))
    )
    assert listing(good_input.parent) == ["in.vtu"]


# ----------------------------------------------------------------- awkward
def check_improved(src: Path, out: Path) -> tuple[int, int]:
    """Assert ``out`` is a valid improvement of ``src``; return flat counts in, out."""
    p0, t0 = raw_mesh(src)
    p1, t1 = raw_mesh(out)
    assert len(p1) == len(p0), "vertex count changed"
    vol = volumes6(p1, t1)
    assert (vol >= 0).all(), f"{int((vol < 0).sum())} inverted tets"
    assert np.array_equal(boundary(t1), boundary(t0)), "boundary faces changed"
    v0, v1 = np.abs(volumes6(p0, t0)).sum(), vol.sum()
    assert v1 == pytest.approx(v0, rel=1e-9)
    on_boundary = np.unique(boundary(t0))
    assert np.array_equal(p1[on_boundary], p0[on_boundary]), "boundary vertices moved"
    return flat_count(p0, t0), flat_count(p1, t1)


ZERO_VOLUME = {"zero_volume_inside", "zero_volume_free", "zero_volume_boundary"}


@pytest.mark.parametrize("name", sorted(AWKWARD))
def test_awkward_input_is_improved(corpus, name, tmp_path):
    src = corpus[name]
    digest_in = digest(src)
    result = invoke("stats", str(src))
    assert result.exit_code == 0, result.stderr
    out = tmp_path / f"out{src.suffix}"
    result = invoke("improve", "--cycles", "3", "--json", "-", str(src), str(out))
    assert result.exit_code == 0, result.stderr
    assert "Error" not in result.stderr and "Traceback" not in result.stderr
    report = json.loads(result.stdout)
    flat_in, flat_out = check_improved(src, out)
    assert digest(src) == digest_in
    assert listing(tmp_path) == [out.name]
    if name not in ZERO_VOLUME:
        assert flat_in == flat_out == 0
        assert (
            report["output"]["radius_ratio"]["min"]
            >= report["input"]["radius_ratio"]["min"]
        )


def test_zero_volume_on_boundary_does_not_block_the_run(corpus, tmp_path):
    # the flat tet's two free faces are boundary faces; the boundary must stay, so
    # the flat tet may only go by flips through its inner faces (here a 3-2 flip
    # with the two tets above it does it), and it never blocks the rest of the run
    src = corpus["zero_volume_boundary"]
    out = tmp_path / "out.msh"
    result = invoke("improve", "--cycles", "3", "--json", "-", str(src), str(out))
    assert result.exit_code == 0, result.stderr
    flat_in, flat_out = check_improved(src, out)
    assert flat_in == 1 and flat_out <= flat_in
    report = json.loads(result.stdout)
    assert report["input"]["radius_ratio"]["min"] == 0.0
    assert "rolled back" not in report["stop_reason"]
    # the rest of the mesh is improved, not rolled back wholesale
    assert (
        report["output"]["radius_ratio"]["mean"]
        > report["input"]["radius_ratio"]["mean"] + 0.1
    )


@pytest.mark.parametrize("name", ["zero_volume_inside", "zero_volume_free"])
def test_zero_volume_inside_is_removed(corpus, name, tmp_path):
    src = corpus[name]
    out = tmp_path / f"out{src.suffix}"
    result = invoke("improve", "--cycles", "3", "-q", str(src), str(out))
    assert result.exit_code == 0, result.stderr
    flat_in, flat_out = check_improved(src, out)
    assert flat_in == 1 and flat_out == 0


def test_awkward_details(corpus):
    mesh = read_mesh(corpus["all_negative"])
    assert mesh.n_reoriented == mesh.n_tets
    mesh = read_mesh(corpus["half_negative"])
    assert mesh.n_reoriented == (mesh.n_tets + 1) // 2
    mesh = read_mesh(corpus["unused_points"])
    assert mesh.n_points == len(cube()[0]) + 3
    assert not mesh.free_vertex_mask[[0, mesh.n_points - 2, mesh.n_points - 1]].any()
    mesh = read_mesh(corpus["no_free_vertex"])
    assert not mesh.free_vertex_mask.any()
    mesh = read_mesh(corpus["embedded_two_regions"])
    assert len(np.unique(mesh.regions)) == 2 and len(mesh.embedded_faces) > 0


# ----------------------------------------------------- scale and translation
def _improved_quality(points: np.ndarray, tets: np.ndarray) -> tuple[float, float]:
    result = improve(
        TetMesh.from_arrays(points, tets), ImproveOptions(cycles=3, seed=4)
    )
    return result.after.radius_ratio_min, result.after.radius_ratio_mean


@pytest.mark.parametrize(
    "scale, shift",
    [(2.0**20, 0.0), (2.0**-20, 0.0), (1e6, 1e8), (1e-6, 0.0), (1.0, 1e3)],
)
def test_results_invariant_to_scale_and_translation(scale, shift):
    points, tets = cube(200, seed=6)
    ref = _improved_quality(points, tets)
    got = _improved_quality(points * scale + shift, tets)
    assert got == pytest.approx(ref, rel=1e-6)


# -------------------------------------------------------------- subprocess
def odt(*args: str, code: str | None = None) -> subprocess.CompletedProcess[str]:
    if code is None:
        cmd = [sys.executable, "-m", "odt_cli", *args]
    else:
        cmd = [sys.executable, "-c", textwrap.dedent(code), *args]
    return subprocess.run(cmd, capture_output=True, text=True, timeout=300)


def test_subprocess_bad_inputs(corpus):
    for name in ("garbage_msh", "truncated_msh41b", "tetra10_only", "out_of_range_msh"):
        for args in (
            ("stats", str(corpus[name])),
            ("--debug", "stats", str(corpus[name])),
        ):
            proc = odt(*args)
            assert proc.returncode == 2, proc.stderr
            assert proc.stdout == ""
            assert_one_error_line(proc.stderr, BAD[name][1])


INTERNAL = """
    import sys
    import odt_cli.engine.improve as engine

    def boom(*args, **kwargs):
        raise {exc}("simulated failure")

    engine.improve = boom
    sys.argv = ["odt", *sys.argv[1:]]
    from odt_cli.cli import run
    run()
"""


def test_internal_error_is_exit_1(corpus, tmp_path):
    out = tmp_path / "out.vtu"
    out.write_bytes(b"precious")
    src = str(corpus["msh41_binary"])
    proc = odt("improve", src, str(out), code=INTERNAL.format(exc="RuntimeError"))
    assert proc.returncode == 1
    line = assert_one_error_line(proc.stderr, "internal error")
    assert "RuntimeError: simulated failure" in line and "--debug" in line
    proc = odt(
        "--debug",
        "improve",
        src,
        str(out),
        code=INTERNAL.format(exc="ZeroDivisionError"),
    )
    assert proc.returncode == 1
    assert "Traceback" in proc.stderr and "Error: internal error" in proc.stderr
    assert out.read_bytes() == b"precious"
    assert listing(tmp_path) == ["out.vtu"]


def test_interrupt_leaves_existing_output(corpus, tmp_path):
    out = tmp_path / "out.vtu"
    out.write_bytes(b"precious")
    src = str(corpus["msh41_binary"])
    proc = odt("improve", src, str(out), code=INTERNAL.format(exc="KeyboardInterrupt"))
    assert proc.returncode == 130
    assert_one_error_line(proc.stderr, "interrupted")
    assert out.read_bytes() == b"precious"
    assert listing(tmp_path) == ["out.vtu"]


def test_help_is_fast_and_light():
    code = """
        import sys
        sys.argv = ["odt", "--help"]
        from odt_cli.cli import main
        try:
            main()
        except SystemExit:
            pass
        heavy = sorted({"numpy", "meshio", "scipy", "numba", "rich"} & set(sys.modules))
        print("HEAVY", heavy)
    """
    proc = odt(code=code)
    assert "HEAVY []" in proc.stdout, proc.stdout
