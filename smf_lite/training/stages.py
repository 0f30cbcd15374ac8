"""SMF's three training stages (paper Sec. 3), each a step function run by the trainer.

* stage 1, :func:`kinetic_code_stage`: the kinetic-code autoencoder alone (Eq. 6);
* stage 2, :func:`deformation_stage`: the per-frame deformation f_D with the encoder
  frozen, loss = vertex + ``JACOBIAN_WEIGHT`` * Jacobian (Eq. 11, alpha = 0.05);
* stage 3, :func:`end_to_end_stage`: the temporal correction on crops of several
  windows; by default f_D stays frozen and the correction fits the ground truth's
  dynamic part (what no per-frame function of the pose explains), or, as in the paper,
  everything end to end on the vertices (``target="vertices"``). With the correction's
  springs (``CorrectionConfig.spring``) and f_D frozen, :func:`spring_stage` first fits
  the springs' gains alone on inputs computed once per clip: the same loss, at a small
  fraction of the cost per step, so it can take the many steps they need.

:func:`smf_lite.training.recipes.train_smf` runs them in order with the budget of a
``TrainingPreset`` (one dataclass for all three stages), stage 3 when asked for a
correction. Their data are in :mod:`smf_lite.training.data`, their losses in
:mod:`smf_lite.training.losses`. Each stage draws random *crops* of ``crop_frames`` consecutive
frames; W means only the correction's window (``CorrectionConfig.window``).

The stages take *sequences* duck-typed: any object with ``keypoints`` (T, K, D)
(and, for stages 2-3, ``vertices`` (T, n, 3), ``rest_vertices`` (n, 3), ``faces`` (m, 3)).
A 2D model's training sequences also need ``turned(degrees)`` (`smf_lite.training.data.turned_views`).
``data_tools`` sequences fit, but this module never imports ``data_tools``.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import torch

from smf_lite.geometry.mesh_context import area_weighted_centroid
from smf_lite.models import SMF
from smf_lite.models.correction import CorrectionConfig
from smf_lite.models.springs import bank_response, spring_drive
from smf_lite.training.data import (
    CorrectionCrops,
    FrameCrops,
    KeypointBatches,
    PreparedSequence,
    pad_sequences,
    prepare_sequences,
)
from smf_lite.training.losses import (
    DYNAMIC_JACOBIAN_WEIGHT,
    DYNAMIC_LOSS_SCALE,
    JACOBIAN_WEIGHT,
    dynamic_part_loss,
    mean_distance,
    mean_over_crops,
    velocity_loss,
    vertex_jacobian_loss,
    volume_loss,
)
from smf_lite.training.trainer import Trainer, TrainerConfig

if TYPE_CHECKING:
    from smf_lite.geometry.mesh_context import MeshContext

__all__ = [
    "STAGE3_TARGETS",
    "SpringInputs",
    "deformation_stage",
    "end_to_end_stage",
    "kinetic_code_stage",
    "spring_dynamic_part",
    "spring_inputs",
    "spring_parameters",
    "spring_stage",
    "train_on_crops",
    "with_correction",
]


def kinetic_code_stage(autoencoder, keypoint_sequences, config: TrainerConfig,
                       batch_size=8, max_len=128, callbacks=()):
    """Stage 1: fit the displacement scale, then train the autoencoder on Eq. 6.

    Returns the :class:`Trainer` (its ``history`` holds the losses).
    """
    if not any(True for _ in autoencoder.parameters()):
        raise ValueError("autoencoder has no parameters")
    if config.resume is False or config.out_dir is None or not (
            Path(config.out_dir) / f"{config.name}_last.pt").is_file():
        autoencoder.fit_scale(keypoint_sequences)
    keypoint_sequences = [autoencoder.in_body_units(kp) for kp in keypoint_sequences]
    data = KeypointBatches(keypoint_sequences, batch_size=batch_size, max_len=max_len,
                           batches=max(1, min(100, config.max_steps)), seed=config.seed)

    def step_fn(model, batch):

        kp, lengths = pad_sequences(batch)
        return model.loss(kp, lengths=lengths)

    trainer = Trainer(config, autoencoder, step_fn, data, callbacks=callbacks)
    trainer.fit()
    return trainer


def deformation_stage(model, sequences, config: TrainerConfig, crop_frames=16,
                      jacobian_weight: float = JACOBIAN_WEIGHT, callbacks=(),
                      crops_per_batch: int = 1, same_mesh: bool = False,
                      stretch_weight: float = 0.0, volume_weight: float = 0.0,
                      velocity_weight: float = 0.0):
    """Stage 2: train f_D (and the per-face PointNet) with the encoder frozen.

    ``model`` is an :class:`smf_lite.models.SMF`; ``sequences`` duck-typed as in the module
    docstring. Per mesh the context (features, factorisation, GT Jacobians) and per
    sequence the frozen kinetic codes are computed once, before the loop.
    Returns the :class:`Trainer`.
    """
    model.kinetic.freeze()
    prepared = prepare_sequences(model, sequences)
    meshes = {id(p.ctx): k for k, p in enumerate(prepared)}
    data = FrameCrops([p.n_frames for p in prepared], crop_frames=crop_frames,
                        batches=max(1, min(100, config.max_steps)), seed=config.seed,
                        crops_per_batch=crops_per_batch,
                        groups=[meshes[id(p.ctx)] for p in prepared] if same_mesh else None)
    return train_on_crops(model, prepared, data, config, jacobian_weight, callbacks,
                          stretch_weight=stretch_weight, volume_weight=volume_weight,
                          velocity_weight=velocity_weight)


def train_on_crops(model, prepared, data, config: TrainerConfig,
                   jacobian_weight: float = JACOBIAN_WEIGHT, callbacks=(),
                   stretch_weight: float = 0.0, volume_weight: float = 0.0,
                   velocity_weight: float = 0.0):
    """Train all but the (frozen) kinetic codes on crops of prepared sequences.

    Each batch of ``data`` is a crop ``(sequence_index, start, stop)`` or a list of them;
    the step runs the model on those frames of ``prepared[sequence_index]`` and minimises
    the paper's loss, vertex + ``jacobian_weight`` * Jacobian (Sec. 3.4) (+ the stretch,
    volume and velocity terms with their weights, `smf_lite.training.losses`), averaged over the
    crops. Shared by stage 2 (:func:`deformation_stage`) and stage 3
    (:func:`end_to_end_stage`), which differ only in the crops they draw.
    Returns the fitted :class:`Trainer`.
    """

    def crop_loss(m, i, start, stop, face_terms):
        p = prepared[i]
        if id(p.ctx) not in face_terms:  # once per mesh and step
            face_terms[id(p.ctx)] = m.deformation.face_term(p.ctx)
        X, J = m(p.ctx, p.motion.crop(start, stop), face_term=face_terms[id(p.ctx)])
        X_gt = p.vertices[start:stop]
        J_gt = p.ctx.solver.jacobians(X_gt)           # (w, m, 3, 3), cheap: a gather + matmul
        loss, logs = vertex_jacobian_loss(X, X_gt, J, J_gt, jacobian_weight, stretch_weight)
        if volume_weight:
            l_volume = volume_loss(X, X_gt, p.ctx.solver.faces)
            loss = loss + volume_weight * l_volume
            logs["volume"] = float(l_volume.detach())
        if velocity_weight:
            l_velocity = velocity_loss(X, X_gt)
            loss = loss + velocity_weight * l_velocity
            logs["velocity"] = float(l_velocity.detach())
        return loss, logs

    def step_fn(m, batch):
        face_terms = {}
        return mean_over_crops(batch, lambda *crop: crop_loss(m, *crop, face_terms))

    params = [p for n, p in model.named_parameters() if not n.startswith("kinetic.")]
    trainer = Trainer(config, model, step_fn, data, parameters=params, callbacks=callbacks)
    trainer.fit()
    return trainer


STAGE3_TARGETS = ("dynamic_part", "vertices")
"""What stage 3 fits: the dynamic part (default) or, as in the paper, the vertices."""


@dataclass
class SpringInputs:
    """One training clip as the correction's springs see it with f_D frozen (computed once
    by :func:`spring_inputs`): everything but the learned gains and softness."""

    ctx: MeshContext
    responses: torch.Tensor  # (T, m, 3S) the faces' springs' responses (float16, cm)
    frames: torch.Tensor     # (T, m, 3, 3) the faces' frames on f_D's surface, world axes
    target: torch.Tensor     # (T, n, 3) the ground truth's dynamic part, in cm


@torch.no_grad()
def spring_inputs(model, p: PreparedSequence) -> SpringInputs:
    """f_D's surface of a whole prepared clip, its springs' drive run through the bank
    from the clip's first frame (as at test time), and the target dynamic part."""
    if p.skinned is None:
        raise ValueError("the spring stage needs sequences with skinned_vertices (a dataset "
                         "built with --dynamics soft)")
    surface, _ = model(p.ctx, p.motion, correction=False)
    drive, frames = spring_drive(surface, p.ctx.faces)
    responses, _ = bank_response(drive)
    return SpringInputs(p.ctx, responses.half(), frames,
                        DYNAMIC_LOSS_SCALE * (p.vertices - p.skinned))


