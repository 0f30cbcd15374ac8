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

:func:`train_smf` runs them in order with the budget of a :class:`TrainingPreset` (one
dataclass for all three stages; named presets in :data:`TRAINING_PRESETS`), stage 3 when
asked for a correction. Each stage draws random *crops* of ``crop_frames`` consecutive
frames; W means only the correction's window (``CorrectionConfig.window``).

The stages take *sequences* duck-typed: any object with ``keypoints`` (T, K, D)
(and, for stages 2-3, ``vertices`` (T, n, 3), ``rest_vertices`` (n, 3), ``faces`` (m, 3)).
A 2D model's training sequences also need ``turned(degrees)`` (:func:`turned_views`).
``data_tools`` sequences fit, but this module never imports ``data_tools``.
"""
from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import torch

from smf_lite.models import SMF
from smf_lite.models.correction import CorrectionConfig
from smf_lite.models.deformation import area_weighted_centroid
from smf_lite.models.kinetic_codes import pad_sequences
from smf_lite.models.springs import bank_response, spring_drive
from smf_lite.training.trainer import Trainer, TrainerConfig
from smf_lite.units import CM_PER_M

if TYPE_CHECKING:
    from smf_lite.models.deformation import MeshContext
    from smf_lite.models.inputs import MotionInputs

__all__ = [
    "JACOBIAN_WEIGHT",
    "STAGE3_TARGETS",
    "TRAINING_PRESETS",
    "CorrectionCrops",
    "FrameCrops",
    "KeypointBatches",
    "PreparedSequence",
    "TrainingPreset",
    "correction_stages",
    "deformation_stage",
    "dynamic_part_loss",
    "end_to_end_stage",
    "kinetic_code_stage",
    "mean_over_crops",
    "prepare_sequences",
    "spring_stage",
    "train_correction",
    "train_on_crops",
    "train_smf",
    "turned_views",
    "vertex_jacobian_loss",
    "with_correction",
]

JACOBIAN_WEIGHT = 0.05  # alpha of the paper's loss: L = L_vertex + alpha * L_Jacobian (Eq. 11)


# ====================================================================== data
class KeypointBatches:
    """Random batches of keypoint crops, for stage 1 (one epoch = ``batches``): each a
    list of ``batch_size`` (L_i, K, D) tensors, padded by the step.

    Parameters
    ----------
    keypoint_sequences : list of (T_i, K, D) arrays or tensors
    batch_size : int
    max_len : int
        Longest crop; shorter sequences are used whole and padded.
    batches : int
        Batches per epoch.
    min_len : int
        Shortest crop (variable lengths teach the masks).
    """

    def __init__(self, keypoint_sequences, batch_size=8, max_len=128, batches=50, min_len=16,
                 seed=0):
        if len(keypoint_sequences) == 0:
            raise ValueError("KeypointBatches needs at least one sequence")
        self.seqs = [torch.as_tensor(np.asarray(s), dtype=torch.float32)
                     for s in keypoint_sequences]
        self.batch_size, self.max_len, self.batches = batch_size, max_len, batches
        self.min_len = min_len
        self.rng = np.random.default_rng(seed)

    def __iter__(self):
        for _ in range(self.batches):
            crops = []
            for i in self.rng.integers(0, len(self.seqs), self.batch_size):
                s = self.seqs[i]
                T = s.shape[0]
                L = int(self.rng.integers(min(self.min_len, T), min(self.max_len, T) + 1))
                start = int(self.rng.integers(0, T - L + 1))
                crops.append(s[start:start + L])
            yield crops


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


class FrameCrops:
    """Random crops of frames from mesh sequences, for stage 2 and 3.

    Each crop is ``(sequence_index, start, stop)``: one sequence, ``crop_frames``
    consecutive frames (the whole sequence if shorter). With probability ``p_start`` a
    crop starts
    at frame 0 (the test-time situation for the temporal correction, whose state is zero
    at a sequence's first frame), else anywhere. A batch is one crop, or with
    ``crops_per_batch`` c > 1 a list of c crops from c random sequences (more motions per
    step: a less noisy gradient). With ``groups`` (one label per sequence, e.g. its body)
    the c crops of a batch come from one random group, so they share one mesh's
    time-independent work. One epoch = ``batches`` batches.
    """

    def __init__(self, lengths, crop_frames=16, batches=50, seed=0, p_start: float = 0.0,
                 crops_per_batch: int = 1, groups=None):
        if len(lengths) == 0:
            raise ValueError(f"{type(self).__name__} needs at least one sequence")
        if not 0.0 <= p_start <= 1.0:
            raise ValueError(f"p_start must lie in [0, 1], got {p_start!r}")
        if not isinstance(crops_per_batch, int) or crops_per_batch < 1:
            raise ValueError(f"crops_per_batch must be a positive int, got {crops_per_batch!r}")
        self.lengths = [int(t) for t in lengths]
        if not isinstance(crop_frames, int) or crop_frames < 1:
            raise ValueError(f"crop_frames must be a positive int, got {crop_frames!r}")
        self.crop_frames, self.batches = crop_frames, int(batches)
        self.p_start = float(p_start)
        self.crops_per_batch = crops_per_batch
        if groups is not None and len(groups) != len(self.lengths):
            raise ValueError(f"groups has {len(groups)} entries for {len(self.lengths)} "
                             f"sequences")
        self.members = None if groups is None else [
            np.flatnonzero(np.asarray(groups) == g) for g in sorted(set(groups))]
        self.rng = np.random.default_rng(seed)

    def _crop(self, pool=None):
        i = int(self.rng.integers(0, len(self.lengths)) if pool is None else self.rng.choice(pool))
        T = self.lengths[i]
        n = min(self.crop_frames, T)
        at_zero = self.p_start > 0 and self.rng.random() < self.p_start
        start = 0 if at_zero else int(self.rng.integers(0, T - n + 1))
        return i, start, start + n

    def __iter__(self):
        for _ in range(self.batches):
            if self.crops_per_batch == 1:
                yield self._crop()
            else:
                pool = (None if self.members is None
                        else self.members[int(self.rng.integers(0, len(self.members)))])
                yield [self._crop(pool) for _ in range(self.crops_per_batch)]


@dataclass
class PreparedSequence:
    """One training sequence with everything time-independent precomputed (stages 2-3)."""

    ctx: MeshContext
    motion: MotionInputs          # frozen encoder: the codes do not change during training
    vertices: torch.Tensor        # (T, n, 3) ground truth
    skinned: torch.Tensor | None = None    # (T, n, 3) the same motion without soft tissue

    @property
    def n_frames(self) -> int:
        return self.motion.n_frames


@torch.no_grad()
def prepare_sequences(model, sequences, contexts: dict | None = None) -> list[PreparedSequence]:
    """Stages 2-3 precompute, per rest mesh, the SMF model's mesh context (shared by the
    sequences of one body) and, per sequence, its motion inputs (the codes of the frozen
    encoder), checking each sequence's arrays once."""
    contexts = {} if contexts is None else contexts
    out = []
    for seq in sequences:
        rest = np.asarray(seq.rest_vertices, dtype=np.float64)
        faces = np.asarray(seq.faces, dtype=np.int64)
        key = (getattr(seq, "body", None), rest.shape, faces.shape,
               hash(rest.tobytes()), hash(faces.tobytes()))
        if key not in contexts:
            contexts[key] = model.prepare(rest, faces)
        ctx = contexts[key]
        motion = model.motion_inputs(np.asarray(seq.keypoints if model.config.keypoint_dim == 3
                                                else seq.keypoints_2d, dtype=np.float32))
        X = torch.as_tensor(np.asarray(seq.vertices, dtype=np.float32))
        if X.shape[1:] != (ctx.n_vertices, 3) or X.shape[0] != motion.n_frames:
            raise ValueError(f"sequence vertices {tuple(X.shape)} do not match "
                             f"{motion.n_frames} frames of a {ctx.n_vertices}-vertex mesh")
        skinned = getattr(seq, "skinned_vertices", None)
        if skinned is not None:
            skinned = torch.as_tensor(np.asarray(skinned, dtype=np.float32))
            if skinned.shape != X.shape:
                raise ValueError(f"sequence skinned_vertices {tuple(skinned.shape)} do not "
                                 f"match its vertices {tuple(X.shape)}")
        out.append(PreparedSequence(ctx, motion, X, skinned))
    return out


