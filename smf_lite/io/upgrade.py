"""Rewrite a format-1 checkpoint (an older smf_lite) as format 2, with the same weights
(the command line: ``python -m smf_lite upgrade OLD.pt NEW.pt``).

Format 1 stored the keypoint layout twice and copies of it in the parts' configs, and
three speed-only switches in the model config; format 2 (:mod:`smf_lite.io.checkpoint`) has
every value once.
"""
from __future__ import annotations

import dataclasses
from pathlib import Path

import torch

from smf_lite.io.checkpoint import FORMAT, FORMAT_1, atomic_torch_save
from smf_lite.models import SMF, SMFConfig
from smf_lite.models.config import config_parts

__all__ = ["upgrade_checkpoint"]


def upgrade_checkpoint(src, dst) -> Path:
    """Rewrite a format-1 checkpoint as format 2, with the same weights (atomically).

    The keypoint layout is kept once (in the config); the copies of it in the parts'
    configs and the speed-only switches (``chunk_frames``, the correction's
    ``fold_projection`` and ``integrator``) are dropped, and ``canonical_rotation``
    moves into the kinetic codes' config. A file that lacks one of the model's fields
    cannot say how it was trained on it: retrain it (``python -m smf_lite train``)."""
    src = Path(src)
    try:
        payload = torch.load(src, map_location="cpu", weights_only=True)
    except Exception as exc:  # torch raises several types for a missing or damaged file
        raise ValueError(f"could not read {src}: {exc}") from exc
    if not isinstance(payload, dict) or payload.get("format") != FORMAT_1:
        got = payload.get("format") if isinstance(payload, dict) else type(payload).__name__
        raise ValueError(f"{src}: format {FORMAT_1!r} expected, got {got!r}")
    config = {k: (dict(v) if isinstance(v, dict) else v) for k, v in payload["config"].items()}
    layout = payload["keypoints"]
    config.update(n_keypoints=layout["n_keypoints"], keypoint_dim=layout["keypoint_dim"],
                  keypoint_names=layout["names"])
    kinetic = config["kinetic"] = config.get("kinetic") or {}  # absent: every field missing
    deformation = config["deformation"] = config.get("deformation") or {}
    for name in ("n_keypoints", "keypoint_dim"):
        kinetic.pop(name, None)
    for name in ("code_size", "keypoint_dim", "use_kinetic_codes"):
        deformation.pop(name, None)
    kinetic["canonical_rotation"] = bool(config.pop("canonical_rotation", True)
                                         and kinetic.get("canonical_rotation", True))
    config.pop("chunk_frames", None)
    for name in ("fold_projection", "integrator"):  # speed only, not part of the model
        (config.get("correction") or {}).pop(name, None)
    if not config.pop("use_correction", False):
        config["correction"] = None
    # a field the file does not name: the default may not be what it was trained with (no
    # guessing)
    missing = [f"{name + '.' if name else ''}{f.name}" for name, d, cls in config_parts(config)
               for f in dataclasses.fields(cls) if f.name not in d]
    if missing:
        raise ValueError(f"{src} lacks the model's fields ({', '.join(missing)}) and "
                         f"cannot be upgraded; retrain it with `python -m smf_lite train`")
    try:
        SMF(SMFConfig.from_dict(config)).load_state_dict(payload["state_dict"])
    except (TypeError, ValueError, KeyError, RuntimeError) as exc:
        raise ValueError(f"{src} does not fit the model and cannot be upgraded "
                         f"({str(exc).splitlines()[0]}); retrain it with "
                         f"`python -m smf_lite train`") from exc
    out = {**{k: v for k, v in payload.items() if k != "keypoints"}, "format": FORMAT,
           "config": config}
    return atomic_torch_save(out, dst)

