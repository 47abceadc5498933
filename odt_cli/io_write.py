"""How a mesh file gets written: the arrays each writer gets (tets first, then
the carried cells, with the rules of each format), the checks of an output path
before any work, and the atomic write (a temporary file beside the target,
checked, then renamed into place, or removed).

:mod:`odt_cli.io` chooses the writer (the fast one or meshio) and the check of
what it wrote; this module knows no file format but by its meshio name.
"""

from __future__ import annotations

import contextlib
import dataclasses
import logging
import os
import stat
import tempfile
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from .engine.mesh import TetMesh
from .errors import MeshWriteError
from .io_formats import _reason, mesh_format

logger = logging.getLogger(__name__)


@dataclasses.dataclass
class _Output:
    """The arrays a writer gets, laid out as for ``meshio.Mesh``."""

    points: npt.NDArray[np.float64]
    cells: list[tuple[str, npt.NDArray[Any]]]
    cell_data: dict[str, list[npt.NDArray[Any]]]
    point_data: dict[str, npt.NDArray[Any]]


def _output(
    mesh: TetMesh,
    extra_cell_data: Mapping[str, npt.NDArray[Any]] | None,
    file_format: str | None,
) -> _Output:
    """The cells and data to write; see :func:`to_meshio` for the rules."""
    tet_data = dict(mesh.cell_data)
    tet_data.update(extra_cell_data or {})
    gmsh = file_format == "gmsh22"
    point_data = dict(mesh.point_data)
    if gmsh:
        tags = {k: v for k, v in tet_data.items() if k.startswith("gmsh:")}
        for key in ("gmsh:physical", "gmsh:geometrical"):
            tags.setdefault(key, np.asarray(mesh.regions) + 1)
        others = {k: v for k, v in tet_data.items() if not k.startswith("gmsh:")}
        if mesh.extra_cells and others:
            logger.warning(
                "Gmsh output keeps region tags only; cell arrays %s need .vtu/.vtk",
                sorted(others),
            )
            others = {}
        tet_data = {**tags, **{k: _plain(v) for k, v in others.items()}}
        # NodeData too is written value by value (gmsh:dim_tags is not written)
        point_data = {
            k: v if k == "gmsh:dim_tags" else _plain(v) for k, v in point_data.items()
        }
    cells = [("tetra", np.asarray(mesh.tets))]
    cells += [(block.cell_type, block.data) for block in mesh.extra_cells]
    names = list(tet_data)
    for block in mesh.extra_cells:
        names += [
            n
            for n in block.cell_data
            if n not in names and (not gmsh or n.startswith("gmsh:"))
        ]
    cell_data: dict[str, list[npt.NDArray[Any]]] = {}
    for name in names:
        ref = tet_data.get(name)
        if ref is None:
            ref = next(
                b.cell_data[name] for b in mesh.extra_cells if name in b.cell_data
            )
        ref = np.asarray(ref)
        blocks = [
            np.asarray(tet_data[name]) if name in tet_data else _zeros(ref, mesh.n_tets)
        ]
        for block in mesh.extra_cells:
            blocks.append(
                np.asarray(block.cell_data[name])
                if name in block.cell_data
                else _zeros(ref, len(block.data))
            )
        cell_data[name] = blocks
    # the checks meshio.Mesh makes, before any file exists (the fast writers
    # trust the lengths)
    for name, blocks in cell_data.items():
        for (cell_type, data), values in zip(cells, blocks, strict=True):
            if len(values) != len(data):
                raise ValueError(
                    f"Incompatible cell data {name!r}: {len(values)} values for "
                    f"{len(data)} {cell_type} cells"
                )
    for name, values in point_data.items():
        if len(values) != mesh.n_points:
            raise ValueError(
                f"point data {name!r} has {len(values)} values for "
                f"{mesh.n_points} points"
            )
    return _Output(np.asarray(mesh.points), cells, cell_data, point_data)


def _plain(values: npt.NDArray[Any]) -> npt.NDArray[Any]:
    return np.asarray(values, dtype=np.float64).astype(object)


def _zeros(ref: npt.NDArray[Any], n: int) -> npt.NDArray[Any]:
    return np.zeros((n,) + ref.shape[1:], dtype=ref.dtype)


def check_output(path: str | os.PathLike[str]) -> str:
    """Check, before any work, that a mesh can be written to ``path``.

    Returns
    -------
    file_format : str
        The meshio writer the suffix selects.

    Raises
    ------
    MeshWriteError
        The path is a directory, its suffix is not a known volume-mesh format, or
        its folder is missing or not writable.
    """
    p = Path(path)
    if p.is_dir():
        raise MeshWriteError(f"{p}: is a directory, expected a file name")
    file_format = mesh_format(p, writing=True)
    check_folder(p)
    return file_format


def check_folder(path: str | os.PathLike[str]) -> None:
    """Check that the folder of ``path`` exists and is writable.

    Raises
    ------
    MeshWriteError
    """
    p = Path(path)
    folder = p.parent if str(p.parent) else Path(".")
    if folder.exists() and not folder.is_dir():
        raise MeshWriteError(f"{p}: {folder} is a file, not a folder")
    if not folder.is_dir():
        raise MeshWriteError(
            f"{p}: the folder {folder} does not exist; create it first"
        )
    if p.is_dir():
        raise MeshWriteError(f"{p}: is a directory, expected a file name")
    if not os.access(folder, os.W_OK):
        raise MeshWriteError(
            f"{p}: the folder {folder} is not writable; choose another output path"
        )


def write_atomically(
    path: Path, file_format: str, write: Callable[[str], None]
) -> None:
    """Run ``write(tmp)`` on a new temporary file beside ``path``, then rename it.

    ``write`` writes the file and checks it (raising if it is not whole), so a
    failure or an interrupt leaves an existing file untouched and no partial
    file behind.  A replaced file keeps its permissions; a new one gets the
    umask's.

    Raises
    ------
    MeshWriteError
        The temporary file cannot be made, ``write`` raised an ``OSError`` or a
        :class:`MeshWriteError` (its words kept), or the writer failed otherwise
        (said in plain words).  Anything else (``KeyboardInterrupt``) passes on,
        after the temporary file is removed.
    """
    folder = path.parent if str(path.parent) else Path(".")
    try:
        mode = stat.S_IMODE(os.stat(path).st_mode)
    except OSError:
        mode = 0o666 & ~_umask()
    try:
        fd, tmp = tempfile.mkstemp(
            prefix=f".{path.name}.", suffix=path.suffix, dir=folder
        )
    except OSError as err:
        raise MeshWriteError(f"{path}: cannot write ({err.strerror or err})") from None
    os.close(fd)
    try:
        write(tmp)
        os.chmod(tmp, mode)
        os.replace(tmp, path)
    except BaseException as err:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        if isinstance(err, MeshWriteError):
            raise MeshWriteError(f"{path}: {err}") from None
        if isinstance(err, OSError):
            raise MeshWriteError(
                f"{path}: cannot write ({err.strerror or err})"
            ) from None
        if isinstance(err, Exception):
            raise MeshWriteError(
                f"{path}: the {file_format} writer failed ({_reason(err)})"
            ) from None
        raise


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask
