"""The one cycle loop: ODT smoothing alternated with re-triangulation.

``improve(mesh, options)`` runs up to ``options.cycles`` cycles of the paper's
method (section 5):

1. :func:`smooth_odt` moves every free vertex by formula (5), checks legality
   (container, then signed volumes) and places illegal ones by the constrained
   model of eqs. (8)-(11) (chaos search, then BFGS);
2. :func:`flip_to_delaunay` flips back toward Delaunay, never removing a
   constrained face (boundary, material interfaces, embedded surfaces);

and, unless ``options.quality_phase`` is off, a quality phase that goes beyond the
paper and attacks the worst tets, which ODT + Delaunay is blind to:

3. quality flips (2-3, 3-2, 4-4, edge removal, multi-face removal), each accepted
   only if it raises the local minimum quality (:func:`flip_to_quality`);
4. optimisation-based smoothing of the vertices of the worst tets, maximising the
   minimum quality of their stars (:func:`optimize_vertices`), then quality flips
   again on what changed.

After the last cycle the final phase: the worst tets (quality flips over every
tet, optimisation of their vertices), their dihedral angles (up to 30 degrees,
the radius ratio guarded), rounds of polish (each star's total radius ratio, then
flips for the mean) that lower neither the worst tet nor the smallest dihedral
angle, and a last dihedral repair.  Every cycle is checked (no inverted tet, locked
faces kept); the full invariant check of :mod:`invariants` runs at the end (and
after every cycle with ``check_every_cycle``), and a mesh that fails is never
returned: the last valid one is.  A run that widens the input's dihedral range
is redone with it held (``ImproveOptions.keep_angles``).  Progress goes to an
``on_cycle`` callback; nothing here prints.  What a run returns
(:class:`ImproveResult`) is in :mod:`outcome`.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable
from dataclasses import dataclass, replace

import numpy as np
import numpy.typing as npt

from .invariants import cheap_check, final_ok, violations
from .mesh import TetMesh
from .odt import SmoothResult, smooth_odt
from .outcome import (
    BAD_RHO,
    BadTets,
    CycleRecord,
    ImproveResult,
    angle_range,
    bad_tets,
    input_angles,
    result_notes,
    widened_angles,
    worse_figure,
)
from .quality import QualitySummary, summarize
from .quality_phase import QUALITY_CHOICES, polish, repair, worst
from .retriangulate import flip_to_delaunay
from .sizing import (
    SIZING_CHOICES,
    corrected_sizes,
    input_sizes,
    size_report,
    tet_density,
)
from .state import (
    MIN_SLACK,
    RunSetup,
    State,
    lean_snapshot,
    restore,
    run_setup,
    snapshot,
)

# what a run returns lives in outcome; these names are also imported from here
__all__ = [
    "ANGLE_RERUN",
    "BAD_RHO",
    "BadTets",
    "CycleRecord",
    "ImproveOptions",
    "ImproveResult",
    "bad_tets",
    "improve",
    "result_notes",
]

logger = logging.getLogger(__name__)

FloatArray = npt.NDArray[np.float64]
IndexArray = npt.NDArray[np.int64]
BoolArray = npt.NDArray[np.bool_]


@dataclass(frozen=True)
class ImproveOptions:
    """Settings of :func:`improve` (the CLI's ``odt improve`` flags).

    Attributes
    ----------
    cycles : int
        Smoothing + re-triangulation cycles.
    tol : float
        Stop early when a cycle raises the mean radius ratio by less (0: never).
    mode : {"sweep", "jacobi"}
        How ODT moves are applied (see :func:`smooth_odt`).
    fallback : {"chaos-bfgs", "reject"}
        What to do where formula (5) is illegal.
    quality_phase : bool
        Run the sliver-removal phase (beyond the paper).
    quality : {"radius-ratio", "dihedral", "mean-ratio", "combined"}
        What the quality phase maximises ("combined": the worse of the radius
        ratio and the dihedral sine).
    sliver_limit : float
        In every cycle, tets below this quality are repaired (quality flips and
        optimisation of their vertices).
    worst_fraction : float
        The final phase optimises the vertices of tets whose quality is below
        ``max(worst_floor, this quantile)``.
    worst_floor : float
        Also the polish's floor: it never makes a tet worse than this (or than
        the tet's star already was).
    polish_rounds : int
        Rounds of the final polish.
    polish_below : float
        The polish moves the vertices whose star holds a tet below this quality.
    threshold : float
        The report's "below" threshold (radius ratio).
    seed : int or None
        Seeds the chaos search.
    check_every_cycle : bool
        Run the full invariant check after every cycle, not only at the end.
    delaunay_guard : bool
        Veto Delaunay flips that make a tet worse than both the worst one they
        replace and the larger of the input's worst tet and ``threshold``, from
        the first cycle on (otherwise
        switched on only for a cycle whose slivers the repair could not remove;
        never used by the paper's method alone).
    boundary : {"fixed", "slide"}
        ``"slide"`` lets the quality phase move boundary vertices within flat
        facets and along straight feature edges (see :mod:`boundary`); the
        geometry and the boundary faces stay the same.
    slide_tolerance : float
        With ``boundary="slide"``, vertices of curved parts of the boundary may
        also move, in their tangent plane and at most this far (in the mesh's
        units): the boundary moves by at most this (Hausdorff distance), its faces
        stay the same (0: curved vertices stay).
    sizing : {"input", "uniform"}
        ``"input"``: the ODT moves keep the input's element sizes (density-
        weighted ODT with the sizes :func:`sizing.input_sizes` estimates, or the
        ``size_field`` given to :func:`improve`); ``"uniform"``: the paper's
        formula (5) as printed, whose optimum is a mesh of uniform size.
    smooth_guard : float, optional
        Refuse ODT moves that leave a star's minimum radius ratio below both its
        old value and this (``None``: every legal move, as the paper does).  With
        the quality phase, a cycle that ends below the input's worst tet even
        with guarded flips is redone with this guard at the input's worst, and
        the guard stays on.
    keep_angles : bool
        With the quality phase: neither dihedral figure of the report (smallest,
        largest angle) ends worse than the input's.  A run that widens the
        input's range is redone with every move and flip held inside it (a
        window on top of the other guards, csrc/angle_window.hpp), which can
        cost mean radius ratio (``ImproveResult.notes["angles"]`` says how
        much).  ``False`` releases the angles.
    """

    cycles: int = 10
    tol: float = 0.0
    mode: str = "sweep"
    fallback: str = "chaos-bfgs"
    quality_phase: bool = True
    quality: str = "radius-ratio"
    sliver_limit: float = 0.2
    worst_fraction: float = 0.02
    worst_floor: float = 0.3
    polish_rounds: int = 4
    polish_below: float = 1.0
    threshold: float = 0.01
    seed: int | None = 0
    check_every_cycle: bool = False
    delaunay_guard: bool = False
    boundary: str = "fixed"
    slide_tolerance: float = 0.0
    smooth_guard: float | None = None
    sizing: str = "input"
    keep_angles: bool = True

    def __post_init__(self) -> None:
        if self.sizing not in SIZING_CHOICES:
            raise ValueError(
                f"sizing must be one of {list(SIZING_CHOICES)}, got {self.sizing!r}"
            )
        if self.boundary not in ("fixed", "slide"):
            raise ValueError(
                f"boundary must be 'fixed' or 'slide', got {self.boundary!r}"
            )
        if not (np.isfinite(self.slide_tolerance) and self.slide_tolerance >= 0):
            raise ValueError(
                f"slide_tolerance must be finite and >= 0, got {self.slide_tolerance}"
            )
        if self.slide_tolerance > 0 and self.boundary != "slide":
            raise ValueError("slide_tolerance needs boundary='slide'")
        if self.quality not in QUALITY_CHOICES:
            raise ValueError(
                f"quality must be one of {sorted(QUALITY_CHOICES)}, "
                f"got {self.quality!r}"
            )


# The cycles' guard (see _cycle), switched on when a cycle leaves the worst tet
# below the input's.
GUARD_NONE, GUARD_FLIPS = 0, 1

# The stage of improve() that reruns a run which widened the dihedral range.
ANGLE_RERUN = "rerun keeping the angles"


def improve(
    mesh: TetMesh,
    options: ImproveOptions | None = None,
    *,
    on_cycle: Callable[[CycleRecord], None] | None = None,
    size_field: npt.ArrayLike | None = None,
    on_stage: Callable[[str, float], None] | None = None,
) -> ImproveResult:
    """Improve ``mesh`` by alternating ODT smoothing and re-triangulation.

    Parameters
    ----------
    mesh : TetMesh
    options : ImproveOptions, optional
    on_cycle : callable, optional
        Called with each cycle's :class:`CycleRecord`.
    size_field : (n,) float64, optional
        A target size per vertex (a solver's estimator, an MMG ``.sol``): the
        moves follow it instead of the input's own sizes.  Not with
        ``sizing="uniform"``.
    on_stage : callable, optional
        Called as ``on_stage(name, seconds)`` when a stage starts, with the
        seconds since ``improve`` started: ``"cycles"``, then the steps of the
        final phase (``"quality flips"``, ``"dihedral repair"``, ``"dihedral
        finish"``, ``"polish round k"``, ``"final dihedral repair"``, ``"final
        dihedral finish"``, ``"last resort"``), then ``"checks"`` (the final
        invariant check and measures); after them ``"rerun keeping the angles"``
        (``ANGLE_RERUN``) and the stages again if the run widened the input's
        dihedral range (see ``keep_angles``).

    Returns
    -------
    ImproveResult
        ``mesh`` keeps the vertex count, every constrained vertex and face, and
        the total and per-region volume.  With the quality phase its minimum
        radius ratio is never below the input's (if the last cycle's is, the
        best cycle is returned), and with ``keep_angles`` its dihedral angles stay
        within the input's range; the paper's method alone is returned as it ends.
    """
    opts = options or ImproveOptions()
    start = time.perf_counter()
    result, setup = _improve(
        mesh, opts, on_cycle=on_cycle, size_field=size_field, on_stage=on_stage
    )
    if not (opts.quality_phase and opts.keep_angles):
        return result
    after = result.after
    widened = widened_angles(
        result.before, after.dihedral_min_deg, after.dihedral_max_deg
    )
    if not widened:
        return result
    # the free run widened the input's dihedral range: run again with every move
    # and flip held inside it (the window slows a run and can cost mean, so it
    # is only on where needed); of the free run only its summaries are read,
    # so its mesh (and the measures kept with it) goes before the rerun
    before = result.before
    del result
    if on_stage is not None:
        on_stage(ANGLE_RERUN, time.perf_counter() - start)
    kept, _ = _improve(
        mesh,
        opts,
        on_cycle=on_cycle,
        size_field=size_field,
        on_stage=on_stage,
        angles=input_angles(before),
        before=before,
        setup=setup,
    )
    b, a, f = kept.before, kept.after, after
    notes = dict(kept.notes)
    notes["angles"] = (
        f"dihedral angles held within the input's {angle_range(b)} (free, the run "
        f"reached {angle_range(f)} and a mean radius ratio of "
        f"{f.radius_ratio_mean:.4f} against {a.radius_ratio_mean:.4f}); "
        "--free-angles releases them (keep_angles=False in the API)"
    )
    return replace(
        kept,
        stop_reason=f"{kept.stop_reason}; rerun with the input's dihedral range kept "
        f"({widened} went beyond it)",
        seconds=time.perf_counter() - start,
        notes=notes,
    )


def _improve(
    mesh: TetMesh,
    opts: ImproveOptions,
    *,
    on_cycle: Callable[[CycleRecord], None] | None,
    size_field: npt.ArrayLike | None,
    on_stage: Callable[[str, float], None] | None,
    angles: tuple[float, float] | None = None,
    before: QualitySummary | None = None,
    setup: RunSetup | None = None,
) -> tuple[ImproveResult, RunSetup]:
    """One run of :func:`improve`, its moves and flips held within the dihedral
    window ``angles`` (radians) if given, and its setup; ``before`` (the input's
    summary) and ``setup`` are an earlier run's of the same input, if any."""
    start = time.perf_counter()

    def enter(name: str) -> None:
        if on_stage is not None:
            on_stage(name, time.perf_counter() - start)

    su = setup if setup is not None else _setup(mesh, opts, size_field)
    target, sizing_name, weighted = su.target, su.sizing, su.weighted
    order, slide = su.order, su.slide
    rng = np.random.default_rng(opts.seed)
    if before is None:
        before = summarize(mesh, threshold=opts.threshold)
    movable = mesh.free_vertex_mask[order.perm]
    work_slide = slide.permuted(order.perm) if slide is not None else None
    # the quality phase may also move the boundary vertices that can slide
    q_movable = movable | (work_slide.mode > 0) if work_slide is not None else movable
    state = order.state(mesh, work_slide)
    state.angles = angles
    if weighted:
        state.sizes = target[order.perm]
        # the sizes the density starts from: the target, measured on the input
        # the way the cycles measure the mesh (a user's field keeps its own)
        state.size_gain = np.ones(len(state.sizes))
    last_good = snapshot(state)
    # the input's worst radius ratio, less a hair: the compiled and the numpy
    # measures differ in the last bits, and an unchanged locked sliver must count
    # as "not worse"
    in_min = before.radius_ratio_min - MIN_SLACK
    best = snapshot(state)
    best_key = _rank(in_min, before.radius_ratio_min, before.radius_ratio_mean)
    history: list[CycleRecord] = []
    rolled_back: list[str] = []
    stop_reason = "cycles"
    prev_mean = before.radius_ratio_mean
    guard = GUARD_FLIPS if opts.quality_phase and opts.delaunay_guard else GUARD_NONE
    smooth_guard = opts.smooth_guard if opts.quality_phase else None
    enter("cycles")
    for cycle in range(1, opts.cycles + 1):
        t0 = time.perf_counter()
        smooth, n_flips, q_flips, optimized = _cycle(
            state, movable, q_movable, opts, rng, guard, in_min, smooth_guard
        )
        if opts.quality_phase and guard == GUARD_NONE and worst(state) < in_min:
            # the Delaunay flips made slivers the repair could not remove (meshes
            # whose vertices are nearly all on the boundary): redo the cycle with
            # flips that never make a tet worse than the input's worst (unless
            # they replace one), and keep them on
            restore(state, last_good)
            guard = GUARD_FLIPS
            smooth, n_flips, q_flips, optimized = _cycle(
                state, movable, q_movable, opts, rng, guard, in_min, smooth_guard
            )
        if opts.quality_phase and smooth_guard is None and worst(state) < in_min:
            # still worse: the ODT moves themselves made tets the repair could
            # not lift (anisotropic meshes, whose formula-(5) steps overshoot):
            # redo it with moves shortened until no star falls below the input's
            # worst tet (cylinder_plate_gmsh: mean 0.298 -> 0.40, where every
            # unguarded cycle ended below the input's worst and was discarded)
            restore(state, last_good)
            smooth_guard = in_min
            smooth, n_flips, q_flips, optimized = _cycle(
                state, movable, q_movable, opts, rng, guard, in_min, smooth_guard
            )
        problem = cheap_check(state, su.n_locked, su.n_flat)
        if not problem and opts.check_every_cycle:
            problem = "; ".join(violations(mesh, order.mesh(mesh, state), slide=slide))
        if problem:
            rolled_back.append(f"cycle {cycle}: {problem}")
            stop_reason = f"invariant violated in cycle {cycle}, rolled back"
            logger.warning("cycle %d rolled back: %s", cycle, problem)
            restore(state, last_good)
            break
        last_good = snapshot(state)
        rho = state.qualities("radius_ratio")
        record = CycleRecord(
            cycle=cycle,
            moved=smooth.moved,
            illegal=smooth.illegal,
            fallback=smooth.fallback,
            kept=smooth.kept,
            guarded=smooth.guarded,
            flips=n_flips,
            quality_flips=q_flips,
            optimized=optimized,
            seconds=time.perf_counter() - t0,
            rho_min=float(rho.min()),
            rho_mean=float(rho.mean()),
            below=int(np.count_nonzero(rho < opts.threshold)),
            threshold=opts.threshold,
        )
        history.append(record)
        if on_cycle is not None:
            on_cycle(record)
        key = _rank(in_min, record.rho_min, record.rho_mean)
        if key > best_key:
            best, best_key = snapshot(state), key
        if opts.tol > 0 and abs(record.rho_mean - prev_mean) < opts.tol:
            stop_reason = "converged"
            break
        prev_mean = record.rho_mean
    if opts.quality_phase and not rolled_back:
        # the final phase starts from the best cycle: on boundary-dominated meshes
        # ODT + Delaunay can lower the mean, and the polish only climbs from there
        restore(state, best)
        # the best cycle is now only a fallback, and the last cycle's arrays were
        # for a roll-back within the cycles: hold one lean copy through the phase
        # where memory peaks (1M tets: 60-140 MB less)
        best = last_good = lean_snapshot(best)
        polish(state, q_movable, opts, in_min, enter=enter)
        if not final_ok(state, su.n_locked, su.n_flat, in_min):
            restore(state, best)
    enter("checks")
    final = order.mesh(mesh, state)
    worse = worse_figure(final, before, in_min, state.angles)
    if worse:
        if opts.quality_phase:
            # never return a mesh whose worst tet (or, with keep_angles, whose
            # dihedral range) is worse than the input's: the best cycle, or the
            # input if even that is (the guards make both unreachable)
            restore(state, best)
            final = order.mesh(mesh, state)
            stop_reason += f"; {worse} fell below the input's, returned the best cycle"
            if worse_figure(final, before, in_min, state.angles):
                final = mesh
                stop_reason += "; that too, returned the input's"
        else:
            # the paper's method alone is reported as it is: ODT + Delaunay is
            # blind to slivers and can lower the worst tet
            stop_reason += "; the minimum quality dropped (paper's method alone)"
    del state, best, last_good  # the working copies: free them before the checks
    problems = violations(mesh, final, slide=slide)
    if problems:
        rolled_back.extend(problems)
        stop_reason = "invariant violated; returned the input unchanged"
        logger.error("invariants violated, returning the input: %s", problems)
        final = mesh
    after = summarize(final, threshold=opts.threshold)
    fixed = ~mesh.free_vertex_mask
    bad = bad_tets(final, fixed)
    # flat-facet and crease sliding keep the geometry exactly: only curved-surface
    # vertices move the boundary, by at most their displacement
    curved = slide.mode == 3 if slide is not None else np.zeros(len(fixed), bool)
    shift = np.linalg.norm(final.points[curved] - mesh.points[curved], axis=1)
    result = ImproveResult(
        mesh=final,
        before=before,
        after=after,
        history=history,
        stop_reason=stop_reason,
        seconds=time.perf_counter() - start,
        rolled_back=rolled_back,
        bad=bad,
        boundary_shift=float(shift.max()) if len(shift) else 0.0,
        notes=result_notes(bad),
        size=size_report(
            (mesh.points, mesh.tets),
            (final.points, final.tets),
            target,
            sizing_name,
            weighted,
        ),
    )
    return result, su


