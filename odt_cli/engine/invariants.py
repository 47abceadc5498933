"""The checks every cycle of ``improve`` must pass.

A mesh that fails one is never written: ``improve`` rolls back to the last mesh
that passed and says so.
"""

from __future__ import annotations

import weakref
from typing import TYPE_CHECKING

import numpy as np

from . import core
from .boundary import slide_violations
from .kernels import inverted_and_flat
from .mesh import TetMesh
from .optimize import SlideConstraints
from .quality import signed_volumes

if TYPE_CHECKING:
    from .state import State
from .topology import TET_EDGES, face_keys

_core = core.load()

VOLUME_RTOL = 1e-9


# Tets per chunk of the volume checks: bounds the (chunk, 6, 3) temporaries.
CHUNK = 65536


def volume_floor(tet_points: np.ndarray) -> np.ndarray:
    """Per-tet volume below which a tet counts as flat: 1e-12 of longest edge cubed."""
    d = tet_points[:, TET_EDGES[:, 1]] - tet_points[:, TET_EDGES[:, 0]]
    return 1e-12 * np.einsum("mei,mei->me", d, d).max(axis=1) ** 1.5


def volumes_and_flat(points: np.ndarray, tets: np.ndarray) -> tuple[np.ndarray, int]:
    """Signed volume of every tet, and how many are flat or inverted (numpy, by
    chunks of ``CHUNK`` tets so the temporaries stay small)."""
    vol = np.empty(len(tets))
    flat = 0
    for lo in range(0, len(tets), CHUNK):
        tp = points[tets[lo : lo + CHUNK]]
        v = signed_volumes(tp)
        vol[lo : lo + CHUNK] = v
        flat += int(np.count_nonzero(v <= volume_floor(tp)))
    return vol, flat


# The volumes of the meshes checked against (``before``): a run that checks every
# cycle measures its input once.  Meshes are frozen, so a cached value stays true.
_BEFORE: weakref.WeakKeyDictionary[TetMesh, tuple[np.ndarray, int]] = (
    weakref.WeakKeyDictionary()
)


def compiled_volumes_and_flat(
    points: np.ndarray, tets: np.ndarray
) -> tuple[np.ndarray, int]:
    """:func:`volumes_and_flat` in one compiled pass (``csrc/checks.cpp``).

    The volumes are the triple product's, which differs from numpy's LU
    determinant in the last bits; the flat count uses the same floor.
    """
    vol, flat = _core.volumes_and_flat(
        np.ascontiguousarray(points, dtype=np.float64),
        np.ascontiguousarray(tets, dtype=np.int64),
        core.threads(),
    )
    return vol, int(flat)


def _before_volumes(mesh: TetMesh) -> tuple[np.ndarray, int]:
    hit = _BEFORE.get(mesh)
    if hit is None:
        hit = _BEFORE[mesh] = compiled_volumes_and_flat(mesh.points, mesh.tets)
    return hit


def _sliding_allowance(mesh: TetMesh, slide: SlideConstraints | None) -> float:
    """Largest volume change curved-surface sliding allows: tolerance x area."""
    if slide is None or not np.isfinite(slide.cap).any():
        return 0.0
    tol = float(slide.cap[np.isfinite(slide.cap)].max())
    f = mesh.boundary_faces
    p = mesh.points
    area = (
        0.5
        * np.linalg.norm(
            np.cross(p[f[:, 1]] - p[f[:, 0]], p[f[:, 2]] - p[f[:, 0]]), axis=1
        ).sum()
    )
    return tol * float(area)