def spring_dynamic_part(correction, x: SpringInputs, start: int, stop: int) -> torch.Tensor:
    """What the correction's springs add to frames [start, stop) of a clip, in cm, with
    its W_p output at zero (as built): the same numbers as the full model's X - X_static
    then (the springs' displacement, balanced, averaged onto the vertices, and centred
    as the Poisson solve of its gradient and the placement centre it)."""
    ctx = x.ctx
    G = ctx.solver.jacobian
    d = correction.displacement(correction.rest_inputs(ctx.J0, ctx.features), 0.0,
                                x.responses[start:stop].float(), x.frames[start:stop],
                                G.as_tensor("face_areas", torch.float32, ctx.J0.device))
    X = ctx.solver.centre_components(G.vertex_field(d))  # = the solve of its Jacobians
    return X - area_weighted_centroid(X, ctx.vertex_weights)[:, None, :]


def spring_parameters(correction) -> list:
    """What :func:`spring_stage` trains: the springs' gains and the balance's softness."""
    params = list(correction.tissue.parameters())
    if correction.softness is not None:
        params += list(correction.softness.parameters())
    return params


def spring_stage(model, sequences, config: TrainerConfig, callbacks=(), prepared=None,
                 crops_per_batch: int = 4):
    """Stage 3, first part: the correction's springs (their gains and the balance's
    softness) on the dynamic part, with f_D frozen and W_p's output at zero.

    The springs are linear and their bank fixed, so each training clip's responses are
    computed once (:func:`spring_inputs`) and a step is only the gains, the balance and a
    Poisson solve: the loss of :func:`dynamic_part_loss` (the mean distance in cm) on
    whole clips, at a fraction of a full stage-3 step. Each batch is ``crops_per_batch``
    clips. Returns the :class:`Trainer`.
    """
    correction = model.correction
    if correction is None or correction.tissue is None:
        raise ValueError("spring_stage trains the correction's springs, but the model has "
                         "none (SMFConfig.correction=None or CorrectionConfig.spring=False)")
    model.kinetic.freeze()
    if prepared is None:
        prepared = prepare_sequences(model, sequences)
    inputs = [spring_inputs(model, p) for p in prepared]
    lengths = [p.n_frames for p in prepared]
    data = CorrectionCrops(lengths, crop_frames=max(lengths),
                           batches=max(1, min(100, config.max_steps)), seed=config.seed,
                           crops_per_batch=crops_per_batch)

    def crop_loss(m, i, start, stop):
        loss = mean_distance(spring_dynamic_part(m.correction, inputs[i], start, stop)
                             - inputs[i].target[start:stop])
        return loss, {"distance": float(loss.detach())}

    def step_fn(m, batch):
        return mean_over_crops(batch, lambda *crop: crop_loss(m, *crop))

    trainer = Trainer(config, model, step_fn, data, parameters=spring_parameters(correction),
                      callbacks=callbacks)
    trainer.fit()
    return trainer


