"""The methods of the paper's tables as switches on one model, and how each is trained.

Every method is the same :class:`smf_lite.models.SMF` with a few switches flipped
(:data:`SWITCHES`), so an instructor can turn one part off and see what breaks:

==========================  ====================================================  =========
name                        what it is                                            paper
==========================  ====================================================  =========
``njf_per_frame``           f_D on raw keypoint displacements, per frame           NJF^TF
``per_frame_codes``         f_D on kinetic codes, per frame (no correction)        Sec. 3.3
``smf_no_codes``            raw displacements + ANODE correction                   Table 1
``per_frame_2d``            f_D on kinetic codes of 2D keypoints, per frame        ours
``smf_2d``                  full SMF from 2D keypoints                             Table 1
``smf_3d``                  full SMF from 3D keypoints                             Table 1
``smf_3d_state_feedback``   full SMF, f_C also reads its state (Dupont's ANODE)    ours
==========================  ====================================================  =========

:func:`ablation_config` applies a method's switches to any base :class:`SMFConfig`
(sizes stay those of the base), :data:`ABLATIONS` holds them applied to the defaults.

Training (:func:`train_methods`): stage 1, the kinetic-code autoencoder, then frozen;
stage 2, f_D with the per-frame loss (both :func:`smf_lite.training.recipes.train_smf`, exactly
what ``python -m smf_lite train`` runs); stage 3 for the methods with correction,
:func:`smf_lite.training.recipes.correction_stages`: the correction (its springs first) trained on
the ground truth's dynamic part with f_D frozen. Methods that read the same motion input share stages 1 and
2, so a method with correction differs from its per-frame twin by the correction alone.
``TrainingPreset(correction_target="vertices")`` trains the paper's way instead (f_D and
the correction end to end on the vertices, per-frame methods getting the same steps).
"""
from __future__ import annotations

import dataclasses
import time
from pathlib import Path

import torch

from smf_lite.models import SMF, SMFConfig
from smf_lite.models.correction import CorrectionConfig
from smf_lite.training.data import prepare_sequences
from smf_lite.training.recipes import (
    TRAINING_PRESETS,
    TrainingPreset,
    correction_stages,
    train_smf,
)

__all__ = [
    "ABLATIONS",
    "SWITCHES",
    "ablation_config",
    "method_name",
    "train_methods",
]

SWITCHES: dict[str, dict] = {
    "njf_per_frame": {"use_kinetic_codes": False, "correction": False},
    "per_frame_codes": {"use_kinetic_codes": True, "correction": False},
    "smf_no_codes": {"use_kinetic_codes": False, "correction": True},
    "per_frame_2d": {"use_kinetic_codes": True, "correction": False, "keypoint_dim": 2},
    "njf_2d": {"use_kinetic_codes": False, "correction": False, "keypoint_dim": 2},
    "smf_2d": {"use_kinetic_codes": True, "correction": True, "keypoint_dim": 2},
    "smf_3d": {"use_kinetic_codes": True, "correction": True},
    "smf_3d_state_feedback": {"use_kinetic_codes": True, "correction": True,
                              "state_feedback": True},
}
"""Method name -> the switches it flips: ``use_kinetic_codes`` and ``keypoint_dim`` are
SMFConfig fields, ``correction`` whether ``SMFConfig.correction`` is set (a CorrectionConfig),
``state_feedback`` goes to the CorrectionConfig."""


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
    return dataclasses.replace(base, correction=correction if switches.pop("correction")
                               else None, **switches)


ABLATIONS: dict[str, SMFConfig] = {name: ablation_config(name) for name in SWITCHES}
"""Method name -> its SMFConfig on the default sizes."""


def method_name(config: SMFConfig) -> str | None:
    """The key of :data:`SWITCHES` whose switches ``config`` has, or None (a config with
    a switch combination no method of the table has, e.g. the correction on 2D keypoints
    without codes)."""
    corrected = config.correction is not None
    feedback = bool(corrected and config.correction.state_feedback)
    have = {"use_kinetic_codes": config.use_kinetic_codes,
            "correction": corrected, "keypoint_dim": config.keypoint_dim,
            "state_feedback": feedback}
    for name, switches in SWITCHES.items():
        if have == {"keypoint_dim": 3, "state_feedback": False, **switches}:
            return name
    return None


# ----------------------------------------------------------------------------- all stages


