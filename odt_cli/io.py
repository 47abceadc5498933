"""The meshio adapter: every mesh file is read and written through this module.

meshio has sharp edges, each handled here (verified on meshio 5.3.5):

* it guesses ``.msh`` as ANSYS and writes ANSYS for ``.msh``, so the format is always
  picked from our own suffix table, and ``.msh`` is written as Gmsh 2.2 (its 4.1
  writer rejects tets plus triangles);
* its readers print to stdout and some call ``sys.exit`` on a corrupt file, so reads
  run with stdout captured and ``SystemExit`` turned into :class:`MeshReadError`;
* it returns int32 or big-endian arrays depending on the reader; the engine casts.

meshio is slow to import and parses most formats line by line, so the common ones
(Gmsh 2.2 and 4.1, Medit ``.mesh``, ``.vtu``) are read by :mod:`odt_cli.fastio`,
which gives exactly what meshio gives, and ``.msh`` and ``.vtu`` are written by it.
meshio stays the fallback for every other format and for anything the fast path
does not handle, malformed files included, so its error handling still speaks.

Files are written atomically: to a temporary file beside the target, checked, then
renamed.  The suffix tables live in :mod:`odt_cli.io_formats`, the arrays each
writer gets and the atomic write in :mod:`odt_cli.io_write`; their public names
are importable from here as before.
"""

from __future__ import annotations

import contextlib
import io as _io
import logging
import os
import warnings
from collections.abc import Iterator, Mapping
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from . import fastio
from .engine.mesh import EMBEDDED_CHOICES, CellBlock, TetMesh
from .errors import InvalidMeshError, MeshReadError, MeshWriteError
from .io_formats import (
    FORMATS,
    SURFACE_FORMATS,
    _corrupt,
    _reason,
    _require_file,
    _suffix,
    mesh_format,
)
from .io_write import (
    _Output,
    _output,
    check_folder,
    check_output,
    write_atomically,
)

__all__ = [
    "FAST_IO",
    "FORMATS",
    "MAX_REGION_TAGS",
    "SIZE_NAMES",
    "SURFACE_FORMATS",
    "check_folder",
    "check_output",
    "mesh_format",
    "read_mesh",
    "read_size_field",
    "read_surface",
    "region_ids",
    "to_meshio",
    "write_mesh",
]

logger = logging.getLogger(__name__)

# Use odt_cli.fastio where it can; False: meshio for everything (as before).
FAST_IO = True

# Integer per-tet arrays with at most this many distinct values are region tags;
# more (e.g. element ids) are carried as data but do not constrain faces.
MAX_REGION_TAGS = 10_000


@contextlib.contextmanager
def _quiet(sink: _io.StringIO | None = None) -> Iterator[_io.StringIO]:
    """Silence meshio's prints and warnings; they go to the log instead.

    stdout must carry only our data, and meshio prints both to stdout and, through
    rich, to stderr.  The captured text is yielded, so a failed read can quote it.
    """
    sink = sink if sink is not None else _io.StringIO()
    try:
        with contextlib.redirect_stdout(sink), contextlib.redirect_stderr(sink):
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                yield sink
    finally:
        _log_lines(sink.getvalue())


def _log_lines(text: str) -> None:
    for line in text.splitlines():
        if line.strip():
            logger.info("meshio: %s", line.strip())


# meshio's own words before it gives up (it prints the ReadError, then exits)
_MESHIO_GIVES_UP = "Error: Couldn't read file"


def _said_before_exit(printed: str) -> str:
    """Return the message meshio printed just before calling ``sys.exit``."""
    before = printed.split(_MESHIO_GIVES_UP)[0]
    if not before.endswith("\n"):
        return ""
    # ``print(err)`` wrote the last line; earlier ones are warnings
    return before[:-1].rsplit("\n", 1)[-1].strip()


