"""The benchmark's peer adapters: their file round trips, and the peers where
they are installed (TetGen, CGAL); the peers themselves are skipped otherwise."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np
import pytest

from .conftest import random_cube

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
peers = pytest.importorskip("peers")


def _mesh() -> peers.TetMesh:
    points, tets = random_cube(60, seed=5)
    tp = points[tets]
    neg = np.linalg.det(tp[:, 1:] - tp[:, :1]) < 0
    tets = tets.copy()
    tets[neg] = tets[neg][:, [0, 1, 3, 2]]
    refs = (points[tets].mean(axis=1)[:, 0] > 0.5).astype(np.int32) + 1
    return peers.TetMesh(points, tets.astype(np.int32), refs)


def test_tetgen_files_round_trip(tmp_path: Path) -> None:
    # TetGen reads STEM.node / STEM.ele for "tetgen -r STEM" (STEM = mesh.1)
    mesh = _mesh()
    stem = tmp_path / "mesh.1"
    peers._write_tetgen(stem, mesh)
    assert (tmp_path / "mesh.1.node").exists() and (tmp_path / "mesh.1.ele").exists()
    back = peers._read_tetgen(stem)
    np.testing.assert_array_equal(back.points, mesh.points)
    np.testing.assert_array_equal(back.tets, mesh.tets)
    np.testing.assert_array_equal(back.tet_refs, mesh.tet_refs)


def test_medit_files_round_trip_in_double_precision(tmp_path: Path) -> None:
    mesh = _mesh()
    mesh.points[0] += 1e-13  # not a float32 value
    path = tmp_path / "m.mesh"
    peers._write_medit(path, mesh)
    back = peers._read_medit(path)
    np.testing.assert_array_equal(back.points, mesh.points)
    np.testing.assert_array_equal(back.tets, mesh.tets)
    # regions from 1: CGAL's subdomain 0 is the outside
    np.testing.assert_array_equal(
        back.tet_refs, mesh.tet_refs - mesh.tet_refs.min() + 1
    )


@pytest.mark.parametrize("peer", ["tetgen", "cgal"])
def test_peer_gives_a_valid_mesh_of_the_same_volume(peer: str, tmp_path: Path) -> None:
    if peer == "tetgen" and peers.tetgen_executable() is None:
        pytest.skip("tetgen is not installed")
    if peer == "cgal" and peers.cgal_executable() is None:
        pytest.skip("g++ or CGAL's headers are not installed")
    mesh = _mesh()
    src = tmp_path / "in.vtu"
    peers.write_tet_mesh(src, mesh)
    out = tmp_path / "out.vtu"
    peers.RUNNERS[peer](src, out)
    got = peers.read_tet_mesh(out)
    summary = peers.quality_summary(got.points, got.tets)
    assert summary["inverted"] == 0
    volume = np.abs(
        np.linalg.det(got.points[got.tets][:, 1:] - got.points[got.tets][:, :1])
    )
    np.testing.assert_allclose(volume.sum() / 6.0, 1.0, rtol=1e-9)  # the unit cube


def test_make_meshes_scales_name_and_size_the_re_meshed_variants() -> None:
    pytest.importorskip("gmsh")
    make_meshes = pytest.importorskip("make_meshes")
    cube = next(s for s in make_meshes.SPECS if s.filename == "cube.msh")
    assert make_meshes.scaled(cube, 1.0) is cube
    finer = make_meshes.scaled(cube, 0.85)
    assert finer.filename == "cube_0.85.msh"
    assert finer.size_max == pytest.approx(cube.size_max * 0.85)
    assert finer.build is cube.build and finer.size_class == cube.size_class
    assert make_meshes._parse_scales("0.85,1.25,0.85") == [0.85, 1.25]
    for bad in ("0", "x", "", "9"):
        with pytest.raises(argparse.ArgumentTypeError, match="scales"):
            make_meshes._parse_scales(bad)
