"""The four error metrics of the paper (Sec. 4.2): L2-V, L2-dV, L2-J, L2-N.

All take a predicted and a ground-truth sequence with the same topology, accept torch
tensors or numpy arrays (one frame or T frames), and return a python float averaged over
all frames and all vertices / faces. The exact definitions (the paper names the metrics
but not their normalisation, so we fix one and state it):

=========  =====================================================  ======================
metric     definition                                             units
=========  =====================================================  ======================
L2-V       mean_k,v  || X_k[v] - X^GT_k[v] ||_2                   units of X times scale
L2-dV      mean_k,v  || (X_{k+1} - X_k)[v] - (X^GT_{k+1} -        units of X per frame,
           X^GT_k)[v] ||_2,  k = 0 .. T-2                         times scale
L2-J       mean_k,f  || J_k[f] - J^GT_k[f] ||_F  (Frobenius)      dimensionless
L2-N       mean_k,f  angle(n_k[f], n^GT_k[f])                     degrees
=========  =====================================================  ======================

The smf_lite data are in metres; pass ``scale=100`` to report L2-V and L2-dV in
centimetres (the paper's tables appear to use cm). Velocities are per frame, so L2-dV
depends on the frame rate: compare it only between sequences sampled at the same rate.

The measures beyond the paper (volume, bone lengths, foot sliding, ...) are in
:mod:`smf_lite.evaluation.quality`.
"""
from __future__ import annotations

import numpy as np
import torch

__all__ = ["as_float64", "l2_dv", "l2_j", "l2_n", "l2_v", "paired"]


def as_float64(x, name: str) -> torch.Tensor:
    """A tensor or array of numbers as a float64 tensor, or an error naming ``name``."""
    if isinstance(x, torch.Tensor):
        return x.detach().to(torch.float64)
    try:
        return torch.as_tensor(np.asarray(x, dtype=np.float64))
    except (TypeError, ValueError) as exc:
        raise TypeError(
            f"`{name}` should be a tensor or array of numbers, got {type(x).__name__}"
        ) from exc


def paired(pred, gt, tail: tuple, what: str) -> tuple[torch.Tensor, torch.Tensor]:
    """``pred`` and ``gt`` checked (same shape, (T, count, *tail) or one frame without T)
    and returned as float64 tensors on ``pred``'s device, with a T axis."""
    p, g = as_float64(pred, "pred"), as_float64(gt, "gt")
    k = len(tail) + 1  # trailing dims incl. the vertex/face count
    for name, x in (("pred", p), ("gt", g)):
        if x.ndim not in (k, k + 1) or tuple(x.shape[-len(tail):]) != tail:
            shape = "(" + ", ".join(["T", what] + [str(t) for t in tail]) + ")"
            raise ValueError(
                f"`{name}` should have shape {shape} or without T; got {tuple(x.shape)}"
            )
    if p.shape != g.shape:
        raise ValueError(
            f"`pred` and `gt` should have the same shape; got {tuple(p.shape)} and "
            f"{tuple(g.shape)}"
        )
    if p.ndim == k:
        p, g = p[None], g[None]
    return p, g.to(p.device)


def l2_v(pred, gt, scale: float = 1.0) -> float:
    """L2-V: mean per-vertex Euclidean distance between predicted and true vertices.

    Parameters
    ----------
    pred, gt : (T,n,3) or (n,3) tensor or array
        Vertex positions, same topology.
    scale : float
        Multiplies the result (100 turns metres into centimetres).

    Returns
    -------
    float
        In the units of the vertices times ``scale``.
    """
    p, g = paired(pred, gt, (3,), "n")
    return float((p - g).norm(dim=-1).mean()) * scale


def l2_dv(pred, gt, scale: float = 1.0) -> float:
    """L2-dV: mean per-vertex Euclidean distance between per-frame vertex velocities.

    Velocity of frame k is ``X_{k+1} - X_k`` (a forward difference, per frame).

    Parameters
    ----------
    pred, gt : (T,n,3) tensor or array, T >= 2
    scale : float
        Multiplies the result.

    Returns
    -------
    float
        In the units of the vertices per frame, times ``scale``.
    """
    p, g = paired(pred, gt, (3,), "n")
    if p.shape[0] < 2:
        raise ValueError(
            f"`pred` and `gt` should hold T >= 2 frames for velocities; got T={p.shape[0]}"
        )
    dp, dg = p[1:] - p[:-1], g[1:] - g[:-1]  # (T-1, n, 3)
    return float((dp - dg).norm(dim=-1).mean()) * scale


def l2_j(pred, gt) -> float:
    """L2-J: mean per-face Frobenius norm of the Jacobian difference.

    Parameters
    ----------
    pred, gt : (T,m,3,3) or (m,3,3) tensor or array
        Per-face Jacobians (see ``smf_lite.geometry.frames`` for the convention).

    Returns
    -------
    float
        Dimensionless.
    """
    p, g = paired(pred, gt, (3, 3), "m")
    return float((p - g).flatten(-2).norm(dim=-1).mean())


def _normals(X: torch.Tensor, F: torch.Tensor) -> torch.Tensor:
    x0, x1, x2 = X[..., F[:, 0], :], X[..., F[:, 1], :], X[..., F[:, 2], :]
    c = torch.linalg.cross(x1 - x0, x2 - x0, dim=-1)  # (T, m, 3)
    return c / c.norm(dim=-1, keepdim=True).clamp_min(1e-300)


def l2_n(pred, gt, faces) -> float:
    """L2-N: mean angle between predicted and true face normals, in degrees.

    Parameters
    ----------
    pred, gt : (T,n,3) or (n,3) tensor or array
        Vertex positions.
    faces : (m,3) int tensor or array
        Triangles shared by both meshes.

    Returns
    -------
    float
        Degrees, in [0, 180]. A face that collapses to zero area in either mesh counts
        as 90 degrees (its normal is the zero vector).
    """
    p, g = paired(pred, gt, (3,), "n")
    if isinstance(faces, torch.Tensor):
        faces = faces.detach().cpu()
    F = torch.as_tensor(np.asarray(faces))
    if F.ndim != 2 or F.shape[1] != 3 or F.is_floating_point():
        raise ValueError(
            f"`faces` should be an (m,3) integer array; got shape {tuple(F.shape)}, "
            f"dtype {F.dtype}"
        )
    n = p.shape[-2]
    if int(F.min()) < 0 or int(F.max()) >= n:
        raise ValueError(
            f"`faces` indices should lie in [0, {n}); got [{int(F.min())}, {int(F.max())}]"
        )
    F = F.to(device=p.device, dtype=torch.int64)
    cos = (_normals(p, F) * _normals(g, F)).sum(-1).clamp(-1.0, 1.0)  # (T, m)
    return float(torch.rad2deg(torch.arccos(cos)).mean())
