"""Listed triangles: kept as constraints, or ignored (``--embedded``)."""

from __future__ import annotations

import json
from collections import Counter

import numpy as np
import pytest

from odt_cli.engine.improve import ImproveOptions, bad_tets, improve
from odt_cli.engine.mesh import CellBlock, TetMesh
from odt_cli.engine.quality import summarize
from odt_cli.io import read_mesh

from .conftest import carved_two_region, random_cube, shared_mesh
from .independent import radius_ratio_by_solve

LOCAL_FACES = ((1, 2, 3), (0, 2, 3), (0, 1, 3), (0, 1, 2))  # face k omits vertex k


def face_tets(tets: np.ndarray) -> dict[tuple[int, ...], list[int]]:
    """Each face (sorted vertex tuple) -> the tets it belongs to, by brute force."""
    out: dict[tuple[int, ...], list[int]] = {}
    for t, tet in enumerate(tets.tolist()):
        for f in LOCAL_FACES:
            out.setdefault(tuple(sorted(tet[i] for i in f)), []).append(t)
    return out


def interior_only(tets, regions, triangles) -> set[tuple[int, ...]]:
    """Listed triangles with two tets of one region: what only the list locks."""
    faces = face_tets(np.asarray(tets))
    out = set()
    for tri in np.asarray(triangles).tolist():
        key = tuple(sorted(tri))
        owners = faces.get(key, [])
        if len(owners) == 2 and regions[owners[0]] == regions[owners[1]]:
            out.add(key)
    return out


def listed_cube() -> tuple[TetMesh, np.ndarray]:
    """A two-region mesh listing a boundary face, an interface face and five
    faces inside the regions; returns it and the listed triangles."""
    base = carved_two_region(400, seed=4)
    faces = face_tets(np.asarray(base.tets))
    boundary = [f for f, ts in faces.items() if len(ts) == 1]
    interface = [
        f
        for f, ts in faces.items()
        if len(ts) == 2 and base.regions[ts[0]] != base.regions[ts[1]]
    ]
    inner = [
        f
        for f, ts in faces.items()
        if len(ts) == 2 and base.regions[ts[0]] == base.regions[ts[1]]
    ]
    listed = np.array([boundary[0], interface[0], *inner[::97][:5]])
    mesh = TetMesh.from_arrays(
        base.points,
        base.tets,
        regions=base.regions,
        embedded_faces=listed,
        extra_cells=(CellBlock("triangle", listed, {"ref": np.arange(len(listed))}),),
    )
    return mesh, listed


def test_interior_listed_faces_are_counted_and_locked():
    mesh, listed = listed_cube()
    want = interior_only(mesh.tets, mesh.regions, listed)
    assert len(want) == 5
    assert mesh.embedded_face_count == 5
    assert summarize(mesh).embedded_faces == 5
    # the mask marks each such face from both of its tets
    t, k = np.nonzero(mesh.embedded_only_faces)
    got = Counter(
        tuple(sorted(mesh.tets[ti, list(LOCAL_FACES[ki])].tolist()))
        for ti, ki in zip(t, k, strict=True)
    )
    assert set(got) == want and set(got.values()) == {2}
    corners = np.array(sorted(want)).reshape(-1)
    assert not mesh.free_vertex_mask[corners].any()


def test_ignore_releases_only_the_interior_triangles():
    mesh, listed = listed_cube()
    free = mesh.with_embedded("ignore")
    assert free.embedded_face_count == 0 and len(free.embedded_faces) == 0
    assert mesh.with_embedded("keep") is mesh
    inner = interior_only(mesh.tets, mesh.regions, listed)
    # the boundary and interface triangles stay in the carried cells, with data
    (block,) = free.extra_cells
    kept = [tuple(sorted(t)) for t in block.data.tolist()]
    assert kept == [tuple(sorted(t)) for t in listed[:2].tolist()]
    assert block.cell_data["ref"].tolist() == [0, 1]
    # free: every used vertex on no boundary or interface face (all of them,
    # listed or not), and, when kept, on no inner listed triangle
    faces = face_tets(np.asarray(mesh.tets))
    fixed = {
        v
        for f, ts in faces.items()
        if len(ts) == 1 or mesh.regions[ts[0]] != mesh.regions[ts[1]]
        for v in f
    }
    free_want = np.zeros(mesh.n_points, dtype=bool)
    free_want[np.unique(mesh.tets)] = True  # the carved octant's points are unused
    free_want[list(fixed)] = False
    assert np.array_equal(free.free_vertex_mask, free_want)
    free_want[[v for f in inner for v in f]] = False
    assert np.array_equal(mesh.free_vertex_mask, free_want)
    with pytest.raises(ValueError, match="keep, ignore"):
        mesh.with_embedded("drop")


