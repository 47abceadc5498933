"""One input of a command: read (or tetrahedralise), improve, write, report.

A :class:`Task` carries everything a worker process needs (it is picklable);
:func:`run_task` runs it and never raises for a bad input or a bug: it returns an
:class:`Outcome` with the report or the error, so one bad file fails alone while
the others of a batch are written.  While it works it reports each stage and
cycle as :class:`~odt_cli.progress.Event` objects to a ``sink`` (the display, or
a queue to it from a worker process), and times each stage for the report's
``stages``.
"""

from __future__ import annotations

import os
import time
import traceback
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

from .console import from_interrupt, one_line
from .errors import CoreMissingError, OdtError
from .progress import Event
from .schema import STAGES

Sink = Callable[[Event], None]


@dataclass(frozen=True)
class Task:
    """One input of a run: everything a worker process needs, picklable."""

    kind: str  # "stats", "improve" or "generate"
    src: Path
    dst: Path | None = None
    options: Any = None  # ImproveOptions
    threshold: float = 0.01
    edge_length: float | None = None
    envelope: float = 1e-3
    threads: int = 0  # the kernels' and fTetWild's threads; 0: the default
    overwrite: bool = False
    histograms: bool = False  # and the cut: what --plot draws
    embedded: str = "keep"  # --embedded: listed interior triangles kept or not
    sizing: str = "input"  # --sizing: input, uniform, a point-data name or a file
    # how to name src and dst in reports, when they were made absolute for
    # workers with another working directory (empty: as they are)
    src_name: str = ""
    dst_name: str = ""

    @property
    def src_label(self) -> str:
        return self.src_name or str(self.src)

    @property
    def dst_label(self) -> str | None:
        return self.dst_name or (None if self.dst is None else str(self.dst))

    def absolute(self) -> Task:
        """The same task with absolute paths, reported under the given names."""
        return replace(
            self,
            src=Path(os.path.abspath(self.src)),
            dst=None if self.dst is None else Path(os.path.abspath(self.dst)),
            src_name=self.src_label,
            dst_name=self.dst_label or "",
        )


@dataclass
class Outcome:
    """What a task returns: its report, or its error."""

    kind: str
    src: str
    dst: str | None
    report: dict[str, Any] | None = None
    error: str | None = None
    internal: bool = False
    trace: str = ""
    before: Any = None  # QualitySummary
    after: Any = None
    cycles: int = 0
    notes: dict[str, str] = field(default_factory=dict)
    hist: dict[str, Any] | None = None
    seconds: float = 0.0  # the whole task, read to write

    @property
    def ok(self) -> bool:
        return self.error is None

    def json_line(self) -> dict[str, Any]:
        """The ``--json`` object of this input (see :mod:`odt_cli.schema`)."""
        from .report import error_dict

        if self.error is not None:
            return error_dict(self.kind, self.src, self.dst, self.error)
        assert self.report is not None
        return self.report


# What the display says when improve reruns with the dihedral range kept.
ANGLE_RERUN_NOTE = (
    "the run widened the input's dihedral range; running again with it kept "
    "(--free-angles skips this)"
)