def _read_raw(path: Path, file_format: str) -> Any:
    try:
        if path.is_dir():
            raise MeshReadError(f"{path}: is a directory, expected a mesh file")
        with open(path, "rb") as fh:  # read-only; meshio opens it read-only too
            head = fh.read(1)
    except FileNotFoundError:
        raise MeshReadError(f"{path}: no such file; check the path") from None
    except OSError as err:
        raise MeshReadError(
            f"{path}: cannot open ({err.strerror or err}); check its permissions"
        ) from None
    if not head:
        raise MeshReadError(f"{path}: the file is empty (0 bytes)")
    raw = _read_fast(path, file_format)
    if raw is not None:
        return raw
    import meshio  # heavy (0.2 s); only for what the fast path leaves to it

    sink = _io.StringIO()
    try:
        with _quiet(sink):
            return meshio.read(path, file_format=file_format)
    except SystemExit:  # meshio prints the ReadError, then calls sys.exit(1)
        said = _said_before_exit(sink.getvalue())
        raise _corrupt(
            path, file_format, said or "its data is malformed or ends early"
        ) from None
    except (Exception, MemoryError) as err:  # ReadError, ValueError, IndexError, ...
        raise _corrupt(path, file_format, _reason(err)) from None


def _read_fast(path: Path, file_format: str) -> fastio.RawMesh | None:
    """Read with :mod:`odt_cli.fastio`; ``None`` leaves the file to meshio.

    The fast readers give up on anything they do not handle exactly as meshio
    does, malformed data included; meshio then reads the file or says what is
    wrong with it.
    """
    if not FAST_IO or file_format not in fastio.READERS:
        return None
    try:
        return fastio.read(path, file_format)
    except Exception as err:  # Unsupported, or any parse trouble: meshio decides
        logger.debug("fast %s reader left %s to meshio: %r", file_format, path, err)
        return None


def read_mesh(path: str | os.PathLike[str], *, embedded: str = "keep") -> TetMesh:
    """Read a tetrahedral mesh file into a :class:`TetMesh`.

    The format comes from the suffix (see ``FORMATS``).  Tets are re-oriented to
    positive volume; every per-tet cell-data array is kept by name; integer arrays
    with few distinct values (``gmsh:physical``, ``medit:ref``, ``mat_id``, ...)
    define regions whose interfaces stay fixed; triangles in the file become
    embedded faces that stay fixed too (with ``embedded="ignore"`` only those on
    the boundary or an interface, see ``TetMesh.with_embedded``); other cells are
    carried unchanged.

    Parameters
    ----------
    path : str or os.PathLike
    embedded : {"keep", "ignore"}
        What the listed triangles inside the volume are: constraints, or nothing.

    Raises
    ------
    MeshReadError
        Missing, unreadable, empty or corrupt file, unknown suffix, no tetrahedra,
        quadratic tetrahedra.
    InvalidMeshError
        The file parses but is not a valid mesh (see ``TetMesh.from_arrays``).
    """
    p = Path(path)
    if embedded not in EMBEDDED_CHOICES:
        raise ValueError(
            f"embedded must be one of {', '.join(EMBEDDED_CHOICES)}, got {embedded!r}"
        )
    _require_file(p)
    raw = _read_raw(p, mesh_format(p))
    try:
        return _from_meshio(raw).with_embedded(embedded)
    except InvalidMeshError as err:
        raise InvalidMeshError(f"{p}: {err}") from None
    except MeshReadError as err:
        raise MeshReadError(f"{p}: {err}") from None
    except (IndexError, KeyError, TypeError, ValueError) as err:
        # e.g. cell data that does not match the cell blocks
        reason = f"its data is inconsistent ({_reason(err)})"
        raise _corrupt(p, mesh_format(p), reason) from None


