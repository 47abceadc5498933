"""The ``odt`` command line: a thin shell over the library.

Exit status: 0 success, 1 internal error, 2 usage or bad input (one ``Error:`` line,
nothing written), 3 quality under ``--fail-below``.  Human output goes to stderr;
stdout carries only the data asked for with ``--json`` or ``--csv``.

The commands are here; the options they share are in :mod:`options`, what one
input does in :mod:`tasks`, how inputs run and are reported in :mod:`batch`, and
the display in :mod:`progress`.  Batches (``--out-dir``) run each input as a
task: in this process, in ``--jobs N`` local processes, or on a Dask cluster
(``--scheduler``).
"""

from __future__ import annotations

import os
import sys
import traceback
from pathlib import Path
from typing import TYPE_CHECKING

import click

from . import options as opt
from .console import Exit, bad_input, configure_logging, error, from_interrupt
from .errors import CoreMissingError, OdtError

if TYPE_CHECKING:
    from .batch import Reports, Runner
    from .tasks import Task


def _print_version(ctx: click.Context, value: bool) -> None:
    # the version comes from importlib.metadata (~0.1 s): only when asked
    if not value or ctx.resilient_parsing:
        return
    from . import _version

    click.echo(f"odt, version {_version()}")
    ctx.exit()


class Interrupted(BaseException):
    """Ctrl-C inside a command, on its way to :func:`run` (which exits 130).

    Not a ``KeyboardInterrupt``, which click would meet first and answer with a
    blank line and "Aborted!".
    """


class _Group(click.Group):
    def invoke(self, ctx: click.Context) -> object:
        try:
            return super().invoke(ctx)
        except KeyboardInterrupt:
            raise Interrupted from None
        except Exception as err:
            if from_interrupt(err):
                raise Interrupted from None
            raise


