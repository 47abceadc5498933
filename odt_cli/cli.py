"""The ``odt`` command line: a thin shell over the library.

Exit status: 0 success, 1 internal error, 2 usage or bad input (one ``Error:`` line,
nothing written), 3 quality under ``--fail-below``.  Human output goes to stderr;
stdout carries only the data asked for with ``--json`` or ``--csv``.

Batches (``--out-dir``) run each input as a task: in this process, in ``--jobs N``
local processes, or on a Dask cluster (``--scheduler``).  A task never raises: it
returns an :class:`_Outcome` with the report or the error, so one bad file fails
alone while the others are written.
"""

from __future__ import annotations

import enum
import json
import logging
import os
import sys
import traceback
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, NoReturn

import click

from . import __version__
from .errors import OdtError

ENV_PREFIX = "ODT"


class Exit(enum.IntEnum):
    """Documented exit statuses."""

    OK = 0
    INTERNAL = 1
    BAD_INPUT = 2
    BELOW_TARGET = 3


def _console() -> Any:
    from rich.console import Console

    return Console(stderr=True)


def _one_line(message: str) -> str:
    # messages are ours, but paths may contain newlines
    return " ".join(str(message).split())


def _error(message: str) -> None:
    from rich.markup import escape

    _console().print(
        f"[red]Error:[/red] {escape(_one_line(message))}",
        highlight=False,
        soft_wrap=True,
    )


def _note(message: str) -> None:
    from rich.markup import escape

    _console().print(escape(_one_line(message)), highlight=False, soft_wrap=True)


def _emit_json(obj: dict[str, Any]) -> None:
    click.echo(json.dumps(obj))


def _env(name: str) -> dict[str, Any]:
    """Read an option's default from ``ODT_<NAME>`` and say so in ``--help``."""
    return {"envvar": f"{ENV_PREFIX}_{name}", "show_envvar": True}


# Options whose value must come from the command line: an environment variable
# would silently change what the positional arguments mean or what is replaced.
NO_ENV: dict[str, Any] = {"allow_from_autoenv": False}


@click.group(
    context_settings={
        "help_option_names": ["-h", "--help"],
        "auto_envvar_prefix": ENV_PREFIX,
    }
)
@click.version_option(__version__, prog_name="odt")
@click.option(
    "--debug", is_flag=True, help="Show tracebacks of internal errors.", **_env("DEBUG")
)
@click.pass_context
def main(ctx: click.Context, debug: bool) -> None:
    """Improve tetrahedral meshes by ODT smoothing and re-triangulation.

    Defaults of most options come from environment variables (ODT_CYCLES,
    ODT_JOBS, ODT_THRESHOLD, ...; each option's help names its own).  Shell
    completion: eval "$(_ODT_COMPLETE=bash_source odt)" (zsh_source, fish_source).

    \b
    Examples:
      odt stats mesh.vtu
      odt stats a.msh b.mesh --json
      odt improve in.msh out.vtu --cycles 10
      odt improve part.stl part.vtu --edge-length 2
      odt improve *.msh --out-dir improved --jobs 4 --json - > runs.jsonl
      odt generate part.stl part.vtu --edge-length 2
    """
    ctx.ensure_object(dict)
    ctx.obj["debug"] = debug
    _configure_logging(debug)


class _StderrHandler(logging.Handler):
    """Log records as ``Warning: ...`` lines on the *current* ``sys.stderr``."""

    def emit(self, record: logging.LogRecord) -> None:
        label = "Warning" if record.levelno >= logging.WARNING else "Note"
        sys.stderr.write(f"{label}: {' '.join(record.getMessage().split())}\n")


def _configure_logging(debug: bool) -> None:
    """Engine warnings reach the user as one line each; meshio's notes with --debug."""
    log = logging.getLogger("odt_cli")
    if not any(isinstance(h, _StderrHandler) for h in log.handlers):
        log.addHandler(_StderrHandler())
    log.setLevel(logging.INFO if debug else logging.WARNING)
    log.propagate = False


# ------------------------------------------------------------------ options
def _batch_options(f: Callable[..., Any]) -> Callable[..., Any]:
    """``--out-dir``, ``--format``, ``--jobs`` and ``--scheduler``."""
    for decorator in reversed(
        [
            click.option(
                "--out-dir",
                type=click.Path(path_type=Path, file_okay=False),
                default=None,
                help="Batch: every positional argument is an input, each written to "
                "DIR/<input name>.<format> (DIR is created).",
                **NO_ENV,
            ),
            click.option(
                "--format",
                "out_format",
                default="vtu",
                show_default=True,
                metavar="SUFFIX",
                help="Output format of a batch, by suffix (vtu, msh, mesh, vtk, ...).",
                **_env("FORMAT"),
            ),
            click.option(
                "--jobs",
                "-j",
                type=click.IntRange(1),
                default=1,
                show_default=True,
                help="Inputs processed at once, each in its own process.",
                **_env("JOBS"),
            ),
            click.option(
                "--scheduler",
                metavar="ADDRESS",
                default=None,
                help="Run the inputs on the Dask cluster at ADDRESS (such as "
                "tcp://host:8786; needs odt[dask], and paths every worker can read "
                "and write) instead of local processes; --jobs is then ignored.",
                **_env("SCHEDULER"),
            ),
        ]
    ):
        f = decorator(f)
    return f