def test_improve_keeps_listed_faces_or_may_remove_them():
    mesh, listed = listed_cube()
    inner = interior_only(mesh.tets, mesh.regions, listed)
    opts = ImproveOptions(cycles=3, seed=1)
    kept = improve(mesh, opts).mesh
    assert inner <= set(face_tets(np.asarray(kept.tets)))
    released = improve(mesh.with_embedded("ignore"), opts).mesh
    # released or not, the boundary and the interfaces stay faces
    faces = face_tets(np.asarray(released.tets))
    assert {tuple(sorted(f)) for f in listed[:2].tolist()} <= set(faces)


def test_a_mesh_held_by_its_list_says_so():
    # every face listed, as Medit exporters do: nothing can move or flip
    points, tets = random_cube(300, seed=1)
    base = TetMesh.from_arrays(points, tets)
    every = np.array(sorted(face_tets(np.asarray(base.tets))))
    mesh = TetMesh.from_arrays(points, tets, embedded_faces=every)
    rho = radius_ratio_by_solve(mesh.points[mesh.tets])
    n_bad = int(np.count_nonzero(rho < 0.1))
    assert n_bad > 0  # the random Delaunay has slivers
    bad = bad_tets(mesh, ~mesh.free_vertex_mask)
    assert (bad.count, bad.embedded) == (n_bad, n_bad)
    result = improve(mesh, ImproveOptions(cycles=0, quality_phase=False))
    note = result.notes["embedded"]
    assert "\n" not in note and "--embedded ignore" in note
    assert f"{n_bad:,} of the {n_bad:,} tets below 0.1" in note
    result = improve(
        mesh.with_embedded("ignore"), ImproveOptions(cycles=0, quality_phase=False)
    )
    assert result.bad is not None and result.bad.embedded == 0
    assert "embedded" not in result.notes


def test_read_mesh_embedded_choice(tmp_path):
    import meshio

    mesh, listed = listed_cube()
    path = tmp_path / "listed.vtu"
    meshio.write(
        path,
        meshio.Mesh(
            mesh.points,
            [("tetra", mesh.tets), ("triangle", listed)],
            cell_data={"region": [mesh.regions, np.zeros(len(listed), int)]},
        ),
    )
    assert read_mesh(path).embedded_face_count == 5
    back = read_mesh(path, embedded="ignore")
    assert back.embedded_face_count == 0
    assert sum(len(b.data) for b in back.extra_cells if b.cell_type == "triangle") == 2
    with pytest.raises(ValueError, match="embedded must be one of keep, ignore"):
        read_mesh(path, embedded="no")


# --------------------------------------------------------- the shared meshes
@pytest.mark.shared
def test_bunny_lists_its_interior_and_is_told_so():
    path = shared_mesh("bunny_hull_igl.mesh")
    mesh = read_mesh(path)
    listed = np.concatenate(
        [b.data for b in mesh.extra_cells if b.cell_type == "triangle"]
    )
    want = interior_only(mesh.tets, mesh.regions, listed)
    assert mesh.embedded_face_count == len(want) > len(listed) // 2
    result = improve(mesh, ImproveOptions(cycles=0, quality_phase=False))
    assert result.bad is not None and 2 * result.bad.embedded > result.bad.count
    assert "embedded" in result.notes
    free = read_mesh(path, embedded="ignore")
    assert free.embedded_face_count == 0
    assert free.free_vertex_mask.sum() > mesh.free_vertex_mask.sum()
    result = improve(free, ImproveOptions(cycles=0, quality_phase=False))
    assert "embedded" not in result.notes