class Tracker:
    """Times the stages of one task and reports them (and its cycles) to a sink.

    ``stages`` maps each group (``read``, ``cycles``, ``quality_phase``, ...) to
    its seconds; the engine's final-phase steps count as ``quality_phase``.
    """

    def __init__(self, sink: Sink | None, groups: tuple[str, ...] = ()) -> None:
        self.sink = sink
        self.start = time.perf_counter()
        self.stages: dict[str, float] = dict.fromkeys(groups, 0.0)
        self.group = ""
        self.since = 0.0
        self.total_cycles = 0

    def elapsed(self) -> float:
        return time.perf_counter() - self.start

    def stage(self, name: str, group: str = "", **info: Any) -> None:
        """Stage ``name`` starts (it counts under ``group``, by default itself)."""
        now = self._close()
        self.group = group or name
        self.stages.setdefault(self.group, 0.0)
        self._send(Event("stage", name, now, self.group, info))

    def engine_stage(self, name: str, seconds: float) -> None:
        """``improve(on_stage=...)``: "cycles", the final phase's steps, "checks"."""
        from .engine.improve import ANGLE_RERUN  # loaded: improve is running

        if name == ANGLE_RERUN:
            # the whole run again: its time counts as cycles; say why it runs
            self.stage(name, "cycles", announce=ANGLE_RERUN_NOTE)
            return
        group = name if name in ("cycles", "checks") else "quality_phase"
        self.stage(name, group)

    def cycle(self, record: Any) -> None:
        """``improve(on_cycle=...)``: one cycle's figures."""
        info = {
            k: getattr(record, k)
            for k in (
                "cycle", "moved", "illegal", "fallback", "kept", "guarded", "flips",
                "quality_flips", "optimized", "seconds", "rho_min", "rho_mean",
                "below", "threshold",
            )
        }  # fmt: skip
        info["total"] = self.total_cycles
        self._send(Event("cycle", "cycle", self.elapsed(), "cycles", info))

    def done(self) -> dict[str, float]:
        """Close the last stage; return (and report) the seconds per group."""
        now = self._close()
        self.group = ""
        stages = {k: round(v, 6) for k, v in self.stages.items()}
        self._send(Event("done", "", now, "", {"stages": stages}))
        return stages

    def _close(self) -> float:
        now = self.elapsed()
        if self.group:
            self.stages[self.group] += now - self.since
        self.since = now
        return now

    def _send(self, event: Event) -> None:
        if self.sink is not None:
            self.sink(event)


def _threads() -> int:
    from .engine import core

    return core.threads()


def perform(task: Task, sink: Sink | None = None) -> Outcome:
    """Run one task with its thread budget; errors propagate (see :func:`run_task`)."""
    from .engine import core

    if task.threads <= 0:
        return TASKS[task.kind](task, sink)
    core.set_threads(task.threads)
    try:
        return TASKS[task.kind](task, sink)
    finally:
        core.set_threads(None)


def run_task(task: Task, sink: Sink | None = None) -> Outcome:
    """Run one task; errors become part of the outcome, never exceptions.

    ``KeyboardInterrupt`` (and other ``BaseException``) propagates: an
    interrupted batch stops.
    """
    try:
        return perform(task, sink)
    except CoreMissingError as err:  # the install is broken: exit 1, one line
        return Outcome(
            task.kind,
            task.src_label,
            task.dst_label,
            error=one_line(err),
            internal=True,
        )
    except OdtError as err:
        return Outcome(
            task.kind, task.src_label, task.dst_label, error=relabel(task, err)
        )
    except Exception as err:  # a bug: report it for this input, go on with the rest
        if from_interrupt(err):
            raise KeyboardInterrupt from None
        return internal_outcome(task, err, traceback.format_exc())


def relabel(task: Task, err: BaseException) -> str:
    """The error's message, naming the files as the user did."""
    text = one_line(str(err))
    if task.dst_name and task.dst is not None:
        text = text.replace(str(task.dst), task.dst_name)
    if task.src_name:
        text = text.replace(str(task.src), task.src_name)
    return text


def internal_outcome(task: Task, err: BaseException, trace: str = "") -> Outcome:
    """The outcome of a task that hit a bug (or whose worker died)."""
    return Outcome(
        task.kind,
        task.src_label,
        task.dst_label,
        error=one_line(
            f"{task.src_label}: internal error ({type(err).__name__}: "
            f"{relabel(task, err)}); rerun with --debug for a traceback and "
            "report it"
        ),
        internal=True,
        trace=trace,
    )


