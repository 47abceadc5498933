"""odt: tetrahedral mesh quality improvement by Optimal Delaunay Triangulation.

The library API works on :class:`TetMesh` (see :mod:`odt_cli.engine.mesh`) and on
files; heavy modules (meshio, scipy, numba) are imported only when used.
"""

from __future__ import annotations

from importlib.metadata import PackageNotFoundError, version

try:
    __version__ = version("odt")
except PackageNotFoundError:  # running from a source tree without installing
    __version__ = "0.0.0+unknown"

__all__ = ["__version__"]
