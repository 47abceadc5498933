"""The ``odt`` command line: a thin shell over the library.

Exit status: 0 success, 1 internal error, 2 usage or bad input (one ``Error:`` line,
nothing written), 3 quality under ``--fail-below``.  Human output goes to stderr;
stdout carries only the data asked for with ``--json``.
"""

from __future__ import annotations

import enum
import json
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
    _console().print(f"[red]Error:[/red] {escape(text)}", highlight=False, soft_wrap=True)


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


@main.command()
@click.argument("meshes", nargs=-1, required=True, type=click.Path(path_type=Path))
@click.option("--json", "as_json", is_flag=True, help="One JSON object per file on stdout.")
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
