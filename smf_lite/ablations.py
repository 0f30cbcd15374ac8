"""The methods of the paper's tables as switches on one model, and how each is trained.

Every method is the same :class:`smf_lite.models.SMF` with a few switches flipped
(:data:`SWITCHES`), so an instructor can turn one part off and see what breaks:

==========================  ====================================================  =========
name                        what it is                                            paper
==========================  ====================================================  =========
``njf_per_frame``           f_D on raw keypoint displacements, per frame           NJF^TF
``per_frame_codes``         f_D on kinetic codes, per frame (no correction)        Sec. 3.3
``smf_no_codes``            raw displacements + ANODE correction                   Table 1
``smf_2d``                  full SMF from 2D keypoints                             Table 1
``smf_3d``                  full SMF from 3D keypoints                             Table 1
``smf_3d_state_feedback``   full SMF, f_C also reads its state (Dupont's ANODE)    DESIGN
==========================  ====================================================  =========

:func:`ablation_config` applies a method's switches to any base :class:`SMFConfig`
(sizes stay those of the base), :data:`ABLATIONS` holds them applied to the defaults.

Training (:func:`train_methods`) follows the paper: stage 1, the kinetic-code autoencoder
(`smf_lite.training.kinetic_code_stage`), then frozen; stage 2, f_D with the per-frame
loss (`smf_lite.training.deformation_stage`); stage 3 for the methods with correction,
:func:`end_to_end_stage`: f_D and the correction trained end to end on crops of several
windows (vertex + 0.05 Jacobian loss, Eq. 14). Per-frame methods get the same stage-3
steps on the same crops without the correction, so every method gets the same number of
f_D updates. Methods that read the same motion input share stages 1 and 2.
"""
from __future__ import annotations

import dataclasses
import time

import numpy as np
import torch

from smf_lite.models import SMF, SMFConfig
from smf_lite.models.correction import CorrectionConfig
from smf_lite.training import (
    JACOBIAN_WEIGHT,
    TRAINING_PRESETS,
    FrameWindows,
    TrainerConfig,
    deformation_stage,
    kinetic_code_stage,
    train_on_crops,
)

__all__ = [
    "ABLATIONS",
    "SWITCHES",
    "CorrectionWindows",
    "StageSteps",
    "ablation_config",
    "end_to_end_stage",
    "train_methods",
]

SWITCHES: dict[str, dict] = {
    "njf_per_frame": {"use_kinetic_codes": False, "use_correction": False},
    "per_frame_codes": {"use_kinetic_codes": True, "use_correction": False},
    "smf_no_codes": {"use_kinetic_codes": False, "use_correction": True},
    "smf_2d": {"use_kinetic_codes": True, "use_correction": True, "keypoint_dim": 2},
    "smf_3d": {"use_kinetic_codes": True, "use_correction": True},
    "smf_3d_state_feedback": {"use_kinetic_codes": True, "use_correction": True,
                              "state_feedback": True},
}
"""Method name -> the switches it flips (``state_feedback`` goes to the CorrectionConfig)."""


def ablation_config(name: str, base: SMFConfig | None = None) -> SMFConfig:
    """The SMFConfig of method ``name``: ``base`` with the method's switches applied.

    Parameters
    ----------
    name : str
        A key of :data:`SWITCHES`.
    base : SMFConfig, optional
        Sizes to keep (default ``SMFConfig()``). Its ``correction`` config, if any, is the
        one the methods with correction use (default ``CorrectionConfig()``).

    Returns
    -------
    SMFConfig
    """
    if name not in SWITCHES:
        raise ValueError(f"unknown method {name!r}; known: {sorted(SWITCHES)}")
    base = base if base is not None else SMFConfig()
    if not isinstance(base, SMFConfig):
        raise TypeError(f"base must be an SMFConfig, got {type(base).__name__}")
    switches = dict(SWITCHES[name])
    feedback = switches.pop("state_feedback", False)
    correction = base.correction if base.correction is not None else CorrectionConfig()
    correction = dataclasses.replace(correction, state_feedback=feedback)
    return dataclasses.replace(base, correction=correction if switches["use_correction"] else None,
                               **switches)


ABLATIONS: dict[str, SMFConfig] = {name: ablation_config(name) for name in SWITCHES}
"""Method name -> its SMFConfig on the default sizes."""


# ----------------------------------------------------------------------------- stage 3


