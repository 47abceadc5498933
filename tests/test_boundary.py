"""--boundary slide: classification of boundary vertices, and geometry kept."""

from __future__ import annotations

import numpy as np

from odt_cli.engine.boundary import slide_constraints, slide_violations
from odt_cli.engine.improve import ImproveOptions, improve
from odt_cli.engine.mesh import TetMesh

from .conftest import carved_two_region, random_cube


def on_cube_faces(points: np.ndarray, tol: float = 1e-12) -> np.ndarray:
    """How many of the planes x, y, z in {0, 1} each point lies on."""
    return ((np.abs(points) < tol) | (np.abs(points - 1) < tol)).sum(axis=1)


def test_cube_vertices_are_classified_by_the_planes_they_lie_on():
    mesh = TetMesh.from_arrays(*random_cube(300, seed=41))
    slide = slide_constraints(mesh)
    fixed = ~mesh.free_vertex_mask
    planes = on_cube_faces(mesh.points)
    # independent truth: a point on one face plane slides in it, on two (an edge)
    # slides along the edge, on three (a corner) stays
    assert (slide.mode[fixed & (planes == 1)] == 1).all()
    assert (slide.mode[fixed & (planes == 2)] == 2).all()
    assert (slide.mode[fixed & (planes == 3)] == 0).all()
    assert (slide.mode[~fixed] == 0).all()
    face = np.flatnonzero(fixed & (planes == 1))
    axis = np.argmax(
        (np.abs(mesh.points[face]) < 1e-12) | (np.abs(mesh.points[face] - 1) < 1e-12),
        axis=1,
    )
    assert np.allclose(np.abs(slide.direction[face, axis]), 1.0)
    edge = np.flatnonzero(fixed & (planes == 2))
    free_axis = np.argmin(
        (np.abs(mesh.points[edge]) < 1e-12) | (np.abs(mesh.points[edge] - 1) < 1e-12),
        axis=1,
    )
    assert np.allclose(np.abs(slide.direction[edge, free_axis]), 1.0)


def test_interface_vertices_never_slide():
    mesh = carved_two_region(500, seed=42)
    slide = slide_constraints(mesh)
    nb = mesh.neighbors
    t, k = np.nonzero(
        (nb >= 0) & (mesh.regions[:, None] != mesh.regions[np.maximum(nb, 0)])
    )
    faces = np.array([[1, 2, 3], [0, 3, 2], [0, 1, 3], [0, 2, 1]])
    on_interface = np.unique(mesh.tets[t[:, None], faces[k]])
    assert (slide.mode[on_interface] == 0).all()


def test_slide_keeps_the_geometry_and_beats_fixed():
    mesh = TetMesh.from_arrays(*random_cube(800, seed=43))
    fixed_run = improve(mesh, ImproveOptions(cycles=3))
    slide_run = improve(mesh, ImproveOptions(cycles=3, boundary="slide"))
    out = slide_run.mesh
    boundary_v = ~mesh.free_vertex_mask
    moved = (out.points != mesh.points).any(axis=1) & boundary_v
    assert moved.sum() > 0
    # every boundary vertex is still on exactly the same cube planes
    assert np.array_equal(
        on_cube_faces(out.points[boundary_v]), on_cube_faces(mesh.points[boundary_v])
    )
    assert np.array_equal(out.constrained_faces, mesh.constrained_faces)
    tp = out.points[out.tets]
    vol = np.linalg.det(tp[:, 1:] - tp[:, :1]) / 6.0
    assert (vol > 0).all()
    assert np.isclose(vol.sum(), 1.0, rtol=1e-9)
    assert slide_run.rolled_back == []
    assert slide_run.after.radius_ratio_mean > fixed_run.after.radius_ratio_mean
    assert slide_run.after.radius_ratio_min >= slide_run.before.radius_ratio_min


def test_slide_violations_catch_a_vertex_off_its_plane():
    mesh = TetMesh.from_arrays(*random_cube(200, seed=44))
    slide = slide_constraints(mesh)
    v = int(np.flatnonzero(slide.mode == 1)[0])
    moved = mesh.points.copy()
    moved[v] += 1e-3 * slide.direction[v]  # off the plane
    assert slide_violations(mesh, moved, slide)
    moved = mesh.points.copy()
    moved[v] += 1e-3 * np.cross(slide.direction[v], [0.3, 0.5, 0.7])  # in the plane
    assert slide_violations(mesh, moved, slide) == []
    corner = int(np.flatnonzero((slide.mode == 0) & ~mesh.free_vertex_mask)[0])
    moved = mesh.points.copy()
    moved[corner] += 1e-6
    assert slide_violations(mesh, moved, slide)
