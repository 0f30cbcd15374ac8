"""Rotations fitted to point sets: the one Kabsch fit every part of smf_lite uses (the
kinetic codes' canonical frame, the accessories' rigid motion, the rigid-fit metric).

Shapes: K points of dimension D (2 or 3), any leading batch dimensions.
"""
from __future__ import annotations

import torch

__all__ = ["kabsch"]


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
