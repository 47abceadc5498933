"""One input of a command: read (or tetrahedralise), improve, write, report.

A :class:`Task` carries everything a worker process needs (it is picklable);
:func:`run_task` runs it and never raises for a bad input or a bug: it returns an
:class:`Outcome` with the report or the error, so one bad file fails alone while
the others of a batch are written.
"""

from __future__ import annotations

import os
import traceback
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

from .console import one_line
from .errors import OdtError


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
    threads: int = 0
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

    @property
    def ok(self) -> bool:
        return self.error is None

    def json_line(self) -> dict[str, Any]:
        """The object ``--json`` writes for this input in a batch."""
        if self.error is not None:
            line: dict[str, Any] = {"schema": 1, "file": self.src}
            if self.dst is not None:
                line["output"] = self.dst
            line["error"] = self.error
            return line
        assert self.report is not None
        return {"file": self.src, **self.report}


def run_task(task: Task) -> Outcome:
    """Run one task; errors become part of the outcome, never exceptions."""
    try:
        return TASKS[task.kind](task, None)
    except OdtError as err:
        return Outcome(task.src_label, task.dst_label, error=relabel(task, err))
    except Exception as err:  # a bug: report it for this input, go on with the rest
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


def _read_input(task: Task) -> tuple[Any, dict[str, Any] | None]:
    """Read a tet mesh, or tetrahedralise a surface (by its suffix)."""
    from .errors import InvalidMeshError
    from .io import SURFACE_FORMATS, read_mesh, read_surface

    if task.src.suffix.lower() not in SURFACE_FORMATS:
        return read_mesh(task.src, embedded=task.embedded), None
    from .tetwild import generate

    points, faces = read_surface(task.src)
    try:
        result = generate(
            points,
            faces,
            edge_length=task.edge_length,
            envelope=task.envelope,
            threads=task.threads,
        )
    except InvalidMeshError as err:
        raise InvalidMeshError(f"{task.src_label}: {err}") from None
    surface = {
        **result.surface.as_dict(),
        "edge_length": result.edge_length,
        "seconds": result.seconds,
    }
    return result.mesh, surface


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


def _stats_file(task: Task, on_cycle: Any = None) -> Outcome:
    from .engine.quality import summarize
    from .io import read_mesh
    from .report import plot_data, stats_dict

    mesh = read_mesh(task.src)
    summary = summarize(mesh, threshold=task.threshold)
    return Outcome(
        task.src_label,
        None,
        report=stats_dict(summary, task.src_label),
        after=summary,
        hist=plot_data(mesh, label=Path(task.src_label).name)
        if task.histograms
        else None,
    )


def _improve_file(task: Task, on_cycle: Any = None) -> Outcome:
    from .engine.improve import improve as run_improve
    from .engine.quality import cell_quality_arrays
    from .errors import UsageError
    from .io import check_output, write_mesh
    from .paths import same_file
    from .report import improve_dict, plot_data

    assert task.dst is not None
    # refuse a bad output before any work, so nothing is read, run or written
    check_output(task.dst)
    if not task.overwrite and same_file(task.src, task.dst):
        raise UsageError(
            f"{task.dst}: is the input file; pass --overwrite to replace it"
        )
    mesh, surface = _read_input(task)
    size_field = _size_field(task, mesh)
    result = run_improve(mesh, task.options, on_cycle=on_cycle, size_field=size_field)
    out = result.mesh
    write_mesh(out, task.dst, extra_cell_data=cell_quality_arrays(out.points, out.tets))
    report = improve_dict(result, task.src_label, str(task.dst_label))
    notes = run_notes(result)
    if surface is not None:
        report["surface"] = surface
        notes = {"surface": surface_note(surface), **notes}
    hist = plot_data(mesh, out) if task.histograms else None
    return Outcome(
        task.src_label,
        task.dst_label,
        report=report,
        before=result.before,
        after=result.after,
        cycles=len(result.history),
        notes=notes,
        hist=hist,
    )


def _generate_file(task: Task, on_cycle: Any = None) -> Outcome:
    from .engine.quality import summarize
    from .errors import UsageError
    from .io import SURFACE_FORMATS, check_output, write_mesh
    from .report import generate_dict, plot_data

    assert task.dst is not None
    check_output(task.dst)
    if task.src.suffix.lower() not in SURFACE_FORMATS:
        known = ", ".join(sorted(SURFACE_FORMATS))
        raise UsageError(
            f"{task.src}: odt generate needs a triangle surface ({known}); "
            "for a tet mesh use odt improve"
        )
    mesh, surface = _read_input(task)
    assert surface is not None
    write_mesh(mesh, task.dst)
    summary = summarize(mesh, threshold=task.threshold)
    counts = {k: v for k, v in surface.items() if k not in ("edge_length", "seconds")}
    report = generate_dict(
        counts,
        summary,
        task.src_label,
        str(task.dst_label),
        edge_length=surface["edge_length"],
        seconds=surface["seconds"],
    )
    label = Path(str(task.dst_label)).name
    hist = plot_data(mesh, label=label) if task.histograms else None
    return Outcome(
        task.src_label,
        task.dst_label,
        report=report,
        after=summary,
        notes={"surface": surface_note(surface)},
        hist=hist,
    )


TASKS: dict[str, Callable[[Task, Any], Outcome]] = {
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
            f"{b.count}, of which {b.locked} locked (all four vertices on the "
            f"boundary, an interface or an embedded surface; {b.locked_two_faces} "
            f"with two constrained faces) and {b.face_bound} on a constrained "
            f"face so poor that no apex over it reaches {b.threshold:g}"
        )
    notes.update(result.notes)  # "embedded": listed triangles hold the bad tets
    if result.rolled_back:
        notes["rolled back"] = "; ".join(result.rolled_back)
    if getattr(result, "size", None) is not None:
        from .report import size_line

        notes["sizes"] = size_line(result.size)
    return notes
