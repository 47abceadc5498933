"""The greedy colouring (csrc/stars.cpp) and its colour classes against a plain
Python first-fit loop: random meshes, orders and subsets, repeated vertices,
more than 64 colours, and the range checks of both entry points."""

from __future__ import annotations

import numpy as np
import pytest

from odt_cli.engine import core
from odt_cli.engine.topology import color_class_arrays, color_classes, vertex_tets
from odt_cli.io import read_mesh

from .conftest import SAMPLES, random_cube

_core = core.load()


def python_greedy(tets: np.ndarray, n: int, order: np.ndarray) -> np.ndarray:
    """First fit in order: the smallest colour no vertex sharing a tet holds yet
    (the definition, written from the tets directly, not from the CSR stars)."""
    neighbours: list[set[int]] = [set() for _ in range(n)]
    for tet in tets.tolist():
        for a in tet:
            neighbours[a].update(tet)
    colors = np.full(n, -1, dtype=np.int64)
    for v in order.tolist():
        taken = {int(colors[u]) for u in neighbours[v]} - {-1}
        c = 0
        while c in taken:
            c += 1
        colors[v] = c
    return colors


def python_classes(colors: np.ndarray, order: np.ndarray) -> list[list[int]]:
    """order's vertices by colour, each class in order's order."""
    k = int(colors[order].max(initial=-1)) + 1
    return [[v for v in order.tolist() if colors[v] == c] for c in range(k)]


def check(tets: np.ndarray, n: int, order: np.ndarray) -> None:
    indptr, indices = vertex_tets(tets, n)
    expected = python_greedy(tets, n, order)
    colors = _core.greedy_colors(indptr, indices, tets, order, n)
    assert colors.dtype == np.int64
    np.testing.assert_array_equal(colors, expected)
    class_ptr, class_idx = color_class_arrays(tets, n, order, (indptr, indices))
    classes = python_classes(expected, order)
    assert class_ptr.tolist() == np.cumsum([0] + [len(c) for c in classes]).tolist()
    assert class_idx.tolist() == [v for c in classes for v in c]
    split = [c.tolist() for c in color_classes(tets, n, order)]
    assert split == (classes if len(order) else [[]])  # np.split of nothing: [[]]


@pytest.mark.parametrize("seed", range(4))
def test_random_orders_and_subsets_match_python(seed):
    points, tets = random_cube(150 + 100 * seed, seed=seed)
    n = len(points)
    rng = np.random.default_rng(seed)
    check(tets, n, np.arange(n))
    check(tets, n, rng.permutation(n))
    check(tets, n, np.sort(rng.permutation(n)[: n // 3]))
    check(tets, n, rng.permutation(n)[: n // 2])
    check(tets, n, rng.permutation(n)[:1])
    check(tets, n, np.zeros(0, dtype=np.int64))


def test_a_vertex_listed_twice_sees_its_own_colour():
    # the second time round, its own first colour is taken (as in the loop it
    # replaces), and both entries land in the class of the second colour
    points, tets = random_cube(120, seed=7)
    n = len(points)
    rng = np.random.default_rng(7)
    order = rng.permutation(n)[:60]
    order = np.concatenate([order, order[:5], order[10:12]])
    check(tets, n, order)


VOLUME_SAMPLES = [
    p for p in sorted(SAMPLES.iterdir()) if p.suffix in (".msh", ".vtk", ".vtu")
]


@pytest.mark.parametrize("path", VOLUME_SAMPLES, ids=lambda p: p.name)
def test_sample_meshes_match_python(path):
    mesh = read_mesh(path)
    tets = np.ascontiguousarray(mesh.tets, dtype=np.int64)
    free = np.flatnonzero(mesh.free_vertex_mask).astype(np.int64)
    check(tets, mesh.n_points, free)
    check(tets, mesh.n_points, np.random.default_rng(3).permutation(free))


def clique(k: int) -> tuple[np.ndarray, int]:
    """Tets joining every pair of k vertices (with two spare vertices k, k + 1):
    first fit gives vertex i colour i, well past the 64 of the bit mask."""
    a, b = np.triu_indices(k, 1)
    tets = np.column_stack([a, b, np.full_like(a, k), np.full_like(a, k + 1)])
    return tets.astype(np.int64), k + 2


def test_more_than_64_colours():
    tets, n = clique(70)
    order = np.arange(70)
    indptr, indices = vertex_tets(tets, n)
    colors = _core.greedy_colors(indptr, indices, tets, order, n)
    assert colors[:70].tolist() == list(range(70)) and colors[70:].tolist() == [-1, -1]
    rng = np.random.default_rng(1)
    check(tets, n, rng.permutation(70))
    # the spares last: each sees all 70 colours (and the other spare)
    check(tets, n, np.concatenate([rng.permutation(70), [70, 71]]))
    # colour 64 exactly: the 65th of a clique takes the first colour past the mask
    tets, n = clique(65)
    check(tets, n, np.arange(65))


@pytest.mark.parametrize("entry", ["greedy_colors", "color_class_arrays"])
def test_what_is_read_must_be_in_range(entry):
    points, tets = random_cube(200, seed=2)
    n = len(points)
    indptr, indices = vertex_tets(tets, n)
    call = getattr(_core, entry)
    vs = np.arange(0, n, 2)
    for bad in (np.array([n]), np.array([-1]), np.array([0, n + 5])):
        with pytest.raises(ValueError, match="out of range"):
            call(indptr, indices, tets, bad, n)
    with pytest.raises(ValueError, match="n \\+ 1"):
        call(indptr[:-1], indices, tets, vs, n)
    v = int(vs[-1])
    star = slice(int(indptr[v]), int(indptr[v + 1]))
    for damage in ("tet", "negative tet", "corner", "negative corner", "slice"):
        ix, tt, ip = indices.copy(), tets.copy(), indptr.copy()
        if damage == "tet":
            ix[star.stop - 1] = len(tets)
        elif damage == "negative tet":
            ix[star.start] = -1
        elif damage == "corner":
            tt[ix[star.start], 3] = n
        elif damage == "negative corner":
            tt[ix[star.start], 0] = -2
        else:
            ip[v + 1 :] = len(ix) + 1
        with pytest.raises(ValueError, match="out of range"):
            call(ip, ix, tt, vs, n)
    # an unlisted vertex's star is never read
    w = 1
    ix = indices.copy()
    ix[indptr[w] : indptr[w + 1]] = len(tets)
    rest = np.setdiff1d(vs, np.unique(tets[indices[indptr[w] : indptr[w + 1]]]))
    call(indptr, ix, tets, rest, n)