def _setup(
    mesh: TetMesh, opts: ImproveOptions, size_field: npt.ArrayLike | None
) -> RunSetup:
    return run_setup(
        mesh,
        sizing=opts.sizing,
        size_field=size_field,
        slide_tolerance=opts.slide_tolerance if opts.boundary == "slide" else None,
    )


def _cycle(
    state: State,
    movable: BoolArray,
    q_movable: BoolArray,
    opts: ImproveOptions,
    rng: np.random.Generator,
    guard: int,
    in_min: float,
    smooth_guard: float | None,
) -> tuple[SmoothResult, int, int, int]:
    """One cycle: smoothing, Delaunay flips, and the per-cycle sliver repair.

    ``guard``: ``GUARD_FLIPS`` vetoes Delaunay flips that make a tet worse than
    both the worst one they replace and the larger of ``in_min`` (the input's
    worst tet) and the report's threshold: the flips stay free wherever they
    cannot make a tet that low (a veto of every locally worse flip measured
    0.42 instead of 0.447 mean on knight_igl, 0.517 instead of 0.531 on
    screw_polyfem; the floor at the threshold keeps gargoyle_polyfem at 4 tets
    below 0.01 where ``in_min`` alone left 28).  ``smooth_guard``: the ODT
    moves' guard (see :func:`smooth_odt`'s ``min_quality``), or None.
    """
    smooth = smooth_odt(
        state.points,
        state.tets,
        movable,
        mode=opts.mode,
        fallback=opts.fallback,
        min_quality=smooth_guard,
        rng=rng,
        density=_density(state),
        angles=state.angles,
    )
    state.points = smooth.points
    n_flips = state.flipped(
        flip_to_delaunay(
            state.points,
            state.tets,
            state.locked,
            neighbors=state.neighbors,
            guard_metric="radius_ratio" if guard >= GUARD_FLIPS else None,
            guard_floor=max(in_min, opts.threshold),
            angles=state.angles,
        )
    )
    q_flips = optimized = 0
    if opts.quality_phase:
        q_flips, optimized = repair(state, q_movable, opts, limit=opts.sliver_limit)
    if state.sizes is not None and state.size_gain is not None:
        # steer the density so the target sizes are the cycles' fixed point
        current = input_sizes(state.points, state.tets)
        state.size_gain = corrected_sizes(state.sizes, current, state.size_gain)
    return smooth, n_flips, q_flips, optimized


def _density(state: State) -> FloatArray | None:
    """One density per tet for the ODT moves (None: formula (5))."""
    if state.sizes is None:
        return None
    gain = state.size_gain if state.size_gain is not None else 1.0
    return tet_density(state.sizes * gain, state.tets)


def _rank(in_min: float, rho_min: float, rho_mean: float) -> tuple[int, float]:
    """Order of states: those whose worst tet is no worse than the input's, by mean;
    below them the others, by their worst tet."""
    if rho_min >= in_min:
        return (1, rho_mean)
    return (0, rho_min)
