"""How well the kinetic codes keep a motion: the decoded displacements against the input's
(paper Table 3)."""
from __future__ import annotations

import numpy as np
import torch

from smf_lite.units import CM_PER_M

__all__ = ["reconstruction_error", "reconstruction_table"]


@torch.no_grad()
def reconstruction_error(model, keypoints) -> float:
    """Mean Euclidean error per keypoint and frame, ``mean_k,j ||gamma_hat^delta_kj -
    gamma^delta_kj||``, of a :class:`~smf_lite.models.KineticAutoencoder` (run in eval
    mode) on (T, K, D) keypoints, in the keypoints' units (metres for the smf_lite data)."""
    kp = model.in_body_units(torch.as_tensor(np.asarray(keypoints), dtype=torch.float32))
    was_training = model.training
    model.eval()
    try:
        _, rec = model(kp)
        delta = model.delta(kp)
    finally:
        model.train(was_training)
    return float((rec - delta).norm(dim=-1).mean())


def reconstruction_table(model, sequences, keypoint_attr: str = "keypoints",
                         scale: float = CM_PER_M) -> dict:
    """``{category: mean reconstruction_error * scale}`` (centimetres for metre data) over
    duck-typed sequences (``category`` or ``motion``, and ``keypoint_attr``)."""
    errors: dict = {}
    for s in sequences:
        key = getattr(s, "category", None) or getattr(s, "motion", "?")
        errors.setdefault(key, []).append(reconstruction_error(model, getattr(s, keypoint_attr)))
    return {k: scale * float(np.mean(v)) for k, v in sorted(errors.items())}