@click.group(
    cls=_Group,
    context_settings={
        "help_option_names": ["-h", "--help"],
        "auto_envvar_prefix": opt.ENV_PREFIX,
    },
)
@click.option(
    "--version",
    is_flag=True,
    expose_value=False,
    is_eager=True,
    callback=lambda ctx, _param, value: _print_version(ctx, value),
    help="Show the version and exit.",
    **opt.NO_ENV,  # else ODT_VERSION=1 would print it instead of any command
)
@click.option(
    "--debug",
    is_flag=True,
    help="Show tracebacks of internal errors.",
    **opt.env("DEBUG"),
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
    configure_logging(debug)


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
    **opt.NO_ENV,
)
@click.option(
    "--csv",
    "as_csv",
    is_flag=True,
    help="One CSV row per file on stdout.",
    **opt.NO_ENV,
)
@opt.plot(
    "Draw the radius-ratio and dihedral histograms (pooled over the files) and, "
    "for one file, a mid-plane cut coloured by radius ratio; needs odt[plot]."
)
@opt.threshold("Count tets with radius ratio below this.")
@opt.fail_below(
    "Exit with status 3 if some mesh's minimum radius ratio is lower (one line "
    "each names the mesh, its value and the threshold)."
)
@opt.jobs("Files read at once, each in its own process.")
@opt.scheduler("Measure the files on the Dask cluster at ADDRESS (needs odt[dask]).")
@opt.verbosity("No table (errors and --fail-below lines only).")
@click.pass_context
def stats(
    ctx: click.Context,
    meshes: tuple[Path, ...],
    as_json: bool,
    as_csv: bool,
    plot_path: Path | None,
    threshold: float,
    fail_below: float | None,
    jobs: int,
    scheduler: str | None,
    verbose: bool,
    quiet: bool,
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
    from .batch import Reports, Runner
    from .errors import UsageError
    from .tasks import Task

    reports = Reports(
        json="-" if as_json else None, csv="-" if as_csv else None, plot=plot_path
    )
    try:
        verbosity = opt.level(ctx, verbose, quiet)
        if as_json and as_csv:
            raise UsageError("--json and --csv cannot both write to stdout")
        if plot_path is not None:
            from .batch import require_plotting
            from .paths import check_reports

            check_reports({"--plot": str(plot_path)}, [(m, m) for m in meshes])
            require_plotting(plot_path)
        runner = Runner(jobs=jobs, scheduler=scheduler, debug=_debug(ctx))
    except OdtError as err:
        bad_input(err)
    tasks = [
        Task("stats", path, threshold=threshold, histograms=plot_path is not None)
        for path in meshes
    ]
    _run_batch(ctx, runner, tasks, reports, verbosity, fail_below)


@main.command()
@click.argument(
    "paths",
    nargs=-1,
    required=True,
    metavar="IN OUT | IN... --out-dir DIR",
    type=click.Path(path_type=Path),
)
@opt.batch()
@opt.threads()
@opt.surface()
@opt.improve_settings()
@opt.threshold("Report tets with radius ratio below this.")
@opt.json_report(
    "Write the run report as JSON to PATH ('-' for stdout); a batch writes "
    "one object per input per line."
)
@click.option(
    "--csv",
    "csv_path",
    type=str,
    default=None,
    metavar="PATH|-",
    help="Write the Table-1 rows (initial, after N cycles) of every input as CSV "
    "to PATH ('-' for stdout).",
    **opt.NO_ENV,
)
@opt.plot(
    "Draw the radius-ratio and dihedral histograms before and after (a batch "
    "pools its inputs) and, for one input, a mid-plane cut coloured by radius "
    "ratio, before and after, as an image in the format FILE's suffix names "
    "(png, jpg, pdf, svg, ...); needs matplotlib."
)
@click.option(
    "--embedded",
    type=click.Choice(["keep", "ignore"]),
    default="keep",
    show_default=True,
    help="Triangles the file lists inside the volume: fixed faces (keep), or "
    "nothing (ignore: only the boundary and material interfaces stay fixed, "
    "and those triangles are left out of OUT).",
    **opt.NO_ENV,
)
@opt.verbosity("No progress and no table (errors and --fail-below lines only).")
@click.option(
    "--overwrite",
    is_flag=True,
    help="Allow an output to be its input file itself.",
    **opt.NO_ENV,
)
@opt.fail_below(
    "Exit with status 3 if the result's minimum radius ratio is lower (one line "
    "names the output, its value and the threshold)."
)
@click.pass_context
def improve(
    ctx: click.Context,
    paths: tuple[Path, ...],
    out_dir: Path | None,
    out_format: str,
    jobs: int,
    scheduler: str | None,
    threads: int | None,
    edge_length: float | None,
    envelope: float,
    cycles: int,
    tol: float,
    fallback: str,
    mode: str,
    sizing: str,
    quality_phase: bool,
    quality: str,
    keep_angles: bool,
    boundary: str,
    slide_tolerance: float,
    seed: int,
    threshold: float,
    json_path: str | None,
    csv_path: str | None,
    plot_path: Path | None,
    embedded: str,
    verbose: bool,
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
    from .batch import Reports
    from .engine.improve import ImproveOptions
    from .errors import UsageError
    from .tasks import Task

    reports = Reports(json=json_path, csv=csv_path, plot=plot_path)
    try:
        verbosity = opt.level(ctx, verbose, quiet)
        pairs, batch = _prepare(ctx, paths, out_dir, out_format, reports)
        if slide_tolerance > 0 and boundary != "slide":
            raise UsageError("--slide-tolerance needs --boundary slide")
        options = ImproveOptions(
            cycles=cycles,
            tol=tol,
            fallback=fallback,
            mode=mode,
            sizing=sizing if sizing in ("input", "uniform") else "input",
            quality_phase=quality_phase,
            quality=quality,
            keep_angles=keep_angles,
            boundary=boundary,
            slide_tolerance=slide_tolerance,
            seed=seed,
            threshold=threshold,
        )
    except OdtError as err:
        bad_input(err)
    tasks = [
        Task(
            "improve",
            src,
            dst,
            options=options,
            threshold=threshold,
            edge_length=edge_length,
            envelope=envelope,
            threads=threads or 0,
            overwrite=overwrite,
            histograms=plot_path is not None,
            embedded=embedded,
            sizing=sizing,
        )
        for src, dst in pairs
    ]
    _run(ctx, tasks, batch, out_dir, jobs, scheduler, reports, verbosity, fail_below)


@main.command()
@click.argument(
    "paths",
    nargs=-1,
    required=True,
    metavar="SURFACE OUT | SURFACE... --out-dir DIR",
    type=click.Path(path_type=Path),
)
@opt.batch()
@opt.threads()
@opt.surface()
@opt.threshold("Report tets with radius ratio below this.")
@opt.json_report(
    "Write the report as JSON to PATH ('-' for stdout); a batch writes one "
    "object per input per line."
)
@opt.plot(
    "Draw the radius-ratio and dihedral histograms of the tets and, for one "
    "surface, a mid-plane cut coloured by radius ratio, as an image in the format "
    "FILE's suffix names (png, jpg, pdf, svg, ...); needs matplotlib."
)
@opt.verbosity("No progress and no table (errors only).")
@click.pass_context
def generate(
    ctx: click.Context,
    paths: tuple[Path, ...],
    out_dir: Path | None,
    out_format: str,
    jobs: int,
    scheduler: str | None,
    threads: int | None,
    edge_length: float | None,
    envelope: float,
    threshold: float,
    json_path: str | None,
    plot_path: Path | None,
    verbose: bool,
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
    from .batch import Reports
    from .tasks import Task

    reports = Reports(json=json_path, plot=plot_path)
    try:
        verbosity = opt.level(ctx, verbose, quiet)
        pairs, batch = _prepare(ctx, paths, out_dir, out_format, reports)
    except OdtError as err:
        bad_input(err)
    tasks = [
        Task(
            "generate",
            src,
            dst,
            threshold=threshold,
            edge_length=edge_length,
            envelope=envelope,
            threads=threads or 0,
            histograms=plot_path is not None,
        )
        for src, dst in pairs
    ]
    _run(ctx, tasks, batch, out_dir, jobs, scheduler, reports, verbosity, None)


def _prepare(
    ctx: click.Context,
    paths: tuple[Path, ...],
    out_dir: Path | None,
    out_format: str,
    reports: Reports,
) -> tuple[list[tuple[Path, Path]], bool]:
    """The (input, output) pairs, checked with the reports' paths before any work.

    Raises
    ------
    OdtError
    """
    from .batch import require_plotting
    from .paths import check_reports, pairs_of

    pairs, batch = pairs_of(paths, out_dir, out_format, opt.format_given(ctx))
    plot = str(reports.plot) if reports.plot else None
    check_reports(
        {"--json": reports.json, "--csv": reports.csv, "--plot": plot}, pairs, out_dir
    )
    if reports.plot is not None:
        require_plotting(reports.plot)
    return pairs, batch


def _run(
    ctx: click.Context,
    tasks: list[Task],
    batch: bool,
    out_dir: Path | None,
    jobs: int,
    scheduler: str | None,
    reports: Reports,
    verbosity: int,
    fail_below: float | None,
) -> None:
    """Run an improve or generate command's tasks, report them, exit."""
    from .batch import Runner, below_target, finish_single, single
    from .paths import make_folder

    if not batch:
        outcome = single(tasks[0], verbosity=verbosity)
        finish_single(outcome, reports, verbosity=verbosity, kind=tasks[0].kind)
        if below_target([outcome], fail_below):
            sys.exit(Exit.BELOW_TARGET)
        return
    try:
        runner = Runner(jobs=jobs, scheduler=scheduler, debug=_debug(ctx))
        if out_dir is not None:
            make_folder(out_dir)
    except OdtError as err:
        bad_input(err)
    _run_batch(ctx, runner, tasks, reports, verbosity, fail_below)


def _run_batch(
    ctx: click.Context,
    runner: Runner,
    tasks: list[Task],
    reports: Reports,
    verbosity: int,
    fail_below: float | None,
) -> None:
    """Run a batch, report it, and exit with the worst failure's status, or 3
    when a result is below ``--fail-below``."""
    from .batch import below_target, exit_status, run_batch

    outcomes = run_batch(runner, tasks, reports, verbosity=verbosity, debug=_debug(ctx))
    status = exit_status(outcomes)
    if status != Exit.OK:
        sys.exit(status)
    if below_target(outcomes, fail_below):
        sys.exit(Exit.BELOW_TARGET)


def run() -> None:
    """Console-script entry point: ``main`` with internal errors turned into exit 1."""
    debug = "--debug" in sys.argv[1:] or os.environ.get(
        f"{opt.ENV_PREFIX}_DEBUG", ""
    ).lower() in ("1", "true", "yes", "on")
    try:
        main(standalone_mode=False)
    except (Interrupted, click.exceptions.Abort):
        error("interrupted")
        sys.exit(Exit.INTERRUPTED)
    except click.ClickException as err:
        err.show()
        sys.exit(err.exit_code)
    except CoreMissingError as err:  # a broken install, not the user's input
        error(str(err))
        sys.exit(Exit.INTERNAL)
    except OdtError as err:
        error(str(err))
        sys.exit(Exit.BAD_INPUT)
    except SystemExit:
        raise
    except KeyboardInterrupt:
        error("interrupted")
        sys.exit(Exit.INTERRUPTED)
    except BaseException as err:  # anything unexpected is our bug, not the user's
        if from_interrupt(err):
            error("interrupted")
            sys.exit(Exit.INTERRUPTED)
        if debug:
            traceback.print_exc()
        error(
            f"internal error ({type(err).__name__}: {err}); "
            "rerun with --debug for a traceback and report it"
        )
        sys.exit(Exit.INTERNAL)