def _surface_options(f: Callable[..., Any]) -> Callable[..., Any]:
    """``--edge-length`` and ``--envelope`` for surface inputs."""
    f = click.option(
        "--envelope",
        type=click.FloatRange(0, 1, min_open=True, max_open=True),
        default=1e-3,
        show_default=True,
        help="Surfaces: how far the tet boundary may stray from the surface, "
        "relative to its bounding-box diagonal (fTetWild's epsilon).",
        **_env("ENVELOPE"),
    )(f)
    f = click.option(
        "--edge-length",
        type=click.FloatRange(0, min_open=True),
        default=None,
        metavar="L",
        help="Surfaces: target tet edge length in the surface's units "
        "[default: 1/20 of the bounding-box diagonal].",
        **_env("EDGE_LENGTH"),
    )(f)
    return f


# --------------------------------------------------------------------- tasks
@dataclass(frozen=True)
class _Task:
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
    histograms: bool = False
    # how to name src and dst in reports, when they were made absolute for
    # workers with another working directory (empty: as they are)
    src_name: str = ""
    dst_name: str = ""

    @property
    def src_label(self) -> str:
        return self.src_name or str(self.src)

    @property
    def dst_label(self) -> str | None:
        return self.dst_name or _str(self.dst)

    def absolute(self) -> _Task:
        """The same task with absolute paths, reported under the given names."""
        return replace(
            self,
            src=Path(os.path.abspath(self.src)),
            dst=None if self.dst is None else Path(os.path.abspath(self.dst)),
            src_name=self.src_label,
            dst_name=self.dst_label or "",
        )


@dataclass
class _Outcome:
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


def _run_task(task: _Task) -> _Outcome:
    """Run one task; errors become part of the outcome, never exceptions."""
    try:
        return _TASKS[task.kind](task, None)
    except OdtError as err:
        return _Outcome(task.src_label, task.dst_label, error=_relabel(task, err))
    except Exception as err:  # a bug: report it for this input, go on with the rest
        return _internal_outcome(task, err, traceback.format_exc())


def _relabel(task: _Task, err: BaseException) -> str:
    """The error's message, naming the files as the user did."""
    text = _one_line(str(err))
    if task.dst_name and task.dst is not None:
        text = text.replace(str(task.dst), task.dst_name)
    if task.src_name:
        text = text.replace(str(task.src), task.src_name)
    return text


def _internal_outcome(task: _Task, err: BaseException, trace: str = "") -> _Outcome:
    return _Outcome(
        task.src_label,
        task.dst_label,
        error=_one_line(
            f"{task.src_label}: internal error ({type(err).__name__}: "
            f"{_relabel(task, err)}); rerun with --debug for a traceback and "
            "report it"
        ),
        internal=True,
        trace=trace,
    )


def _str(path: Path | None) -> str | None:
    return None if path is None else str(path)


def _read_input(task: _Task) -> tuple[Any, dict[str, Any] | None]:
    """Read a tet mesh, or tetrahedralise a surface (by its suffix)."""
    from .errors import InvalidMeshError
    from .io import SURFACE_FORMATS, read_mesh, read_surface

    if task.src.suffix.lower() not in SURFACE_FORMATS:
        return read_mesh(task.src), None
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


def _surface_note(surface: dict[str, Any]) -> str:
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


def _stats_file(task: _Task, on_cycle: Any = None) -> _Outcome:
    from .engine.quality import summarize
    from .io import read_mesh
    from .report import stats_dict

    summary = summarize(read_mesh(task.src), threshold=task.threshold)
    return _Outcome(
        task.src_label,
        None,
        report=stats_dict(summary, task.src_label),
        after=summary,
    )


def _improve_file(task: _Task, on_cycle: Any = None) -> _Outcome:

    from .engine.improve import improve as run_improve
    from .engine.quality import cell_quality_arrays
    from .errors import UsageError
    from .io import check_output, write_mesh
    from .report import improve_dict, quality_histograms

    assert task.dst is not None
    # refuse a bad output before any work, so nothing is read, run or written
    check_output(task.dst)
    if not task.overwrite and _same_file(task.src, task.dst):
        raise UsageError(
            f"{task.dst}: is the input file; pass --overwrite to replace it"
        )
    mesh, surface = _read_input(task)
    result = run_improve(mesh, task.options, on_cycle=on_cycle)
    out = result.mesh
    write_mesh(out, task.dst, extra_cell_data=cell_quality_arrays(out.points, out.tets))
    report = improve_dict(result, task.src_label, str(task.dst_label))
    notes = _run_notes(result)
    if surface is not None:
        report["surface"] = surface
        notes = {"surface": _surface_note(surface), **notes}
    hist = None
    if task.histograms:
        hist = {
            "before": quality_histograms(mesh.points[mesh.tets]),
            "after": quality_histograms(out.points[out.tets]),
        }
    return _Outcome(
        task.src_label,
        task.dst_label,
        report=report,
        before=result.before,
        after=result.after,
        cycles=len(result.history),
        notes=notes,
        hist=hist,
    )


def _generate_file(task: _Task, on_cycle: Any = None) -> _Outcome:
    from .engine.quality import summarize
    from .errors import UsageError
    from .io import SURFACE_FORMATS, check_output, write_mesh
    from .report import generate_dict, quality_histograms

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
    hist = None
    if task.histograms:
        hist = {"before": quality_histograms(mesh.points[mesh.tets])}
    return _Outcome(
        task.src_label,
        task.dst_label,
        report=report,
        after=summary,
        notes={"surface": _surface_note(surface)},
        hist=hist,
    )


_TASKS: dict[str, Callable[[_Task, Any], _Outcome]] = {
    "stats": _stats_file,
    "improve": _improve_file,
    "generate": _generate_file,
}


