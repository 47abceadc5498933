"""The run's state: what a flip call keeps of the measured qualities.

A flip call (:class:`retriangulate.FlipResult`) flags the tets it left as they
were (``kept``); :meth:`State.flipped` then carries every metric measured on the
state's points over to the new tets.  Checked against the flip's input rows
(set algebra, no engine code) and against :func:`tet_qualities` of the whole new
mesh, bit for bit, on real flip calls.
"""

from __future__ import annotations

import numpy as np
import pytest

from odt_cli.engine import core
from odt_cli.engine import state as state_module
from odt_cli.engine.kernels import METRIC_IDS, tet_qualities
from odt_cli.engine.odt import smooth_odt
from odt_cli.engine.retriangulate import FlipResult, flip_to_delaunay, flip_to_quality
from odt_cli.engine.state import State, WorkOrder, restore, snapshot

from .conftest import carved_two_region

_core = core.load()


def rows(tets: np.ndarray) -> set[tuple[int, ...]]:
    return set(map(tuple, tets.tolist()))


def assert_kept_flags(before: np.ndarray, result: FlipResult) -> None:
    """``kept`` against the input rows: a kept tet is its parent's row, no two
    share a parent, and every row the input did not have is flagged new."""
    kept = result.kept
    assert kept.dtype == np.bool_ and kept.shape == (len(result.tets),)
    assert np.array_equal(result.tets[kept], before[result.parent[kept]])
    assert len(np.unique(result.parent[kept])) == int(kept.sum())
    created = rows(result.tets) - rows(before)
    assert created and created <= rows(result.tets[~kept])
    # survived: the kept tets' inputs, and the kept come out in input order
    survived = np.zeros(len(before), dtype=bool)
    survived[result.parent[kept]] = True
    assert np.array_equal(result.survived, survived)
    assert (np.diff(result.parent[kept]) > 0).all()


@pytest.fixture(scope="module")
def smoothed() -> tuple[State, np.ndarray]:
    """A two-material mesh in its working order, and its ODT-smoothed points."""
    mesh = carved_two_region(n=1500, seed=5)
    order = WorkOrder.of(mesh)
    state = order.state(mesh, None)
    movable = mesh.free_vertex_mask[order.perm]
    moved = smooth_odt(state.points, state.tets, movable, rng=0).points
    return state, moved


def measure_all(state: State) -> None:
    for metric in METRIC_IDS:
        state.qualities(metric)


def assert_carried(state: State, monkeypatch: pytest.MonkeyPatch) -> None:
    """Every metric is read without measuring the whole mesh again, and equals
    the whole mesh's figures bit for bit."""

    def whole_mesh(*args: object) -> None:
        raise AssertionError("measured the whole mesh again")

    with monkeypatch.context() as patch:
        patch.setattr(state_module, "tet_qualities", whole_mesh)
        carried = {metric: state.qualities(metric) for metric in METRIC_IDS}
    for metric, mid in METRIC_IDS.items():
        q = carried[metric]
        assert not q.flags.writeable
        assert state.qualities(metric) is q  # cached once carried
        whole = tet_qualities(state.points, state.tets, mid)
        assert q.tobytes() == whole.tobytes(), metric


def test_delaunay_flips_after_smoothing_carry_every_metric(
    smoothed, monkeypatch: pytest.MonkeyPatch
) -> None:
    base, moved = smoothed
    state = State(base.points, base.tets, base.locked, base.neighbors, base.parent)
    state.points = moved
    measure_all(state)
    before = state.tets
    result = flip_to_delaunay(
        state.points, state.tets, state.locked, neighbors=state.neighbors
    )
    assert result.n_flips > 0 and not result.kept.all()
    assert_kept_flags(before, result)
    assert state.flipped(result) == result.n_flips
    assert_carried(state, monkeypatch)


@pytest.mark.parametrize("objective", ["min", "sum"])
def test_quality_flips_carry_every_metric(
    smoothed, objective: str, monkeypatch: pytest.MonkeyPatch
) -> None:
    base, moved = smoothed
    state = State(base.points, base.tets, base.locked, base.neighbors, base.parent)
    state.points = moved
    state.flipped(
        flip_to_delaunay(
            state.points, state.tets, state.locked, neighbors=state.neighbors
        )
    )
    measure_all(state)
    before = state.tets
    result = flip_to_quality(
        state.points,
        state.tets,
        state.locked,
        neighbors=state.neighbors,
        metric="radius_ratio",
        objective=objective,
    )
    assert result.n_flips > 0
    assert_kept_flags(before, result)
    state.flipped(result)
    assert_carried(state, monkeypatch)


def test_nothing_carried_once_the_points_moved(smoothed) -> None:
    base, moved = smoothed
    state = State(base.points, base.tets, base.locked, base.neighbors, base.parent)
    measure_all(state)
    state.points = moved  # measured on the old points: stale, not carried
    state.flipped(
        flip_to_delaunay(
            state.points, state.tets, state.locked, neighbors=state.neighbors
        )
    )
    assert state._measured == {}
    for metric, mid in METRIC_IDS.items():
        whole = tet_qualities(state.points, state.tets, mid)
        assert state.qualities(metric).tobytes() == whole.tobytes()