def _from_meshio(raw: Any) -> TetMesh:
    points = np.asarray(raw.points)
    if points.ndim != 2 or points.shape[1] != 3:
        dim = points.shape[1] if points.ndim == 2 else points.ndim
        raise InvalidMeshError(
            f"points are {dim}-D (shape {points.shape}); a tetrahedral mesh needs "
            "3-D points (x, y, z)"
        )
    counts: dict[str, int] = {}
    for block in raw.cells:
        counts[block.type] = counts.get(block.type, 0) + len(block.data)
    if not counts.get("tetra"):
        found = ", ".join(f"{n} {t}" for t, n in sorted(counts.items())) or "none"
        if any(t.startswith("tetra") for t in counts):
            raise MeshReadError(
                f"only linear tetrahedra ('tetra', 4 nodes) are supported (its "
                f"cells: {found}); convert the mesh to linear tets first"
            )
        raise MeshReadError(
            f"no tetrahedra in the file (its cells: {found}); odt needs a volume "
            "mesh of linear tetrahedra"
        )
    names = list(raw.cell_data)
    tet_parts: list[npt.NDArray[Any]] = []
    tet_data: dict[str, list[npt.NDArray[Any]]] = {name: [] for name in names}
    extra: list[CellBlock] = []
    triangles: list[npt.NDArray[Any]] = []
    for i, block in enumerate(raw.cells):
        data = {name: np.asarray(raw.cell_data[name][i]) for name in names}
        if block.type == "tetra":
            tet_parts.append(np.asarray(block.data))
            for name in names:
                tet_data[name].append(data[name])
        else:
            extra.append(CellBlock(block.type, np.asarray(block.data), data))
            if block.type == "triangle":
                triangles.append(np.asarray(block.data))
    tets = np.concatenate(tet_parts)
    cell_data = {name: np.concatenate(parts) for name, parts in tet_data.items()}
    regions = region_ids(cell_data)
    faces = np.concatenate(triangles) if triangles else None
    if (
        faces is not None
        and len(faces)
        and (faces.min() < 0 or faces.max() >= len(points))
    ):
        raise InvalidMeshError(
            f"triangles use point indices {faces.min()}..{faces.max()}, "
            f"but there are {len(points)} points"
        )
    return TetMesh.from_arrays(
        points,
        tets,
        regions=regions,
        cell_data=cell_data,
        embedded_faces=faces,
        extra_cells=tuple(extra),
        point_data={k: np.asarray(v) for k, v in raw.point_data.items()},
    )


def region_ids(
    cell_data: Mapping[str, npt.NDArray[Any]],
) -> npt.NDArray[np.int64] | None:
    """Combine the integer tag arrays of the tets into one region id per tet.

    Two tets are in the same region when they agree on every integer array with at
    most ``MAX_REGION_TAGS`` distinct values.  Returns ``None`` when no array is a
    tag array (one region).
    """
    ids: npt.NDArray[np.int64] | None = None
    for values in cell_data.values():
        arr = np.asarray(values)
        if arr.ndim != 1 or not np.issubdtype(arr.dtype, np.integer):
            continue
        n_uniq, inverse = _dense_ranks(arr)
        if n_uniq > MAX_REGION_TAGS:
            continue
        if ids is None:
            ids = inverse
        elif n_uniq > 1:  # one value everywhere (ids * 1 + 0) splits nothing
            # the pair (region so far, this tag) as one dense id, in the
            # lexicographic order np.unique(axis=0) would give (5x faster)
            ids = _dense_ranks(ids * n_uniq + inverse)[1]
    return ids


def _dense_ranks(values: npt.NDArray[Any]) -> tuple[int, npt.NDArray[np.int64]]:
    """How many distinct ``values``, and the rank of each among them: the length
    of ``np.unique(values)`` and its ``return_inverse``, by a count when the
    values span a short range (tags do; 1M tets: 4 ms instead of 30)."""
    if len(values) == 0:
        return 0, np.zeros(0, dtype=np.int64)
    lo, hi = int(values.min()), int(values.max())
    if lo == hi:  # one tag for all (a single region): nothing to count
        return 1, np.zeros(len(values), dtype=np.int64)
    if hi - lo > 4 * len(values) + 1024:
        uniq, inverse = np.unique(values, return_inverse=True)
        return len(uniq), inverse.reshape(-1).astype(np.int64)
    offset = values.astype(np.int64) - lo
    present = np.bincount(offset, minlength=hi - lo + 1) > 0
    rank = np.cumsum(present) - 1
    return int(rank[-1]) + 1, rank[offset]


def to_meshio(
    mesh: TetMesh,
    extra_cell_data: Mapping[str, npt.NDArray[Any]] | None = None,
    *,
    file_format: str | None = None,
) -> Any:
    """Return a ``meshio.Mesh`` of ``mesh``: tets first, then the carried cells.

    ``extra_cell_data`` adds per-tet arrays (e.g. quality); carried cell blocks get
    zeros for arrays they do not have.  For Gmsh output the regions become
    ``gmsh:physical``/``gmsh:geometrical`` when the mesh has no such tags, and
    other arrays are written as ElementData (as plain Python numbers: meshio 5.3.5
    writes numpy 2 scalars by their repr, so point data goes the same way) only
    when the tets are the only cells (its reader cannot split ElementData over
    several cell blocks).
    """
    import meshio

    out = _output(mesh, extra_cell_data, file_format)
    return meshio.Mesh(
        out.points, out.cells, cell_data=out.cell_data, point_data=out.point_data
    )