# ----------------------------------------------------------------- executors
class _Runner:
    """Runs tasks here, in local processes, or on a Dask cluster.

    Created before any work so that a missing package or an unreachable
    scheduler is a usage error with nothing written.
    """

    def __init__(self, *, jobs: int, scheduler: str | None, debug: bool) -> None:
        from .errors import UsageError

        self.jobs, self.scheduler, self.debug = jobs, scheduler, debug
        self.client: Any = None
        if scheduler:
            try:
                from distributed import Client
            except ImportError:
                raise UsageError(
                    "--scheduler needs dask.distributed; install it with "
                    "pip install 'odt[dask]'"
                ) from None
            try:
                self.client = Client(scheduler, timeout=10, set_as_default=False)
            except (OSError, TimeoutError, ValueError) as err:
                raise UsageError(
                    f"cannot connect to the Dask scheduler at {scheduler} "
                    f"({type(err).__name__}: {err})"
                ) from None

    def run(self, tasks: Sequence[_Task]) -> Iterator[tuple[int, _Outcome]]:
        """Yield ``(index, outcome)`` for every task, as each finishes."""
        if self.client is not None:
            yield from self._dask(tasks)
        elif self.jobs > 1 and len(tasks) > 1:
            yield from self._processes(tasks, min(self.jobs, len(tasks)))
        else:
            for i, task in enumerate(tasks):
                yield i, _run_task(task)

    def close(self) -> None:
        if self.client is not None:
            self.client.close()
            self.client = None

    def _processes(
        self, tasks: Sequence[_Task], workers: int
    ) -> Iterator[tuple[int, _Outcome]]:
        import concurrent.futures as cf
        import multiprocessing

        # share the cores: fTetWild and the engine's compiled loops are threaded
        threads = max(1, (os.cpu_count() or 1) // workers)
        # spawn, not fork: a forked child of a process whose BLAS or numba
        # threads are running can deadlock
        pool = cf.ProcessPoolExecutor(
            max_workers=workers,
            mp_context=multiprocessing.get_context("spawn"),
            initializer=_init_worker,
            initargs=(threads, self.debug),
        )
        try:
            futures = {
                pool.submit(_run_task, replace(task, threads=threads)): i
                for i, task in enumerate(tasks)
            }
            for future in cf.as_completed(futures):
                i = futures[future]
                try:
                    outcome = future.result()
                except Exception as err:  # the worker died (memory, signal, ...)
                    outcome = _internal_outcome(tasks[i], err)
                yield i, outcome
        except BaseException:
            pool.shutdown(wait=False, cancel_futures=True)
            raise
        pool.shutdown()

    def _dask(self, tasks: Sequence[_Task]) -> Iterator[tuple[int, _Outcome]]:
        from distributed import as_completed

        # absolute paths: a worker has its own working directory (and, in
        # threads, must not depend on one; see tetwild._scratch_directory)
        futures = [
            self.client.submit(_run_task, task.absolute(), pure=False) for task in tasks
        ]
        index = {future.key: i for i, future in enumerate(futures)}
        try:
            # not the default client (set_as_default=False), so name its loop
            for future in as_completed(futures, loop=self.client.loop):
                i = index[future.key]
                try:
                    outcome = future.result()
                except Exception as err:  # the worker died or lost the task
                    outcome = _internal_outcome(tasks[i], err)
                yield i, outcome
        except BaseException:
            self.client.cancel(futures)
            raise


def _init_worker(threads: int, debug: bool) -> None:
    """Set up a local worker process: thread budget (before numba loads), logging."""
    os.environ.setdefault("NUMBA_NUM_THREADS", str(threads))
    os.environ.setdefault("OMP_NUM_THREADS", str(threads))
    _configure_logging(debug)


def _in_order(
    results: Iterator[tuple[int, _Outcome]], n: int
) -> Iterator[tuple[_Outcome, bool]]:
    """Yield ``(outcome, finished_now)`` for each finished task, then flush in order.

    Every outcome is yielded once with ``finished_now=True`` as soon as it arrives
    (for progress lines), and once more with ``False`` in input order, as soon as
    all earlier ones are in (for output that must follow the inputs' order).
    """
    done: list[_Outcome | None] = [None] * n
    next_i = 0
    for i, outcome in results:
        done[i] = outcome
        yield outcome, True
        while next_i < n and done[next_i] is not None:
            ready = done[next_i]
            assert ready is not None
            yield ready, False
            next_i += 1


# ---------------------------------------------------------------- arguments
def _pairs(
    paths: Sequence[Path], out_dir: Path | None, out_format: str, format_given: bool
) -> tuple[list[tuple[Path, Path]], bool]:
    """Map the positional arguments to (input, output) pairs; whether a batch.

    With ``--out-dir`` every path is an input; without it exactly two mean IN OUT.

    Raises
    ------
    UsageError
    """
    from .errors import UsageError
    from .io import FORMATS

    if out_dir is None:
        if len(paths) != 2:
            raise UsageError(
                f"expected IN OUT, or inputs with --out-dir DIR; got {len(paths)} "
                f"path{'s' if len(paths) != 1 else ''} and no --out-dir"
            )
        if format_given:
            raise UsageError(
                "--format applies to --out-dir batches; for IN OUT the suffix of "
                "OUT picks the format"
            )
        return [(paths[0], paths[1])], False
    suffix = "." + out_format.strip().lstrip(".").lower()
    if suffix not in FORMATS:
        known = ", ".join(s.lstrip(".") for s in sorted(FORMATS))
        raise UsageError(
            f"--format {out_format!r}: not a tetrahedral mesh format; use one of "
            f"{known}"
        )
    if out_dir.exists() and not out_dir.is_dir():
        raise UsageError(f"--out-dir {out_dir}: is a file, not a folder")
    pairs = [(src, out_dir / (src.stem + suffix)) for src in paths]
    seen: dict[str, Path] = {}
    for src, dst in pairs:
        key = os.path.normcase(os.path.abspath(dst))
        if key in seen:
            raise UsageError(
                f"{seen[key]} and {src} would both be written to {dst}; rename one "
                "or run them separately"
            )
        seen[key] = src
    return pairs, True


def _check_reports(
    reports: dict[str, str | None],
    pairs: Sequence[tuple[Path, Path]],
    out_dir: Path | None = None,
) -> None:
    """Check the report destinations (``--json`` etc.) before any work.

    A report may go into ``out_dir``, which is created later.

    Raises
    ------
    UsageError, MeshWriteError
    """
    from .errors import UsageError
    from .io import check_folder

    to_stdout = [flag for flag, value in reports.items() if value == "-"]
    if len(to_stdout) > 1:
        raise UsageError(
            f"{' and '.join(to_stdout)} cannot both write to stdout; give one a "
            "file path"
        )
    labels = {"--json": "JSON", "--csv": "CSV", "--plot": "plot"}
    for flag, value in reports.items():
        if not value or value == "-":
            continue
        path = Path(value)
        into_out_dir = out_dir is not None and os.path.abspath(
            path.parent
        ) == os.path.abspath(out_dir)
        if not into_out_dir:
            check_folder(path)
        for src, dst in pairs:
            for role, other in (("input", src), ("output", dst)):
                if _same_file(other, path):
                    raise UsageError(
                        f"{path}: is the {role} file; choose another path for the "
                        f"{labels.get(flag, flag)} report"
                    )


def _require_plotting() -> None:
    from .errors import UsageError

    try:
        import matplotlib  # noqa: F401
    except ImportError:
        raise UsageError(
            "--plot needs matplotlib; install it with pip install 'odt[plot]'"
        ) from None


def _write_plot(path: Path, outcomes: Sequence[_Outcome], title: str) -> None:
    from .report import add_histograms, histogram_png

    before = after = None
    for outcome in outcomes:
        if outcome.ok and outcome.hist is not None:
            before = add_histograms(before, outcome.hist["before"])
            if "after" in outcome.hist:
                after = add_histograms(after, outcome.hist["after"])
    if before is None:
        _note(f"{path}: not drawn, no input succeeded")
        return
    _write_bytes_atomic(path, histogram_png(before, after, title))


def _write_report(value: str | None, text: str) -> None:
    if value == "-":
        click.echo(text, nl=False)
    elif value:
        _write_text_atomic(Path(value), text)


def _exit_status(outcomes: Sequence[_Outcome]) -> Exit:
    if any(o.internal for o in outcomes):
        return Exit.INTERNAL
    if any(not o.ok for o in outcomes):
        return Exit.BAD_INPUT
    return Exit.OK


def _bad_input(err: OdtError) -> NoReturn:
    _error(str(err))
    sys.exit(Exit.BAD_INPUT)


def _debug(ctx: click.Context) -> bool:
    return bool(ctx.find_root().obj and ctx.find_root().obj.get("debug"))


# ------------------------------------------------------------------ commands
@main.command()
@click.argument("meshes", nargs=-1, required=True, type=click.Path(path_type=Path))
@click.option(
    "--json",
    "as_json",
    is_flag=True,
    help="One JSON object per file on stdout.",
    **NO_ENV,
)
@click.option(
    "--csv", "as_csv", is_flag=True, help="One CSV row per file on stdout.", **NO_ENV
)
@click.option(
    "--threshold",
    type=click.FloatRange(0, 1),
    default=0.01,
    show_default=True,
    help="Count tets with radius ratio below this.",
    **_env("THRESHOLD"),
)
@click.option(
    "--fail-below",
    type=click.FloatRange(0, 1),
    default=None,
    help="Exit with status 3 if some mesh's minimum radius ratio is lower.",
    **_env("FAIL_BELOW"),
)
@click.option(
    "--jobs",
    "-j",
    type=click.IntRange(1),
    default=1,
    show_default=True,
    help="Files read at once, each in its own process.",
    **_env("JOBS"),
)
@click.option(
    "--scheduler",
    metavar="ADDRESS",
    default=None,
    help="Measure the files on the Dask cluster at ADDRESS (needs odt[dask]).",
    **_env("SCHEDULER"),
)
@click.pass_context
def stats(
    ctx: click.Context,
    meshes: tuple[Path, ...],
    as_json: bool,
    as_csv: bool,
    threshold: float,
    fail_below: float | None,
    jobs: int,
    scheduler: str | None,
) -> None:
    """Print size and quality figures of each MESH.

    A table (and, for up to three files, a radius-ratio histogram) goes to
    stderr; --json writes one JSON object per file to stdout, in the order
    given ({"file": ..., "error": ...} for a file that cannot be read), --csv
    one row per file.  Exit status 2 if any file could not be read.

    \b
    Examples:
      odt stats mesh.vtu
      odt stats *.msh --json | jq .radius_ratio.min
      odt stats *.msh --csv --jobs 4 > quality.csv
    """
    from .errors import UsageError
    from .report import STATS_CSV_FIELDS, csv_text, render_stats, stats_csv_row

    try:
        if as_json and as_csv:
            raise UsageError("--json and --csv cannot both write to stdout")
        runner = _Runner(jobs=jobs, scheduler=scheduler, debug=_debug(ctx))
    except OdtError as err:
        _bad_input(err)
    tasks = [_Task("stats", path, threshold=threshold) for path in meshes]
    outcomes: list[_Outcome] = []
    csv_rows: list[dict[str, Any]] = []
    try:
        for outcome, now in _in_order(runner.run(tasks), len(tasks)):
            if now:
                if not outcome.ok:
                    _error(outcome.error or "")
                    if outcome.trace and _debug(ctx):
                        sys.stderr.write(outcome.trace)
                continue
            outcomes.append(outcome)
            if as_json:
                if outcome.ok:
                    assert outcome.report is not None
                    _emit_json(outcome.report)
                else:
                    _emit_json(
                        {"schema": 1, "file": outcome.src, "error": outcome.error}
                    )
            if as_csv:
                if outcome.ok:
                    assert outcome.report is not None
                    csv_rows.append(stats_csv_row(outcome.report))
                else:
                    csv_rows.append({"file": outcome.src, "error": outcome.error})
    finally:
        runner.close()
    if as_csv:
        click.echo(csv_text(STATS_CSV_FIELDS, csv_rows), nl=False)
    rows = [(o.src, o.after) for o in outcomes if o.ok]
    if rows and not (as_json or as_csv):
        render_stats(rows, _console(), histogram=len(rows) <= 3)
    status = _exit_status(outcomes)
    if status != Exit.OK:
        sys.exit(status)
    if fail_below is not None and any(s.radius_ratio_min < fail_below for _, s in rows):
        sys.exit(Exit.BELOW_TARGET)


@main.command()
@click.argument(
    "paths",
    nargs=-1,
    required=True,
    metavar="IN OUT | IN... --out-dir DIR",
    type=click.Path(path_type=Path),
)
@_batch_options
@_surface_options
@click.option(
    "--cycles",
    type=click.IntRange(0, 1000),
    default=10,
    show_default=True,
    help="Smoothing + re-triangulation cycles.",
    **_env("CYCLES"),
)
@click.option(
    "--tol",
    type=click.FloatRange(0),
    default=0.0,
    show_default=True,
    help="Stop early once a cycle moves nothing and the mean changes less.",
    **_env("TOL"),
)
@click.option(
    "--fallback",
    type=click.Choice(["chaos-bfgs", "reject"]),
    default="chaos-bfgs",
    show_default=True,
    help="Where formula (5) is illegal: the paper's constrained optimisation, "
    "or leave the vertex (the paper's simplest strategy).",
    **_env("FALLBACK"),
)
@click.option(
    "--mode",
    type=click.Choice(["sweep", "jacobi"]),
    default="sweep",
    show_default=True,
    help="Move vertices in colour sweeps or all at once.",
    **_env("MODE"),
)
@click.option(
    "--quality-phase/--no-quality-phase",
    default=True,
    show_default=True,
    help="Attack the worst tets with quality flips and optimisation "
    "(beyond the paper); --no-quality-phase runs the paper's method alone.",
    **_env("QUALITY_PHASE"),
)
@click.option(
    "--quality",
    type=click.Choice(["radius-ratio", "dihedral", "mean-ratio", "combined"]),
    default="radius-ratio",
    show_default=True,
    help="What the quality phase maximises (combined: the worse of the radius "
    "ratio and the dihedral-angle sine).",
    **_env("QUALITY"),
)
@click.option(
    "--boundary",
    type=click.Choice(["fixed", "slide"]),
    default="fixed",
    show_default=True,
    help="slide: the quality phase may move boundary vertices within flat facets "
    "and along straight feature edges (the geometry and the boundary faces stay).",
    **_env("BOUNDARY"),
)
@click.option(
    "--slide-tolerance",
    type=click.FloatRange(min=0.0),
    default=0.0,
    show_default=True,
    metavar="DIST",
    help="With --boundary slide: vertices of curved parts of the boundary may move "
    "too, in their tangent plane and at most DIST (mesh units), so the boundary "
    "moves by at most DIST (Hausdorff distance); its faces stay.",
    **_env("SLIDE_TOLERANCE"),
)
@click.option(
    "--seed",
    type=int,
    default=0,
    show_default=True,
    help="Seed of the chaos search (results are deterministic per seed).",
    **_env("SEED"),
)
@click.option(
    "--threshold",
    type=click.FloatRange(0, 1),
    default=0.01,
    show_default=True,
    help="Report tets with radius ratio below this.",
    **_env("THRESHOLD"),
)
@click.option(
    "--json",
    "json_path",
    type=str,
    default=None,
    metavar="PATH|-",
    help="Write the run report as JSON to PATH ('-' for stdout); a batch writes "
    "one object per input per line.",
    **NO_ENV,
)
@click.option(
    "--csv",
    "csv_path",
    type=str,
    default=None,
    metavar="PATH|-",
    help="Write the Table-1 rows (initial, after N cycles) of every input as CSV "
    "to PATH ('-' for stdout).",
    **NO_ENV,
)
@click.option(
    "--plot",
    "plot_path",
    type=click.Path(path_type=Path, dir_okay=False),
    default=None,
    metavar="FILE.png",
    help="Draw the radius-ratio and dihedral histograms before and after (a "
    "batch pools its inputs); needs odt[plot].",
    **NO_ENV,
)
@click.option(
    "--quiet",
    "-q",
    is_flag=True,
    help="No progress bar and no table.",
    **_env("QUIET"),
)
@click.option(
    "--overwrite",
    is_flag=True,
    help="Allow an output to be its input file itself.",
    **NO_ENV,
)
@click.option(
    "--fail-below",
    type=click.FloatRange(0, 1),
    default=None,
    help="Exit with status 3 if the result's minimum radius ratio is lower.",
    **_env("FAIL_BELOW"),
)
@click.pass_context
def improve(
    ctx: click.Context,
    paths: tuple[Path, ...],
    out_dir: Path | None,
    out_format: str,
    jobs: int,
    scheduler: str | None,
    edge_length: float | None,
    envelope: float,
    cycles: int,
    tol: float,
    fallback: str,
    mode: str,
    quality_phase: bool,
    quality: str,
    boundary: str,
    slide_tolerance: float,
    seed: int,
    threshold: float,
    json_path: str | None,
    csv_path: str | None,
    plot_path: Path | None,
    quiet: bool,
    overwrite: bool,
    fail_below: float | None,
) -> None:
    """Improve the tet mesh IN and write it to OUT (format from OUT's suffix).

    Each cycle moves every free interior vertex to its ODT position (the paper's
    formula 5; the constrained model of eqs. 8-11 where that would invert a tet)
    and then flips the mesh back toward Delaunay without touching the boundary,
    material interfaces or embedded surfaces.  OUT gets every cell array of IN
    plus per-tet radius_ratio and min_dihedral (degrees).

    IN may be a closed triangle surface (.stl, .obj, .off, .ply): it is
    tetrahedralised by fTetWild first (see odt generate).  With --out-dir DIR
    every argument is an input, written to DIR/<name>.<format>; a file that
    fails is reported and the others are still written; the exit status is
    then that of the worst failure.

    \b
    Examples:
      odt improve in.msh out.vtu
      odt improve in.mesh out.mesh --cycles 20 --json report.json
      odt improve in.vtu out.vtu --fallback reject --json - | jq .output
      odt improve part.stl part.vtu --edge-length 2 --plot part.png
      odt improve a.msh b.msh c.msh --out-dir better --jobs 3 --json -
      odt improve *.msh --out-dir better --scheduler tcp://head:8786 --csv runs.csv
    """
    from .engine.improve import ImproveOptions
    from .errors import UsageError

    format_given = ctx.get_parameter_source("out_format") not in (
        click.core.ParameterSource.DEFAULT,
        click.core.ParameterSource.ENVIRONMENT,
        None,
    )
    reports = {"--json": json_path, "--csv": csv_path}
    try:
        pairs, batch = _pairs(paths, out_dir, out_format, format_given)
        _check_reports(
            {**reports, "--plot": str(plot_path) if plot_path else None},
            pairs,
            out_dir,
        )
        if plot_path is not None:
            _require_plotting()
        if slide_tolerance > 0 and boundary != "slide":
            raise UsageError("--slide-tolerance needs --boundary slide")
        options = ImproveOptions(
            cycles=cycles,
            tol=tol,
            fallback=fallback,
            mode=mode,
            quality_phase=quality_phase,
            quality=quality,
            boundary=boundary,
            slide_tolerance=slide_tolerance,
            seed=seed,
            threshold=threshold,
        )
        runner = (
            _Runner(jobs=jobs, scheduler=scheduler, debug=_debug(ctx))
            if batch
            else None
        )
        if batch and out_dir is not None:
            _make_folder(out_dir)
    except OdtError as err:
        _bad_input(err)
    tasks = [
        _Task(
            "improve",
            src,
            dst,
            options=options,
            threshold=threshold,
            edge_length=edge_length,
            envelope=envelope,
            overwrite=overwrite,
            histograms=plot_path is not None,
        )
        for src, dst in pairs
    ]
    if runner is None:
        outcome = _single(tasks[0], quiet=quiet, cycles=cycles)
        _finish_single(
            outcome, json_path, csv_path, plot_path, quiet=quiet, kind="improve"
        )
        if fail_below is not None and outcome.after.radius_ratio_min < fail_below:
            sys.exit(Exit.BELOW_TARGET)
        return
    outcomes = _run_batch(
        ctx, runner, tasks, json_path, csv_path, plot_path, quiet=quiet
    )
    status = _exit_status(outcomes)
    if status != Exit.OK:
        sys.exit(status)
    if fail_below is not None and any(
        o.after.radius_ratio_min < fail_below for o in outcomes
    ):
        sys.exit(Exit.BELOW_TARGET)


@main.command()
@click.argument(
    "paths",
    nargs=-1,
    required=True,
    metavar="SURFACE OUT | SURFACE... --out-dir DIR",
    type=click.Path(path_type=Path),
)
@_batch_options
@_surface_options
@click.option(
    "--threshold",
    type=click.FloatRange(0, 1),
    default=0.01,
    show_default=True,
    help="Report tets with radius ratio below this.",
    **_env("THRESHOLD"),
)
@click.option(
    "--json",
    "json_path",
    type=str,
    default=None,
    metavar="PATH|-",
    help="Write the report as JSON to PATH ('-' for stdout); a batch writes one "
    "object per input per line.",
    **NO_ENV,
)
@click.option(
    "--plot",
    "plot_path",
    type=click.Path(path_type=Path, dir_okay=False),
    default=None,
    metavar="FILE.png",
    help="Draw the radius-ratio and dihedral histograms of the tets; needs odt[plot].",
    **NO_ENV,
)
@click.option("--quiet", "-q", is_flag=True, help="No table.", **_env("QUIET"))
@click.pass_context
def generate(
    ctx: click.Context,
    paths: tuple[Path, ...],
    out_dir: Path | None,
    out_format: str,
    jobs: int,
    scheduler: str | None,
    edge_length: float | None,
    envelope: float,
    threshold: float,
    json_path: str | None,
    plot_path: Path | None,
    quiet: bool,
) -> None:
    """Tetrahedralise the closed triangle SURFACE and write the tets to OUT.

    SURFACE is STL, OBJ, OFF or PLY; duplicate vertices (as STL stores them)
    are welded and the orientation normalised.  It must be closed and manifold:
    every edge shared by exactly two triangles (an open or non-manifold surface
    is refused, saying how many edges are wrong).  fTetWild (through pytetwild)
    meshes the inside; the tets' boundary follows the surface to within
    --envelope.  OUT is any volume format (.vtu, .msh, .mesh, ...).

    \b
    Examples:
      odt generate part.stl part.vtu
      odt generate part.stl part.msh --edge-length 0.5 --json -
      odt generate *.stl --out-dir volumes --jobs 2
    """
    format_given = ctx.get_parameter_source("out_format") not in (
        click.core.ParameterSource.DEFAULT,
        click.core.ParameterSource.ENVIRONMENT,
        None,
    )
    try:
        pairs, batch = _pairs(paths, out_dir, out_format, format_given)
        _check_reports(
            {"--json": json_path, "--plot": str(plot_path) if plot_path else None},
            pairs,
            out_dir,
        )
        if plot_path is not None:
            _require_plotting()
        runner = (
            _Runner(jobs=jobs, scheduler=scheduler, debug=_debug(ctx))
            if batch
            else None
        )
        if batch and out_dir is not None:
            _make_folder(out_dir)
    except OdtError as err:
        _bad_input(err)
    tasks = [
        _Task(
            "generate",
            src,
            dst,
            threshold=threshold,
            edge_length=edge_length,
            envelope=envelope,
            histograms=plot_path is not None,
        )
        for src, dst in pairs
    ]
    if runner is None:
        outcome = _single(tasks[0], quiet=True, cycles=0)
        _finish_single(
            outcome, json_path, None, plot_path, quiet=quiet, kind="generate"
        )
        return
    outcomes = _run_batch(ctx, runner, tasks, json_path, None, plot_path, quiet=quiet)
    status = _exit_status(outcomes)
    if status != Exit.OK:
        sys.exit(status)


# ------------------------------------------------------------ run and report
def _make_folder(folder: Path) -> None:
    from .errors import MeshWriteError

    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        raise MeshWriteError(
            f"--out-dir {folder}: cannot create it ({err.strerror or err})"
        ) from None


def _kernels_cached() -> bool:
    """Whether numba's cache holds the ODT sweep kernel (false on a first run, or
    after an upgrade: every kernel then compiles, about a minute in all)."""
    from .engine.odt import _sweep_kernel

    cache: Any = getattr(_sweep_kernel, "_cache", None)  # numba's FunctionCache
    try:
        return Path(cache._cache_file._index_path).exists()
    except AttributeError:  # another numba's layout: no note rather than a crash
        return True


def _compile_note(console: Any, quiet: bool) -> None:
    if not quiet and not _kernels_cached():
        console.print(
            "first run: compiling the engine's kernels (about a minute, once; "
            "later runs load them from numba's cache)",
            style="dim",
        )


def _single(task: _Task, *, quiet: bool, cycles: int) -> _Outcome:
    """Run one IN OUT task here: bad input exits 2, a bug propagates to ``run``."""
    console = _console()
    show = not quiet and console.is_terminal
    if task.kind == "improve":
        _compile_note(console, quiet)
    try:
        with _progress(console, cycles, show) as advance:
            return _TASKS[task.kind](task, advance)
    except OdtError as err:
        _bad_input(err)
        raise  # unreachable: _bad_input exits


def _finish_single(
    outcome: _Outcome,
    json_path: str | None,
    csv_path: str | None,
    plot_path: Path | None,
    *,
    quiet: bool,
    kind: str,
) -> None:
    from .report import (
        IMPROVE_CSV_FIELDS,
        csv_text,
        improve_csv_rows,
        render_improve,
        render_stats,
    )

    report = outcome.report
    assert report is not None
    try:
        if json_path == "-":
            _emit_json(report)
        elif json_path:
            _write_text_atomic(Path(json_path), json.dumps(report, indent=2) + "\n")
        if csv_path:
            _write_report(
                csv_path, csv_text(IMPROVE_CSV_FIELDS, improve_csv_rows(report))
            )
        if plot_path is not None:
            what = f"after {outcome.cycles} cycles" if kind == "improve" else "fTetWild"
            _write_plot(plot_path, [outcome], f"{Path(outcome.src).name}: {what}")
    except OdtError as err:
        _bad_input(err)
    if quiet:
        return
    console = _console()
    if kind == "improve":
        render_improve(
            outcome.before, outcome.after, outcome.cycles, console, extra=outcome.notes
        )
    else:
        render_stats([(str(outcome.dst), outcome.after)], console, histogram=True)
        for key, value in outcome.notes.items():
            _note(f"{key}: {value}")


def _run_batch(
    ctx: click.Context,
    runner: _Runner,
    tasks: Sequence[_Task],
    json_path: str | None,
    csv_path: str | None,
    plot_path: Path | None,
    *,
    quiet: bool,
) -> list[_Outcome]:
    """Run a batch; stream JSON lines in input order; write the reports; summarise."""
    from .report import (
        IMPROVE_CSV_FIELDS,
        csv_text,
        improve_csv_rows,
        render_batch,
    )

    outcomes: list[_Outcome] = []
    lines: list[str] = []
    csv_rows: list[dict[str, Any]] = []
    n, finished = len(tasks), 0
    if tasks and tasks[0].kind == "improve":
        _compile_note(_console(), quiet)
    try:
        for outcome, now in _in_order(runner.run(tasks), n):
            if now:
                finished += 1
                if not outcome.ok:
                    _error(outcome.error or "")
                    if outcome.trace and _debug(ctx):
                        sys.stderr.write(outcome.trace)
                elif not quiet:
                    _note(f"[{finished}/{n}] {outcome.src} -> {outcome.dst}")
                continue
            outcomes.append(outcome)
            line = json.dumps(outcome.json_line())
            if json_path == "-":
                click.echo(line)
            else:
                lines.append(line)
            if outcome.ok and outcome.report and "cycles" in outcome.report:
                csv_rows.extend(improve_csv_rows(outcome.report))
            elif not outcome.ok:
                csv_rows.append(
                    {"file": outcome.src, "output": outcome.dst, "error": outcome.error}
                )
    finally:
        runner.close()
    try:
        if json_path and json_path != "-":
            _write_text_atomic(Path(json_path), "".join(x + "\n" for x in lines))
        if csv_path:
            _write_report(csv_path, csv_text(IMPROVE_CSV_FIELDS, csv_rows))
        if plot_path is not None:
            done = sum(o.ok for o in outcomes)
            _write_plot(plot_path, outcomes, f"{done} meshes, pooled")
    except OdtError as err:
        _error(str(err))
        sys.exit(Exit.BAD_INPUT)
    if not quiet:
        render_batch([_batch_row(o) for o in outcomes], _console())
    return outcomes


def _batch_row(outcome: _Outcome) -> dict[str, Any]:
    row: dict[str, Any] = {
        "file": outcome.src,
        "output": outcome.dst or "",
        "error": outcome.error,
    }
    if outcome.ok and outcome.after is not None:
        a, b = outcome.after, outcome.before
        row["tets"] = f"{a.tets:,}"
        row["min_out"] = f"{a.radius_ratio_min:.3g}"
        row["mean_out"] = f"{a.radius_ratio_mean:.3f}"
        if b is not None:
            row["min_in"] = f"{b.radius_ratio_min:.3g}"
            row["mean_in"] = f"{b.radius_ratio_mean:.3f}"
        seconds = (outcome.report or {}).get("seconds")
        if isinstance(seconds, float):
            row["seconds"] = f"{seconds:.1f}"
    return row


def _run_notes(result: Any) -> dict[str, str]:
    notes = {"seconds": f"{result.seconds:.2f}", "stopped": result.stop_reason}
    if result.bad is not None and result.bad.count:
        b = result.bad
        notes[f"tets below {b.threshold:g}"] = (
            f"{b.count}, of which {b.locked} locked (all four vertices on the "
            f"boundary, an interface or an embedded surface; {b.locked_two_faces} "
            f"with two constrained faces) and {b.face_bound} on a constrained "
            f"face so poor that no apex over it reaches {b.threshold:g}"
        )
    if result.rolled_back:
        notes["rolled back"] = "; ".join(result.rolled_back)
    return notes


def _same_file(a: Path, b: Path) -> bool:
    """Whether ``a`` and ``b`` name one file (same path, symlink or hard link)."""
    try:
        if os.path.realpath(a) == os.path.realpath(b):
            return True
        return b.exists() and a.exists() and a.samefile(b)
    except OSError:
        return False


def _write_text_atomic(path: Path, text: str) -> None:
    _write_bytes_atomic(path, text.encode())


def _write_bytes_atomic(path: Path, data: bytes) -> None:
    import contextlib
    import stat
    import tempfile

    from .errors import MeshWriteError

    folder = path.parent if str(path.parent) else Path(".")
    tmp = None
    try:
        mode = stat.S_IMODE(os.stat(path).st_mode)  # a replaced file keeps its mode
    except OSError:
        umask = os.umask(0)
        os.umask(umask)
        mode = 0o666 & ~umask  # what open() would have made
    try:
        fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", dir=folder)
        with os.fdopen(fd, "wb") as fh:
            fh.write(data)
        os.chmod(tmp, mode)
        os.replace(tmp, path)
    except BaseException as err:
        if tmp is not None:
            with contextlib.suppress(OSError):
                os.unlink(tmp)
        if isinstance(err, OSError):
            raise MeshWriteError(
                f"{path}: cannot write ({err.strerror or err})"
            ) from None
        raise


class _progress:
    """A rich progress bar over cycles on a terminal; a no-op otherwise."""

    def __init__(self, console: Any, total: int, show: bool) -> None:
        self.console, self.total, self.show = console, total, show
        self.bar: Any = None

    def __enter__(self) -> Any:
        if not self.show:
            return None
        from rich.progress import Progress

        self.bar = Progress(console=self.console, transient=True)
        self.bar.start()
        task = self.bar.add_task("improving", total=self.total)

        def advance(record: Any) -> None:
            self.bar.update(
                task,
                advance=1,
                description=f"cycle {record.cycle}: min {record.rho_min:.3f} "
                f"mean {record.rho_mean:.3f}",
            )

        return advance

    def __exit__(self, *exc: object) -> None:
        if self.bar is not None:
            self.bar.stop()


def run() -> None:
    """Console-script entry point: ``main`` with internal errors turned into exit 1."""
    debug = "--debug" in sys.argv[1:] or os.environ.get(
        f"{ENV_PREFIX}_DEBUG", ""
    ).lower() in ("1", "true", "yes", "on")
    try:
        main(standalone_mode=False)
    except click.exceptions.Abort:
        _error("interrupted")
        sys.exit(130)
    except click.ClickException as err:
        err.show()
        sys.exit(err.exit_code)
    except OdtError as err:
        _error(str(err))
        sys.exit(Exit.BAD_INPUT)
    except SystemExit:
        raise
    except KeyboardInterrupt:
        _error("interrupted")
        sys.exit(130)
    except BaseException as err:  # anything unexpected is our bug, not the user's
        if debug:
            traceback.print_exc()
        _error(
            f"internal error ({type(err).__name__}: {err}); "
            "rerun with --debug for a traceback and report it"
        )
        sys.exit(Exit.INTERNAL)
