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
    assert slide_run.boundary_shift == 0.0  # flat facets and edges: geometry exact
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


def random_ball(n_surface: int, n_inside: int, seed: int) -> TetMesh:
    """Delaunay of points on and inside the unit sphere: a curved boundary."""
    from scipy.spatial import Delaunay

    rng = np.random.default_rng(seed)
    s = rng.normal(size=(n_surface, 3))
    s /= np.linalg.norm(s, axis=1, keepdims=True)
    r = rng.uniform(0.0, 0.85, n_inside) ** (1 / 3)
    d = rng.normal(size=(n_inside, 3))
    inner = d / np.linalg.norm(d, axis=1, keepdims=True) * r[:, None]
    points = np.concatenate([s, inner])
    return TetMesh.from_arrays(points, Delaunay(points).simplices)


def point_triangle_distance(p: np.ndarray, tri: np.ndarray) -> float:
    """Distance from point ``p`` to triangle ``tri`` (3, 3), by brute force over a
    fine barycentric lattice plus the exact plane distance when the foot is inside
    (independent of the engine)."""
    a, b, c = tri
    n = np.cross(b - a, c - a)
    n /= np.linalg.norm(n)
    foot = p - np.dot(p - a, n) * n
    m = np.array([b - a, c - a]).T
    lam, *_ = np.linalg.lstsq(m, foot - a, rcond=None)
    if lam.min() >= 0 and lam.sum() <= 1:
        return float(abs(np.dot(p - a, n)))
    k = 40
    i, j = np.meshgrid(np.arange(k + 1), np.arange(k + 1), indexing="ij")
    keep = i + j <= k
    u, v = i[keep] / k, j[keep] / k
    q = a + u[:, None] * (b - a) + v[:, None] * (c - a)
    return float(np.linalg.norm(q - p, axis=1).min())


def test_curved_vertices_slide_only_with_a_tolerance():
    mesh = random_ball(150, 200, seed=45)
    assert (slide_constraints(mesh).mode == 0).all()  # no flat facet, no line
    slide = slide_constraints(mesh, tolerance=0.01)
    faces = mesh.boundary_faces
    p = mesh.points
    normal = np.cross(p[faces[:, 1]] - p[faces[:, 0]], p[faces[:, 2]] - p[faces[:, 0]])
    normal /= np.linalg.norm(normal, axis=1, keepdims=True)
    # independent truth: a vertex at an edge whose two faces turn by more than
    # 30 degrees is on a feature and stays; every other boundary vertex slides
    on_feature = set()
    edge_faces: dict[tuple[int, int], list[int]] = {}
    for f, tri in enumerate(faces):
        for a, b in ((0, 1), (1, 2), (2, 0)):
            edge_faces.setdefault(tuple(sorted((tri[a], tri[b]))), []).append(f)
    for edge, (f, g) in edge_faces.items():
        if normal[f] @ normal[g] < np.cos(np.radians(30.0)):
            on_feature.update(edge)
    boundary_v = np.unique(faces)
    expect = np.array([0 if v in on_feature else 3 for v in boundary_v])
    assert np.array_equal(slide.mode[boundary_v], expect)
    assert (expect == 3).sum() > 0.5 * len(boundary_v)
    assert (slide.mode[mesh.free_vertex_mask] == 0).all()
    boundary_v = boundary_v[expect == 3]
    assert np.allclose(slide.cap[boundary_v], 0.01)
    # the direction is the outward normal of the sphere, up to the faceting
    radial = mesh.points[boundary_v]
    assert (np.einsum("ij,ij->i", slide.direction[boundary_v], radial) > 0.9).all()


def test_curved_slide_keeps_the_boundary_within_the_tolerance():
    mesh = random_ball(120, 150, seed=46)
    tol = 0.02
    run = improve(mesh, ImproveOptions(cycles=3, boundary="slide", slide_tolerance=tol))
    out = run.mesh
    assert run.rolled_back == []
    boundary_v = ~mesh.free_vertex_mask
    shift = np.linalg.norm(out.points - mesh.points, axis=1)
    assert shift[boundary_v].max() <= tol * (1 + 1e-9)
    assert shift[boundary_v].max() > 0.1 * tol  # they did slide
    assert np.isclose(run.boundary_shift, shift[boundary_v].max())
    # the boundary faces are the same vertex triples
    assert np.array_equal(out.constrained_faces, mesh.constrained_faces)
    # one-sided Hausdorff distance, new boundary -> old, at sampled points of the
    # new faces (vertices, edge midpoints, centroids), by brute force
    old = mesh.points[mesh.boundary_faces]
    new = out.points[out.boundary_faces]
    samples = np.concatenate(
        [
            new.reshape(-1, 3),
            (new + new[:, [1, 2, 0]]).reshape(-1, 3) / 2,
            new.mean(axis=1),
        ]
    )[::7]
    near = np.linalg.norm(old.mean(axis=1)[None] - samples[:, None], axis=2)
    worst = max(
        min(point_triangle_distance(s, old[f]) for f in np.argsort(row)[:12])
        for s, row in zip(samples, near, strict=True)
    )
    assert worst <= tol * (1 + 1e-9)
    tp = out.points[out.tets]
    vol = np.linalg.det(tp[:, 1:] - tp[:, :1]) / 6.0
    assert (vol > 0).all()
    fixed = improve(mesh, ImproveOptions(cycles=3))
    assert run.after.radius_ratio_min >= fixed.after.radius_ratio_min - 1e-12
    assert run.after.radius_ratio_min >= run.before.radius_ratio_min


def test_slide_holds_for_every_quality_measure():
    # the polish of measures other than the radius ratio (its generic kernel)
    # keeps sliding vertices in their planes too: the run is not rolled back
    mesh = TetMesh.from_arrays(*random_cube(400, seed=47))
    for quality in ("mean-ratio", "dihedral"):
        run = improve(mesh, ImproveOptions(cycles=2, boundary="slide", quality=quality))
        assert run.rolled_back == [], quality
        assert "returned the input" not in run.stop_reason
        boundary_v = ~mesh.free_vertex_mask
        out = run.mesh
        assert ((out.points != mesh.points).any(axis=1) & boundary_v).any()
        assert np.array_equal(
            on_cube_faces(out.points[boundary_v]),
            on_cube_faces(mesh.points[boundary_v]),
        )
