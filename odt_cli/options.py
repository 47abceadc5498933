"""The command-line options shared by ``odt stats``, ``improve`` and ``generate``.

Each option is written once here and applied by the commands in :mod:`cli`; an
option whose help differs by command takes the help as an argument.  Defaults of
most options come from ``ODT_<NAME>`` environment variables (``--help`` names
each one); options that would change what the positional arguments mean or what
gets replaced never do (:data:`NO_ENV`).
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

import click

ENV_PREFIX = "ODT"

# Options whose value must come from the command line: an environment variable
# would silently change what the positional arguments mean or what is replaced.
NO_ENV: dict[str, Any] = {"allow_from_autoenv": False}

Decorator = Callable[[Callable[..., Any]], Callable[..., Any]]


def env(name: str) -> dict[str, Any]:
    """Read an option's default from ``ODT_<NAME>`` and say so in ``--help``."""
    return {"envvar": f"{ENV_PREFIX}_{name}", "show_envvar": True}


def apply(*decorators: Decorator) -> Decorator:
    """Apply ``decorators`` in the order given (the first is listed first)."""

    def wrap(f: Callable[..., Any]) -> Callable[..., Any]:
        for decorator in reversed(decorators):
            f = decorator(f)
        return f

    return wrap


def jobs(help: str) -> Decorator:
    return click.option(
        "--jobs",
        "-j",
        type=click.IntRange(1),
        default=1,
        show_default=True,
        help=help,
        **env("JOBS"),
    )


def scheduler(help: str) -> Decorator:
    return click.option(
        "--scheduler", metavar="ADDRESS", default=None, help=help, **env("SCHEDULER")
    )


def batch() -> Decorator:
    """``--out-dir``, ``--format``, ``--jobs`` and ``--scheduler``."""
    return apply(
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
            **env("FORMAT"),
        ),
        jobs("Inputs processed at once, each in its own process."),
        scheduler(
            "Run the inputs on the Dask cluster at ADDRESS (such as "
            "tcp://host:8786; needs odt[dask], and paths every worker can read "
            "and write) instead of local processes; --jobs is then ignored."
        ),
    )


def surface() -> Decorator:
    """``--edge-length`` and ``--envelope`` for surface inputs."""
    return apply(
        click.option(
            "--edge-length",
            type=click.FloatRange(0, min_open=True),
            default=None,
            metavar="L",
            help="Surfaces: target tet edge length in the surface's units "
            "[default: 1/20 of the bounding-box diagonal].",
            **env("EDGE_LENGTH"),
        ),
        click.option(
            "--envelope",
            type=click.FloatRange(0, 1, min_open=True, max_open=True),
            default=1e-3,
            show_default=True,
            help="Surfaces: how far the tet boundary may stray from the surface, "
            "relative to its bounding-box diagonal (fTetWild's epsilon).",
            **env("ENVELOPE"),
        ),
    )


def threshold(help: str) -> Decorator:
    return click.option(
        "--threshold",
        type=click.FloatRange(0, 1),
        default=0.01,
        show_default=True,
        help=help,
        **env("THRESHOLD"),
    )


def fail_below(help: str) -> Decorator:
    return click.option(
        "--fail-below",
        type=click.FloatRange(0, 1),
        default=None,
        help=help,
        **env("FAIL_BELOW"),
    )


def json_report(help: str) -> Decorator:
    return click.option(
        "--json",
        "json_path",
        type=str,
        default=None,
        metavar="PATH|-",
        help=help,
        **NO_ENV,
    )


def plot(help: str) -> Decorator:
    return click.option(
        "--plot",
        "plot_path",
        type=click.Path(path_type=Path, dir_okay=False),
        default=None,
        metavar="FILE",
        help=help,
        **NO_ENV,
    )


def verbosity(quiet_help: str) -> Decorator:
    """``-v/--verbose`` and ``-q/--quiet`` (see :func:`level`)."""
    return apply(
        click.option(
            "--verbose",
            "-v",
            is_flag=True,
            help="Say more: each cycle's counts and each input's time per stage.",
            **env("VERBOSE"),
        ),
        click.option("--quiet", "-q", is_flag=True, help=quiet_help, **env("QUIET")),
    )


