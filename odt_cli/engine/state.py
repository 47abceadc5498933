"""The working state of a run: its arrays and what travels with them.

:class:`State` holds the mesh a run works on (points, tets, locks, neighbours,
parents, the slide constraints and the target sizes); :class:`WorkOrder` is the
vertex and tet numbering a run works in (:func:`topology.locality_order`) and
back; :func:`snapshot` and :func:`restore` save and roll back a state (the
arrays are shared: they are only ever replaced, never changed in place).
"""

from __future__ import annotations

import weakref
from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt

from .boundary import slide_constraints
from .kernels import (
    METRIC_IDS,
    Angles,
    carried_qualities,
    inverted_and_flat,
    tet_qualities,
)
from .mesh import TetMesh
from .optimize import SlideConstraints
from .retriangulate import FlipResult
from .sizing import check_sizes, input_sizes, is_graded
from .topology import (
    locality_order,
    renumber_tets,
    stable_argsort,
    tet_neighbors,
)

FloatArray = npt.NDArray[np.float64]
IndexArray = npt.NDArray[np.int64]
BoolArray = npt.NDArray[np.bool_]

# Comparisons of a mesh's worst radius ratio with the input's allow this slack.
MIN_SLACK = 1e-12


@dataclass
class State:
    """The working mesh of a run: arrays plus the locks and parents carried along."""

    points: FloatArray
    tets: IndexArray
    locked: BoolArray
    neighbors: IndexArray
    parent: IndexArray  # into the tets of the input mesh
    slide: SlideConstraints | None = None
    # target size per working vertex (None: the paper's uniform formula (5)),
    # and the controller's correction of the density's sizes (see _cycle)
    sizes: FloatArray | None = None
    size_gain: FloatArray | None = None
    # the dihedral window (radians) the moves and flips keep: the input's
    # smallest and largest angle (ImproveOptions.keep_angles), or None
    angles: Angles = None
    # metric -> (points, tets it was measured on, qualities or what a flip call
    # left to carry them over); the arrays are only ever replaced, never changed
    # in place, so identity tells a fresh value
    _measured: dict[str, tuple[weakref.ref, weakref.ref, FloatArray | _Carry]] = field(
        default_factory=dict, repr=False
    )

    def qualities(self, metric: str) -> FloatArray:
        """Signed quality of every tet (compiled; ``kernels.METRIC_IDS`` names).

        Read-only, and measured once per state of the arrays; after a flip call
        only the tets it made are (see :meth:`flipped`).
        """
        hit = self._measured.get(metric)
        if hit is not None and hit[0]() is self.points and hit[1]() is self.tets:
            if isinstance(hit[2], np.ndarray):
                return hit[2]
            old = hit[2]
            q = carried_qualities(
                self.points,
                self.tets,
                METRIC_IDS[metric],
                old.q,
                old.kept,
                old.survived,
            )
        else:
            q = tet_qualities(self.points, self.tets, METRIC_IDS[metric])
        q.flags.writeable = False
        self._measured[metric] = (weakref.ref(self.points), weakref.ref(self.tets), q)
        return q

    def flipped(self, result: FlipResult) -> int:
        """Take the mesh a flip call made of this state's tets; the flips made.

        What was measured on these points and tets carries over: when a metric
        is next read, the tets no flip rewrote (``result.kept``) take their old
        figures and only the new ones are measured
        (:func:`kernels.carried_qualities`), instead of the whole mesh after every
        flip call (1M tets: 18 ms a metric, a flip call rewriting a few thousand
        tets).  Carried on first read, not here: a metric not read before the
        next change costs neither time nor an array (the peak memory is in a
        later flip call, with a snapshot's arrays alive).
        """
        fresh = {
            metric: q
            for metric, (points, tets, q) in self._measured.items()
            if points() is self.points
            and tets() is self.tets
            and isinstance(q, np.ndarray)
        }
        self._measured.clear()  # what is not carried is stale from now on
        self.tets = result.tets
        self.locked = result.locked
        self.neighbors = result.neighbors
        self.parent = self.parent[result.parent]
        refs = (weakref.ref(self.points), weakref.ref(self.tets))
        for metric, q in fresh.items():
            self._measured[metric] = (*refs, _Carry(q, result.kept, result.survived))
        return int(result.n_flips)


@dataclass(frozen=True, eq=False)
class _Carry:
    """The qualities ``q`` of a flip call's input tets, and the call's ``kept`` and
    ``survived`` (:class:`retriangulate.FlipResult`): what carries them over (2
    bytes a tet held until read, where the call's ``parent`` would be 8)."""

    q: FloatArray
    kept: BoolArray
    survived: BoolArray


