"""Surfaces in: check a closed triangle surface, then tetrahedralise it by fTetWild.

The only module that imports pytetwild (inside :func:`tetrahedralize_surface`:
pytetwild 0.3+ imports pyvista and vtk, which are heavy).  Everything here takes
arrays and returns arrays or a :class:`TetMesh`; files are read by ``io``.

fTetWild (Hu et al. 2020) meshes the volume inside a surface within an envelope
around it, so the tet boundary approximates the surface (to ``envelope`` times the
bounding-box diagonal) rather than reproducing its triangles.  It needs to know
what is inside, so the surface is checked first: every edge must be used by
exactly two triangles, and the triangles of each closed shell must agree on their
orientation.  Orientation is then normalised (outward normals, cavities inward)
and the tets fTetWild returns (negatively oriented) are re-oriented.
"""

from __future__ import annotations

import contextlib
import logging
import os
import tempfile
import threading
import time
from collections.abc import Iterator
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from .engine.mesh import TetMesh
from .errors import InvalidMeshError, UsageError

logger = logging.getLogger(__name__)

FloatArray = npt.NDArray[np.float64]
IndexArray = npt.NDArray[np.int64]

# Vertices closer than this fraction of the bounding-box diagonal are one vertex:
# CAD exporters write a shared corner as floats that differ in the last digits.
WELD_TOLERANCE = 1e-9
# fTetWild's default envelope, relative to the bounding-box diagonal.
DEFAULT_ENVELOPE = 1e-3
# fTetWild's default target edge length, relative to the bounding-box diagonal.
DEFAULT_EDGE_FACTOR = 0.05

TRIANGLE_EDGES = np.array([[0, 1], [1, 2], [2, 0]])

# fTetWild changes the working directory's contents (see _scratch_directory);
# the working directory is the process's, so one call at a time per process.
_CWD_LOCK = threading.Lock()


@dataclass(frozen=True)
class SurfaceSummary:
    """A closed surface ready for fTetWild, and what was repaired to get there.

    Attributes
    ----------
    points : (n, 3) float64
        Welded vertices, each used by some triangle.
    faces : (k, 3) int64
        Triangles with outward normals (inward on cavities).
    welded : int
        Vertices merged into another within ``WELD_TOLERANCE``.
    degenerate : int
        Triangles dropped because welding left them with a repeated vertex.
    flipped : int
        Triangles re-oriented to agree with their shell and face outward.
    shells : int
        Connected closed shells.
    """

    points: FloatArray
    faces: IndexArray
    welded: int
    degenerate: int
    flipped: int
    shells: int

    def as_dict(self) -> dict[str, int]:
        """Return the ``surface`` object of the ``--json`` report."""
        return {
            "points": len(self.points),
            "triangles": len(self.faces),
            "welded": self.welded,
            "degenerate": self.degenerate,
            "flipped": self.flipped,
            "shells": self.shells,
        }


@dataclass(frozen=True)
class GenerateResult:
    """The tet mesh fTetWild made from a surface."""

    mesh: TetMesh
    surface: SurfaceSummary
    edge_length: float
    seconds: float


def weld_vertices(
    points: npt.ArrayLike, faces: npt.ArrayLike, *, tol: float = WELD_TOLERANCE
) -> tuple[FloatArray, IndexArray, int]:
    """Merge vertices closer than ``tol`` times the bounding-box diagonal.

    Returns
    -------
    points : (n', 3) float64
        One vertex per cluster (its first member), unused vertices dropped.
    faces : (k, 3) int64
        Re-indexed triangles.
    welded : int
        How many used vertices were merged into another.
    """
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components
    from scipy.spatial import cKDTree

    pts = np.asarray(points, dtype=np.float64)
    tri = np.asarray(faces, dtype=np.int64)
    used = np.unique(tri)
    sub = pts[used]
    diag = float(np.linalg.norm(sub.max(axis=0) - sub.min(axis=0))) if len(sub) else 0
    pairs = cKDTree(sub).query_pairs(tol * diag, output_type="ndarray")
    n = len(sub)
    graph = coo_matrix((np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])), shape=(n, n))
    n_clusters, label = connected_components(graph, directed=False)
    first = np.full(n_clusters, n, dtype=np.int64)
    np.minimum.at(first, label, np.arange(n))
    remap = np.full(len(pts), -1, dtype=np.int64)
    remap[used] = label
    return sub[first], remap[tri], n - n_clusters


