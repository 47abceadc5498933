"""The volume and surface mesh formats odt reads and writes, by suffix, and the
words for what goes wrong with a file: shared by reading (:mod:`odt_cli.io`) and
writing (:mod:`odt_cli.io_write`).
"""

from __future__ import annotations

import os
from pathlib import Path

from .errors import MeshReadError, MeshWriteError

# suffix -> (meshio reader name, meshio writer name)
FORMATS: dict[str, tuple[str, str]] = {
    ".msh": ("gmsh", "gmsh22"),
    ".vtu": ("vtu", "vtu"),
    ".vtk": ("vtk", "vtk"),
    ".mesh": ("medit", "medit"),
    ".meshb": ("medit", "medit"),
    ".inp": ("abaqus", "abaqus"),
    ".xdmf": ("xdmf", "xdmf"),
    ".xmf": ("xdmf", "xdmf"),
    ".med": ("med", "med"),
    ".f3grid": ("flac3d", "flac3d"),
    ".dat": ("tecplot", "tecplot"),
    ".tec": ("tecplot", "tecplot"),
    ".ele": ("tetgen", "tetgen"),
    ".node": ("tetgen", "tetgen"),
    ".ugrid": ("ugrid", "ugrid"),
    ".su2": ("su2", "su2"),
}
SURFACE_FORMATS: dict[str, str] = {
    ".stl": "stl",
    ".obj": "obj",
    ".off": "off",
    ".ply": "ply",
}


def _suffix(path: Path) -> str:
    return path.suffix.lower()


def mesh_format(path: str | os.PathLike[str], *, writing: bool = False) -> str:
    """Return the meshio format name for a volume-mesh path, by its suffix.

    Raises
    ------
    MeshReadError, MeshWriteError
        If the suffix is not a known volume-mesh format.
    """
    p = Path(path)
    entry = FORMATS.get(_suffix(p))
    if entry is None:
        known = ", ".join(sorted(FORMATS))
        what = "write" if writing else "read"
        err = MeshWriteError if writing else MeshReadError
        if _suffix(p) in SURFACE_FORMATS:
            if writing:
                raise err(
                    f"{p}: {p.suffix!r} is a triangle-surface format, not a "
                    f"tetrahedral mesh format; use one of {known}"
                )
            raise err(
                f"{p}: is a triangle surface ({p.suffix}), not a tetrahedral mesh; "
                "odt generate tetrahedralises it (odt improve too, before "
                "improving the tets)"
            )
        kind = f"{p.suffix!r} files" if p.suffix else "a file without a suffix"
        raise err(
            f"{p}: cannot {what} {kind} as a tetrahedral mesh; use one of {known}"
        )
    return entry[1] if writing else entry[0]


def _require_file(p: Path) -> None:
    """A missing input is "no such file", whatever its suffix says.

    Raises
    ------
    MeshReadError
    """
    if not os.path.lexists(p):
        raise MeshReadError(f"{p}: no such file; check the path")


def _reason(err: BaseException) -> str:
    """Say in plain words why a reader failed, keeping meshio's own detail."""
    text = " ".join(str(err).split())[:200]
    if isinstance(err, UnicodeDecodeError):
        return "it holds binary bytes where text was expected"
    if isinstance(err, MemoryError):
        return "it declares more data than fits in memory"
    if isinstance(err, EOFError) or "cannot reshape array" in text:
        return f"it ends early or its counts do not match its data ({text})"
    if "could not be read to its end" in text or "could not convert" in text:
        return "it has text where numbers were expected"
    if isinstance(err, IndexError):
        return f"an index points past the data it refers to ({text})"
    if not text:
        return "its data is malformed or ends early"
    if type(err).__name__ == "ReadError":  # meshio's messages are for users
        return text
    return f"{type(err).__name__}: {text}"


def _corrupt(path: Path, file_format: str, reason: str) -> MeshReadError:
    return MeshReadError(
        f"{path}: not a valid {file_format} file: {reason}; check that the file is "
        f"complete and that its suffix {path.suffix!r} matches its format"
    )
