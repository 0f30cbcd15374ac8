"""What the model reads of a keypoint sequence: the keypoints, checked by
:func:`check_keypoints`, and the per-call :class:`MotionInputs`."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

__all__ = ["MotionInputs", "check_keypoints"]


def check_keypoints(keypoints, K: int | None = None, D: int | None = None, names=None,
                    name: str = "keypoints", batched: bool = False) -> torch.Tensor:
    """(T, K, D) keypoints (with ``batched`` also (B, T, K, D)), an array or a tensor -> a
    tensor (an array read as float32, a tensor kept as it is), or an error naming ``name``,
    what was expected (K keypoints in the order ``names``, D values each; None: any) and what
    came. The one check of keypoints, at the model's entry points."""
    if isinstance(keypoints, np.ndarray):
        keypoints = torch.from_numpy(np.ascontiguousarray(keypoints))
        if keypoints.is_floating_point():
            keypoints = keypoints.float()
    if not isinstance(keypoints, torch.Tensor):
        raise TypeError(f"{name} must be a numpy array or torch.Tensor, got "
                        f"{type(keypoints).__name__}")
    shapes = "(T, K, D) or (B, T, K, D)" if batched else "(T, K, D)"
    if keypoints.dim() not in ((3, 4) if batched else (3,)):
        raise ValueError(f"{name} should have shape {shapes} with K = {K}, D = {D}, got "
                         f"{tuple(keypoints.shape)}")
    T, k, d = keypoints.shape[-3:]
    if K is not None and k != K:
        order = f" (in the order {list(names)})" if names else ""
        raise ValueError(f"{name} has K = {k} keypoints per frame, expected K = {K}{order}")
    if D is not None and d != D:
        raise ValueError(f"{name} has D = {d} values per keypoint, expected D = {D}")
    if T < 1:
        raise ValueError(f"{name} has no frames (shape {tuple(keypoints.shape)})")
    if not keypoints.is_floating_point():
        raise TypeError(f"{name} must be floating point, got {keypoints.dtype}")
    if not torch.isfinite(keypoints).all():
        bad = (~torch.isfinite(keypoints)).nonzero()[0].tolist()
        raise ValueError(f"{name} contains NaN or inf (first at frame {bad[-3]}, "
                         f"keypoint {bad[-2]})")
    return keypoints


@dataclass
class MotionInputs:
    """What f_D and the correction read of a (T, K, D) keypoint sequence, computed once from
    the whole sequence by :meth:`smf_lite.models.SMF.motion_inputs`. :meth:`crop` keeps frames
    [start, stop) and still carries what was computed over the whole sequence (frame 0's
    context in ``frame_inputs``, the acceleration at the crop's borders)."""

    keypoints: torch.Tensor          # (T, K, D)
    frame_inputs: torch.Tensor       # (T, frame_dim): codes (or raw displacements) + context
    centroid_motion: torch.Tensor    # (T, D), (c_k - c_0) / scale, turned by R_k^T
    rotations: torch.Tensor | None   # (T, 3, 3) R_k canonical -> world, or None (switched off)
    acceleration: torch.Tensor       # (T, K, D) keypoint acceleration (`springs.acceleration`)

    @property
    def n_frames(self) -> int:
        return int(self.keypoints.shape[0])

    def crop(self, start: int, stop: int) -> MotionInputs:
        return MotionInputs(*(None if x is None else x[start:stop]
                              for x in (self.keypoints, self.frame_inputs, self.centroid_motion,
                                        self.rotations, self.acceleration)))
