"""--plot: the mid-plane cut coloured by radius ratio, and the file formats."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from odt_cli.engine.cut import mid_plane_cut, quality_cut
from odt_cli.errors import OdtError
from odt_cli.plot import plot_format, quality_histograms, quality_plot

from .conftest import oriented, random_cube
from .independent import radius_ratio_by_solve

pytest.importorskip("matplotlib")

# the first bytes of each format (PNG and JPEG by their specifications)
MAGIC = {
    "png": b"\x89PNG\r\n\x1a\n",
    "jpg": b"\xff\xd8\xff",
    "pdf": b"%PDF-",
}


def kuhn_cube(k: int) -> tuple[np.ndarray, np.ndarray]:
    """A k x k x k grid of the unit cube, each cell cut into Kuhn's six tets.

    Every tet runs from the cell's corner (0, 0, 0) to (1, 1, 1) along one
    permutation of the axes, so grid planes are unions of tet faces: a cut by
    z = 0.5 (k even) meets vertices, edges and whole faces of the mesh.
    """
    g = np.linspace(0.0, 1.0, k + 1)
    points = np.array(list(itertools.product(g, g, g)))  # index (i*(k+1)+j)*(k+1)+l

    def index(i: int, j: int, m: int) -> int:
        return (i * (k + 1) + j) * (k + 1) + m

    tets = []
    for cell in itertools.product(range(k), repeat=3):
        for perm in itertools.permutations(range(3)):
            corner = list(cell)
            path = [index(*corner)]
            for axis in perm:
                corner[axis] += 1
                path.append(index(*corner))
            tets.append(path)
    tets_arr = np.array(tets, dtype=np.int64)
    return points, oriented(points, tets_arr)


def section_area(triangles: np.ndarray) -> float:
    """Total area of (k, 3, 3) triangles (half the cross products' norms)."""
    u = triangles[:, 1] - triangles[:, 0]
    w = triangles[:, 2] - triangles[:, 0]
    return float(0.5 * np.linalg.norm(np.cross(u, w), axis=1).sum())


def barycentric(tet_points: np.ndarray, x: np.ndarray) -> np.ndarray:
    """(k, 4) barycentric coordinates of points ``x`` (k, 3) in tets (k, 4, 3)."""
    a = np.transpose(tet_points[:, 1:] - tet_points[:, :1], (0, 2, 1))
    lam = np.linalg.solve(a, (x - tet_points[:, 0])[..., None])[..., 0]
    return np.column_stack([1.0 - lam.sum(axis=1), lam])


@pytest.mark.parametrize("axis", [0, 1, 2])
def test_cut_of_random_unit_cube_covers_area_one(axis):
    points, tets = random_cube(300, seed=5)
    tets = oriented(points, tets)
    triangles, tet_idx = mid_plane_cut(points, tets, axis=axis, offset=0.5)
    # the unit square, once: the sections of a valid mesh tile the plane
    assert section_area(triangles) == pytest.approx(1.0, abs=1e-9)
    assert np.allclose(triangles[:, :, axis], 0.5, atol=1e-12)
    assert (triangles >= -1e-12).all() and (triangles <= 1 + 1e-12).all()
    # each section lies in the tet it is said to come from
    lam = barycentric(points[tets[tet_idx]], triangles.mean(axis=1))
    assert (lam > -1e-9).all()


@pytest.mark.parametrize("offset", [0.5, 0.25, 0.3])
def test_cut_through_grid_vertices_and_faces_counts_each_face_once(offset):
    # z = 0.5 and 0.25 are grid planes: faces lie in them, and the tets on both
    # sides of such a face must not both draw it (area 2) nor neither (area 0)
    points, tets = kuhn_cube(4)
    triangles, tet_idx = mid_plane_cut(points, tets, axis=2, offset=offset)
    assert section_area(triangles) == pytest.approx(1.0, abs=1e-9)
    lam = barycentric(points[tets[tet_idx]], triangles.mean(axis=1))
    assert (lam > -1e-9).all()


def test_cut_outside_the_mesh_is_empty():
    points, tets = kuhn_cube(2)
    triangles, tet_idx = mid_plane_cut(points, tets, axis=0, offset=2.0)
    assert triangles.shape == (0, 3, 3) and tet_idx.shape == (0,)


def test_quality_cut_picks_the_thin_axis_and_measures_the_cut_tets():
    points, tets = random_cube(200, seed=8)
    points = points * [2.0, 1.0, 0.25]  # a plate: thinnest along z
    tets = oriented(points, tets)
    cut = quality_cut(points, tets)
    assert cut["axis"] == 2 and cut["offset"] == pytest.approx(0.125)
    assert cut["uv_axes"] == [0, 1]
    triangles, tet_idx = mid_plane_cut(points, tets, axis=2, offset=0.125)
    assert np.allclose(cut["triangles"], triangles[:, :, :2], atol=1e-6)
    want = radius_ratio_by_solve(points[tets[tet_idx]])
    assert np.allclose(cut["rho"], want, atol=1e-6)
    crossed = np.unique(tet_idx)
    assert cut["tets"] == len(crossed)
    rho = radius_ratio_by_solve(points[tets[crossed]])
    assert cut["below"] == int(np.count_nonzero(rho < 0.1))
    # the same plane on demand (the "after" of a run)
    again = quality_cut(points, tets, axis=0, offset=1.0)
    assert again["axis"] == 0 and again["offset"] == 1.0


@pytest.mark.parametrize("fmt", ["png", "jpg", "pdf", "svg"])
def test_quality_plot_writes_the_format_asked(fmt):
    points, tets = random_cube(150, seed=2)
    tets = oriented(points, tets)
    hist = quality_histograms(points[tets])
    cut = quality_cut(points, tets)
    data = quality_plot(
        hist, hist, "t", cuts=[("before", cut), ("after", cut)], file_format=fmt
    )
    if fmt == "svg":
        assert b"<svg" in data[:2000]
    else:
        assert data.startswith(MAGIC[fmt])


@pytest.mark.parametrize(
    "name, fmt",
    [("a.png", "png"), ("a.JPG", "jpg"), ("a.jpeg", "jpeg"), ("a.pdf", "pdf")],
)
def test_plot_format_comes_from_the_suffix(name, fmt):
    from pathlib import Path

    assert plot_format(Path(name)) == fmt


@pytest.mark.parametrize("name", ["a.gif", "a.png.bak", "plot"])
def test_plot_format_refuses_other_suffixes_in_one_line(name):
    from pathlib import Path

    with pytest.raises(OdtError) as err:
        plot_format(Path(name))
    message = str(err.value)
    assert "\n" not in message and "png" in message and name in message


# ------------------------------------------------------------- the commands
def invoke(*args: str):
    from click.testing import CliRunner

    from odt_cli.cli import main

    return CliRunner().invoke(main, list(args), catch_exceptions=False)


@pytest.fixture
def small_vtu(tmp_path):
    from odt_cli.engine.mesh import TetMesh
    from odt_cli.io import write_mesh

    points, tets = random_cube(250, seed=3)
    path = tmp_path / "small.vtu"
    write_mesh(TetMesh.from_arrays(points, tets), path)
    return path


@pytest.mark.parametrize("suffix, fmt", [(".png", "png"), (".jpg", "jpg")])
def test_improve_plot_writes_the_suffix_format(tmp_path, small_vtu, suffix, fmt):
    plot = tmp_path / ("plot" + suffix)
    result = invoke(
        "improve", str(small_vtu), str(tmp_path / "out.vtu"), "--cycles", "1",
        "--plot", str(plot), "-q",
    )  # fmt: skip
    assert result.exit_code == 0, result.stderr
    assert plot.read_bytes().startswith(MAGIC[fmt])


def test_stats_plot_draws_one_mesh(tmp_path, small_vtu):
    plot = tmp_path / "stats.png"
    result = invoke("stats", str(small_vtu), "--plot", str(plot))
    assert result.exit_code == 0, result.stderr
    assert plot.read_bytes().startswith(MAGIC["png"])


def test_batch_plot_pools_the_inputs(tmp_path, small_vtu):
    other = tmp_path / "other.vtu"
    other.write_bytes(small_vtu.read_bytes())
    plot = tmp_path / "batch.pdf"
    result = invoke(
        "improve", str(small_vtu), str(other), "--out-dir", str(tmp_path / "out"),
        "--cycles", "1", "--plot", str(plot), "-q",
    )  # fmt: skip
    assert result.exit_code == 0, result.stderr
    assert plot.read_bytes().startswith(MAGIC["pdf"])


@pytest.mark.parametrize("command", ["improve", "stats"])
def test_plot_with_an_unknown_suffix_is_refused_before_any_work(
    tmp_path, small_vtu, command
):
    plot, out = tmp_path / "plot.gif", tmp_path / "out.vtu"
    args = [command, str(small_vtu)] + ([str(out)] if command == "improve" else [])
    result = invoke(*args, "--plot", str(plot))
    assert result.exit_code == 2
    (line,) = result.stderr.strip().splitlines()
    assert line.startswith("Error:") and ".gif" in line and "png" in line
    assert not plot.exists() and not out.exists()