@pytest.mark.shared
def test_knight_lists_only_its_boundary():
    mesh = read_mesh(shared_mesh("knight_igl.mesh"))
    listed = np.concatenate(
        [b.data for b in mesh.extra_cells if b.cell_type == "triangle"]
    )
    faces = face_tets(np.asarray(mesh.tets))
    assert all(len(faces[tuple(sorted(t))]) == 1 for t in listed.tolist())
    assert summarize(mesh).embedded_faces == 0


# ------------------------------------------------------------- the commands
def invoke(*args: str):
    from click.testing import CliRunner

    from odt_cli.cli import main

    return CliRunner().invoke(main, list(args), catch_exceptions=False)


def write_listed(path, mesh: TetMesh, listed: np.ndarray) -> None:
    import meshio

    meshio.write(
        path,
        meshio.Mesh(
            mesh.points,
            [("tetra", mesh.tets), ("triangle", listed)],
            cell_data={"region": [mesh.regions, np.zeros(len(listed), int)]},
        ),
    )


@pytest.mark.parametrize("embedded, triangles", [("keep", 7), ("ignore", 2)])
def test_improve_embedded_option(tmp_path, embedded, triangles):
    import meshio

    mesh, listed = listed_cube()
    src, dst = tmp_path / "in.vtu", tmp_path / "out.vtu"
    write_listed(src, mesh, listed)
    result = invoke(
        "improve", str(src), str(dst), "--cycles", "2", "--embedded", embedded,
        "--json", "-", "-q",
    )  # fmt: skip
    assert result.exit_code == 0, result.stderr
    out = meshio.read(dst)
    assert len(out.get_cells_type("triangle")) == triangles
    report = json.loads(result.stdout)
    assert report["input"]["embedded_faces"] == (5 if embedded == "keep" else 0)
    assert "embedded" in report["bad"]


def test_improve_says_when_listed_triangles_hold_the_bad_tets(tmp_path):
    points, tets = random_cube(300, seed=1)
    base = TetMesh.from_arrays(points, tets)
    every = np.array(sorted(face_tets(np.asarray(base.tets))))
    src = tmp_path / "every.vtu"
    write_listed(src, base, every)
    args = ["improve", str(src), str(tmp_path / "out.vtu"), "--cycles", "0"]
    result = invoke(*args, "--no-quality-phase")
    assert result.exit_code == 0, result.stderr
    # one note (the terminal may wrap it), naming the option
    text = " ".join(result.stderr.split())
    assert text.count("embedded: ") == 1
    n_bad = int(np.count_nonzero(radius_ratio_by_solve(points[tets]) < 0.1))
    note = text[text.index("embedded: ") :]
    assert note.startswith(f"embedded: {n_bad:,} of the {n_bad:,} tets below 0.1")
    assert "--embedded ignore" in note
    result = invoke(*args, "--no-quality-phase", "--embedded", "ignore", "--overwrite")
    assert result.exit_code == 0, result.stderr
    assert "embedded: " not in " ".join(result.stderr.split())


def test_embedded_is_never_read_from_the_environment(tmp_path, monkeypatch):
    import meshio

    mesh, listed = listed_cube()
    src, dst = tmp_path / "in.vtu", tmp_path / "out.vtu"
    write_listed(src, mesh, listed)
    monkeypatch.setenv("ODT_EMBEDDED", "ignore")
    monkeypatch.setenv("ODT_IMPROVE_EMBEDDED", "ignore")
    result = invoke("improve", str(src), str(dst), "--cycles", "0", "-q")
    assert result.exit_code == 0, result.stderr
    assert len(meshio.read(dst).get_cells_type("triangle")) == 7


@pytest.mark.shared
@pytest.mark.parametrize(
    "name, boundary_listed", [("knight_igl.mesh", True), ("bunny_hull_igl.mesh", False)]
)
def test_stats_embedded_faces_counts_the_interior_ones(name, boundary_listed):
    path = shared_mesh(name)
    mesh = read_mesh(path)
    listed = np.concatenate(
        [b.data for b in mesh.extra_cells if b.cell_type == "triangle"]
    )
    result = invoke("stats", str(path), "--json")
    assert result.exit_code == 0, result.stderr
    got = json.loads(result.stdout)
    want = len(interior_only(mesh.tets, mesh.regions, listed))
    assert got["embedded_faces"] == want
    assert (want == 0) == boundary_listed
