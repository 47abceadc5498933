"""odt: tetrahedral mesh quality improvement by Optimal Delaunay Triangulation.

The scripting API (see :mod:`odt_cli.api`) takes and returns meshio meshes, or
pyvista grids when pyvista is installed::

    import meshio
    import odt_cli

    better = odt_cli.improve(meshio.read("in.msh"), cycles=10)
    print(odt_cli.stats(better)["radius_ratio"])
    volume = odt_cli.generate(meshio.read("part.stl"), edge_length=2.0)

The engine works on :class:`TetMesh` (see :mod:`odt_cli.engine.mesh`); heavy
modules (numpy, meshio, scipy, the compiled core) are imported only when first
used, so ``odt --help`` stays fast.
"""

from __future__ import annotations

from typing import Any

__all__ = [
    "ImproveOptions",
    "TetMesh",
    "__version__",
    "generate",
    "improve",
    "stats",
]

_LAZY = {
    "improve": ("odt_cli.api", "improve"),
    "stats": ("odt_cli.api", "stats"),
    "generate": ("odt_cli.api", "generate"),
    "ImproveOptions": ("odt_cli.engine.improve", "ImproveOptions"),
    "TetMesh": ("odt_cli.engine.mesh", "TetMesh"),
}


def _version() -> str:
    # importlib.metadata costs ~0.1 s to import: only when the version is asked
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("odt")
    except PackageNotFoundError:  # running from a source tree without installing
        return "0.0.0+unknown"


def __getattr__(name: str) -> Any:  # PEP 562: import the API on first use
    if name == "__version__":
        value = _version()
        globals()[name] = value
        return value
    if name in _LAZY:
        import importlib

        module, attr = _LAZY[name]
        value = getattr(importlib.import_module(module), attr)
        globals()[name] = value
        return value
    raise AttributeError(f"module 'odt_cli' has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(__all__))
