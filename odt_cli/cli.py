"""The ``odt`` command line: a thin shell over the library.

Exit status: 0 success, 1 internal error, 2 usage or bad input (one ``Error:`` line,
nothing written), 3 quality under ``--fail-below``.  Human output goes to stderr;
stdout carries only the data asked for with ``--json``.
"""

from __future__ import annotations

import enum
import json
import logging
import sys
import traceback
from pathlib import Path
from typing import Any

import click

from . import __version__
from .errors import OdtError


class Exit(enum.IntEnum):
    """Documented exit statuses."""

    OK = 0
    INTERNAL = 1
    BAD_INPUT = 2
    BELOW_TARGET = 3


def _console() -> Any:
    from rich.console import Console

    return Console(stderr=True)


def _error(message: str) -> None:
    from rich.markup import escape

    # one line: messages are ours, but paths may contain newlines
    text = " ".join(str(message).split())
    _console().print(
        f"[red]Error:[/red] {escape(text)}", highlight=False, soft_wrap=True
    )


def _emit_json(obj: dict[str, Any]) -> None:
    click.echo(json.dumps(obj))


@click.group(context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(__version__, prog_name="odt")
@click.option("--debug", is_flag=True, help="Show tracebacks of internal errors.")
@click.pass_context
def main(ctx: click.Context, debug: bool) -> None:
    """Improve tetrahedral meshes by ODT smoothing and re-triangulation.

    \b
    Examples:
      odt stats mesh.vtu
      odt stats a.msh b.mesh --json
      odt improve in.msh out.vtu --cycles 10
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


@main.command()
@click.argument("meshes", nargs=-1, required=True, type=click.Path(path_type=Path))
@click.option(
    "--json", "as_json", is_flag=True, help="One JSON object per file on stdout."
)
@click.option(
    "--threshold",
    type=click.FloatRange(0, 1),
    default=0.01,
    show_default=True,
    help="Count tets with radius ratio below this.",
)
@click.option(
    "--fail-below",
    type=click.FloatRange(0, 1),
    default=None,
    help="Exit with status 3 if some mesh's minimum radius ratio is lower.",
)
def stats(
    meshes: tuple[Path, ...], as_json: bool, threshold: float, fail_below: float | None
) -> None:
    """Print size and quality figures of each MESH.

    \b
    Examples:
      odt stats mesh.vtu
      odt stats *.msh --json | jq .radius_ratio.min
    """
    from .engine.quality import summarize
    from .io import read_mesh
    from .report import render_stats, stats_dict

    rows = []
    failed = False
    for path in meshes:
        try:
            summary = summarize(read_mesh(path), threshold=threshold)
        except OdtError as err:
            failed = True
            _error(str(err))
            if as_json:
                _emit_json({"schema": 1, "file": str(path), "error": str(err)})
            continue
        rows.append((str(path), summary))
        if as_json:
            _emit_json(stats_dict(summary, str(path)))
    if rows and not as_json:
        render_stats(rows, _console(), histogram=len(rows) <= 3)
    if failed:
        sys.exit(Exit.BAD_INPUT)
    if fail_below is not None and any(s.radius_ratio_min < fail_below for _, s in rows):
        sys.exit(Exit.BELOW_TARGET)


@main.command()
@click.argument("input_path", metavar="IN", type=click.Path(path_type=Path))
@click.argument("output_path", metavar="OUT", type=click.Path(path_type=Path))
@click.option(
    "--cycles",
    type=click.IntRange(0, 1000),
    default=10,
    show_default=True,
    help="Smoothing + re-triangulation cycles.",
)
@click.option(
    "--tol",
    type=click.FloatRange(0),
    default=0.0,
    show_default=True,
    help="Stop early once a cycle moves nothing and the mean changes less.",
)
@click.option(
    "--fallback",
    type=click.Choice(["chaos-bfgs", "reject"]),
    default="chaos-bfgs",
    show_default=True,
    help="Where formula (5) is illegal: the paper's constrained optimisation, "
    "or leave the vertex (the paper's simplest strategy).",
)
@click.option(
    "--mode",
    type=click.Choice(["sweep", "jacobi"]),
    default="sweep",
    show_default=True,
    help="Move vertices in colour sweeps or all at once.",
)
@click.option(
    "--quality-phase/--no-quality-phase",
    default=True,
    show_default=True,
    help="Attack the worst tets with quality flips and optimisation "
    "(beyond the paper); --no-quality-phase runs the paper's method alone.",
)
@click.option(
    "--quality",
    type=click.Choice(["radius-ratio", "dihedral", "mean-ratio"]),
    default="radius-ratio",
    show_default=True,
    help="What the quality phase maximises.",
)
@click.option(
    "--seed",
    type=int,
    default=0,
    show_default=True,
    help="Seed of the chaos search (results are deterministic per seed).",
)
@click.option(
    "--threshold",
    type=click.FloatRange(0, 1),
    default=0.01,
    show_default=True,
    help="Report tets with radius ratio below this.",
)
@click.option(
    "--json",
    "json_path",
    type=str,
    default=None,
    help="Write the run report as JSON to PATH ('-' for stdout).",
)
@click.option("--quiet", "-q", is_flag=True, help="No progress bar and no table.")
@click.option(
    "--overwrite", is_flag=True, help="Allow OUT to be the input file itself."
)
@click.option(
    "--fail-below",
    type=click.FloatRange(0, 1),
    default=None,
    help="Exit with status 3 if the result's minimum radius ratio is lower.",
)
def improve(
    input_path: Path,
    output_path: Path,
    cycles: int,
    tol: float,
    fallback: str,
    mode: str,
    quality_phase: bool,
    quality: str,
    seed: int,
    threshold: float,
    json_path: str | None,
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

    \b
    Examples:
      odt improve in.msh out.vtu
      odt improve in.mesh out.mesh --cycles 20 --json report.json
      odt improve in.vtu out.vtu --fallback reject --json - | jq .output
    """
    import numpy as np

    from .engine.improve import ImproveOptions
    from .engine.improve import improve as run_improve
    from .engine.quality import min_dihedral_angles, radius_ratios
    from .errors import UsageError
    from .io import check_folder, check_output, read_mesh, write_mesh
    from .report import improve_dict, render_improve

    console = _console()
    try:
        # refuse a bad output before any work, so nothing is read, run or written
        check_output(output_path)
        report_path = Path(json_path) if json_path and json_path != "-" else None
        if report_path is not None:
            check_folder(report_path)
        if not overwrite and _same_file(input_path, output_path):
            raise UsageError(
                f"{output_path}: is the input file; pass --overwrite to replace it"
            )
        for role, other in (("input", input_path), ("output", output_path)):
            if report_path is not None and _same_file(other, report_path):
                raise UsageError(
                    f"{report_path}: is the {role} file; choose another path for "
                    "the JSON report"
                )
        mesh = read_mesh(input_path)
    except OdtError as err:
        _error(str(err))
        sys.exit(Exit.BAD_INPUT)
    options = ImproveOptions(
        cycles=cycles,
        tol=tol,
        fallback=fallback,
        mode=mode,
        quality_phase=quality_phase,
        quality=quality,
        seed=seed,
        threshold=threshold,
    )
    show = not quiet and console.is_terminal
    with _progress(console, cycles, show) as advance:
        result = run_improve(mesh, options, on_cycle=advance)
    out = result.mesh
    tp = out.points[out.tets]
    quality = {
        "radius_ratio": radius_ratios(tp),
        "min_dihedral": np.degrees(min_dihedral_angles(tp)),
    }
    try:
        write_mesh(out, output_path, extra_cell_data=quality)
    except OdtError as err:
        _error(str(err))
        sys.exit(Exit.BAD_INPUT)
    report = improve_dict(result, str(input_path), str(output_path))
    if json_path == "-":
        _emit_json(report)
    elif json_path:
        _write_text_atomic(Path(json_path), json.dumps(report, indent=2) + "\n")
    if not quiet:
        render_improve(
            result.before,
            result.after,
            len(result.history),
            console,
            extra=_run_notes(result),
        )
    if fail_below is not None and result.after.radius_ratio_min < fail_below:
        sys.exit(Exit.BELOW_TARGET)


def _run_notes(result: Any) -> dict[str, str]:
    notes = {"seconds": f"{result.seconds:.2f}", "stopped": result.stop_reason}
    if result.bad is not None and result.bad.count:
        b = result.bad
        notes[f"tets below {b.threshold:g}"] = (
            f"{b.count}, of which {b.locked} locked (all four vertices on the "
            f"boundary, an interface or an embedded surface; {b.locked_two_faces} "
            "with two constrained faces)"
        )
    if result.rolled_back:
        notes["rolled back"] = "; ".join(result.rolled_back)
    return notes


def _same_file(a: Path, b: Path) -> bool:
    """Whether ``a`` and ``b`` name one file (same path, symlink or hard link)."""
    import os

    try:
        if os.path.realpath(a) == os.path.realpath(b):
            return True
        return b.exists() and a.exists() and a.samefile(b)
    except OSError:
        return False


def _write_text_atomic(path: Path, text: str) -> None:
    import contextlib
    import os
    import tempfile

    from .errors import MeshWriteError

    folder = path.parent if str(path.parent) else Path(".")
    tmp = None
    try:
        fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", dir=folder)
        with os.fdopen(fd, "w") as fh:
            fh.write(text)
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
    debug = "--debug" in sys.argv[1:]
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
