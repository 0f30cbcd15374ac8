"""The training recipes: one budget for all three stages (:class:`TrainingPreset`, named
in :data:`TRAINING_PRESETS`) and the pipelines that run the stages in order
(:func:`train_smf`, :func:`train_correction`)."""
from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np
import torch

from smf_lite.training.data import prepare_sequences, turned_views
from smf_lite.training.stages import (
    deformation_stage,
    end_to_end_stage,
    kinetic_code_stage,
    spring_parameters,
    spring_stage,
    with_correction,
)
from smf_lite.training.trainer import TrainerConfig

__all__ = [
    "TRAINING_PRESETS",
    "TrainingPreset",
    "correction_stages",
    "train_correction",
    "train_smf",
]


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
    deformation_warmup: int = 0    # stage 2's learning rate rises over these first steps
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
    stretch_weight_3d: float = 0.0  # and a 3D model's this (the paper's loss alone: 0)
    volume_weight: float = 0.0     # stage 2 adds this times the volume loss (any model)
    velocity_weight: float = 0.0   # and this times the velocity loss (any model; its crops
    # are then at least 2 frames long, as many frames per step: see stage2_crops)

    def stage2_crops(self) -> tuple[int, int]:
        """(frames per crop, crops per step) of stage 2. The velocity loss compares
        consecutive frames, so with ``velocity_weight`` a preset of 1-frame crops draws
        pairs, half as many per step: a step sees as many frames."""
        if self.velocity_weight and self.deformation_crop_frames < 2:
            return 2, max(1, self.crops_per_batch // 2)
        return self.deformation_crop_frames, self.crops_per_batch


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
    its stage 2 adds ``preset.stretch_weight_2d`` times the stretch loss, a 3D model's
    ``preset.stretch_weight_3d`` times it (`smf_lite.training.losses.vertex_jacobian_loss`),
    and any model's ``preset.volume_weight`` times the volume loss (`losses.volume_loss`)
    and ``preset.velocity_weight`` times the velocity loss (`losses.velocity_loss`).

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
    crop_frames, crops_per_batch = preset.stage2_crops()
    fd = deformation_stage(
        model, views,
        TrainerConfig(max_steps=preset.deformation_steps, lr=preset.deformation_lr,
                      warmup_steps=preset.deformation_warmup,
                      out_dir=out_dir, name="stage2_deformation", progress=progress, seed=seed),
        crop_frames=crop_frames, callbacks=callbacks, crops_per_batch=crops_per_batch,
        same_mesh=preset.same_mesh,
        stretch_weight=preset.stretch_weight_2d if model.config.keypoint_dim == 2
        else preset.stretch_weight_3d, volume_weight=preset.volume_weight,
        velocity_weight=preset.velocity_weight)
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
