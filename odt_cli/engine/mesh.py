"""The one mesh type of the engine: :class:`TetMesh`.

A :class:`TetMesh` is validated and normalised once, by :meth:`TetMesh.from_arrays`,
then frozen: the engine returns new meshes (``with_*``) instead of mutating.  Derived
topology (neighbours, vertex stars, constrained faces, free vertices) is computed on
first use and cached on the instance, by the compiled kernels of
``csrc/topology.cpp``.  ``from_arrays`` keeps the face kinds its check yields (what
each local face is: boundary, interface, listed), from which every face mask
derives; the neighbours, 8 times their size, are matched again when asked for.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field, replace
from functools import cached_property
from typing import Any

import numpy as np
import numpy.typing as npt

from odt_cli.errors import InvalidMeshError

from . import core, topology

_core = core.load()

FloatArray = npt.NDArray[np.float64]
IndexArray = npt.NDArray[np.int64]
BoolArray = npt.NDArray[np.bool_]

# Volumes, energies and qualities raise lengths to powers up to 6; beyond these
# bounds they overflow or underflow float64, so such meshes are refused, not
# silently scored 0 or NaN.  Anything real (nanometres to light years) is inside.
MAX_COORDINATE = 1e30
MIN_EXTENT = 1e-30

# What a mesh's listed triangles are (``TetMesh.with_embedded``, ``--embedded``).
EMBEDDED_CHOICES = ("keep", "ignore")

# The cached properties of a TetMesh that depend on its tets alone.
_TETS_ONLY = ("neighbors", "boundary_faces", "vertex_stars")


@dataclass(frozen=True)
class CellBlock:
    """Cells other than tetrahedra (triangles, lines, ...), carried unchanged.

    The vertex set of a mesh never changes, so their connectivity stays valid.
    """

    cell_type: str
    data: npt.NDArray[Any]
    cell_data: Mapping[str, npt.NDArray[Any]] = field(default_factory=dict)


@dataclass(frozen=True, eq=False)  # eq=False: `==` on arrays is ambiguous
class TetMesh:
    """A tetrahedral mesh with the faces that must never change.

    Attributes
    ----------
    points : (n, 3) float64
    tets : (m, 4) int64
        Positively oriented: ``det(p1 - p0, p2 - p0, p3 - p0) >= 0``.
    regions : (m,) int64
        Region (material) id of each tet; faces between different ids are kept.
    cell_data : mapping of str to (m, ...) arrays
        Per-tet arrays carried by name (region tags among them).
    embedded_faces : (k, 3) int64
        Triangles listed in the input that must stay faces of the mesh.
    extra_cells : tuple of CellBlock
        Non-tet cells of the input, written back unchanged.
    point_data : mapping of str to (n, ...) arrays
    n_reoriented : int
        How many tets of the input were stored with negative orientation.
    """

    points: FloatArray
    tets: IndexArray
    regions: IndexArray
    cell_data: Mapping[str, npt.NDArray[Any]] = field(default_factory=dict)
    embedded_faces: IndexArray = field(
        default_factory=lambda: np.zeros((0, 3), dtype=np.int64)
    )
    extra_cells: tuple[CellBlock, ...] = ()
    point_data: Mapping[str, npt.NDArray[Any]] = field(default_factory=dict)
    n_reoriented: int = 0

    def __post_init__(self) -> None:
        n, m = len(self.points), len(self.tets)
        if self.points.ndim != 2 or self.points.shape[1] != 3:
            raise InvalidMeshError(
                f"points must have shape (n, 3), got {self.points.shape}"
            )
        if self.tets.ndim != 2 or self.tets.shape[1] != 4:
            raise InvalidMeshError(
                f"tets must have shape (m, 4), got {self.tets.shape}"
            )
        if m == 0:
            raise InvalidMeshError("the mesh has no tetrahedra")
        lo, hi = int(self.tets.min()), int(self.tets.max())
        if lo < 0 or hi >= n:
            raise InvalidMeshError(
                f"tets use point indices {lo}..{hi}, but there are {n} points"
            )
        if self.regions.shape != (m,):
            raise InvalidMeshError(
                f"regions must have shape ({m},), got {self.regions.shape}"
            )
        for name, values in self.cell_data.items():
            if len(values) != m:
                raise InvalidMeshError(
                    f"cell data {name!r} has {len(values)} values for {m} tets"
                )
        for array in (self.points, self.tets, self.regions, self.embedded_faces):
            array.flags.writeable = False

    @classmethod
    def from_arrays(
        cls,
        points: npt.ArrayLike,
        tets: npt.ArrayLike,
        *,
        regions: npt.ArrayLike | None = None,
        cell_data: Mapping[str, npt.ArrayLike] | None = None,
        embedded_faces: npt.ArrayLike | None = None,
        extra_cells: tuple[CellBlock, ...] = (),
        point_data: Mapping[str, npt.ArrayLike] | None = None,
    ) -> TetMesh:
        """Copy, cast, validate and orient the arrays of a mesh.

        Tets stored with negative orientation are re-oriented by swapping two
        vertices; how many were is kept in ``n_reoriented``.

        Raises
        ------
        InvalidMeshError
            On wrong shapes, non-finite coordinates, indices out of range,
            coordinates beyond ``MAX_COORDINATE`` or tets spanning less than
            ``MIN_EXTENT``, a tet that repeats a vertex, duplicate tets or a face
            shared by more than two tets.
        """
        try:
            pts = np.array(points, dtype=np.float64)
        except (TypeError, ValueError) as err:
            raise InvalidMeshError(
                f"point coordinates must be numbers ({err})"
            ) from None
        if pts.ndim != 2 or pts.shape[1] != 3:
            raise InvalidMeshError(
                f"points must be 3-D, shape (n, 3); got shape {pts.shape}"
            )
        bad = ~np.isfinite(pts).all(axis=1)
        if bad.any():
            first = int(np.argmax(bad))
            raise InvalidMeshError(
                f"found {_plural(int(bad.sum()), 'point')} with NaN or infinite "
                f"coordinates (first: point {first} at {pts[first].tolist()}); "
                "every coordinate must be a finite number"
            )
        tet_arr = np.asarray(tets)
        if tet_arr.ndim != 2 or tet_arr.shape[1] != 4:
            raise InvalidMeshError(f"tets must have shape (m, 4), got {tet_arr.shape}")
        if len(tet_arr) == 0:
            raise InvalidMeshError("the mesh has no tetrahedra")
        if not np.issubdtype(tet_arr.dtype, np.integer):
            raise InvalidMeshError(f"tet indices must be integers, got {tet_arr.dtype}")
        tet_arr = tet_arr.astype(np.int64)  # copies; also fixes byte order
        n = len(pts)
        lo, hi = int(tet_arr.min()), int(tet_arr.max())
        if lo < 0 or hi >= n:
            outside = ((tet_arr < 0) | (tet_arr >= n)).any(axis=1)
            first = int(np.argmax(outside))
            raise InvalidMeshError(
                f"tets use point indices {lo}..{hi}, but there are {n} points "
                f"(valid: 0..{n - 1}); {_plural(int(outside.sum()), 'tet')} out of "
                f"range, first: tet {first} = {tet_arr[first].tolist()}"
            )
        used_mask = np.zeros(n, dtype=bool)
        used_mask[tet_arr.reshape(-1)] = True
        used = pts[used_mask]  # unused points are carried, never computed with
        big = float(np.abs(used).max())
        if big > MAX_COORDINATE:
            raise InvalidMeshError(
                f"coordinates reach {big:.3g}, beyond the {MAX_COORDINATE:.0e} odt "
                "can compute with (volumes and qualities would overflow); rescale "
                "the mesh"
            )
        extent = float((used.max(axis=0) - used.min(axis=0)).max())
        if extent < MIN_EXTENT:
            raise InvalidMeshError(
                f"the tets span only {extent:.3g} (at least {MIN_EXTENT:.0e} is "
                "needed: volumes would underflow); rescale the mesh"
            )
        # one compiled face-matching pass checks the tets and gives the neighbours;
        # the numpy checks below run only to word the error of a bad mesh
        nbr, status = topology.match_faces(tet_arr, n)
        if status & topology.REPEATED_VERTEX:
            _check_repeated(tet_arr)
        try:
            topology.check_key_range(n)
        except ValueError as err:  # too many points for exact face keys
            raise InvalidMeshError(f"the mesh is too large: {err}") from None
        if status & topology.SHARED_FACE:
            _check_manifold(np.sort(tet_arr, axis=1), n)
        negative = _negative_tets(pts, tet_arr)
        tet_arr[negative] = tet_arr[negative][:, [0, 1, 3, 2]]
        # swapping local vertices 2 and 3 swaps local faces 2 and 3
        nbr[negative] = nbr[negative][:, [0, 1, 3, 2]]
        m = len(tet_arr)
        reg = (
            np.zeros(m, dtype=np.int64)
            if regions is None
            else np.asarray(regions).astype(np.int64).reshape(-1)
        )
        data = {k: np.array(v) for k, v in (cell_data or {}).items()}
        emb = (
            np.zeros((0, 3), dtype=np.int64)
            if embedded_faces is None
            else np.asarray(embedded_faces).astype(np.int64).reshape(-1, 3)
        )
        if len(emb) and (emb.min() < 0 or emb.max() >= n):
            raise InvalidMeshError(
                f"triangles use point indices {emb.min()}..{emb.max()}, "
                f"but there are {n} points"
            )
        mesh = cls(
            points=pts,
            tets=tet_arr,
            regions=reg,
            cell_data=data,
            embedded_faces=emb,
            extra_cells=extra_cells,
            point_data={k: np.array(v) for k, v in (point_data or {}).items()},
            n_reoriented=int(negative.sum()),
        )
        # the face kinds from the neighbours at hand: every later use of the
        # topology (locks, counts, boundary) starts from them, and the mesh need
        # not keep the neighbours (8 bytes a face) for it
        mesh.__dict__["face_kinds"] = topology.face_kinds(
            tet_arr, nbr, reg, mesh.embedded_keys, n
        )
        return mesh

    # ----------------------------------------------------------------- sizes
    @property
    def n_points(self) -> int:
        """Number of points."""
        return len(self.points)

    @property
    def n_tets(self) -> int:
        """Number of tetrahedra."""
        return len(self.tets)

    # -------------------------------------------------------------- topology
    @cached_property
    def neighbors(self) -> IndexArray:
        """(m, 4) int64: the tet across local face k, ``-1`` on the boundary."""
        return topology.tet_neighbors(self.tets, self.n_points)

    @cached_property
    def boundary_faces(self) -> IndexArray:
        """(k, 3) int64: faces with a single tet, outward-oriented."""
        t, k = np.nonzero(self.face_kinds & topology.FACE_BOUNDARY)
        return self.tets[t[:, None], topology.TET_FACES[k]]  # as topology's

    @cached_property
    def vertex_stars(self) -> tuple[IndexArray, IndexArray]:
        """The tets around each vertex as a CSR pair ``(indptr, indices)``."""
        return topology.vertex_tets(self.tets, self.n_points)

    @cached_property
    def embedded_keys(self) -> npt.NDArray[np.int64]:
        """Sorted unique keys of the embedded triangles (see ``face_keys``)."""
        if len(self.embedded_faces) == 0:
            return np.zeros(0, dtype=np.int64)
        return np.unique(topology.face_keys(self.embedded_faces, self.n_points))

    @cached_property
    def face_kinds(self) -> npt.NDArray[np.int8]:
        """(m, 4) int8: what each local face is (``topology.face_kinds`` bits:
        boundary, interface, listed), from which the face masks below derive.

        From the cached neighbours if there are any, else from neighbours it
        does not keep."""
        nbr = self.__dict__.get("neighbors")
        if nbr is None:
            nbr = topology.tet_neighbors(self.tets, self.n_points)
        return topology.face_kinds(
            self.tets, nbr, self.regions, self.embedded_keys, self.n_points
        )

    @cached_property
    def embedded_only_faces(self) -> BoolArray:
        """(m, 4) bool: faces locked only because the input lists them.

        A listed triangle inside the volume between two tets of one region: the
        constraint that ``with_embedded("ignore")`` releases (a listed boundary or
        interface triangle is locked anyway).  Each such face is marked from both
        of its tets.
        """
        return np.asarray(self.face_kinds == topology.FACE_LISTED)

    @cached_property
    def embedded_only_vertex_mask(self) -> BoolArray:
        """(n,) bool: vertices fixed only by ``embedded_only_faces`` (on one of
        them and on no other locked face): ``with_embedded("ignore")`` frees them."""
        only = self.embedded_only_faces
        on_listed = self._vertices_of(only)
        return on_listed & ~self._vertices_of(self.locked_faces & ~only)

    def _vertices_of(self, face_mask: BoolArray) -> BoolArray:
        """(n,) bool: the vertices of the local faces in ``face_mask`` (m, 4)."""
        return topology.vertex_masks(self.tets, face_mask, self.n_points)[1]

    def _face_keys_at(self, t: IndexArray, k: IndexArray) -> npt.NDArray[np.int64]:
        """Keys (``topology.face_keys``) of the local faces ``k`` of tets ``t``."""
        return topology.face_keys(
            self.tets[t[:, None], topology.TET_FACES[k]], self.n_points
        )

    @cached_property
    def embedded_face_count(self) -> int:
        """Number of listed triangles inside the volume that only the listing
        locks (see ``embedded_only_faces``)."""
        listed = self.face_kinds == topology.FACE_LISTED  # embedded_only_faces
        return int(np.count_nonzero(listed)) // 2

    @cached_property
    def locked_faces(self) -> BoolArray:
        """(m, 4) bool: faces that must never change (boundary, interface, embedded)."""
        return np.asarray(self.face_kinds != 0)

    @cached_property
    def constrained_faces(self) -> IndexArray:
        """(k, 3) int64: every locked face once, vertices sorted, rows sorted."""
        return topology.sorted_faces(self.tets, self.locked_faces)

    @cached_property
    def free_vertex_mask(self) -> BoolArray:
        """(n,) bool: vertices that may move (used, and on no locked face)."""
        used, on_locked = topology.vertex_masks(
            self.tets, self.locked_faces, self.n_points
        )
        return used & ~on_locked

    @cached_property
    def interface_face_count(self) -> int:
        """Number of faces between tets of different regions."""
        interface = self.face_kinds & topology.FACE_INTERFACE
        return int(np.count_nonzero(interface)) // 2

    # ----------------------------------------------------------------- copies
    def with_embedded(self, embedded: str) -> TetMesh:
        """Return the mesh with its listed triangles kept or released.

        Parameters
        ----------
        embedded : {"keep", "ignore"}
            ``"keep"``: every triangle the input lists stays a face (``self``).
            ``"ignore"``: only the boundary and the material interfaces stay; the
            listed triangles inside the volume (``embedded_only_faces``) are no
            constraint and are left out of the carried triangle cells, since they
            need not be faces of an improved mesh.

        Raises
        ------
        ValueError
            ``embedded`` is neither.
        """
        if embedded not in EMBEDDED_CHOICES:
            raise ValueError(
                f"embedded must be one of {', '.join(EMBEDDED_CHOICES)}, "
                f"got {embedded!r}"
            )
        if embedded == "keep" or len(self.embedded_faces) == 0:
            return self
        inner = np.unique(self._face_keys_at(*np.nonzero(self.embedded_only_faces)))
        blocks = []
        for block in self.extra_cells:
            if block.cell_type != "triangle" or len(inner) == 0:
                blocks.append(block)
                continue
            keys = topology.face_keys(np.asarray(block.data), self.n_points)
            keep = ~_in_sorted(keys, inner)
            blocks.append(
                CellBlock(
                    block.cell_type,
                    np.asarray(block.data)[keep],
                    {n: np.asarray(v)[keep] for n, v in block.cell_data.items()},
                )
            )
        out = replace(
            self,
            embedded_faces=np.zeros((0, 3), dtype=np.int64),
            extra_cells=tuple(blocks),
        )
        for name in _TETS_ONLY:  # same tets: what depends on them alone carries
            if name in self.__dict__:
                out.__dict__[name] = self.__dict__[name]
        if "face_kinds" in self.__dict__:  # the same faces, none of them listed
            kinds = self.face_kinds & (topology.FACE_BOUNDARY | topology.FACE_INTERFACE)
            out.__dict__["face_kinds"] = kinds.astype(np.int8)
        return out

    def with_points(self, points: npt.ArrayLike) -> TetMesh:
        """Return a copy with other coordinates (same connectivity)."""
        return replace(self, points=np.array(points, dtype=np.float64))

    def with_tets(self, tets: npt.ArrayLike, parent: npt.ArrayLike) -> TetMesh:
        """Return a copy with new tets; ``parent[i]`` is the old tet new tet i inherits.

        Regions and every cell-data array follow ``parent``.
        """
        parent_idx = np.asarray(parent, dtype=np.int64)
        return replace(
            self,
            tets=np.array(tets, dtype=np.int64),
            regions=self.regions[parent_idx],
            cell_data={k: v[parent_idx] for k, v in self.cell_data.items()},
        )


def _in_sorted(
    keys: npt.NDArray[np.int64], sorted_keys: npt.NDArray[np.int64]
) -> BoolArray:
    """Which ``keys`` are in ``sorted_keys`` (a binary search each)."""
    if len(sorted_keys) == 0:
        return np.zeros(len(keys), dtype=bool)
    at = np.minimum(np.searchsorted(sorted_keys, keys), len(sorted_keys) - 1)
    return np.asarray(sorted_keys[at] == keys)


def _signed_volumes(points: FloatArray, tets: IndexArray) -> FloatArray:
    p = points[tets]
    return np.linalg.det(p[:, 1:] - p[:, :1]) / 6.0


def _negative_tets(points: FloatArray, tets: IndexArray) -> BoolArray:
    """(m,) bool: ``_signed_volumes(points, tets) < 0``, without most of its work.

    The compiled core gives each tet's sign where a margin makes it certain
    (``orientation_signs``: the same as numpy's LU determinant whatever the
    rounding); numpy decides the few within the margin (nearly flat tets), so
    the result is that of ``np.linalg.det`` bit for bit, at 1/20 of its time.
    """
    signs = _core.orientation_signs(points, tets, core.threads())
    negative = signs < 0
    unsure = np.flatnonzero(signs == 0)
    if len(unsure):
        negative[unsure] = _signed_volumes(points, tets[unsure]) < 0
    return np.asarray(negative)


def _check_repeated(tets: IndexArray) -> None:
    """Refuse tets that list one vertex twice."""
    srt = np.sort(tets, axis=1)
    repeated = (srt[:, 1:] == srt[:, :-1]).any(axis=1)
    if repeated.any():
        first = int(np.argmax(repeated))
        raise InvalidMeshError(
            f"found {_plural(int(repeated.sum()), 'tet')} with a repeated vertex "
            f"(first: tet {first} = {tets[first].tolist()}); each tet needs "
            "four distinct vertices"
        )


def _plural(k: int, noun: str) -> str:
    """``"1 tet"``, ``"3 tets"``."""
    return f"{k} {noun}" if k == 1 else f"{k} {noun}s"


def _check_manifold(sorted_tets: IndexArray, n_points: int) -> None:
    """Refuse duplicate tets and faces used by more than two tets."""
    try:
        faces = sorted_tets[:, topology.TET_FACES].reshape(-1, 3)
        keys = topology.face_keys(faces, n_points)
    except ValueError as err:  # too many points for exact face keys
        raise InvalidMeshError(f"the mesh is too large: {err}") from None
    # two tets are the same tet when they share the face opposite their first
    # (smallest) vertex and that vertex: one lexsort over the m tets
    k0, c0 = keys[0::4], sorted_tets[:, 0]
    by_tet = np.lexsort((c0, k0))
    twin = (k0[by_tet[1:]] == k0[by_tet[:-1]]) & (c0[by_tet[1:]] == c0[by_tet[:-1]])
    dup = int(np.count_nonzero(twin))
    if dup:
        i = int(np.argmax(twin))
        a, b = sorted((int(by_tet[i]), int(by_tet[i + 1])))
        raise InvalidMeshError(
            f"found {_plural(dup, 'tet')} listed more than once (same four "
            f"vertices; first: tets {a} and {b} = {sorted_tets[a].tolist()}); "
            "remove the duplicates"
        )
    order = np.argsort(keys)  # any order: only runs of equal keys matter
    k = keys[order]
    same = k[1:] == k[:-1]
    over_mask = same[1:] & same[:-1]  # three tets in a row on one face
    over = int(np.unique(k[2:][over_mask]).size)
    if over:
        i = int(np.argmax(over_mask))
        t, local = divmod(int(order[i]), 4)
        face = sorted_tets[t, topology.TET_FACES[local]]
        raise InvalidMeshError(
            f"found {_plural(over, 'face')} shared by more than two tets (first: "
            f"the face on points {sorted(face.tolist())}); a valid mesh has at most "
            "two tets on each face"
        )
