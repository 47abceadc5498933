"""What a run shows while it works: a progress bar on a terminal, first-run notes.

Everything goes to stderr; nothing here touches stdout.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any


def kernels_cached() -> bool:
    """Whether numba's cache holds the Delaunay flip kernel (false on a first run,
    or after an upgrade: every numba kernel then compiles, about a minute in all).
    True once no numba kernel is left (the C++ core compiles at install)."""
    try:
        from .engine.retriangulate import _delaunay_kernel  # type: ignore[attr-defined]
    except ImportError:
        return True
    cache: Any = getattr(_delaunay_kernel, "_cache", None)  # numba's FunctionCache
    try:
        return Path(cache._cache_file._index_path).exists()
    except AttributeError:  # another numba's layout: no note rather than a crash
        return True


def compile_note(console: Any, quiet: bool) -> None:
    """Say that the kernels compile, on a first run."""
    if not quiet and not kernels_cached():
        console.print(
            "first run: compiling the engine's kernels (about a minute, once; "
            "later runs load them from numba's cache)",
            style="dim",
        )


class CycleBar:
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