def deformation_stage(model, sequences, config: TrainerConfig, crop_frames=16,
                      jacobian_weight: float = JACOBIAN_WEIGHT, callbacks=(),
                      crops_per_batch: int = 1, same_mesh: bool = False,
                      stretch_weight: float = 0.0):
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
                          stretch_weight=stretch_weight)


def mean_over_crops(batch, crop_loss):
    """A batch of crops -- one ``(sequence_index, start, stop)`` or a list of them -- to the
    mean over its crops of ``crop_loss(i, start, stop) -> (loss, logs)``: (loss, logs)."""
    crops = [batch] if isinstance(batch[0], int) else batch
    losses, logs = zip(*(crop_loss(*crop) for crop in crops))
    return (sum(losses) / len(crops),
            {k: float(np.mean([g[k] for g in logs])) for k in logs[0]})


def train_on_crops(model, prepared, data, config: TrainerConfig,
                   jacobian_weight: float = JACOBIAN_WEIGHT, callbacks=(),
                   stretch_weight: float = 0.0):
    """Train all but the (frozen) kinetic codes on crops of prepared sequences.

    Each batch of ``data`` is a crop ``(sequence_index, start, stop)`` or a list of them;
    the step runs the model on those frames of ``prepared[sequence_index]`` and minimises
    the paper's loss, vertex + ``jacobian_weight`` * Jacobian (Sec. 3.4), averaged over the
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
        return vertex_jacobian_loss(X, X_gt, J, J_gt, jacobian_weight, stretch_weight)

    def step_fn(m, batch):
        face_terms = {}
        return mean_over_crops(batch, lambda *crop: crop_loss(m, *crop, face_terms))

    params = [p for n, p in model.named_parameters() if not n.startswith("kinetic.")]
    trainer = Trainer(config, model, step_fn, data, parameters=params, callbacks=callbacks)
    trainer.fit()
    return trainer


# ====================================================================== stage 3


class CorrectionCrops(FrameCrops):
    """Random crops of ``crop_frames`` consecutive frames (several windows), for stage 3.

    A crop starts at frame 0 with probability ``p_start`` (the test-time situation: the
    corrective state is zero at the sequence's first frame), else anywhere. Each batch is
    ``(sequence_index, start, stop)``, or with ``crops_per_batch`` > 1 a list of crops;
    one epoch = ``batches`` batches.
    """

    def __init__(self, lengths, crop_frames: int, batches: int = 50, p_start: float = 0.5,
                 seed=0, crops_per_batch: int = 1):
        super().__init__(lengths, crop_frames=crop_frames, batches=batches, seed=seed,
                         p_start=p_start, crops_per_batch=crops_per_batch)


STAGE3_TARGETS = ("dynamic_part", "vertices")
"""What stage 3 fits: the dynamic part (default) or, as in the paper, the vertices."""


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
    rest = correction.rest_inputs(ctx.J0, ctx.features)
    d = correction.spring_displacement(rest, x.responses[start:stop].float(),
                                       x.frames[start:stop])
    G = ctx.solver.jacobian
    if correction.config.balance:
        d = correction.balanced(rest, d, G.as_tensor("face_areas", d.dtype, d.device))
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
                         "none (use_correction=False or CorrectionConfig.spring=False)")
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
        crop_frames = 2 * (model.config.correction or _default_correction()).window
    data = CorrectionCrops([p.n_frames for p in prepared], crop_frames=crop_frames,
                           batches=max(1, min(100, config.max_steps)), seed=config.seed,
                           crops_per_batch=crops_per_batch)
    if target == "vertices":
        return train_on_crops(model, prepared, data, config, jacobian_weight, callbacks)
    if model.correction is None:
        raise ValueError("stage 3 with target='dynamic_part' trains the correction, but the "
                         "model has none (use_correction=False)")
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


# ====================================================================== training views
def turned_views(sequences, views: int) -> list:
    """Each sequence and ``views - 1`` copies of its motion turned about the vertical axis,
    at 360 / ``views`` degree steps: the training views of a 2D model.

    A dataset's camera sees every clip from about the body's front, so a model reading 2D
    keypoints rarely sees a body side-on or from behind, and on a test motion that turns it
    guesses. Each copy is ``sequence.turned(degrees)`` (``data_tools`` sequences have it:
    the ground truth and 3D keypoints turned, the rest mesh not, the 2D keypoints those the
    dataset's camera rule sees of the turned motion). The originals come first, then the
    copies sequence by sequence. ``views = 1`` returns the sequences as they are.
    """
    if isinstance(views, bool) or not isinstance(views, (int, np.integer)) or views < 1:
        raise ValueError(f"views must be a positive int, got {views!r}")
    sequences = list(sequences)
    if views == 1:
        return sequences
    lacking = next((s for s in sequences if not callable(getattr(s, "turned", None))), None)
    if lacking is not None:
        raise ValueError(f"views = {views}: each training sequence must have a "
                         f"turned(degrees) method (data_tools sequences do), got a "
                         f"{type(lacking).__name__} without one; use views = 1 to train on "
                         f"the clips as they are")
    views = int(views)
    return sequences + [s.turned(k * 360.0 / views) for s in sequences for k in range(1, views)]


# ====================================================================== presets, pipeline
@dataclass
class TrainingPreset:
    """How long and on what crops each stage trains (named instances below)."""

    name: str
    kinetic_steps: int = 600       # stage 1 optimiser steps
    kinetic_lr: float = 2e-3
    kinetic_batch: int = 16        # sequences (random crops) per stage-1 batch
    kinetic_max_len: int = 128     # longest stage-1 crop
    deformation_steps: int = 1500  # stage 2 optimiser steps
    deformation_lr: float = 2e-3
    deformation_crop_frames: int = 16  # frames per stage-2 crop
    crops_per_batch: int = 1       # stage-2 crops (from random sequences) per step
    same_mesh: bool = False        # the crops of a step come from one body (shared work)
    correction_steps: int = 300    # stage 3 optimiser steps (models with a correction)
    correction_lr: float = 3e-3
    correction_crop_frames: int | None = None  # frames per stage-3 crop (None: two
    # windows, 2 W of the model's correction)
    correction_crops_per_batch: int = 1  # stage-3 crops per step
    correction_target: str = "dynamic_part"  # what stage 3 fits (see end_to_end_stage)
    spring_steps: int = 4000       # stage 3's spring steps first (with CorrectionConfig.spring)
    spring_lr: float = 3e-3
    spring_clips_per_batch: int = 4  # whole clips per spring step
    views_2d: int = 4              # a 2D model's stages 1-2 see each clip from this many
    # sides (turned_views); 1: only as the dataset's camera sees it
    stretch_weight_2d: float = 0.1  # a 2D model's stage 2 adds this times the stretch loss
    # (vertex_jacobian_loss): one image fits two depths, and without it f_D flattens the body


TRAINING_PRESETS = {
    "tiny": TrainingPreset("tiny", kinetic_steps=150, deformation_steps=150,
                           deformation_crop_frames=1, spring_steps=100,
                           crops_per_batch=8, same_mesh=True),
    "small": TrainingPreset("small", kinetic_steps=1500, deformation_steps=4000,
                            deformation_crop_frames=1,
                            crops_per_batch=8, same_mesh=True, deformation_lr=3e-3),
    # small's recipe with twice the steps for the larger dataset; not trained here (one
    # 2-core machine): a starting point for several processes or machines (README)
    "full": TrainingPreset("full", kinetic_steps=3000, deformation_steps=8000,
                           deformation_crop_frames=1,
                           crops_per_batch=8, same_mesh=True, deformation_lr=3e-3),
}


def train_smf(model, train_sequences, preset: TrainingPreset, out_dir=None, progress=True,
              callbacks=(), seed: int = 0, correction: bool = False):
    """Stages 1 and 2 on ``train_sequences`` (duck-typed, see module docstring), then with
    ``correction`` stage 3 (:func:`end_to_end_stage`, on the dynamic part). A 2D model's
    stages 1-2 see each clip from ``preset.views_2d`` sides (:func:`turned_views`) and
    its stage 2 adds ``preset.stretch_weight_2d`` times the stretch loss
    (:func:`vertex_jacobian_loss`).

    With ``out_dir`` every stage checkpoints there and resumes after an interruption.
    With ``correction`` a model without one gets the default correction after stage 2
    (a new :class:`~smf_lite.models.SMF` holding the per-frame weights).
    Returns ``{"model": the trained SMF, "kinetic": Trainer or None, "deformation":
    Trainer, "springs" and "correction": Trainer or None, "pose_sequences": how many
    sequences stages 1-2 saw (turned views included), "seconds": float}``.
    """
    t0 = time.perf_counter()
    sequences = list(train_sequences)
    if not sequences:
        raise ValueError("train_smf needs at least one training sequence")
    # a 2D model learns the pose from several sides (stages 1-2); the correction learns the
    # dynamic part, which turning does not change, from the clips as they are
    views = turned_views(sequences, preset.views_2d) if model.config.keypoint_dim == 2 \
        else sequences
    kp_attr = "keypoints" if model.config.keypoint_dim == 3 else "keypoints_2d"
    keypoints = [np.asarray(getattr(s, kp_attr), dtype=np.float32) for s in views]
    kin = None
    if model.config.use_kinetic_codes:
        kin = kinetic_code_stage(
            model.kinetic, keypoints,
            TrainerConfig(max_steps=preset.kinetic_steps, lr=preset.kinetic_lr, out_dir=out_dir,
                          name="stage1_kinetic", progress=progress, seed=seed),
            batch_size=preset.kinetic_batch, max_len=preset.kinetic_max_len,
            callbacks=callbacks)
    else:
        model.kinetic.fit_scale(keypoints)  # the raw-displacement baseline still scales them
    fd = deformation_stage(
        model, views,
        TrainerConfig(max_steps=preset.deformation_steps, lr=preset.deformation_lr,
                      out_dir=out_dir, name="stage2_deformation", progress=progress, seed=seed),
        crop_frames=preset.deformation_crop_frames, callbacks=callbacks,
        crops_per_batch=preset.crops_per_batch,
        same_mesh=preset.same_mesh,
        stretch_weight=preset.stretch_weight_2d if model.config.keypoint_dim == 2 else 0.0)
    third = {"springs": None, "correction": None}
    if correction:
        model, third = train_correction(model, sequences, preset, out_dir=out_dir,
                                        progress=progress, callbacks=callbacks, seed=seed)
    model.eval()
    return {"model": model, "kinetic": kin, "deformation": fd, **third,
            "pose_sequences": len(views), "seconds": time.perf_counter() - t0}


def correction_stages(model, sequences, preset: TrainingPreset, out_dir=None,
                      name: str = "stage3", prepared=None, progress=True, callbacks=(),
                      seed: int = 0):
    """Stage 3 with ``preset``'s budget: with springs (``CorrectionConfig.spring``) and the
    dynamic part as target, first :func:`spring_stage` (checkpoints ``<name>_springs``),
    then :func:`end_to_end_stage` (``<name>_correction``) with the springs held as fitted:
    they were fitted on whole clips from their first frame, and the crops start them at
    rest mid-motion. Returns (the spring stage's Trainer or None, stage 3's Trainer)."""
    sequences = list(sequences)
    springs, held = None, []
    if model.correction is not None and model.correction.tissue is not None \
            and preset.spring_steps > 0 and preset.correction_target == "dynamic_part":
        if prepared is None:
            prepared = prepare_sequences(model, sequences)
        springs = spring_stage(model, sequences, TrainerConfig(
            max_steps=preset.spring_steps, lr=preset.spring_lr, out_dir=out_dir,
            name=f"{name}_springs", progress=progress, seed=seed), callbacks=callbacks,
            prepared=prepared, crops_per_batch=preset.spring_clips_per_batch)
        held = [q for q in spring_parameters(model.correction) if q.requires_grad]
    for q in held:
        q.requires_grad_(False)
    try:
        trainer = end_to_end_stage(
            model, sequences,
            TrainerConfig(max_steps=preset.correction_steps, lr=preset.correction_lr,
                          out_dir=out_dir, name=f"{name}_correction", progress=progress,
                          seed=seed),
            crop_frames=preset.correction_crop_frames, callbacks=callbacks, prepared=prepared,
            target=preset.correction_target, crops_per_batch=preset.correction_crops_per_batch)
    finally:
        for q in held:
            q.requires_grad_(True)
    return springs, trainer


def train_correction(model, train_sequences, preset: TrainingPreset, out_dir=None,
                     progress=True, callbacks=(), seed: int = 0):
    """Stage 3 alone (:func:`correction_stages`) on a trained per-frame model.

    A model without a correction gets the default one first (:func:`with_correction`, its
    initial weights from ``seed`` alone). Checkpoints as ``stage3_springs`` and
    ``stage3_correction`` in ``out_dir`` (resumes). Returns (the model in eval mode,
    ``{"springs": Trainer or None, "correction": Trainer}``)."""
    if model.correction is None:
        torch.manual_seed(seed)
        model = with_correction(model)
    springs, trainer = correction_stages(model, train_sequences, preset, out_dir=out_dir,
                                         progress=progress, callbacks=callbacks, seed=seed)
    model.eval()
    return model, {"springs": springs, "correction": trainer}


def _default_correction():
    return CorrectionConfig()


def with_correction(model, correction=None):
    """A new SMF: ``model``'s config with the temporal correction on (``correction``, a
    CorrectionConfig, default the defaults) and ``model``'s weights; the correction starts
    as built (its output layer at zero: the per-frame result, unchanged)."""
    import dataclasses

    config = dataclasses.replace(model.config, use_correction=True,
                                 correction=correction or model.config.correction
                                 or CorrectionConfig())
    out = SMF(config)
    result = out.load_state_dict(model.state_dict(), strict=False)
    if result.unexpected_keys or not all(k.startswith("correction.")
                                         for k in result.missing_keys):
        raise ValueError(f"with_correction: the weights do not fit: {result}")
    return out.to(next(model.parameters()).device)