def _read_input(task: Task, track: Tracker) -> tuple[Any, dict[str, Any] | None]:
    """Read a tet mesh, or read a surface and tetrahedralise it (by its suffix)."""
    from .errors import InvalidMeshError
    from .io import SURFACE_FORMATS, read_mesh, read_surface

    track.stage("read")
    if task.src.suffix.lower() not in SURFACE_FORMATS:
        return read_mesh(task.src, embedded=task.embedded), None
    import numpy as np

    from .engine.mesh import TetMesh
    from .tetwild import (
        DEFAULT_EDGE_FACTOR,
        prepare_surface,
        tetrahedralize_surface,
    )

    points, faces = read_surface(task.src)
    t0 = time.perf_counter()
    try:
        # checked (closed, manifold) before fTetWild starts, so that a bad
        # surface is one error line; the check counts as reading
        surface = prepare_surface(points, faces)
        diag = float(np.linalg.norm(np.ptp(surface.points, axis=0)))
        edge = task.edge_length or DEFAULT_EDGE_FACTOR * diag
        track.stage(
            "tetrahedralise",
            announce=f"tetrahedralising {len(surface.faces):,} triangles with "
            f"fTetWild (edge length {edge:.4g}); this may take a while, minutes "
            "for a large or finely detailed surface",
        )
        pts, tets = tetrahedralize_surface(
            surface,
            edge_length=task.edge_length,
            envelope=task.envelope,
            threads=task.threads,
        )
        mesh = TetMesh.from_arrays(pts, tets)
    except InvalidMeshError as err:
        raise InvalidMeshError(f"{task.src_label}: {err}") from None
    info = {
        **surface.as_dict(),
        "edge_length": float(edge),
        "seconds": time.perf_counter() - t0,
    }
    return mesh, info


def surface_note(surface: dict[str, Any]) -> str:
    """One line on what fTetWild was given and made."""
    repairs = [
        f"{surface[key]} {what}"
        for key, what in (
            ("welded", "vertices welded"),
            ("degenerate", "collapsed triangles dropped"),
            ("flipped", "triangles re-oriented"),
        )
        if surface[key]
    ]
    return (
        f"{surface['triangles']:,} triangles in {surface['shells']} closed shell(s)"
        + (f" ({', '.join(repairs)})" if repairs else "")
        + f", tetrahedralised by fTetWild in {surface['seconds']:.1f} s "
        f"(edge length {surface['edge_length']:.4g})"
    )


def _stats_file(task: Task, sink: Sink | None) -> Outcome:
    from .engine.quality import summarize
    from .io import read_mesh
    from .plot import plot_data
    from .report import stats_line

    track = Tracker(sink)
    track.stage("read")
    mesh = read_mesh(task.src)
    track.stage("measure")
    summary = summarize(mesh, threshold=task.threshold)
    track.done()
    return Outcome(
        task.kind,
        task.src_label,
        None,
        report=stats_line(summary, task.src_label),
        after=summary,
        hist=plot_data(mesh, label=Path(task.src_label).name)
        if task.histograms
        else None,
        seconds=track.elapsed(),
    )


def _improve_file(task: Task, sink: Sink | None) -> Outcome:
    from .engine.core import settle_allocator
    from .engine.improve import bad_tets
    from .engine.improve import improve as run_improve
    from .engine.quality import cell_quality_arrays, kept_measures
    from .errors import UsageError
    from .io import check_output, write_mesh
    from .paths import same_file
    from .plot import plot_data
    from .report import improve_dict

    assert task.dst is not None
    # refuse a bad output before any work, so nothing is read, run or written
    check_output(task.dst)
    if not task.overwrite and same_file(task.src, task.dst):
        raise UsageError(
            f"{task.dst}: is the input file; pass --overwrite to replace it"
        )
    settle_allocator()  # steadier peak memory (see core.settle_allocator)
    track = Tracker(sink, STAGES["improve"])
    mesh, surface = _read_input(task, track)
    size_field = _size_field(task, mesh)  # a size file counts as reading
    track.stage("setup")
    track.total_cycles = task.options.cycles
    result = run_improve(
        mesh,
        task.options,
        on_cycle=track.cycle,
        on_stage=track.engine_stage,
        size_field=size_field,
    )
    # the closing line counts the tets below the same --threshold as the table
    fixed = ~mesh.free_vertex_mask
    result = replace(result, bad=bad_tets(result.mesh, fixed, task.threshold))
    out = result.mesh
    track.stage("write")
    # the measures improve's checks took of its output, let go once read
    measures = kept_measures(out, release=True)
    cells = cell_quality_arrays(out.points, out.tets, measures=measures)
    del measures
    write_mesh(out, task.dst, extra_cell_data=cells)
    hist = plot_data(mesh, out) if task.histograms else None
    stages = track.done()
    report = improve_dict(
        result,
        task.src_label,
        str(task.dst_label),
        surface=surface,
        stages=stages,
        threads=_threads(),
    )
    notes = run_notes(result)
    if surface is not None:
        notes = {"surface": surface_note(surface), **notes}
    return Outcome(
        task.kind,
        task.src_label,
        task.dst_label,
        report=report,
        before=result.before,
        after=result.after,
        cycles=len(result.history),
        notes=notes,
        hist=hist,
        seconds=track.elapsed(),
    )