def end_to_end_stage(model, sequences, config: TrainerConfig, crop_frames: int | None = None,
                     jacobian_weight: float | None = None, callbacks=(), prepared=None,
                     target: str = "dynamic_part", crops_per_batch: int = 1):
    """Stage 3: the temporal correction on crops of several windows.

    The kinetic codes stay frozen. Each step runs f_D, the temporal correction and the
    Poisson solve on a crop of ``crop_frames`` consecutive frames of one sequence (a few
    windows, so the correction sees a previous window).

    ``target="dynamic_part"`` (default): f_D stays frozen too (the per-frame twin is the
    stage-2 model itself) and only the correction is trained, on the ground truth's
    dynamic part (:func:`dynamic_part_loss`): what no per-frame function of the pose can
    explain. Fitting the vertices instead would also teach the correction f_D's own
    per-frame errors wherever a window predicts them, which is not dynamics.
    ``target="vertices"``: the paper's end-to-end training, f_D and the correction on the
    vertex + ``jacobian_weight`` * Jacobian loss (Eq. 14); on a model without correction
    the same loop is plain per-frame training on the same crops.

    Parameters
    ----------
    model : SMF
    sequences : list of sequences (``vertices``, ``faces``, ``rest_vertices``,
        ``keypoints`` / ``keypoints_2d``)
    config : TrainerConfig
    crop_frames : int, optional
        Crop length; default two windows, 2 W (``model.config.correction.window``).
    prepared : list of PreparedSequence, optional
        Reuse what :func:`prepare_sequences` returned.
    crops_per_batch : int
        Crops per step (their losses averaged; a multiple of the number of processes
        when several train together).

    Returns
    -------
    Trainer
    """
    if target not in STAGE3_TARGETS:
        raise ValueError(f"target must be one of {STAGE3_TARGETS}, got {target!r}")
    if jacobian_weight is None:
        jacobian_weight = DYNAMIC_JACOBIAN_WEIGHT if target == "dynamic_part" else JACOBIAN_WEIGHT
    model.kinetic.freeze()
    if prepared is None:
        prepared = prepare_sequences(model, sequences)
    if crop_frames is None:
        crop_frames = 2 * (model.config.correction or CorrectionConfig()).window
    data = CorrectionCrops([p.n_frames for p in prepared], crop_frames=crop_frames,
                           batches=max(1, min(100, config.max_steps)), seed=config.seed,
                           crops_per_batch=crops_per_batch)
    if target == "vertices":
        return train_on_crops(model, prepared, data, config, jacobian_weight, callbacks)
    if model.correction is None:
        raise ValueError("stage 3 with target='dynamic_part' trains the correction, but the "
                         "model has none (SMFConfig.correction=None)")
    for p in model.deformation.parameters():
        p.requires_grad_(False)

    def step_fn(m, batch):
        face_terms = {}  # f_D is frozen: its face term once per mesh and step, no graph

        def crop_loss(i, start, stop):
            p = prepared[i]
            if id(p.ctx) not in face_terms:
                with torch.no_grad():
                    face_terms[id(p.ctx)] = m.deformation.face_term(p.ctx)
            return dynamic_part_loss(m, p, start, stop, face_terms[id(p.ctx)], jacobian_weight)

        return mean_over_crops(batch, crop_loss)

    trainer = Trainer(config, model, step_fn, data,
                      parameters=list(model.correction.parameters()), callbacks=callbacks)
    try:
        trainer.fit()
    finally:
        for p in model.deformation.parameters():
            p.requires_grad_(True)
    return trainer


def with_correction(model, correction=None):
    """A new SMF: ``model``'s config with the temporal correction on (``correction``, a
    CorrectionConfig, default the defaults) and ``model``'s weights; the correction starts
    as built (its output layer at zero: the per-frame result, unchanged)."""
    import dataclasses

    config = dataclasses.replace(model.config, correction=correction or model.config.correction
                                 or CorrectionConfig())
    out = SMF(config)
    result = out.load_state_dict(model.state_dict(), strict=False)
    if result.unexpected_keys or not all(k.startswith("correction.")
                                         for k in result.missing_keys):
        raise ValueError(f"with_correction: the weights do not fit: {result}")
    return out.to(next(model.parameters()).device)
