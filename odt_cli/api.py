"""The scripting API: meshio meshes (or pyvista grids) in, the same kind out.

>>> import meshio, odt_cli
>>> mesh = meshio.read("in.vtu")
>>> better = odt_cli.improve(mesh, cycles=10)        # a meshio.Mesh
>>> odt_cli.stats(better)["radius_ratio"]["min"]    # the `odt stats --json` dict
>>> part = odt_cli.generate(meshio.read("part.stl"), edge_length=2.0)

Each function also takes a :class:`~odt_cli.engine.mesh.TetMesh` (and returns
one), and a ``pyvista.UnstructuredGrid`` or ``pyvista.PolyData`` when pyvista is
installed (and returns a ``pyvista.UnstructuredGrid``).  Nothing here reads or
writes files; :mod:`odt_cli.io` does (``read_mesh``, ``write_mesh``).
"""

from __future__ import annotations

import warnings
from typing import Any

import numpy as np
import numpy.typing as npt

from .engine.mesh import TetMesh
from .errors import InvalidMeshError, MeshReadError

__all__ = ["generate", "improve", "stats"]


def improve(
    mesh: Any,
    options: Any = None,
    *,
    edge_length: float | None = None,
    embedded: str = "keep",
    size_field: npt.ArrayLike | str | None = None,
    **option_kwargs: Any,
) -> Any:
    """Improve a tetrahedral mesh; return the improved mesh, of the same kind.

    Parameters
    ----------
    mesh : meshio.Mesh, pyvista.UnstructuredGrid or TetMesh
        A volume mesh of linear tets.  A closed triangle surface (a mesh with
        triangles and no tets, or a ``pyvista.PolyData``) is tetrahedralised by
        :func:`generate` first.
    options : ImproveOptions, optional
        The engine's settings; or pass them as keywords (``cycles=10``,
        ``seed=0``, ``quality="dihedral"``, ... see
        :class:`~odt_cli.engine.improve.ImproveOptions`).
    edge_length : float, optional
        Target edge length when ``mesh`` is a surface (see :func:`generate`).
    embedded : {"keep", "ignore"}
        What the triangles ``mesh`` lists inside the volume are: faces that stay
        (``"keep"``), or nothing (``"ignore"``: only the boundary and the
        material interfaces stay, and those triangles are left out of the
        result).  See ``TetMesh.with_embedded``.
    size_field : (n,) array or str, optional
        A target element size per vertex, or the name of a point-data array of
        ``mesh`` holding one; by default (``sizing="input"``) the input's own
        sizes are kept.

    Returns
    -------
    meshio.Mesh, pyvista.UnstructuredGrid or TetMesh
        The same vertices (fixed on the boundary and interfaces), positively
        oriented tets, every cell array of the input plus per-tet
        ``radius_ratio`` and ``min_dihedral`` (degrees); a TetMesh comes back
        without the quality arrays.

    Raises
    ------
    InvalidMeshError, MeshReadError
        Not a valid tet mesh (or not a closed surface).

    Warns
    -----
    UserWarning
        With each note of the run (``ImproveResult.notes``), for instance when
        listed interior triangles hold most of the bad tets.

    Examples
    --------
    >>> better = odt_cli.improve(meshio.read("in.msh"), cycles=5, seed=1)
    >>> better.cell_data["radius_ratio"][0].min()
    """
    from .engine.improve import ImproveOptions
    from .engine.improve import improve as run_improve

    if options is None:
        options = ImproveOptions(**option_kwargs)
    elif option_kwargs:
        raise TypeError("pass either options or keyword options, not both")
    kind = _kind(mesh)
    if _is_surface(mesh):
        tet_mesh = _generate_tets(mesh, edge_length=edge_length)
    else:
        tet_mesh = as_tetmesh(mesh)
    if isinstance(size_field, str):
        if size_field not in tet_mesh.point_data:
            names = ", ".join(sorted(tet_mesh.point_data)) or "none"
            raise InvalidMeshError(
                f"no point-data array {size_field!r} to take sizes from "
                f"(the mesh has: {names})"
            )
        size_field = tet_mesh.point_data[size_field]
    result = run_improve(
        tet_mesh.with_embedded(embedded), options, size_field=size_field
    )
    for note in result.notes.values():
        warnings.warn(note, UserWarning, stacklevel=2)
    if kind == "tetmesh":
        from .engine.quality import kept_measures

        kept_measures(result.mesh, release=True)  # no cell arrays to write
        return result.mesh
    return _export(result.mesh, kind, with_quality=True)


def stats(mesh: Any, *, threshold: float = 0.01) -> dict[str, Any]:
    """Return the quality figures of a tet mesh as the ``odt stats --json`` dict.

    Parameters
    ----------
    mesh : meshio.Mesh, pyvista.UnstructuredGrid or TetMesh
    threshold : float
        Count tets with radius ratio below this.

    Returns
    -------
    dict
        ``points``, ``tets``, ``inverted``, ``radius_ratio {min, mean, max}``,
        ``below {threshold, count}``, ``dihedral_deg {min, max}``, ... (schema 1).

    Examples
    --------
    >>> odt_cli.stats(meshio.read("in.vtu"))["radius_ratio"]
    {'min': 0.0013, 'mean': 0.588, 'max': 0.99}
    """
    from .engine.quality import summarize
    from .report import stats_dict

    return stats_dict(summarize(as_tetmesh(mesh), threshold=threshold))