def _edge_use(faces: IndexArray) -> tuple[IndexArray, IndexArray, IndexArray]:
    """Undirected edges of ``faces``: (edge of each half-edge, counts, directions).

    ``direction`` is +1 where the half-edge runs from the lower vertex index to the
    higher, -1 otherwise.
    """
    half = faces[:, TRIANGLE_EDGES].reshape(-1, 2)
    lo, hi = half.min(axis=1), half.max(axis=1)
    keys = lo * (int(faces.max()) + 1) + hi
    _, edge_of, counts = np.unique(keys, return_inverse=True, return_counts=True)
    direction = np.where(half[:, 0] < half[:, 1], 1, -1)
    return edge_of.reshape(-1), counts, direction


def check_closed(faces: npt.ArrayLike) -> None:
    """Refuse a surface that does not enclose a volume.

    Raises
    ------
    InvalidMeshError
        ``open surface: N boundary edges`` (edges of one triangle) or
        ``non-manifold: N edges shared by more than two triangles``.
    """
    tri = np.asarray(faces, dtype=np.int64)
    if len(tri) < 4:
        raise InvalidMeshError(
            f"open surface: {len(tri)} triangles cannot enclose a volume (a closed "
            "surface has at least 4)"
        )
    _, counts, _ = _edge_use(tri)
    many = int(np.count_nonzero(counts > 2))
    if many:
        dup = len(tri) - len(np.unique(np.sort(tri, axis=1), axis=0))
        also = f" ({dup} triangles are listed twice)" if dup else ""
        raise InvalidMeshError(
            f"non-manifold: {many} edges shared by more than two triangles{also}; "
            "a closed surface has exactly two triangles at every edge"
        )
    single = int(np.count_nonzero(counts == 1))
    if single:
        raise InvalidMeshError(
            f"open surface: {single} boundary edges (used by one triangle); close "
            "the holes first (every edge of a closed surface has two triangles)"
        )


def orient_faces(
    points: npt.ArrayLike, faces: npt.ArrayLike
) -> tuple[IndexArray, int, int]:
    """Orient a closed manifold surface: consistent per shell, enclosing volume.

    Each connected shell is made consistent (neighbouring triangles traverse their
    shared edge in opposite directions) and then faces outward when it is nested
    in an even number of other shells, inward (a cavity) when odd.

    Returns
    -------
    faces : (k, 3) int64
    flipped : int
        How many triangles were reversed.
    shells : int
        How many connected shells the surface has.

    Raises
    ------
    InvalidMeshError
        A shell is not orientable.
    """
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    pts = np.asarray(points, dtype=np.float64)
    tri = np.asarray(faces, dtype=np.int64)
    k = len(tri)
    edge_of, _, direction = _edge_use(tri)
    # the two half-edges of each edge (check_closed guarantees exactly two)
    order = np.argsort(edge_of, kind="stable")
    a, b = order[0::2], order[1::2]
    ta, tb = a // 3, b // 3
    same_way = direction[a] == direction[b]  # then one of the two must flip
    # signed graph on 2k nodes (triangle t kept = t, flipped = t + k): agreeing
    # triangles connect kept-kept and flipped-flipped, disagreeing ones cross
    rows = np.concatenate([ta, ta + k])
    cols = np.concatenate(
        [np.where(same_way, tb + k, tb), np.where(same_way, tb, tb + k)]
    )
    graph = coo_matrix((np.ones(len(rows)), (rows, cols)), shape=(2 * k, 2 * k))
    _, label = connected_components(graph, directed=False)
    if (label[:k] == label[k:]).any():
        bad = int(np.count_nonzero(label[:k] == label[k:]))
        raise InvalidMeshError(
            f"non-orientable surface: {bad} triangles belong to a shell with no "
            "consistent inside and outside (a Moebius-like strip)"
        )
    n_shells, shell = connected_components(
        coo_matrix((np.ones(len(ta)), (ta, tb)), shape=(k, k)), directed=False
    )
    root = np.full(n_shells, k, dtype=np.int64)
    np.minimum.at(root, shell, np.arange(k))
    flip = label[:k] != label[root[shell]]  # agree with the shell's first triangle
    out = tri.copy()
    out[flip] = out[flip][:, ::-1]
    # each shell outward (positive enclosed volume), then cavities inward
    vol = _enclosed_volumes(pts, out, shell, n_shells)
    outward = np.where(vol < 0, -1, 1)
    out[outward[shell] < 0] = out[outward[shell] < 0][:, ::-1]
    if n_shells > 1:
        depth = _nesting_depths(pts, out, shell, n_shells)
        cavity = depth % 2 == 1
        out[cavity[shell]] = out[cavity[shell]][:, ::-1]
    flipped = int(np.count_nonzero((out != tri).any(axis=1)))
    return out, flipped, int(n_shells)