class CorrectionWindows(FrameWindows):
    """Random crops of ``frames`` consecutive frames (several windows), for stage 3.

    A crop starts at frame 0 with probability ``p_start`` (the test-time situation: the
    corrective state is zero at the sequence's first frame), else anywhere. Each batch is
    ``(sequence_index, start, stop)``; one epoch = ``batches`` crops.
    """

    def __init__(self, lengths, frames: int, batches: int = 50, p_start: float = 0.5, seed=0):
        if not isinstance(frames, int) or frames < 1:
            raise ValueError(f"frames must be a positive int, got {frames!r}")
        super().__init__(lengths, window=frames, batches=batches, seed=seed, p_start=p_start)
        self.frames = frames


def end_to_end_stage(model: SMF, sequences, config: TrainerConfig, frames: int = 64,
                     jacobian_weight: float = JACOBIAN_WEIGHT, callbacks=(), prepared=None):
    """Stage 3: f_D (with its PointNet) and, if present, the correction, end to end.

    The kinetic codes stay frozen. Each step runs f_D, the temporal correction and the
    Poisson solve on a crop of ``frames`` consecutive frames of one sequence (a few
    windows, so the correction sees a previous window) and minimises the paper's loss,
    vertex + ``jacobian_weight`` * Jacobian (Eq. 14). On a model without correction the
    same loop is plain per-frame training on the same crops (the fair comparison).

    Parameters
    ----------
    model : SMF
    sequences : list of sequences (``vertices``, ``faces``, ``rest_vertices``,
        ``keypoints`` / ``keypoints_2d``)
    config : TrainerConfig
    frames : int
        Crop length (e.g. 2 windows of ``model.config.correction.window`` frames).
    prepared : list of PreparedSequence, optional
        Reuse what :meth:`SMF.prepare_training_sequences` returned.

    Returns
    -------
    Trainer
    """
    model.freeze_kinetic_codes()
    if prepared is None:
        prepared = model.prepare_training_sequences(sequences)
    data = CorrectionWindows([p.n_frames for p in prepared], frames=frames,
                             batches=max(1, min(100, config.max_steps)), seed=config.seed)
    return train_on_crops(model, prepared, data, config, jacobian_weight, callbacks)


# ----------------------------------------------------------------------------- all stages


_SMALL = TRAINING_PRESETS["small"]


@dataclasses.dataclass
class StageSteps:
    """Optimiser steps and settings per training stage (one budget for every method).

    The defaults are the budget of ``benchmarks/ablation_table.py``: stages 1 and 2 take
    their steps, learning rates and window from ``TRAINING_PRESETS["small"]`` (what
    ``python -m smf_lite train --preset small`` runs; 4,000 autoencoder steps instead of
    800 cut its held-out reconstruction error from 3.3 to 2.4 cm per keypoint), then 300
    steps of stage 3 on two-window crops (about 40 min per group of methods on one core).
    """

    kinetic: int = _SMALL.kinetic_steps  # stage 1, the autoencoder
    kinetic_lr: float = _SMALL.kinetic_lr  # stage 1 Adam learning rate
    deformation: int = _SMALL.deformation_steps  # stage 2, f_D per frame on short windows
    deformation_lr: float = _SMALL.deformation_lr  # stage 2 Adam learning rate
    deformation_window: int = _SMALL.window  # frames per stage-2 crop
    deformation_crops: int = _SMALL.crops_per_batch  # stage-2 crops per step
    deformation_same_mesh: bool = _SMALL.same_mesh  # a step's crops come from one body
    end_to_end: int = 300  # stage 3 (or, per-frame methods, more of stage 2 on the same crops)
    end_to_end_lr: float = 1e-3  # stage 3 Adam learning rate
    end_to_end_frames: int = 64  # frames per stage-3 step (two windows of W = 32)
    seed: int = 0


def _trunk_key(cfg: SMFConfig) -> tuple:
    return (cfg.use_kinetic_codes, cfg.keypoint_dim)


