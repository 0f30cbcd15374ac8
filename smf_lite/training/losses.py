"""The stages' losses: the paper's vertex + alpha * Jacobian loss (Eq. 11) and stage 3's
loss on the dynamic part, averaged over the crops of a batch."""
from __future__ import annotations

import numpy as np
import torch

from smf_lite.units import CM_PER_M

__all__ = [
    "DYNAMIC_JACOBIAN_WEIGHT",
    "DYNAMIC_LOSS_SCALE",
    "JACOBIAN_WEIGHT",
    "dynamic_part_loss",
    "mean_distance",
    "mean_over_crops",
    "velocity_loss",
    "vertex_jacobian_loss",
    "volume_loss",
]


JACOBIAN_WEIGHT = 0.05  # alpha of the paper's loss: L = L_vertex + alpha * L_Jacobian (Eq. 11)


def vertex_jacobian_loss(X, X_gt, J, J_gt, jacobian_weight: float = JACOBIAN_WEIGHT,
                         stretch_weight: float = 0.0):
    """The paper's loss (Eq. 11): mean over frames of sum_i ||X_i - X_i^GT||^2 / n
    plus ``jacobian_weight`` times the same over faces for the 3x3 Jacobians; with
    ``stretch_weight`` also that times the stretch loss, the same over faces for
    ``J^T J`` against ``J_gt^T J_gt``.

    ``J^T J`` is the face's metric (the first fundamental form): how much the face's
    edges are stretched and sheared, whatever the face's rotation. Where one input fits
    two poses (a 2D view: which way the arm points in depth), the squared errors of X and
    J are smallest for their average, and the average of two turned faces is a shrunk
    face: the model learns to flatten the body. Both poses have the same metric, so the
    stretch loss charges that flattening and nothing else.

    X, X_gt : (..., n, 3); J, J_gt : (..., m, 3, 3). Returns (loss, logs).
    """
    l_vertex = ((X - X_gt) ** 2).sum(-1).mean()
    l_jac = ((J - J_gt) ** 2).sum((-1, -2)).mean()
    loss = l_vertex + jacobian_weight * l_jac
    logs = {"vertex": float(l_vertex.detach()), "jacobian": float(l_jac.detach())}
    if stretch_weight:
        metric, metric_gt = J.transpose(-1, -2) @ J, J_gt.transpose(-1, -2) @ J_gt
        l_stretch = ((metric - metric_gt) ** 2).sum((-1, -2)).mean()
        loss = loss + stretch_weight * l_stretch
        logs["stretch"] = float(l_stretch.detach())
    return loss, logs


def volume_loss(X, X_gt, faces):
    """Mean over frames of (V(X) / V(X_gt) - 1)^2, V the enclosed volume (the divergence
    theorem over the faces: the sum of x_0 . (x_1 x x_2) / 6): a whole body shrinking or
    swelling, which a vertex loss spread over the surface charges little.
    X, X_gt : (T, n, 3); faces : (m, 3) int64. Returns a scalar tensor."""
    F = torch.as_tensor(faces, dtype=torch.int64, device=X.device)

    def volume(Y):
        a, b, c = Y[:, F[:, 0]], Y[:, F[:, 1]], Y[:, F[:, 2]]
        return (a * torch.linalg.cross(b, c)).sum((-1, -2)) / 6
    return ((volume(X) / volume(X_gt) - 1) ** 2).mean()


def velocity_loss(X, X_gt):
    """Mean over the steps k -> k+1 of sum_i ||(X_k+1 - X_k) - (X_k+1^GT - X_k^GT)||^2 / n:
    the squared L2-dV. A per-frame vertex loss charges each frame's error alone; a
    residual that changes from frame to frame where the ground truth does not (a
    standing foot that quivers as the arms move) costs it nothing more, this term does.
    X, X_gt : (T, n, 3) with T >= 2. Returns a scalar tensor."""
    if X.shape[0] < 2:
        raise ValueError(f"the velocity loss needs crops of T >= 2 frames, got {X.shape[0]}")
    return ((X.diff(dim=0) - X_gt.diff(dim=0)) ** 2).sum(-1).mean()


