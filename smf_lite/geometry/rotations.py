"""Rotations: the one Kabsch fit every part of smf_lite uses (the kinetic codes'
canonical frame, the accessories' rigid motion, the rigid-fit metric), the smallest
rotation between two directions and the axis-angle map (the keypoint rig, the dataset's
retargeting).

Shapes: K points of dimension D (2 or 3), any leading batch dimensions.
"""
from __future__ import annotations

import numpy as np
import torch

__all__ = ["axis_angle_matrix", "kabsch", "smallest_rotation", "unit"]


def kabsch(P: torch.Tensor, Q: torch.Tensor) -> torch.Tensor:
    """The rotation R (det +1) minimising ``sum_j || R p_j - q_j ||^2`` (Kabsch).

    Parameters
    ----------
    P, Q : (..., K, D) tensors, point sets already centred (their batch dimensions
        broadcast); the fit is computed in float64.

    Returns
    -------
    R : (..., D, D) tensor in Q's dtype, such that ``P @ R.T`` is the best fit of ``Q``.
    """
    H = (P.transpose(-1, -2) @ Q).double()                                   # (..., D, D)
    U, _, Vh = torch.linalg.svd(H)
    V = Vh.transpose(-1, -2)
    d = torch.sign(torch.linalg.det(V @ U.transpose(-1, -2)))               # no reflection
    d = torch.where(d == 0, torch.ones_like(d), d)
    E = torch.ones(H.shape[:-1], dtype=H.dtype, device=H.device)
    E[..., -1] = d
    return (V @ (E[..., :, None] * U.transpose(-1, -2))).to(Q.dtype)        # V E U^T


def unit(v: np.ndarray, eps: float = 1e-12) -> np.ndarray:
    """(..., 3) vectors scaled to length 1 (a zero vector stays zero)."""
    return v / np.maximum(np.linalg.norm(v, axis=-1, keepdims=True), eps)


def axis_angle_matrix(axis: np.ndarray, angle: np.ndarray) -> np.ndarray:
    """Rodrigues' formula: (..., 3) unit axes and (...) angles (radians, right-handed)
    -> (..., 3, 3) rotation matrices."""
    axis, angle = np.asarray(axis, dtype=np.float64), np.asarray(angle, dtype=np.float64)
    x, y, z = axis[..., 0], axis[..., 1], axis[..., 2]
    c, s = np.cos(angle), np.sin(angle)
    C = 1.0 - c
    R = np.empty(np.broadcast_shapes(axis.shape[:-1], angle.shape) + (3, 3))
    R[..., 0, 0], R[..., 0, 1], R[..., 0, 2] = c + x * x * C, x * y * C - z * s, x * z * C + y * s
    R[..., 1, 0], R[..., 1, 1], R[..., 1, 2] = y * x * C + z * s, c + y * y * C, y * z * C - x * s
    R[..., 2, 0], R[..., 2, 1], R[..., 2, 2] = z * x * C - y * s, z * y * C + x * s, c + z * z * C
    return R


def smallest_rotation(u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """The smallest rotations taking directions u to directions v: (..., 3) of any
    nonzero length (broadcast) -> (..., 3, 3). Opposite directions turn by pi about an
    axis perpendicular to u."""
    u, v = np.broadcast_arrays(unit(np.asarray(u, dtype=np.float64)),
                               unit(np.asarray(v, dtype=np.float64)))
    axis = np.cross(u, v)
    s = np.linalg.norm(axis, axis=-1)
    c = np.clip((u * v).sum(-1), -1.0, 1.0)
    other = np.where(np.abs(u[..., :1]) < 0.9, np.array([1.0, 0, 0]), np.array([0, 1.0, 0]))
    axis = np.where((s < 1e-9)[..., None], np.cross(u, other), axis)
    return axis_angle_matrix(unit(axis), np.arctan2(s, c))