def _enclosed_volumes(
    points: FloatArray, faces: IndexArray, shell: IndexArray, n_shells: int
) -> FloatArray:
    """Signed volume enclosed by each shell (divergence theorem, per triangle)."""
    p = points[faces]
    p = p - points.mean(axis=0)  # less cancellation far from the origin
    six_v = np.einsum("ij,ij->i", p[:, 0], np.cross(p[:, 1], p[:, 2]))
    return np.bincount(shell, weights=six_v, minlength=n_shells) / 6.0


def _nesting_depths(
    points: FloatArray, faces: IndexArray, shell: IndexArray, n_shells: int
) -> IndexArray:
    """How many other (outward) shells contain each shell, by winding numbers."""
    depth = np.zeros(n_shells, dtype=np.int64)
    probe = points[faces[np.unique(shell, return_index=True)[1], 0]]  # one per shell
    lo = np.full((n_shells, 3), np.inf)
    hi = np.full((n_shells, 3), -np.inf)
    corners = points[faces]
    np.minimum.at(lo, shell, corners.min(axis=1))
    np.maximum.at(hi, shell, corners.max(axis=1))
    for s in range(n_shells):
        q = probe[s]
        around = ((lo <= q) & (q <= hi)).all(axis=1)
        around[s] = False
        if not around.any():
            continue
        near = around[shell]
        angles = _solid_angles(q, corners[near])
        winding = np.bincount(shell[near], weights=angles, minlength=n_shells)
        depth[s] = int(np.count_nonzero(np.abs(winding / (4 * np.pi)) > 0.5))
    return depth


def _solid_angles(q: FloatArray, tri_points: FloatArray) -> FloatArray:
    """Signed solid angle of each triangle seen from ``q``.

    Van Oosterom & Strackee (1983); a closed outward surface sums to 4 pi around
    a point inside it and to 0 around a point outside.
    """
    a, b, c = (tri_points[:, i] - q for i in range(3))
    la, lb, lc = (np.linalg.norm(v, axis=1) for v in (a, b, c))
    det = np.einsum("ij,ij->i", a, np.cross(b, c))
    den = (
        la * lb * lc
        + np.einsum("ij,ij->i", a, b) * lc
        + np.einsum("ij,ij->i", a, c) * lb
        + np.einsum("ij,ij->i", b, c) * la
    )
    return 2.0 * np.arctan2(det, den)


def prepare_surface(points: npt.ArrayLike, faces: npt.ArrayLike) -> SurfaceSummary:
    """Weld, drop collapsed triangles, check closed and manifold, orient.

    Raises
    ------
    InvalidMeshError
        No triangles, non-finite coordinates, an open, non-manifold or
        non-orientable surface.
    """
    pts = np.asarray(points, dtype=np.float64)
    tri = np.asarray(faces)
    if pts.ndim != 2 or pts.shape[1] != 3:
        raise InvalidMeshError(f"points must have shape (n, 3), got {pts.shape}")
    if tri.ndim != 2 or tri.shape[1] != 3 or len(tri) == 0:
        raise InvalidMeshError(
            f"faces must be triangles, shape (k, 3) with k > 0; got {tri.shape}"
        )
    if not np.issubdtype(tri.dtype, np.integer):
        raise InvalidMeshError(f"triangle indices must be integers, got {tri.dtype}")
    tri = tri.astype(np.int64)
    if tri.min() < 0 or tri.max() >= len(pts):
        raise InvalidMeshError(
            f"triangles use point indices {tri.min()}..{tri.max()}, but there are "
            f"{len(pts)} points"
        )
    if not np.isfinite(pts[np.unique(tri)]).all():
        raise InvalidMeshError("the surface has NaN or infinite coordinates")
    pts, tri, welded = weld_vertices(pts, tri)
    srt = np.sort(tri, axis=1)
    collapsed = (srt[:, 1:] == srt[:, :-1]).any(axis=1)
    degenerate = int(np.count_nonzero(collapsed))
    tri = tri[~collapsed]
    check_closed(tri)
    tri, flipped, n_shells = orient_faces(pts, tri)
    used, tri = np.unique(tri, return_inverse=True)  # drop welded-away vertices
    tri = tri.reshape(-1, 3)
    pts = pts[used]
    return SurfaceSummary(
        points=pts,
        faces=tri,
        welded=welded,
        degenerate=degenerate,
        flipped=flipped,
        shells=n_shells,
    )