def _generate_file(task: Task, sink: Sink | None) -> Outcome:
    from .engine.quality import summarize
    from .errors import UsageError
    from .io import SURFACE_FORMATS, check_output, write_mesh
    from .plot import plot_data
    from .report import generate_dict

    assert task.dst is not None
    check_output(task.dst)
    if task.src.suffix.lower() not in SURFACE_FORMATS:
        known = ", ".join(sorted(SURFACE_FORMATS))
        raise UsageError(
            f"{task.src}: odt generate needs a triangle surface ({known}); "
            "for a tet mesh use odt improve"
        )
    track = Tracker(sink, STAGES["generate"])
    mesh, surface = _read_input(task, track)
    assert surface is not None
    track.stage("measure")
    summary = summarize(mesh, threshold=task.threshold)
    label = Path(str(task.dst_label)).name
    hist = plot_data(mesh, label=label) if task.histograms else None
    track.stage("write")
    write_mesh(mesh, task.dst)
    stages = track.done()
    report = generate_dict(
        surface,
        summary,
        task.src_label,
        str(task.dst_label),
        stages=stages,
        threads=_threads(),
    )
    return Outcome(
        task.kind,
        task.src_label,
        task.dst_label,
        report=report,
        after=summary,
        notes={"surface": surface_note(surface)},
        hist=hist,
        seconds=track.elapsed(),
    )


TASKS: dict[str, Callable[[Task, Sink | None], Outcome]] = {
    "stats": _stats_file,
    "improve": _improve_file,
    "generate": _generate_file,
}


def _size_field(task: Task, mesh: Any) -> Any:
    """The ``--sizing NAME|FILE`` field of ``mesh``, checked (None otherwise)."""
    from .engine.sizing import SIZING_CHOICES, check_sizes
    from .errors import UsageError
    from .io import read_size_field

    spec = task.sizing
    if spec in SIZING_CHOICES:
        return None
    if spec in mesh.point_data:
        return check_sizes(mesh.point_data[spec], mesh.n_points, repr(spec))
    if Path(spec).is_file():
        return check_sizes(read_size_field(spec), mesh.n_points, spec)
    names = ", ".join(sorted(mesh.point_data)) or "none"
    raise UsageError(
        f"--sizing {spec!r}: expected input, uniform, a point-data array of "
        f"{task.src_label} (it has: {names}) or an existing size file (.sol, .vtu)"
    )


def run_notes(result: Any) -> dict[str, str]:
    """The lines printed under the Table-1 table of one run."""
    notes = {"seconds": f"{result.seconds:.2f}", "stopped": result.stop_reason}
    if result.bad is not None and result.bad.count:
        b = result.bad
        notes[f"tets below {b.threshold:g}"] = (
            f"{b.count:,}, of which {b.locked:,} locked (all four vertices on the "
            f"boundary, an interface or an embedded surface; {b.locked_two_faces:,} "
            f"with two constrained faces) and {b.face_bound:,} on a constrained "
            f"face so poor that no apex over it reaches {b.threshold:g}"
        )
    notes.update(result.notes)  # "embedded": listed triangles hold the bad tets
    if result.rolled_back:
        notes["rolled back"] = "; ".join(result.rolled_back)
    if result.size is not None:  # last: printed under the other notes
        from .report import size_line

        notes["sizes"] = size_line(result.size)
    return notes