def mean_over_crops(batch, crop_loss):
    """A batch of crops -- one ``(sequence_index, start, stop)`` or a list of them -- to the
    mean over its crops of ``crop_loss(i, start, stop) -> (loss, logs)``: (loss, logs)."""
    crops = [batch] if isinstance(batch[0], int) else batch
    losses, logs = zip(*(crop_loss(*crop) for crop in crops))
    return (sum(losses) / len(crops),
            {k: float(np.mean([g[k] for g in logs])) for k in logs[0]})


def mean_distance(error: torch.Tensor) -> torch.Tensor:
    """(..., 3) vector errors -> their mean length, as sqrt(|e|^2 + eps^2): the distance,
    with a finite gradient at zero (stage 3's loss on the dynamic part)."""
    return ((error ** 2).sum(-1) + 1e-6).sqrt().mean()


def dynamic_part_loss(model, p, start: int, stop: int, face_term,
                      jacobian_weight: float = JACOBIAN_WEIGHT, distance: bool = True):
    """Stage-3 loss on the dynamic part of frames [start, stop) of a prepared sequence.

    The correction's own contribution, X - X_static (its output minus the same frames'
    quasi-static prediction, a linear function of the correctives), is fitted to the
    ground truth's dynamic part, X_gt - X_skinned. With ``distance`` (default) the vertex
    term is the mean distance in cm, the dynamic-part metric itself: over half of a body
    has no dynamic part at all (bones, head, hands, feet), and a squared error, which
    forgives many small errors, lets the correction stir them; the distance does not.
    Without it, the paper's squared vertex + Jacobian loss. Returns (loss, logs)."""
    if p.skinned is None:
        raise ValueError("stage 3 with target='dynamic_part' needs sequences with "
                         "skinned_vertices (a dataset built with --dynamics soft)")
    X, J, X_static, J_static = model(p.ctx, p.motion.crop(start, stop), face_term=face_term,
                                     return_static=True)
    X_gt, X_sk = p.vertices[start:stop], p.skinned[start:stop]
    solver = p.ctx.solver
    J_dyn_gt = solver.jacobians(X_gt) - solver.jacobians(X_sk)
    # in cm^2: the dynamic part is millimetres, so in m^2 its gradients (~1e-10) would sit
    # below Adam's epsilon (1e-8) and the optimiser would barely move
    loss, logs = vertex_jacobian_loss(DYNAMIC_LOSS_SCALE * (X - X_static),
                                      DYNAMIC_LOSS_SCALE * (X_gt - X_sk),
                                      DYNAMIC_LOSS_SCALE * (J - J_static),
                                      DYNAMIC_LOSS_SCALE * J_dyn_gt, jacobian_weight)
    if distance:
        loss = mean_distance(DYNAMIC_LOSS_SCALE * ((X - X_static) - (X_gt - X_sk)))
        logs["distance"] = float(loss.detach())
        if jacobian_weight:
            loss = loss + jacobian_weight * (
                (DYNAMIC_LOSS_SCALE * (J - J_static - J_dyn_gt)) ** 2).sum((-1, -2)).mean()
    return loss, logs


DYNAMIC_LOSS_SCALE = CM_PER_M
"""Stage 3 on the dynamic part measures it in centimetres (see :func:`dynamic_part_loss`)."""


DYNAMIC_JACOBIAN_WEIGHT = 0.0
"""alpha of stage 3 on the dynamic part. The default correction's corrective is the
gradient of a displacement field, so the vertex term already fits its Jacobians; the
ground truth's Jacobian difference is dominated by face-level strain that no smooth
displacement has (on one jump, fitting it raised the vertex error), so it is left out."""
