"""The compiled core, loaded once, and the thread budget its kernels use.

Every engine module calls the C++ kernels through :data:`core` (the nanobind
extension ``_core``, built from ``csrc/`` when ``pip install .`` runs).  If it
cannot be imported, :func:`load` raises :class:`CoreMissingError` with one line
that says why and how to rebuild; nothing is ever compiled at run time.

Kernels that run in parallel take a ``threads`` argument: :func:`threads` gives
the budget, set by ``--threads`` / ``ODT_THREADS`` through :func:`set_threads`,
by default the cores this process may use.  Results do not depend on it.
"""

from __future__ import annotations

import os
import sys
from pathlib import Path
from types import ModuleType

from odt_cli.errors import CoreMissingError

_threads: int | None = None


def load() -> ModuleType:
    """Return the ``_core`` extension, or raise :class:`CoreMissingError`."""
    try:
        from . import _core  # type: ignore[attr-defined]  # built by pip install
    except ImportError as err:
        raise CoreMissingError(
            missing_core_message(err, Path(__file__).resolve().parent)
        ) from None
    return _core


def missing_core_message(err: ImportError, engine_dir: Path) -> str:
    """The one line for a core that does not import from ``engine_dir``."""
    root = engine_dir.parents[1]
    if (root / "csrc").is_dir() and (root / "pyproject.toml").is_file():
        # odt_cli imported from a source checkout (the current folder comes
        # first on sys.path), not from the installed package
        return (
            f"odt_cli was imported from its source folder {root}, where the "
            "compiled core is not built; run from another folder to use the "
            "installed odt, or build it here with tools/build_inplace.sh"
        )
    py = f"{sys.version_info.major}.{sys.version_info.minor}"
    return (
        f"odt's compiled core is missing or was built for another Python "
        f"(this is Python {py}: {err}); reinstall with `pip install .` from "
        "odt's source folder, which needs a C++17 compiler (g++ or clang++)"
    )


# glibc's mallopt parameter M_MMAP_THRESHOLD, and the value the CLI fixes it at
_M_MMAP_THRESHOLD = -3
MMAP_THRESHOLD = 32 << 20


def settle_allocator() -> bool:
    """Fix glibc's mmap threshold at 32 MB for the CLI's process; whether it took.

    glibc raises the threshold as large blocks are freed (to 31 MB: a 1M-tet
    mesh's tets), and its heap then keeps up to twice that free at the top: peak
    memory of ``odt improve`` on 1M tets varied from 0.53 to 0.62 KB per tet
    between identical runs.  Fixed from the environment before start-up it was
    0.54-0.56, at 5 % more time (median of 5 runs each, alternated); set by
    this call, after the imports, 0.53-0.58 (4 runs).  A library caller's
    process is left as it is; elsewhere than glibc this does nothing.
    """
    try:
        import ctypes

        mallopt = ctypes.CDLL(None).mallopt
    except (OSError, AttributeError):
        return False
    return bool(mallopt(_M_MMAP_THRESHOLD, MMAP_THRESHOLD))


def available_cores() -> int:
    """The cores this process may run on (its CPU affinity), at least 1."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except (AttributeError, OSError):  # not on Linux
        return max(1, os.cpu_count() or 1)


def threads() -> int:
    """The kernels' thread budget: :func:`set_threads`'s, else ``ODT_THREADS``,
    else :func:`available_cores`."""
    if _threads is not None:
        return _threads
    env = os.environ.get("ODT_THREADS", "").strip()
    if env.isdigit() and int(env) > 0:
        return int(env)
    return available_cores()


def set_threads(n: int | None) -> None:
    """Set the thread budget (``None`` or 0: back to the default)."""
    global _threads
    if n is not None and n < 0:
        raise ValueError(f"threads must be >= 0, got {n}")
    _threads = n or None
