"""Pinhole camera maths in the OpenCV convention (x right, y down, z forward), vectorised over leading dims."""
from __future__ import annotations

import numpy as np


def backproject(uv: np.ndarray, z: np.ndarray, K: np.ndarray, E: np.ndarray) -> np.ndarray:
    """Continuous pixels (..., 2) with depth z (...) -> world points (..., 3). K (..., 3, 3), E (..., 3, 4)."""
    fx, fy, cx, cy = K[..., 0, 0], K[..., 1, 1], K[..., 0, 2], K[..., 1, 2]
    cam = np.stack([(uv[..., 0] - cx[..., None]) * z / fx[..., None], (uv[..., 1] - cy[..., None]) * z / fy[..., None], z], -1)
    R, t = E[..., :3, :3], E[..., :3, 3]
    # world = R^T (cam - t)
    return np.einsum("...ji,...nj->...ni", R, cam - t[..., None, :])


def project(world: np.ndarray, K: np.ndarray, E: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """World points (..., N, 3) -> continuous pixels (..., N, 2) and camera depth z (..., N)."""
    cam = np.einsum("...ij,...nj->...ni", E[..., :3, :3], world) + E[..., None, :3, 3]
    z = cam[..., 2]
    zs = np.where(np.abs(z) < 1e-9, 1e-9, z)
    u = K[..., None, 0, 0] * cam[..., 0] / zs + K[..., None, 0, 2]
    v = K[..., None, 1, 1] * cam[..., 1] / zs + K[..., None, 1, 2]
    return np.stack([u, v], -1), z


def transform(T: np.ndarray, p: np.ndarray) -> np.ndarray:
    """Apply 4x4 transforms (..., 4, 4) to points (..., 3)."""
    return np.einsum("...ij,...j->...i", T[..., :3, :3], p) + T[..., :3, 3]


def invert(T: np.ndarray) -> np.ndarray:
    R, t = T[..., :3, :3], T[..., :3, 3]
    out = np.zeros_like(T)
    Rt = np.swapaxes(R, -1, -2)
    out[..., :3, :3] = Rt
    out[..., :3, 3] = -np.einsum("...ij,...j->...i", Rt, t)
    out[..., 3, 3] = 1
    return out


def pixel_index(uv: np.ndarray, h: int, w: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Row, column of the pixel containing each continuous point, and whether it lies inside the image."""
    col, row = np.floor(uv[..., 0]).astype(np.int64), np.floor(uv[..., 1]).astype(np.int64)
    inside = (col >= 0) & (col < w) & (row >= 0) & (row < h)
    return np.clip(row, 0, h - 1), np.clip(col, 0, w - 1), inside