def write_mesh(
    mesh: TetMesh,
    path: str | os.PathLike[str],
    *,
    extra_cell_data: Mapping[str, npt.NDArray[Any]] | None = None,
) -> None:
    """Write ``mesh`` atomically in the format its suffix names.

    The file is written to a temporary file in the target's folder, checked to
    hold every point and tet (see :func:`_check_written`), and only then renamed
    into place, so a failure or an interrupt leaves an existing file untouched
    and no partial file behind.  A replaced file keeps its permissions.

    Raises
    ------
    MeshWriteError
        Unknown suffix, missing or unwritable folder, a writer failure, or a file
        that does not read back.
    """
    p = Path(path)
    file_format = check_output(p)
    reader = FORMATS[_suffix(p)][0]
    out = _output(mesh, extra_cell_data, file_format)
    kwargs: dict[str, Any] = {}
    if file_format == "xdmf":
        kwargs["data_format"] = "XML"  # inline, so one file can be renamed atomically
    if file_format == "gmsh22":
        kwargs["binary"] = False

    def write(tmp: str) -> None:
        written = _write_fast(tmp, out, file_format)
        if written is None:
            import meshio  # heavy; only for formats the fast path does not write

            with _quiet():
                meshio.write(
                    tmp,
                    meshio.Mesh(
                        out.points,
                        out.cells,
                        cell_data=out.cell_data,
                        point_data=out.point_data,
                    ),
                    file_format=file_format,
                    **kwargs,
                )
        _check_written(Path(tmp), reader, mesh, written)

    write_atomically(p, file_format, write)


def _write_fast(tmp: str, out: _Output, file_format: str) -> Any | None:
    """Write with :mod:`odt_cli.fastio`; ``None`` if it leaves the mesh to meshio.

    The fast writers check everything before writing a byte, so ``None`` means
    nothing useful was written; meshio then writes (or refuses) as before.
    Otherwise the writer's account of what it wrote is returned: ``True``, or an
    object whose ``check(path)`` checks the file against it (see
    :func:`_check_written`).
    """
    writer = fastio.WRITERS.get(file_format) if FAST_IO else None
    if writer is None:
        return None
    try:
        written = writer(tmp, out.points, out.cells, out.cell_data, out.point_data)
    except fastio.Unsupported as err:
        logger.debug("fast %s writer left the mesh to meshio: %s", file_format, err)
        return None
    return True if written is None else written


def _check_written(tmp: Path, reader: str, mesh: TetMesh, written: Any) -> None:
    """Refuse a freshly written file unless it holds every point and tet.

    Where the writer gave an account of what it wrote (``.vtu``:
    :class:`odt_cli.fastio.vtu.VtuWritten`), the file on disk is checked against
    it: its XML parsed, every array decoded and compared with the array it was
    written from, its length.  That proves what a full read-back proves, that
    the file reads back to the mesh's arrays, at a tenth of the cost (1M tets:
    0.35 s).  Any other file is read back whole.
    """
    counts: dict[str, int] | None = None
    back: Any = None
    try:
        if hasattr(written, "check"):
            counts = written.check(tmp)
        else:
            back = _read_fast(tmp, reader)
            if back is None:
                import meshio

                with _quiet():
                    back = meshio.read(tmp, file_format=reader)
    except (Exception, SystemExit) as err:
        detail = _reason(err) if isinstance(err, Exception) else "unreadable"
        raise MeshWriteError(
            f"the written {reader} file did not read back ({detail}); the output "
            "was not written"
        ) from None
    if counts is not None:
        n_points, n_tets = int(written.n_points), counts.get("tetra", 0)
    else:
        n_points = len(back.points)
        n_tets = sum(len(b.data) for b in back.cells if b.type == "tetra")
    if n_points != mesh.n_points or n_tets != mesh.n_tets:
        raise MeshWriteError(
            f"the written {reader} file did not read back whole ({n_points} "
            f"of {mesh.n_points} points, {n_tets} of {mesh.n_tets} tets); the output "
            "was not written"
        )