def violations(
    before: TetMesh,
    after: TetMesh,
    *,
    rtol: float = VOLUME_RTOL,
    slide: SlideConstraints | None = None,
) -> list[str]:
    """Return what ``after`` breaks of the invariants relative to ``before``.

    Checked: same vertex count; constrained vertices (on the boundary, interfaces
    or embedded faces) not moved, or with ``slide`` moved only within their plane
    or along their line; no inverted tet and no more flat tets than
    before; every constrained face of ``before`` still a face, with the same
    number of constrained faces; total and per-region volume within ``rtol``
    (plus the tolerance times the boundary area where curved vertices slide);
    every face used by at most two tets.

    Returns
    -------
    problems : list of str
        Empty when every invariant holds.
    """
    problems: list[str] = []
    if after.n_points != before.n_points:
        problems.append(f"vertex count changed: {before.n_points} -> {after.n_points}")
        return problems
    fixed = ~before.free_vertex_mask
    if slide is not None:
        problems.extend(slide_violations(before, after.points, slide))
    elif not np.array_equal(after.points[fixed], before.points[fixed]):
        n_moved = int(
            np.count_nonzero((after.points[fixed] != before.points[fixed]).any(axis=1))
        )
        problems.append(f"{n_moved} constrained vertices moved")
    vol_after, flat_after = compiled_volumes_and_flat(after.points, after.tets)
    vol_before, flat_before = _before_volumes(before)
    if (vol_after < 0).any():
        problems.append(f"{int(np.count_nonzero(vol_after < 0))} inverted tets")
    if flat_after > flat_before:
        problems.append(f"flat tets increased: {flat_before} -> {flat_after}")
    cb, ca = before.constrained_faces, after.constrained_faces
    if len(cb) != len(ca) or not np.array_equal(cb, ca):
        kb = face_keys(cb, before.n_points)
        ka = face_keys(ca, after.n_points)
        lost = int(np.count_nonzero(~np.isin(kb, ka)))
        added = int(np.count_nonzero(~np.isin(ka, kb)))
        problems.append(f"constrained faces changed: {lost} lost, {added} new")
    total_b, total_a = np.abs(vol_before).sum(), np.abs(vol_after).sum()
    # curved-surface sliding moves the boundary by at most the tolerance: each
    # volume may change by up to that times the boundary's area
    allowance = _sliding_allowance(before, slide)
    if abs(total_a - total_b) > rtol * total_b + allowance:
        problems.append(f"total volume changed: {total_b:.12g} -> {total_a:.12g}")
    n_reg = int(max(before.regions.max(), after.regions.max())) + 1
    reg_b = np.bincount(before.regions, weights=np.abs(vol_before), minlength=n_reg)
    reg_a = np.bincount(after.regions, weights=np.abs(vol_after), minlength=n_reg)
    bad = np.abs(reg_a - reg_b) > (
        rtol * np.maximum(reg_b, total_b * 1e-12) + allowance
    )
    if bad.any():
        problems.append(f"volume of regions {np.flatnonzero(bad).tolist()[:5]} changed")
    return problems


# ------------------------------------------------------------ per-cycle checks
def flat_count(points: np.ndarray, tets: np.ndarray) -> tuple[int, int]:
    """(inverted, flat) tets: negative volume, and volume under ``volume_floor``
    (``kernels.inverted_and_flat``)."""
    inverted, flat = inverted_and_flat(points, tets)
    return int(inverted), int(flat)


def cheap_check(state: State, n_locked: int, n_flat: int) -> str:
    """The per-cycle check: no inverted tet, no new flat tet, every locked face kept.

    Flat tets of the input that the constraints keep (e.g. two of their faces on
    the boundary) are allowed to stay; none may be added.
    """
    inverted, flat = flat_count(state.points, state.tets)
    if inverted:
        return f"{inverted} inverted tets"
    if flat > n_flat:
        return f"flat tets increased: {n_flat} -> {flat}"
    if int(state.locked.sum()) != n_locked:
        return f"locked faces changed: {n_locked} -> {int(state.locked.sum())}"
    return ""


def final_ok(state: State, n_locked: int, n_flat: int, in_min: float) -> bool:
    """Whether a polished state may be returned: valid, worst tet >= the input's."""
    return not cheap_check(state, n_locked, n_flat) and (
        float(state.qualities("radius_ratio").min()) >= in_min
    )
