"""Gmsh 2.2 ASCII node numbering: the fast reader's shortcut for nodes numbered
1..n in order, and its general path for any other numbering, against meshio."""

from __future__ import annotations

import meshio
import numpy as np
import pytest

from odt_cli import fastio

from .conftest import random_cube


def msh22(ids: np.ndarray, points: np.ndarray, tets: np.ndarray) -> bytes:
    """An ASCII MSH 2.2 file; ``tets`` refer to node ids (not positions)."""
    lines = ["$MeshFormat", "2.2 0 8", "$EndMeshFormat", "$Nodes", str(len(ids))]
    rows = zip(ids.tolist(), points.tolist(), strict=True)
    lines += [f"{i} {x!r} {y!r} {z!r}" for i, (x, y, z) in rows]
    lines += ["$EndNodes", "$Elements", str(len(tets))]
    lines += [
        f"{k + 1} 4 2 7 3 " + " ".join(str(v) for v in t) for k, t in enumerate(tets)
    ]
    lines += ["$EndElements", ""]
    return "\n".join(lines).encode()


def assert_reads_as_meshio(tmp_path, text: bytes) -> None:
    path = tmp_path / "m.msh"
    path.write_bytes(text)
    ours = fastio.read(path, "gmsh")
    ref = meshio.read(path, file_format="gmsh")
    np.testing.assert_array_equal(ours.points, ref.points)
    assert [b.type for b in ours.cells] == [b.type for b in ref.cells]
    for a, b in zip(ours.cells, ref.cells, strict=True):
        assert a.data.dtype == b.data.dtype
        np.testing.assert_array_equal(a.data, b.data)
    assert list(ours.cell_data) == list(ref.cell_data)
    for name in ref.cell_data:
        for a, b in zip(ours.cell_data[name], ref.cell_data[name], strict=True):
            assert a.dtype == b.dtype
            np.testing.assert_array_equal(a, b)


@pytest.mark.parametrize("numbering", ["in order", "shuffled", "with gaps"])
def test_any_node_numbering_reads_as_meshio(tmp_path, numbering):
    points, tets = random_cube(60, seed=3)
    n = len(points)
    rng = np.random.default_rng(4)
    ids = {
        "in order": np.arange(1, n + 1),
        "shuffled": rng.permutation(n) + 1,
        "with gaps": np.sort(rng.choice(5 * n, n, replace=False)) + 1,
    }[numbering]
    assert_reads_as_meshio(tmp_path, msh22(ids, points, ids[tets]))


def test_a_node_zero_reads_as_meshio(tmp_path):
    # node id 0 does not exist; meshio's remap[-1] makes it the last node
    points, tets = random_cube(40, seed=5)
    ids = np.arange(1, len(points) + 1)
    refs = ids[tets]
    refs[3, 1] = 0
    assert_reads_as_meshio(tmp_path, msh22(ids, points, refs))