def train_methods(names, sequences, base: SMFConfig | None = None,
                  steps: StageSteps | None = None, out_dir=None, progress: bool = True,
                  callbacks=()) -> dict:
    """Train several methods (keys of :data:`SWITCHES`) with shared early stages.

    Methods that read the same motion input (codes or raw displacements, D = 2 or 3)
    share stage 1 and stage 2: both are trained once into a per-frame "trunk". Each method
    then starts from the trunk's weights and gets ``steps.end_to_end`` more steps on crops
    of ``steps.end_to_end_frames`` frames: end to end with the correction (stage 3) for the
    SMF methods, per frame for the others. So every method sees the same data and the
    same number of f_D updates; the only difference is the switch.

    Parameters
    ----------
    names : list of str, or dict name -> SMFConfig
        Methods of :data:`SWITCHES` (built with :func:`ablation_config` on ``base``), or
        your own configs (e.g. one with a switch flipped); configs that read the same
        motion input share a trunk.
    sequences : list of training sequences
    base : SMFConfig, optional
        Sizes and keypoint layout shared by all methods.
    steps : StageSteps, optional
    out_dir : path, optional
        Checkpoints of every stage (an interrupted run resumes).
    progress : bool
    callbacks : list of Callback, passed to every stage

    Returns
    -------
    dict name -> (SMF in eval mode, info dict with ``seconds`` and ``history`` per stage)
    """
    steps = steps or StageSteps()
    if isinstance(names, dict):  # your own variants: name -> SMFConfig
        configs = dict(names)
        for name, cfg in configs.items():
            if not isinstance(cfg, SMFConfig):
                raise TypeError(f"names[{name!r}] must be an SMFConfig, got {type(cfg).__name__}")
    else:
        for name in names:
            if name not in SWITCHES:
                raise ValueError(f"unknown method {name!r}; known: {sorted(SWITCHES)}")
        configs = {name: ablation_config(name, base) for name in names}
    names = list(configs)
    sequences = list(sequences)
    if not sequences:
        raise ValueError("train_methods needs at least one training sequence")

    def tconfig(stage, n, lr):
        return TrainerConfig(max_steps=n, lr=lr, name=stage, progress=progress, seed=steps.seed,
                             out_dir=None if out_dir is None else str(out_dir))

    trunks = {}
    for name in names:
        key = _trunk_key(configs[name])
        if key in trunks:
            continue
        codes, D = key
        tag = f"trunk_{'codes' if codes else 'raw'}_{D}d"
        cfg = dataclasses.replace(configs[name], use_correction=False, correction=None)
        torch.manual_seed(steps.seed)
        trunk = SMF(cfg)
        info = {"seconds": {}, "history": {}}
        kp = [np.asarray(s.keypoints if D == 3 else s.keypoints_2d, dtype=np.float32)
              for s in sequences]
        t0 = time.perf_counter()
        if codes:
            tr = kinetic_code_stage(trunk.kinetic, kp,
                                    tconfig(f"{tag}_kinetic", steps.kinetic, steps.kinetic_lr),
                                    callbacks=callbacks)
            info["history"]["kinetic"] = tr.history
        else:
            trunk.kinetic.fit_scale(kp)  # raw displacements are still divided by the scale
        info["seconds"]["kinetic"] = time.perf_counter() - t0
        t0 = time.perf_counter()
        tr = deformation_stage(trunk, sequences,
                               tconfig(f"{tag}_deformation", steps.deformation,
                                       steps.deformation_lr),
                               window=steps.deformation_window, callbacks=callbacks,
                               crops_per_batch=steps.deformation_crops,
                               same_mesh=steps.deformation_same_mesh)
        info["history"]["deformation"] = tr.history
        info["seconds"]["deformation"] = time.perf_counter() - t0
        trunks[key] = (trunk.state_dict(), info, trunk.prepare_training_sequences(sequences))

    out = {}
    for name in names:
        cfg = configs[name]
        # the trunk's prepared sequences hold its (frozen) codes: the same for every model
        # that starts from the trunk's weights
        state, trunk_info, prepared = trunks[_trunk_key(cfg)]
        torch.manual_seed(steps.seed)
        model = SMF(cfg)
        result = model.load_state_dict(state, strict=False)
        assert not result.unexpected_keys and all(
            k.startswith("correction.") for k in result.missing_keys), result
        t0 = time.perf_counter()
        tr = end_to_end_stage(model, sequences,
                              tconfig(f"{name}_end_to_end", steps.end_to_end, steps.end_to_end_lr),
                              frames=steps.end_to_end_frames, callbacks=callbacks,
                              prepared=prepared)
        info = {"method": name, "seconds": {**trunk_info["seconds"],
                                            "end_to_end": time.perf_counter() - t0},
                "history": {**trunk_info["history"], "end_to_end": tr.history}}
        model.eval()
        out[name] = (model, info)
    return out

