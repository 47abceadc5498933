"""The quality phase, beyond the paper: what ODT + Delaunay is blind to.

:func:`repair` (in every cycle, and first in the final phase) flips and
optimises around the worst tets; :func:`polish` is the final phase: the worst
tets (quality flips over every tet, optimisation of their vertices), their
dihedral angles (up to 30 degrees, the radius ratio guarded), rounds of polish
(each star's total radius ratio, then flips for the mean) that lower neither the
worst tet nor the smallest dihedral angle, a last dihedral repair and the
:func:`last_resort`.  Each works on a :class:`state.State` in place.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import TYPE_CHECKING, Any

import numpy as np
import numpy.typing as npt

from .kernels import vertex_min
from .optimize import optimize_vertices, smooth_mean_quality
from .retriangulate import SINE_RHO_WEIGHT, flip_to_quality
from .state import MIN_SLACK, State, lean_snapshot, restore, snapshot

if TYPE_CHECKING:
    from .improve import ImproveOptions

FloatArray = npt.NDArray[np.float64]
IndexArray = npt.NDArray[np.int64]
BoolArray = npt.NDArray[np.bool_]

# CLI spelling of --quality -> (metric of the flip kernel, of the compiled
# measures and optimisation kernels, ``kernels.METRIC_IDS``)
QUALITY_CHOICES = {
    "radius-ratio": ("radius_ratio", "radius_ratio"),
    "dihedral": ("min_sine", "dihedral"),
    "mean-ratio": ("mean_ratio", "mean_ratio"),
    "combined": ("radius_ratio", "combined"),
}

# Min-objective flip passes start only from tets below this quality.
SKIP_ABOVE = 0.5

# Ascent steps per vertex and polish round: the first step wins nearly all of it
# (cube, 57k tets: mean 0.8700 after 1 step, 0.8704 after 5, from 0.8665), and the
# rounds alternate with flips, so 2 steps measured as good as 5 in 60 % of the time.
POLISH_STEPS = 2
# A polish round's mean flips are skipped once the previous round's flipped
# fewer than this fraction of the tets (cube, 57k tets: 487, 30, 10, 6 flips).
POLISH_FLIP_SKIP = 0.002
# With the radius ratio (the default measure), the polish's mean flips start only
# from tets below this: a flip among good tets rarely raises the mean (cube_445k:
# 7.7 -> 6.5-7.2 s in-process, mean 0.9002 either way; on the five Gmsh-style
# meshes and ten re-meshed ones the mean moved by at most 0.0001; 0.7 cost cube
# 0.0008).  Not with the other measures: with --quality dihedral it left
# two_materials at 23.3 degrees instead of 30.1.
POLISH_FLIP_START_BELOW = 0.8


def quality_flips(state: State, **options: Any) -> int:
    """:func:`flip_to_quality` on the state's mesh, with its locks, neighbours and
    angle window (``options``: the driver's other settings); the flips made."""
    return state.flipped(
        flip_to_quality(
            state.points,
            state.tets,
            state.locked,
            neighbors=state.neighbors,
            angles=state.angles,
            **options,
        )
    )


def move_vertices(state: State, vertex_idx: IndexArray, **options: Any) -> int:
    """:func:`optimize_vertices` of ``vertex_idx`` on the state, with its slide
    constraints and angle window (``options``: the metric, the guard); the
    vertices moved."""
    res = optimize_vertices(
        state.points,
        state.tets,
        vertex_idx,
        slide=state.slide,
        angles=state.angles,
        **options,
    )
    state.points = res.points
    return res.moved


def worst(state: State) -> float:
    return float(state.qualities("radius_ratio").min())


def repair(
    state: State,
    movable: BoolArray,
    opts: ImproveOptions,
    *,
    limit: float | None,
    quality: str | None = None,
) -> tuple[int, int]:
    """Quality flips around the tets below ``limit``, optimise their vertices, flip.

    ``limit=None`` takes every tet for the first flips and ``max(worst_floor,
    the worst_fraction quantile)`` as the limit of the optimisation.  ``quality``
    overrides ``opts.quality`` (a key of ``QUALITY_CHOICES``).
    """
    flip_metric, opt_metric = QUALITY_CHOICES[quality or opts.quality]
    q = state.qualities(opt_metric)
    if limit is None:
        candidates = None
        limit = max(opts.worst_floor, float(np.quantile(q, opts.worst_fraction)))
    else:
        candidates = q < limit
    flips = 0
    if candidates is None or candidates.any():
        # start only from tets below SKIP_ABOVE: every flip that can raise a low
        # minimum is still tried, and the pass is several times faster
        flips += quality_flips(
            state, metric=flip_metric, candidate_mask=candidates, skip_above=SKIP_ABOVE
        )
        q = state.qualities(opt_metric)
    bad = q < limit
    if not bad.any():
        return flips, 0
    vs = worst_first(state.tets, q, bad, movable)
    moved = move_vertices(state, vs, metric=opt_metric)
    flips += quality_flips(
        state, metric=flip_metric, candidate_mask=state.qualities(opt_metric) < limit
    )
    return flips, moved


def worst_first(
    tets: IndexArray, q: FloatArray, bad: BoolArray, movable: BoolArray
) -> IndexArray:
    """The movable vertices of the ``bad`` tets, worst first: each vertex's key is
    the worst quality ``q`` among its bad tets."""
    worst = vertex_min(tets, q, bad, len(movable))
    vs = np.flatnonzero(movable & (worst < np.inf))
    return vs[np.argsort(worst[vs], kind="stable")]


# Dihedral angles outside [30, 150] degrees have a sine below sin(30 deg) (30.05 is
# used: a hair of margin over round-off in how angles are reported); the final
# phase repairs the tets whose min_sine (sine over the regular tet's) is below this.
DIHEDRAL_REPAIR = float(np.sin(np.radians(30.05)) / (2.0 * np.sqrt(2.0) / 3.0))
# A dihedral repair is undone if it lowers the mean radius ratio by more than this
# fraction, or the worst quality below DIHEDRAL_RHO_FLOOR (where it was higher).
DIHEDRAL_MEAN_COST = 0.004
DIHEDRAL_FIRST_COST = 0.01  # before the polish rounds, which win most of it back
DIHEDRAL_RHO_FLOOR = 0.4
# The dihedral finish guards the radius ratio at this (where it was higher); its
# flips' measure trades the dihedral sine against the same floor.
DIHEDRAL_FINISH_RHO = DIHEDRAL_REPAIR / SINE_RHO_WEIGHT
# The last resort's guard (see _polish): a hair above DIHEDRAL_RHO_FLOOR.
LAST_RESORT_RHO = DIHEDRAL_RHO_FLOOR + 0.002


def polish(
    state: State,
    movable: BoolArray,
    opts: ImproveOptions,
    in_min: float,
    *,
    enter: Callable[[str], None] = lambda name: None,
) -> None:
    """The final phase: fix the worst tets, their dihedral angles, then the mean.

    Each stage is kept only if it lowers neither the worst tet of the chosen
    quality (the dihedral repairs may trade it down to ``DIHEDRAL_RHO_FLOOR``) nor
    the worst radius ratio below the input's, and costs the mean at most its
    allowance (none for the polish rounds, ``DIHEDRAL_MEAN_COST`` for the dihedral
    repairs); otherwise it is undone.  The polish rounds never lower the
    minimum quality nor the minimum dihedral sine (their moves and their flips
    are held at the current minima, or 30 degrees): what the repairs won stays,
    and the last dihedral repair and finish only catch what the first left.
    """
    flip_metric, opt_metric = QUALITY_CHOICES[opts.quality]

    def stage(run: Callable[[], object], mean_cost: float, floor: float = 1.0) -> bool:
        # undone seldom: the neighbours are matched again then, not held (the
        # final phase is where memory peaks)
        saved = lean_snapshot(state, measures=True)
        worst = float(state.qualities(opt_metric).min())
        rho = state.qualities("radius_ratio")
        # a state already below the input's worst tet may only climb
        rho_floor = min(in_min, float(rho.min()))
        mean = float(rho.mean())
        run()
        rho = state.qualities("radius_ratio")
        if (
            float(state.qualities(opt_metric).min()) < min(worst, floor) - MIN_SLACK
            or float(rho.min()) < rho_floor
            or float(rho.mean()) < mean * (1.0 - mean_cost)
        ):
            restore(state, saved)
            return False
        return True

    enter("quality flips")
    stage(lambda: repair(state, movable, opts, limit=None), np.inf)

    def dihedral_repair() -> None:
        repair(state, movable, opts, limit=DIHEDRAL_REPAIR, quality="combined")

    # slivers and needles are gone; small and large dihedral angles may remain
    # (the polish rounds win back most of what this costs the mean)
    enter("dihedral repair")
    stage(dihedral_repair, DIHEDRAL_FIRST_COST, DIHEDRAL_RHO_FLOOR)
    enter("dihedral finish")
    stage(
        lambda: dihedral_finish(state, movable),
        DIHEDRAL_FIRST_COST,
        DIHEDRAL_RHO_FLOOR,
    )
    flips = [state.tets.shape[0]]  # the last round's mean flips (first: run them)
    for k in range(1, opts.polish_rounds + 1):
        enter(f"polish round {k}")
        if not stage(
            lambda: flips.append(polish_round(state, movable, opts, flips[-1])), 0.0
        ):
            break
    # the mean flips guard the radius ratio, not the dihedral angles: repair the
    # angles again where that is cheap (on meshes whose bad angles sit at a fixed
    # boundary it would trade a lot of mean for angles it cannot fix)
    enter("final dihedral repair")
    stage(dihedral_repair, DIHEDRAL_MEAN_COST, DIHEDRAL_RHO_FLOOR)
    # what is left below 30 degrees: its own angles, the radius ratio as a guard
    enter("final dihedral finish")
    stage(
        lambda: dihedral_finish(state, movable),
        DIHEDRAL_MEAN_COST,
        DIHEDRAL_RHO_FLOOR,
    )
    # the last angles below 30 degrees: vertex moves that may lower the radius
    # ratio to just above its floor (instead of the finish's 0.45), kept only if
    # no angle below 30 degrees is left (sphere_0.85: 28.5 -> 30.1 degrees, worst
    # radius ratio 0.406 -> 0.402; where an angle stays, as on the medium sphere's
    # 28.3 -> 29.7, the better radius ratio is kept)
    enter("last resort")
    stage(lambda: last_resort(state, movable), DIHEDRAL_MEAN_COST, DIHEDRAL_RHO_FLOOR)


def last_resort(state: State, movable: BoolArray) -> None:
    """:func:`_dihedral_finish` guarded at ``LAST_RESORT_RHO``, moves only; undone
    unless every dihedral angle ends within 30-150 degrees."""
    saved = snapshot(state)
    dihedral_finish(state, movable, LAST_RESORT_RHO, flips=False)
    if (state.qualities("dihedral") < DIHEDRAL_REPAIR).any():
        restore(state, saved)


def dihedral_finish(
    state: State,
    movable: BoolArray,
    rho_guard: float = DIHEDRAL_FINISH_RHO,
    *,
    flips: bool = True,
) -> None:
    """Raise the dihedral angles still below 30 degrees (``DIHEDRAL_REPAIR``).

    The dihedral sine of their free vertices' stars is maximised with the radius
    ratio guarded at ``rho_guard`` (where it was higher): the combined measure of
    the earlier repairs stops where a star's worst radius ratio, not the angle,
    is its minimum.  With ``flips``, flips first, maximising ``min_sine_rho``
    (the sine, unless the radius ratio falls below about 0.45).
    """
    target = DIHEDRAL_REPAIR
    for _ in range(2):
        bad = state.qualities("dihedral") < target
        if not bad.any():
            return
        if flips:
            quality_flips(state, metric="min_sine_rho", candidate_mask=bad)
        q = state.qualities("dihedral")
        bad = q < target
        vs = worst_first(state.tets, q, bad, movable)
        if len(vs) == 0:
            return
        move_vertices(
            state, vs, metric="dihedral", guard="radius_ratio", guard_floor=rho_guard
        )


def polish_round(
    state: State, movable: BoolArray, opts: ImproveOptions, last_flips: int
) -> int:
    """Raise each star's total quality, then flip for the mean, under floors.

    The flip pass is skipped when the last round's flipped fewer than
    ``POLISH_FLIP_SKIP`` of the tets: after the first round it finds a few dozen
    flips in 50k tets and costs a whole pass.  Returns the flips made.
    """
    flip_metric, opt_metric = QUALITY_CHOICES[opts.quality]
    q = state.qualities(opt_metric)
    star_min = vertex_min(state.tets, q, np.ones(len(q), np.bool_), len(state.points))
    vs = np.flatnonzero(movable & (star_min < opts.polish_below))
    floor = max(float(q.min()), opts.worst_floor)
    # the moves make no dihedral angle worse than 30 degrees (or the worst there
    # is, if higher); the flips none worse than the worst there is: where the
    # repairs left angles below 30 degrees (locked slivers), a 30-degree veto on
    # every new tet cost real meshes up to 0.008 of mean (dinosaur_polyfem)
    smallest = float(state.qualities("dihedral").min())
    dihedral_floor = max(smallest, DIHEDRAL_REPAIR)
    res = smooth_mean_quality(
        state.points,
        state.tets,
        vs,
        metric=opt_metric,
        max_steps=POLISH_STEPS,
        floor=floor,
        guard="dihedral",
        guard_floor=dihedral_floor,
        slide=state.slide,
        angles=state.angles,
    )
    state.points = res.points
    if last_flips < POLISH_FLIP_SKIP * len(state.tets):
        return 0
    # flips that raise the mean (a min-objective flip can lower it: 2-3 flips
    # add tets), never below the floors
    return quality_flips(
        state,
        metric=flip_metric,
        objective="sum",
        floor=floor,
        skip_above=POLISH_FLIP_START_BELOW if flip_metric == "radius_ratio" else None,
        guard_metric="min_sine",
        guard_floor=smallest,
    )