def tetrahedralize_surface(
    surface: SurfaceSummary,
    *,
    edge_length: float | None = None,
    envelope: float = DEFAULT_ENVELOPE,
    threads: int = 0,
) -> tuple[FloatArray, IndexArray]:
    """Tetrahedralise a prepared surface with fTetWild (through pytetwild).

    Parameters
    ----------
    surface : SurfaceSummary
        From :func:`prepare_surface`.
    edge_length : float, optional
        Target edge length in the surface's units; default 1/20 of the
        bounding-box diagonal (fTetWild's default).
    envelope : float
        How far the tet boundary may be from the surface, relative to the
        bounding-box diagonal.
    threads : int
        fTetWild's threads; 0 uses every core.

    Returns
    -------
    points : (n, 3) float64
    tets : (m, 4) int64
        Positively oriented, every point used.

    Raises
    ------
    UsageError
        pytetwild cannot be imported.
    InvalidMeshError
        fTetWild fails or returns no tetrahedra.
    """
    try:
        import pytetwild
    except ImportError as err:
        raise UsageError(
            f"surfaces need pytetwild, which failed to import ({err}); install it "
            "with pip install 'pytetwild>=0.2.3,<0.3' (0.3 and later also need "
            "pip install pyvista)"
        ) from None
    try:
        with _scratch_directory():
            v, c = pytetwild.tetrahedralize(
                np.ascontiguousarray(surface.points),
                np.ascontiguousarray(surface.faces, dtype=np.int32),
                edge_length_abs=None if edge_length is None else float(edge_length),
                epsilon=float(envelope),
                num_threads=int(threads),
                quiet=True,
            )
    except Exception as err:  # the C++ side raises RuntimeError, ValueError, ...
        raise InvalidMeshError(
            f"fTetWild failed on the surface ({type(err).__name__}: {err})"
        ) from None
    points = np.asarray(v, dtype=np.float64).reshape(-1, 3)
    tets = np.asarray(c, dtype=np.int64).reshape(-1, 4)
    if len(tets) == 0:
        raise InvalidMeshError(
            "fTetWild returned no tetrahedra; is the surface closed around a volume "
            "larger than the envelope?"
        )
    used, tets = np.unique(tets, return_inverse=True)
    tets = tets.reshape(-1, 4)
    points = points[used]
    tp = points[tets]
    negative = np.linalg.det(tp[:, 1:] - tp[:, :1]) < 0
    tets[negative] = tets[negative][:, [0, 1, 3, 2]]  # fTetWild's are negative
    return points, tets


@contextlib.contextmanager
def _scratch_directory() -> Iterator[None]:
    """Run in a private temporary working directory, then remove it.

    fTetWild writes ``__tracked_surface.stl`` into the working directory on every
    call (pytetwild 0.2-0.4), which must not litter the user's folder, fail in a
    read-only one, or race with another process in the same folder.  Callers in
    other threads must not rely on the working directory meanwhile: the CLI
    hands its tasks absolute paths when they may run in threads.
    """
    with _CWD_LOCK, tempfile.TemporaryDirectory(prefix="odt-tetwild-") as scratch:
        try:
            old = os.getcwd()
        except OSError:  # the working directory was deleted: nothing to litter
            yield
            return
        os.chdir(scratch)
        try:
            yield
        finally:
            os.chdir(old)


def generate(
    points: npt.ArrayLike,
    faces: npt.ArrayLike,
    *,
    edge_length: float | None = None,
    envelope: float = DEFAULT_ENVELOPE,
    threads: int = 0,
) -> GenerateResult:
    """Tetrahedralise the closed triangle surface ``(points, faces)``.

    Parameters
    ----------
    points : (n, 3) float64
    faces : (k, 3) int
    edge_length, envelope, threads
        See :func:`tetrahedralize_surface`.

    Returns
    -------
    GenerateResult
        ``mesh`` holds positively oriented tets; ``surface`` says what was
        repaired (welded vertices, dropped collapsed triangles, flipped ones).

    Raises
    ------
    InvalidMeshError
        The surface is open, non-manifold or non-orientable, or fTetWild fails.
    UsageError
        pytetwild is missing, or ``edge_length`` or ``envelope`` is not positive.
    """
    if edge_length is not None and not edge_length > 0:
        raise UsageError(f"edge length must be positive, got {edge_length}")
    if not 0 < envelope < 1:
        raise UsageError(f"envelope must be between 0 and 1, got {envelope}")
    start = time.perf_counter()
    surface = prepare_surface(points, faces)
    for count, what in (
        (surface.welded, "vertices welded (closer than 1e-9 of the diagonal)"),
        (surface.degenerate, "collapsed triangles dropped"),
        (surface.flipped, "triangles re-oriented"),
    ):
        if count:
            logger.info("surface: %d %s", count, what)
    diag = float(np.linalg.norm(np.ptp(surface.points, axis=0)))
    pts, tets = tetrahedralize_surface(
        surface, edge_length=edge_length, envelope=envelope, threads=threads
    )
    mesh = TetMesh.from_arrays(pts, tets)
    return GenerateResult(
        mesh=mesh,
        surface=surface,
        edge_length=float(edge_length) if edge_length else DEFAULT_EDGE_FACTOR * diag,
        seconds=time.perf_counter() - start,
    )