@dataclass(frozen=True)
class WorkOrder:
    """The numbering a run works in (:func:`topology.locality_order`), and back.

    The input's point numbering is restored on output; tets come out sorted by
    the input tet they inherit from, so untouched tets keep their input order.
    """

    perm: IndexArray  # old index of each working point
    tet_order: IndexArray  # old index of each working tet

    @classmethod
    def of(cls, mesh: TetMesh) -> WorkOrder:
        perm, tet_order = locality_order(mesh.points, mesh.tets)
        return cls(perm, tet_order)

    def state(self, mesh: TetMesh, slide: SlideConstraints | None) -> State:
        inv = np.empty_like(self.perm)
        inv[self.perm] = np.arange(len(self.perm))
        tets = renumber_tets(mesh.tets, self.tet_order, inv)
        return State(
            points=mesh.points[self.perm],
            tets=tets,
            locked=mesh.locked_faces[self.tet_order],
            # matched afresh in the working order (cache-friendly there) rather
            # than renumbered from the input's, which the mesh then need not keep
            neighbors=tet_neighbors(tets, len(self.perm)),
            parent=self.tet_order.copy(),
            slide=slide,
        )

    def mesh(self, mesh: TetMesh, state: State) -> TetMesh:
        points = np.empty_like(state.points)
        points[self.perm] = state.points
        by_parent = stable_argsort(state.parent, mesh.n_tets)
        return mesh.with_points(points).with_tets(
            renumber_tets(state.tets, by_parent, self.perm), state.parent[by_parent]
        )


def snapshot(state: State) -> State:
    """A saved state: it shares the arrays, which are only ever replaced, never
    changed in place (every engine function returns new ones), and their measured
    qualities (445k tets: 0.2 s of copies and a dozen re-measures saved)."""
    return State(
        state.points,
        state.tets,
        state.locked,
        state.neighbors,
        state.parent,
        _measured=dict(state._measured),
    )


def lean_snapshot(state: State, *, measures: bool = False) -> State:
    """A saved state for a fallback that is seldom taken: without its neighbours,
    which :func:`restore` then matches again (1M tets: 0.15 s, 31 MB less held),
    and with its measured qualities only if ``measures``."""
    return State(
        state.points,
        state.tets,
        state.locked,
        _NO_NEIGHBORS,
        state.parent,
        _measured=dict(state._measured) if measures else {},
    )


_NO_NEIGHBORS = np.empty((0, 4), dtype=np.int64)


def restore(state: State, saved: State) -> None:
    state.points, state.tets = saved.points, saved.tets
    state.locked, state.neighbors = saved.locked, saved.neighbors
    if saved.neighbors is _NO_NEIGHBORS:  # a lean snapshot
        state.neighbors = tet_neighbors(saved.tets, len(saved.points))
    state.parent = saved.parent
    state._measured.update(saved._measured)


@dataclass(frozen=True)
class RunSetup:
    """What a run of ``improve`` derives from its input alone (the rerun keeping
    the angles takes the free run's): the sizing field ``target`` (``sizing``:
    "field", "input" or "uniform"; ``weighted``: the moves follow it), the work
    order, the slide constraints, and the locked faces and flat tets the
    per-cycle check compares with (``invariants.cheap_check``)."""

    target: FloatArray
    sizing: str
    weighted: bool
    order: WorkOrder
    slide: SlideConstraints | None
    n_locked: int
    n_flat: int


def run_setup(
    mesh: TetMesh,
    *,
    sizing: str,
    size_field: npt.ArrayLike | None,
    slide_tolerance: float | None,
) -> RunSetup:
    """The :class:`RunSetup` of ``mesh`` (``slide_tolerance``: None unless the
    boundary slides).

    Raises
    ------
    ValueError
        A ``size_field`` with ``sizing="uniform"``, or one that does not fit.
    """
    if size_field is not None and sizing == "uniform":
        raise ValueError("a size_field needs sizing='input', not 'uniform'")
    if size_field is not None:
        target = check_sizes(size_field, mesh.n_points, "size_field")
        sizing = "field"
    else:
        target = input_sizes(mesh.points, mesh.tets)
    return RunSetup(
        target=target,
        sizing=sizing,
        # a field without a grading (a uniform mesh's own sizes) runs formula (5)
        weighted=sizing != "uniform" and is_graded(target),
        order=WorkOrder.of(mesh),
        slide=(
            None
            if slide_tolerance is None
            else slide_constraints(mesh, tolerance=slide_tolerance)
        ),
        n_locked=int(mesh.locked_faces.sum()),
        n_flat=int(inverted_and_flat(mesh.points, mesh.tets)[1]),
    )