def read_surface(
    path: str | os.PathLike[str],
) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.int64]]:
    """Read a closed triangle surface (STL, OBJ, OFF, PLY) as points and triangles.

    Duplicate vertices (as STL stores them) are welded exactly.

    Raises
    ------
    MeshReadError
        Unreadable file or no triangles.
    """
    p = Path(path)
    _require_file(p)
    fmt = SURFACE_FORMATS.get(_suffix(p))
    if fmt is None:
        known = ", ".join(sorted(SURFACE_FORMATS))
        raise MeshReadError(f"{p}: not a surface format; use one of {known}")
    raw = _read_raw(p, fmt)
    tris = [np.asarray(b.data) for b in raw.cells if b.type == "triangle"]
    if not tris:
        found = sorted({b.type for b in raw.cells}) or ["no cells"]
        raise MeshReadError(f"{p}: no triangles in the file (found {', '.join(found)})")
    points = np.asarray(raw.points, dtype=np.float64)[:, :3]
    faces = np.concatenate(tris).astype(np.int64)
    uniq, inverse = np.unique(points, axis=0, return_inverse=True)
    return uniq, inverse.reshape(-1)[faces]


# point-data names read as a size field when a .vtu/.vtk holds several arrays
SIZE_NAMES = ("size", "sizes", "h", "metric", "target_size")


def read_size_field(path: str | os.PathLike[str]) -> npt.NDArray[np.float64]:
    """Read one target size per vertex from a file (``odt improve --sizing FILE``).

    ``.sol``: an MMG/Medit ASCII solution with one scalar per vertex
    (``SolAtVertices``, type 1).  A mesh file (``.vtu``, ``.vtk``, ...): its one
    scalar point-data array, or the one named as in :data:`SIZE_NAMES`.  Values
    are returned as read; :func:`odt_cli.engine.sizing.check_sizes` checks them
    against the mesh.

    Raises
    ------
    MeshReadError
        The file is missing, not a scalar field, or malformed.
    """
    path = Path(path)
    if not path.is_file():
        raise MeshReadError(f"{path}: no such file")
    if _suffix(path) == ".sol":
        return _read_sol(path)
    mesh = read_mesh(path)
    scalars = {
        k: np.asarray(v, dtype=np.float64).reshape(len(v), -1)[:, 0]
        for k, v in mesh.point_data.items()
        if np.asarray(v).ndim == 1 or np.asarray(v).shape[1:] == (1,)
    }
    named = [k for k in scalars if k.lower() in SIZE_NAMES]
    if len(scalars) == 1:
        return next(iter(scalars.values()))
    if len(named) == 1:
        return scalars[named[0]]
    found = ", ".join(sorted(scalars)) or "none"
    raise MeshReadError(
        f"{path}: expected one scalar point-data array (or one named "
        f"{'/'.join(SIZE_NAMES)}) as the size field, found: {found}"
    )


def _read_sol(path: Path) -> npt.NDArray[np.float64]:
    try:
        tokens = path.read_text(encoding="ascii", errors="strict").split()
    except (OSError, UnicodeDecodeError) as err:
        raise MeshReadError(
            f"{path}: cannot read it as an ASCII MMG .sol file ({err})"
        ) from None
    lowered = [t.lower() for t in tokens]
    if "solatvertices" not in lowered:
        raise MeshReadError(f"{path}: no SolAtVertices section (not an MMG .sol?)")
    i = lowered.index("solatvertices")
    try:
        n, n_sol, kind = int(tokens[i + 1]), int(tokens[i + 2]), int(tokens[i + 3])
        if n_sol != 1 or kind != 1:
            raise MeshReadError(
                f"{path}: expected one scalar solution per vertex (types '1 1'), "
                f"found {n_sol} solution(s) of type {kind}"
            )
        values = np.array(tokens[i + 4 : i + 4 + n], dtype=np.float64)
    except (IndexError, ValueError) as err:
        raise MeshReadError(
            f"{path}: malformed SolAtVertices section ({err})"
        ) from None
    if len(values) != n:
        raise MeshReadError(
            f"{path}: SolAtVertices lists {n} values, found {len(values)}"
        )
    return values