def level(ctx: click.Context, verbose: bool, quiet: bool) -> int:
    """The display's verbosity (``progress.QUIET``, ``NORMAL`` or ``VERBOSE``).

    When both are on, the one typed on the command line wins over the one from
    the environment (``ODT_QUIET``, ``ODT_VERBOSE``).

    Raises
    ------
    UsageError
        Both were typed.
    """
    from .errors import UsageError
    from .progress import NORMAL, QUIET, VERBOSE

    if verbose and quiet:
        typed = [
            name
            for name in ("verbose", "quiet")
            if ctx.get_parameter_source(name) == click.core.ParameterSource.COMMANDLINE
        ]
        if len(typed) != 1:
            raise UsageError("--verbose and --quiet contradict each other; give one")
        verbose, quiet = typed == ["verbose"], typed == ["quiet"]
    return VERBOSE if verbose else QUIET if quiet else NORMAL


def threads() -> Decorator:
    return click.option(
        "--threads",
        type=click.IntRange(1),
        default=None,
        metavar="N",
        help="Threads of the compiled kernels and of fTetWild [default: the cores "
        "this process may use; in a --jobs J batch, that divided by J for each "
        "input].",
        **env("THREADS"),
    )


def improve_settings() -> Decorator:
    """The engine's settings (``ImproveOptions``) that ``odt improve`` exposes."""
    return apply(
        click.option(
            "--cycles",
            type=click.IntRange(0, 1000),
            default=10,
            show_default=True,
            help="Smoothing + re-triangulation cycles.",
            **env("CYCLES"),
        ),
        click.option(
            "--tol",
            type=click.FloatRange(0),
            default=0.0,
            show_default=True,
            help="Stop early once a cycle moves nothing and the mean changes less.",
            **env("TOL"),
        ),
        click.option(
            "--fallback",
            type=click.Choice(["chaos-bfgs", "reject"]),
            default="chaos-bfgs",
            show_default=True,
            help="Where formula (5) is illegal: the paper's constrained "
            "optimisation, or leave the vertex (the paper's simplest strategy).",
            **env("FALLBACK"),
        ),
        click.option(
            "--mode",
            type=click.Choice(["sweep", "jacobi"]),
            default="sweep",
            show_default=True,
            help="Move vertices in colour sweeps or all at once.",
            **env("MODE"),
        ),
        click.option(
            "--sizing",
            default="input",
            show_default=True,
            metavar="input|uniform|NAME|FILE",
            help="Element sizes the moves keep: input (the mesh's own), uniform "
            "(the paper's formula 5, which evens sizes out), NAME (a point-data "
            "array of IN with a target size per vertex) or FILE (an MMG .sol or "
            ".vtu with one size per vertex).",
            **env("SIZING"),
        ),
        click.option(
            "--quality-phase/--no-quality-phase",
            default=True,
            show_default=True,
            help="Attack the worst tets with quality flips and optimisation "
            "(beyond the paper); --no-quality-phase runs the paper's method alone.",
            **env("QUALITY_PHASE"),
        ),
        click.option(
            "--quality",
            type=click.Choice(["radius-ratio", "dihedral", "mean-ratio", "combined"]),
            default="radius-ratio",
            show_default=True,
            help="What the quality phase maximises (combined: the worse of the "
            "radius ratio and the dihedral-angle sine).",
            **env("QUALITY"),
        ),
        click.option(
            "--keep-angles/--free-angles",
            default=True,
            show_default=True,
            help="With the quality phase, the smallest and largest dihedral angle "
            "end no worse than the input's (a run that widens them is redone with "
            "them held, which can cost mean quality); --free-angles releases them.",
            **env("KEEP_ANGLES"),
        ),
        click.option(
            "--boundary",
            type=click.Choice(["fixed", "slide"]),
            default="fixed",
            show_default=True,
            help="slide: the quality phase may move boundary vertices within flat "
            "facets and along straight feature edges (the geometry and the "
            "boundary faces stay).",
            **env("BOUNDARY"),
        ),
        click.option(
            "--slide-tolerance",
            type=click.FloatRange(min=0.0),
            default=0.0,
            show_default=True,
            metavar="DIST",
            help="With --boundary slide: vertices of curved parts of the boundary "
            "may move too, in their tangent plane and at most DIST (mesh units), "
            "so the boundary moves by at most DIST (Hausdorff distance); its "
            "faces stay.",
            **env("SLIDE_TOLERANCE"),
        ),
        click.option(
            "--seed",
            type=int,
            default=0,
            show_default=True,
            help="Seed of the chaos search (results are deterministic per seed).",
            **env("SEED"),
        ),
    )


def format_given(ctx: click.Context) -> bool:
    """Whether ``--format`` was typed on the command line (not a default)."""
    return ctx.get_parameter_source("out_format") not in (
        click.core.ParameterSource.DEFAULT,
        click.core.ParameterSource.ENVIRONMENT,
        None,
    )