def generate(
    surface: Any,
    *,
    edge_length: float | None = None,
    envelope: float = 1e-3,
    threads: int = 0,
) -> Any:
    """Tetrahedralise a closed triangle surface with fTetWild.

    Parameters
    ----------
    surface : meshio.Mesh, pyvista.PolyData or (points, faces)
        A closed, manifold triangle surface; duplicate vertices (as in STL) are
        welded, the orientation is normalised.
    edge_length : float, optional
        Target tet edge length, in the surface's units; default 1/20 of the
        bounding-box diagonal.
    envelope : float
        How far the tet boundary may stray from the surface, relative to the
        bounding-box diagonal (fTetWild's epsilon).
    threads : int
        fTetWild's threads; 0 uses every core.

    Returns
    -------
    meshio.Mesh, or pyvista.UnstructuredGrid for a pyvista input, or TetMesh
    for a ``(points, faces)`` tuple.

    Raises
    ------
    InvalidMeshError
        Open (``open surface: N boundary edges``), non-manifold or
        non-orientable surface, or fTetWild failed.

    Examples
    --------
    >>> vol = odt_cli.generate(meshio.read("part.stl"), edge_length=2.0)
    >>> better = odt_cli.improve(vol)
    """
    kind = "tetmesh" if isinstance(surface, tuple) else _kind(surface)
    mesh = _generate_tets(
        surface, edge_length=edge_length, envelope=envelope, threads=threads
    )
    return mesh if kind == "tetmesh" else _export(mesh, kind, with_quality=False)


# ----------------------------------------------------------------- conversion
def as_tetmesh(mesh: Any) -> TetMesh:
    """Convert a meshio.Mesh or pyvista grid to a :class:`TetMesh` (no copy of one).

    Raises
    ------
    MeshReadError
        No tetrahedra.
    InvalidMeshError
        Invalid indices, shapes or coordinates.
    """
    from .io import _from_meshio

    if isinstance(mesh, TetMesh):
        return mesh
    raw = _to_meshio_like(mesh)
    try:
        return _from_meshio(raw)
    except (IndexError, KeyError, TypeError, ValueError) as err:
        if isinstance(err, InvalidMeshError):
            raise
        raise InvalidMeshError(f"inconsistent mesh data ({err})") from None


def surface_arrays(surface: Any) -> tuple[npt.NDArray[np.float64], npt.NDArray[Any]]:
    """Return ``(points, faces)`` of a triangle surface (meshio, pyvista or tuple).

    Raises
    ------
    MeshReadError
        It has no triangles.
    """
    if isinstance(surface, tuple) and len(surface) == 2:
        return np.asarray(surface[0], dtype=np.float64), np.asarray(surface[1])
    raw = _to_meshio_like(surface)
    tris = [np.asarray(b.data) for b in raw.cells if b.type == "triangle"]
    if not tris:
        found = sorted({b.type for b in raw.cells}) or ["no cells"]
        raise MeshReadError(f"no triangles in the surface (found {', '.join(found)})")
    return np.asarray(raw.points, dtype=np.float64)[:, :3], np.concatenate(tris)


def _generate_tets(
    surface: Any,
    *,
    edge_length: float | None = None,
    envelope: float = 1e-3,
    threads: int = 0,
) -> TetMesh:
    from .tetwild import generate as run_generate

    points, faces = surface_arrays(surface)
    result = run_generate(
        points, faces, edge_length=edge_length, envelope=envelope, threads=threads
    )
    return result.mesh


def _is_pyvista(obj: Any) -> bool:
    return type(obj).__module__.split(".")[0] == "pyvista"


def _kind(obj: Any) -> str:
    if isinstance(obj, TetMesh):
        return "tetmesh"
    if _is_pyvista(obj):
        return "pyvista"
    if hasattr(obj, "points") and hasattr(obj, "cells"):
        return "meshio"
    raise TypeError(
        f"expected a meshio.Mesh, a pyvista grid or a TetMesh, got {type(obj).__name__}"
    )


def _to_meshio_like(obj: Any) -> Any:
    """A meshio.Mesh for meshio and pyvista inputs."""
    kind = _kind(obj)
    if kind == "pyvista":
        import pyvista  # noqa: TID251 - the one module that may

        if isinstance(obj, pyvista.PolyData):
            obj = obj.triangulate()
        return pyvista.to_meshio(obj)
    return obj


def _is_surface(obj: Any) -> bool:
    kind = _kind(obj)
    if kind == "tetmesh":
        return False
    if kind == "pyvista":
        import pyvista  # noqa: TID251 - the one module that may

        if isinstance(obj, pyvista.PolyData):
            return True
    raw = _to_meshio_like(obj)
    types = {b.type for b in raw.cells}
    return "triangle" in types and not any(t.startswith("tetra") for t in types)


def _export(mesh: TetMesh, kind: str, *, with_quality: bool) -> Any:
    from .io import to_meshio

    extra = None
    if with_quality:
        from .engine.quality import cell_quality_arrays, kept_measures

        # improve's checks measured its output already
        measures = kept_measures(mesh, release=True)
        extra = cell_quality_arrays(mesh.points, mesh.tets, measures=measures)
    out = to_meshio(mesh, extra)
    if kind == "pyvista":
        import pyvista  # noqa: TID251 - the one module that may

        return pyvista.from_meshio(out)
    return out