def test_two_flip_calls_and_a_rollback(smoothed) -> None:
    """A carry not read before the next flip call is dropped (measured afresh
    when read); a snapshot taken before the flips restores its own figures."""
    base, moved = smoothed
    state = State(base.points, base.tets, base.locked, base.neighbors, base.parent)
    state.points = moved
    measure_all(state)
    saved = snapshot(state)
    before = {metric: state.qualities(metric) for metric in METRIC_IDS}
    state.flipped(
        flip_to_delaunay(
            state.points, state.tets, state.locked, neighbors=state.neighbors
        )
    )
    state.qualities("dihedral")  # read: carried; the others are not
    q = state.qualities("dihedral")
    n = state.flipped(
        flip_to_quality(
            state.points,
            state.tets,
            state.locked,
            neighbors=state.neighbors,
            candidate_mask=q < np.quantile(q, 0.1),
        )
    )
    assert n > 0
    assert set(state._measured) == {"dihedral"}
    assert_carried_or_measured(state)
    restore(state, saved)
    for metric in METRIC_IDS:
        assert state.qualities(metric) is before[metric]


def assert_carried_or_measured(state: State) -> None:
    for metric, mid in METRIC_IDS.items():
        whole = tet_qualities(state.points, state.tets, mid)
        assert state.qualities(metric).tobytes() == whole.tobytes(), metric


def test_no_flip_keeps_every_tet(smoothed) -> None:
    base, _ = smoothed
    result = flip_to_delaunay(base.points, base.tets, base.locked, max_flips=0)
    assert result.n_flips == 0 and result.kept.all()
    assert np.array_equal(result.parent, np.arange(len(base.tets)))


def test_carried_qualities_kernel(smoothed) -> None:
    base, moved = smoothed
    result = flip_to_delaunay(moved, base.tets, base.locked, neighbors=base.neighbors)
    for mid in METRIC_IDS.values():
        old = tet_qualities(moved, base.tets, mid)
        args = (moved, result.tets, mid, old, result.kept, result.survived)
        one = _core.carried_qualities(*args, 1)
        two = _core.carried_qualities(*args, 2)
        assert one.tobytes() == two.tobytes()
        assert one.tobytes() == tet_qualities(moved, result.tets, mid).tobytes()
    # the kept tets' values come from old, the others are measured
    marked = np.arange(len(base.tets), dtype=np.float64) + 10.0
    got = _core.carried_qualities(
        moved, result.tets, 0, marked, result.kept, result.survived, 2
    )
    assert np.array_equal(got[result.kept], marked[result.parent[result.kept]])
    assert (got[~result.kept] <= 1.0).all()
    fewer = result.survived.copy()
    fewer[np.flatnonzero(fewer)[0]] = False
    with pytest.raises(ValueError, match="as many kept"):
        _core.carried_qualities(moved, result.tets, 0, old, result.kept, fewer, 1)
    with pytest.raises(ValueError, match="one kept flag"):
        _core.carried_qualities(
            moved, result.tets, 0, old, result.kept[:-1], result.survived, 1
        )


def test_carried_qualities_block_edges() -> None:
    """Hand cases around the kernel's 8192-tet blocks: runs of new tets and of
    dropped input tets across block ends, none kept, all kept."""
    rng = np.random.default_rng(7)
    points = rng.uniform(size=(40, 3))
    n_in, n_out = 20000, 19000
    tets = rng.integers(0, 40, size=(n_out, 4))
    for seed in range(6):
        r = np.random.default_rng(seed)
        n_kept = [0, n_out, 1, 8192, 8193, int(r.integers(0, n_out))][seed]
        kept = np.zeros(n_out, dtype=bool)
        kept[r.choice(n_out, n_kept, replace=False)] = True
        survived = np.zeros(n_in, dtype=bool)
        survived[r.choice(n_in, n_kept, replace=False)] = True
        old = r.uniform(size=n_in)
        want = tet_qualities(points, tets, 2)
        want[kept] = old[survived]
        for threads in (1, 2):
            got = _core.carried_qualities(points, tets, 2, old, kept, survived, threads)
            assert got.tobytes() == want.tobytes(), (seed, threads)


@pytest.mark.parametrize("measures", [False, True])
def test_lean_snapshot_restores_the_neighbours(smoothed, measures: bool) -> None:
    """A lean snapshot holds no neighbours: restoring it matches them again, as
    the face matching of the saved tets gives them; its qualities come back only
    if it kept them."""
    base, moved = smoothed
    state = State(base.points, base.tets, base.locked, base.neighbors, base.parent)
    state.points = moved
    rho = state.qualities("radius_ratio")
    saved = state_module.lean_snapshot(state, measures=measures)
    assert saved.neighbors.size == 0
    tets, locked, parent = state.tets, state.locked, state.parent
    state.flipped(
        flip_to_delaunay(
            state.points, state.tets, state.locked, neighbors=state.neighbors
        )
    )
    assert not np.array_equal(state.tets, tets)
    restore(state, saved)
    assert state.tets is tets and state.locked is locked and state.parent is parent
    np.testing.assert_array_equal(
        state.neighbors, state_module.tet_neighbors(tets, len(state.points))
    )
    np.testing.assert_array_equal(state.neighbors, base.neighbors)
    again = state.qualities("radius_ratio")
    assert (again is rho) == measures  # kept, or measured afresh
    assert again.tobytes() == rho.tobytes()
