"""``odt improve --sizing``: the sources of sizes, their errors, the report."""

from __future__ import annotations

import json

import meshio
import numpy as np
import pytest
from click.testing import CliRunner

from odt_cli import cli
from odt_cli.io import read_mesh, read_size_field

from .test_sizing import graded_cube


def invoke(*args: str):
    return CliRunner().invoke(cli.main, list(args), catch_exceptions=False)


@pytest.fixture
def graded_vtu(tmp_path):
    """A graded cube with a per-vertex target size ``h`` as point data."""
    mesh = graded_cube(n_side=7)
    path = tmp_path / "graded.vtu"
    h = 0.05 + 0.2 * np.linalg.norm(mesh.points, axis=1)
    meshio.write(
        path,
        meshio.Mesh(mesh.points, [("tetra", mesh.tets)], point_data={"h": h}),
    )
    return path, mesh, h


def _sol(path, values):
    lines = ["MeshVersionFormatted 2", "", "Dimension 3", "", "SolAtVertices"]
    lines += [str(len(values)), "1 1", *(f"{v:.17g}" for v in values), "", "End"]
    path.write_text("\n".join(lines) + "\n")


def test_size_sources_reach_the_engine(graded_vtu, tmp_path):
    path, mesh, h = graded_vtu
    sol = tmp_path / "h.sol"
    _sol(sol, h)
    np.testing.assert_array_equal(read_size_field(sol), h)
    np.testing.assert_array_equal(read_size_field(path), h)  # its one scalar array
    for spec, sizing in (("input", "input"), ("uniform", "uniform"), ("h", "field")):
        out = tmp_path / f"out_{spec}.vtu"
        res = invoke(
            "improve",
            str(path),
            str(out),
            "--cycles",
            "2",
            "-q",
            "--sizing",
            spec,
            "--json",
            "-",
        )
        assert res.exit_code == 0, res.stderr
        report = json.loads(res.stdout)
        size = report["size"]
        assert size["sizing"] == sizing
        assert size["ratio_p5"] <= size["ratio_median"] <= size["ratio_p95"]
        assert 0.0 <= size["moved_share"] <= 1.0
        # the vertex count and the boundary are kept whatever the sizes
        got = read_mesh(out)
        assert got.n_points == mesh.n_points
        fixed = ~mesh.free_vertex_mask
        np.testing.assert_array_equal(got.points[fixed], mesh.points[fixed])
    out = tmp_path / "out_sol.vtu"
    res = invoke(
        "improve", str(path), str(out), "--cycles", "1", "-q", "--sizing", str(sol)
    )
    assert res.exit_code == 0, res.stderr


def test_the_table_has_a_sizes_line(graded_vtu, tmp_path):
    path, _, _ = graded_vtu
    res = invoke("improve", str(path), str(tmp_path / "o.vtu"), "--cycles", "1")
    assert res.exit_code == 0
    assert "sizes: the input's sizes" in res.stderr


@pytest.mark.parametrize(
    ("values", "message"),
    [
        (lambda h: h[:-1], "one size per vertex"),
        (lambda h: np.where(np.arange(len(h)) == 3, np.nan, h), "NaN"),
        (lambda h: -h, "must be > 0"),
    ],
)
def test_a_field_that_does_not_fit_is_one_line_exit_2(
    graded_vtu, tmp_path, values, message
):
    path, _, h = graded_vtu
    sol = tmp_path / "bad.sol"
    _sol(sol, values(h))
    out = tmp_path / "o.vtu"
    res = invoke("improve", str(path), str(out), "-q", "--sizing", str(sol))
    assert res.exit_code == 2
    lines = [line for line in res.stderr.splitlines() if line.strip()]
    assert len(lines) == 1 and lines[0].startswith("Error:") and message in lines[0]
    assert not out.exists()


def test_an_unknown_name_says_what_the_mesh_has(graded_vtu, tmp_path):
    path, _, _ = graded_vtu
    res = invoke(
        "improve", str(path), str(tmp_path / "o.vtu"), "-q", "--sizing", "nope"
    )
    assert res.exit_code == 2
    assert "--sizing 'nope'" in res.stderr and "it has: h" in res.stderr


def test_stats_reports_edge_lengths(graded_vtu):
    path, mesh, _ = graded_vtu
    res = invoke("stats", str(path), "--json")
    assert res.exit_code == 0
    stats = json.loads(res.stdout.splitlines()[0])
    e = mesh.tets[:, [[0, 1], [0, 2], [0, 3], [1, 2], [1, 3], [2, 3]]].reshape(-1, 2)
    lengths = np.linalg.norm(mesh.points[e[:, 0]] - mesh.points[e[:, 1]], axis=1)
    assert stats["edge_length"]["min"] == pytest.approx(lengths.min())
    assert stats["edge_length"]["max"] == pytest.approx(lengths.max())
    assert stats["size_spread"] > 1.5  # graded: the sizes differ several-fold
