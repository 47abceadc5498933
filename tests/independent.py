"""Reference measures computed another way than the engine, for tests only."""

from __future__ import annotations

import numpy as np


def radius_ratio_by_solve(tp: np.ndarray) -> np.ndarray:
    """rho = 3 r / R with R from a linear solve for the circumcentre, r = 3V / S."""
    a = tp[:, 1:] - tp[:, :1]
    rhs = 0.5 * (a**2).sum(axis=2)
    out = np.zeros(len(tp))
    vol = np.abs(np.linalg.det(a)) / 6.0
    areas = np.zeros(len(tp))
    for f in ([0, 1, 2], [0, 1, 3], [0, 2, 3], [1, 2, 3]):
        u = tp[:, f[1]] - tp[:, f[0]]
        w = tp[:, f[2]] - tp[:, f[0]]
        areas += 0.5 * np.linalg.norm(np.cross(u, w), axis=1)
    ok = vol > 1e-14 * np.abs(a).max(axis=(1, 2)) ** 3
    c = np.linalg.solve(a[ok], rhs[ok][..., None])[..., 0]
    r_circ = np.linalg.norm(c, axis=1)
    out[ok] = 3.0 * (3.0 * vol[ok] / areas[ok]) / r_circ
    return out


def dihedral_by_acos(tp: np.ndarray) -> np.ndarray:
    """All six dihedral angles (degrees) from unit face normals and arccos."""
    faces = {0: [1, 2, 3], 1: [0, 2, 3], 2: [0, 1, 3], 3: [0, 1, 2]}
    normals = {}
    centroid = tp.mean(axis=1)
    for k, f in faces.items():
        n = np.cross(tp[:, f[1]] - tp[:, f[0]], tp[:, f[2]] - tp[:, f[0]])
        flip = np.einsum("ij,ij->i", n, tp[:, f[0]] - centroid) < 0
        n[flip] *= -1
        normals[k] = n / np.linalg.norm(n, axis=1, keepdims=True)
    out = []
    for i, j in ((0, 1), (0, 2), (0, 3), (1, 2), (1, 3), (2, 3)):
        k, m = [x for x in range(4) if x not in (i, j)]
        cos = np.clip(np.einsum("ij,ij->i", normals[k], normals[m]), -1, 1)
        out.append(180.0 - np.degrees(np.arccos(cos)))
    return np.stack(out, axis=1)
