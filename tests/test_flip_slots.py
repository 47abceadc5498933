"""The flip kernels' slots (csrc/flips.hpp): the index checks made while the
mesh is copied in, the 32-bit slot limit, and the two ways the result is
compacted (slots keep their numbers when none died, else they are renumbered)."""

from __future__ import annotations

import numpy as np
import pytest

from odt_cli.engine import core
from odt_cli.engine.retriangulate import flip_to_delaunay, flip_to_quality

from .test_core_flips import neighbours_by_sorting, perturbed_cube, volumes

_core = core.load()


def _delaunay(points, tets, nbr, locked, threads=2, max_flips=None):
    return _core.flip_delaunay(
        points,
        tets,
        nbr,
        np.ascontiguousarray(locked),
        cap=len(tets) + 64,
        max_flips=20 * len(tets) if max_flips is None else max_flips,
        guard=-1,
        guard_floor=np.inf,
        threads=threads,
    )


@pytest.fixture(scope="module")
def cube() -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    points, tets, locked = perturbed_cube(1500, 7)
    assert len(tets) > 2 * 2048  # the copy in runs on two threads
    return points, tets, neighbours_by_sorting(tets), locked


@pytest.mark.parametrize("row", [0, -1])
def test_bad_indices_are_caught_on_every_thread(cube, row: int) -> None:
    """A bad index in the first or the last row (the second thread's share) is
    refused; a wild neighbour is reported, never followed."""
    points, tets, nbr, locked = cube
    bad_nbr = nbr.copy()
    bad_nbr[row, 2] = 1 << 40
    with pytest.raises(ValueError, match="neighbor out of range"):
        _delaunay(points, tets, bad_nbr, locked)
    bad_nbr[row, 2] = -5
    with pytest.raises(ValueError, match="neighbor out of range"):
        _delaunay(points, tets, bad_nbr, locked)
    bad_tets = tets.copy()
    bad_tets[row, 1] = len(points)
    # both wrong: the corners are reported first, as before the checks moved
    bad_nbr[row, 2] = len(tets)
    for driver in (flip_to_delaunay, flip_to_quality):
        with pytest.raises(ValueError, match="tet index out of range"):
            driver(points, bad_tets, locked, neighbors=bad_nbr)


def test_more_points_than_slots_hold_is_refused(tmp_path) -> None:
    """Slots hold 32-bit indices: 2^31 points are refused before any is read
    (a sparse file, so nothing is allocated)."""
    n = 1 << 31
    try:
        points = np.memmap(
            tmp_path / "p.bin", dtype=np.float64, mode="w+", shape=(n, 3)
        )
    except OSError as exc:  # no sparse files here
        pytest.skip(f"cannot map a sparse file: {exc}")
    tets = np.array([[0, 1, 2, 3]])
    with pytest.raises(ValueError, match="2\\^31 - 1"):
        _delaunay(points, tets, np.full((1, 4), -1), np.ones((1, 4), bool), threads=1)


def test_no_flip_gives_the_input_back(cube) -> None:
    points, tets, nbr, locked = cube
    out_t, out_nb, out_lk, parent, counts, kept, survived = _delaunay(
        points, tets, nbr, locked, max_flips=0
    )
    assert counts.sum() == 0
    np.testing.assert_array_equal(out_t, tets)
    np.testing.assert_array_equal(out_nb, nbr)
    np.testing.assert_array_equal(out_lk, locked)
    np.testing.assert_array_equal(parent, np.arange(len(tets)))
    assert kept.all() and survived.all()


def test_compaction_with_and_without_dead_slots(cube) -> None:
    """A few flips (no 3-2 flip: no slot dies, the slots keep their numbers)
    and many (3-2 flips free slots: renumbered): neighbours as an independent
    matching finds them, parents and kept flags as the flips left them."""
    points, tets, nbr, locked = cube
    three_two = []
    for max_flips in (1, 2, 3, 40, None):
        out_t, out_nb, out_lk, parent, counts, kept, survived = _delaunay(
            points, tets, nbr, locked, max_flips=max_flips
        )
        assert counts.sum() > 0
        three_two.append(int(counts[1]))
        assert len(out_t) == len(tets) + counts[0] - counts[1]  # 2-3 +1, 3-2 -1
        assert (volumes(points, out_t) > 0).all()
        np.testing.assert_array_equal(out_nb, neighbours_by_sorting(out_t))
        # a kept tet is its parent's input row, and the kept come in input order
        np.testing.assert_array_equal(out_t[kept], tets[parent[kept]])
        np.testing.assert_array_equal(parent[kept], np.flatnonzero(survived))
        assert 0 < (~kept).sum() and (parent >= 0).all()
        assert (parent < len(tets)).all()
        # the boundary keeps its lock
        assert out_lk[out_nb < 0].all()
    assert three_two[0] == 0 and three_two[-1] > 0  # both ways were taken