def _trunk_key(cfg: SMFConfig) -> tuple:
    return (cfg.use_kinetic_codes, cfg.keypoint_dim)


def train_methods(names, sequences, base: SMFConfig | None = None,
                  preset: TrainingPreset | None = None, seed: int = 0, out_dir=None,
                  progress: bool = True, callbacks=()) -> dict:
    """Train several methods (keys of :data:`SWITCHES`) with shared early stages.

    Methods that read the same motion input (codes or raw displacements, D = 2 or 3)
    share stages 1 and 2: both are trained once into a per-frame "trunk", exactly what
    ``python -m smf_lite train --seed SEED`` trains (:func:`smf_lite.training.recipes.train_smf`).
    A method with a correction then gets stage 3 from the trunk's weights
    (:func:`~smf_lite.training.recipes.correction_stages`: its springs, then
    ``preset.correction_steps`` steps on crops of ``preset.correction_crop_frames`` frames). On the dynamic part (the default
    ``preset.correction_target``) f_D stays frozen, so a per-frame method *is* its trunk
    and each SMF method differs from its per-frame twin by the correction alone; with
    ``"vertices"`` (the paper's end-to-end loss) per-frame methods get the same stage-3
    steps on the same crops, so every method gets the same number of f_D updates.

    Parameters
    ----------
    names : list of str, or dict name -> SMFConfig
        Methods of :data:`SWITCHES` (built with :func:`ablation_config` on ``base``), or
        your own configs (e.g. one with a switch flipped); configs that read the same
        motion input share a trunk.
    sequences : list of training sequences
    base : SMFConfig, optional
        Sizes and keypoint layout shared by all methods.
    preset : TrainingPreset, optional
        The budget of every stage (default ``TRAINING_PRESETS["small"]``).
    seed : int
        Seeds initial weights and data order of every stage (the same for every method).
    out_dir : path, optional
        Checkpoints of every stage (an interrupted run resumes): ``trunk_<kind>/`` holds a
        trunk's stages as ``train --work`` does, ``<method>_springs_last.pt`` and
        ``<method>_correction_last.pt`` stage 3.
    progress : bool
    callbacks : list of Callback, passed to every stage

    Returns
    -------
    dict name -> (SMF in eval mode, info dict with ``seconds`` and ``history`` per stage)
    """
    preset = preset or TRAINING_PRESETS["small"]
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
    out_dir = None if out_dir is None else Path(out_dir)

    trunks = {}
    for name in names:
        key = _trunk_key(configs[name])
        if key in trunks:
            continue
        codes, D = key
        tag = f"trunk_{'codes' if codes else 'raw'}_{D}d"
        cfg = dataclasses.replace(configs[name], correction=None)
        torch.manual_seed(seed)
        trunk = SMF(cfg)
        result = train_smf(trunk, sequences, preset,
                           out_dir=None if out_dir is None else str(out_dir / tag),
                           progress=progress, callbacks=callbacks, seed=seed)
        info = {"seconds": {k: (result[k].elapsed if result[k] is not None else 0.0)
                            for k in ("kinetic", "deformation")},
                "history": {k: (result[k].history if result[k] is not None else [])
                            for k in ("kinetic", "deformation")}}
        trunks[key] = (trunk.state_dict(), info, prepare_sequences(trunk, sequences))

    out = {}
    for name in names:
        cfg = configs[name]
        # the trunk's prepared sequences hold its (frozen) codes: the same for every model
        # that starts from the trunk's weights
        state, trunk_info, prepared = trunks[_trunk_key(cfg)]
        torch.manual_seed(seed)
        model = SMF(cfg)
        result = model.load_state_dict(state, strict=False)
        assert not result.unexpected_keys and all(
            k.startswith("correction.") for k in result.missing_keys), result
        t0 = time.perf_counter()
        history = []
        springs = None
        if model.correction is not None or preset.correction_target == "vertices":
            springs, trainer = correction_stages(
                model, sequences, preset, out_dir=None if out_dir is None else str(out_dir),
                name=name, prepared=prepared, progress=progress, callbacks=callbacks,
                seed=seed)
            history = trainer.history
        info = {"method": name, "seed": seed,
                "seconds": {**trunk_info["seconds"], "correction": time.perf_counter() - t0},
                "history": {**trunk_info["history"], "correction": history,
                            "springs": [] if springs is None else springs.history}}
        model.eval()
        out[name] = (model, info)
    return out
