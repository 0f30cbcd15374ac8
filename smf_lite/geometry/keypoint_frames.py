"""Where a frame of keypoints stands: its best-fit rotation onto a reference layout
(Kabsch) and, for image keypoints, the body's size in the image. The kinetic codes read
every frame turned back by its rotation; the keypoint rig fits its bones the same way.

Shapes: T frames, K keypoints, D = 2 or 3 values each, any leading batch dimensions.
"""
from __future__ import annotations

import torch

from .rotations import kabsch

__all__ = ["frame_rotations", "image_size"]


def frame_rotations(keypoints: torch.Tensor, reference: torch.Tensor | None = None
                    ) -> torch.Tensor:
    """(..., T, K, D) keypoints -> (..., T, D, D) rotations R_k, the best fit of a reference
    layout (``reference`` (K, D), default each sequence's frame 0) onto every frame's
    centred keypoints: R_k minimises sum_j || R_k (r_j - r_c) - (gamma_kj - c_k) ||^2.
    ``R_k^T (gamma_k - c_k)`` is frame k turned back to the reference's orientation; with a
    fixed reference, turning every frame by Q turns every R_k into Q R_k."""
    if reference is None:
        P = keypoints[..., :1, :, :]                                                # (...,1,K,D)
    else:
        P = reference.to(keypoints).expand(keypoints.shape[:-3] + (1,) + reference.shape)
    P = P - P.mean(-2, keepdim=True)
    Q = keypoints - keypoints.mean(-2, keepdim=True)                                # (...,T,K,D)
    return kabsch(P, Q)                                                             # (...,T,D,D)


def image_size(keypoints: torch.Tensor) -> torch.Tensor:
    """The body's size in a sequence of image keypoints, (..., T, K, D) -> (..., 1, 1, 1):
    the median over the T frames (the lower middle one for an even T) of the keypoints'
    RMS distance from their centroid (steady over a clip, with no skeleton needed)."""
    rel = keypoints - keypoints.mean(-2, keepdim=True)
    radius = rel.pow(2).sum(-1).mean(-1).sqrt()                     # (..., T)
    size = radius.median(-1).values.clamp_min(1e-6)                 # (...,)
    return size[..., None, None, None]
