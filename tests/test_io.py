"""Round trips through the meshio adapter, and its refusals."""

from __future__ import annotations

import numpy as np
import pytest

from odt_cli.engine.mesh import TetMesh
from odt_cli.errors import InvalidMeshError, MeshReadError, MeshWriteError
from odt_cli.io import read_mesh, write_mesh

from .conftest import carved_two_region, random_cube


@pytest.mark.parametrize("suffix", [".msh", ".vtu", ".vtk", ".mesh", ".inp"])
def test_round_trip_keeps_everything(tmp_path, suffix):
    mesh = carved_two_region(200, seed=4)
    path = tmp_path / f"m{suffix}"
    write_mesh(mesh, path, extra_cell_data={"quality": np.linspace(0, 1, mesh.n_tets)})
    back = read_mesh(path)
    assert back.n_points == mesh.n_points
    assert np.allclose(back.points, mesh.points)
    assert np.array_equal(back.tets, mesh.tets)
    assert back.n_reoriented == 0
    if suffix == ".inp":  # Abaqus input carries no cell data through meshio
        return
    # the two materials survive as distinct regions with the same interface
    assert len(np.unique(back.regions)) == 2
    assert back.interface_face_count == mesh.interface_face_count
    assert sorted(back.cell_data)  # at least the material tag comes back
    if suffix in (".vtu", ".vtk"):
        assert np.array_equal(back.cell_data["material"], mesh.cell_data["material"])
        assert np.allclose(back.cell_data["quality"], np.linspace(0, 1, mesh.n_tets))
    assert not list(tmp_path.glob(".m*"))  # no temporary file left behind


def test_negative_orientation_is_normalised_and_counted(tmp_path):
    points, tets = random_cube(100, seed=2)
    mesh = TetMesh.from_arrays(points, tets)
    p = points[tets]
    negative = int((np.linalg.det(p[:, 1:] - p[:, :1]) < 0).sum())
    assert mesh.n_reoriented == negative > 0
    p = mesh.points[mesh.tets]
    assert (np.linalg.det(p[:, 1:] - p[:, :1]) > 0).all()


def test_triangles_become_embedded_faces(tmp_path):
    import meshio

    points, tets = random_cube(100, seed=2)
    mesh = TetMesh.from_arrays(points, tets)
    inner = np.flatnonzero((mesh.neighbors >= 0).all(axis=1))[0]
    tri = mesh.tets[inner, :3]
    path = tmp_path / "emb.vtu"
    meshio.write(path, meshio.Mesh(points, [("tetra", tets), ("triangle", tri[None])]))
    back = read_mesh(path)
    assert len(back.embedded_faces) == 1
    assert np.array_equal(np.sort(back.embedded_faces[0]), np.sort(tri))
    # an embedded face is constrained, so its corners may not move
    assert not back.free_vertex_mask[tri].any()


@pytest.mark.parametrize(
    "content, message",
    [
        (b"", "empty"),
        (b"garbage\x00\x01 not a mesh", "not a valid"),
        (b"$MeshFormat\n2.2 0 8\n$EndMeshFormat\n$Nodes\n3\n1 0 0", "not a valid"),
    ],
)
def test_bad_files_raise_read_errors(tmp_path, content, message):
    path = tmp_path / "bad.msh"
    path.write_bytes(content)
    with pytest.raises(MeshReadError, match=message):
        read_mesh(path)
    assert path.read_bytes() == content


def test_no_tets_and_unknown_suffix(tmp_path):
    import meshio

    path = tmp_path / "tri.vtu"
    meshio.write(path, meshio.Mesh(np.eye(3), [("triangle", np.array([[0, 1, 2]]))]))
    with pytest.raises(MeshReadError, match="no tetrahedra"):
        read_mesh(path)
    unknown = tmp_path / "x.foo"
    unknown.write_text("some data")
    with pytest.raises(MeshReadError, match="use one of"):
        read_mesh(unknown)
    # a missing file is "no such file", whatever its suffix
    for missing in ("missing.msh", "missing.foo", "x.off.missing"):
        with pytest.raises(MeshReadError, match="no such file"):
            read_mesh(tmp_path / missing)


def test_invalid_meshes_are_refused():
    points, tets = random_cube(50, seed=1)
    with pytest.raises(InvalidMeshError, match="point indices"):
        TetMesh.from_arrays(points, np.vstack([tets, [[0, 1, 2, len(points)]]]))
    with pytest.raises(InvalidMeshError, match="more than once"):
        TetMesh.from_arrays(points, np.vstack([tets, tets[:1]]))
    bad = points.copy()
    bad[3, 1] = np.nan
    with pytest.raises(InvalidMeshError, match="NaN"):
        TetMesh.from_arrays(bad, tets)
    with pytest.raises(InvalidMeshError, match="3-D"):
        TetMesh.from_arrays(points[:, :2], tets)
    # a fan of three tets on one face is not a manifold mesh
    pts = np.array(
        [[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1], [0, 0, -1], [1, 1, 1]], float
    )
    fan = np.array([[0, 1, 2, 3], [0, 1, 2, 4], [0, 1, 2, 5]])
    with pytest.raises(InvalidMeshError, match="more than two"):
        TetMesh.from_arrays(pts, fan)


def test_write_errors_leave_nothing(tmp_path):
    mesh = carved_two_region(100, seed=4)
    with pytest.raises(MeshWriteError, match="does not exist"):
        write_mesh(mesh, tmp_path / "nope" / "out.vtu")
    with pytest.raises(MeshWriteError, match="use one of"):
        write_mesh(mesh, tmp_path / "out.xyz")
    assert list(tmp_path.iterdir()) == []


def test_region_ids_are_the_distinct_tag_tuples():
    # independent: the rows of the stacked tag arrays, numbered in lexicographic
    # order by np.unique(axis=0); float arrays and arrays with too many values
    # (not tags) are ignored
    from odt_cli.io import region_ids

    rng = np.random.default_rng(7)
    m = 5000
    tags = {
        "gmsh:physical": rng.integers(1, 6, m),
        "gmsh:geometrical": rng.integers(100, 104, m),
        "mat": rng.integers(-3, 3, m).astype(np.int32),
        "part": np.full(m, 4),  # one value: splits nothing (and skips the count)
        "ids": np.arange(m) * 7,  # 5,000 values: still at most MAX_REGION_TAGS
        "weight": rng.random(m),
    }
    got = region_ids(tags)
    cols = [
        np.unique(v, return_inverse=True)[1] for k, v in tags.items() if k != "weight"
    ]
    _, expect = np.unique(np.stack(cols, axis=1), axis=0, return_inverse=True)
    assert np.array_equal(got, expect.reshape(-1))
    many = {"ids": np.arange(20_000)}
    assert region_ids(many) is None


@pytest.mark.parametrize(
    "values",
    [
        np.array([7, 7, 7]),
        np.array([-3, 40, 5, -3, 5], dtype=np.int32),
        np.array([2**40, 3, 2**40]),  # a wide range: np.unique itself
        np.zeros(0, dtype=np.int64),
    ],
)
def test_dense_ranks_are_np_unique_inverse(values):
    from odt_cli.io import _dense_ranks

    uniq, inverse = np.unique(values, return_inverse=True)
    count, ranks = _dense_ranks(values)
    assert count == len(uniq)
    assert ranks.dtype == np.int64 and np.array_equal(ranks, inverse.reshape(-1))
