"""Saving and loading model checkpoints.

A checkpoint is one ``torch.save`` file holding plain data only (it loads with
``weights_only=True``)::

    {
      "format": "smf_lite.checkpoint/2",
      "package_version": "0.1.0",          # smf_lite.__version__ that wrote it
      "model": "SMF",                       # class name, informative
      "config": {...},                      # the model config as nested dicts, with the
                                            # keypoint layout: "n_keypoints" K,
                                            # "keypoint_dim" D, "keypoint_names" (or None)
      "state_dict": {...},                  # the weights
      "extra": {...},                       # free: training stage, wall time, history
    }

Files are written atomically (a temporary file in the same folder, then ``os.replace``),
so an interrupted save never leaves a half-written checkpoint behind.

Format 1 (before the configs had one place per value) stored the keypoint layout twice and
copies of it in the parts' configs; :func:`smf_lite.io.upgrade.upgrade_checkpoint` rewrites
such a file as format 2 with the same weights (``python -m smf_lite upgrade OLD.pt NEW.pt``).
"""
from __future__ import annotations

from pathlib import Path

import torch

from smf_lite.io import atomic_write

__all__ = [
    "ASSETS",
    "FORMAT",
    "atomic_torch_save",
    "check_keypoint_layout",
    "current_config",
    "load_checkpoint",
    "save_checkpoint",
    "shipped_checkpoint",
]

FORMAT = "smf_lite.checkpoint/2"
FORMAT_1 = "smf_lite.checkpoint/1"


def _package_version() -> str:
    from smf_lite import __version__

    return __version__


def atomic_torch_save(obj, path) -> Path:
    """``torch.save(obj, path)`` through a temporary file and ``os.replace``."""
    return atomic_write(path, lambda fh: torch.save(obj, fh))


def save_checkpoint(path, model: torch.nn.Module, config: dict,
                    extra: dict | None = None) -> Path:
    """Write a model checkpoint atomically.

    Parameters
    ----------
    path : str or Path
        Destination file (its folder is created).
    model : torch.nn.Module
        Its ``state_dict()`` is stored.
    config : dict
        The model config as plain nested dicts, with the keypoint layout: ``n_keypoints``
        (K), ``keypoint_dim`` (D) and optionally ``keypoint_names`` (length K).
    extra : dict, optional
        Anything else made of plain data (training time, command, history).
    """
    for key in ("n_keypoints", "keypoint_dim"):
        if not isinstance(config.get(key), int):
            raise TypeError(f"config[{key!r}] must be an int (the keypoint layout), got "
                             f"{config.get(key)!r}")
    names = config.get("keypoint_names")
    if names is not None:
        names = [str(n) for n in names]
        if len(names) != config["n_keypoints"]:
            raise ValueError(f"config['keypoint_names'] has {len(names)} names, expected "
                             f"n_keypoints = {config['n_keypoints']}")
    payload = {
        "format": FORMAT,
        "package_version": _package_version(),
        "model": type(model).__name__,
        "config": {**config, "keypoint_names": names},
        "state_dict": {k: v.detach().cpu() for k, v in model.state_dict().items()},
        "extra": dict(extra or {}),
    }
    return atomic_torch_save(payload, path)


def load_checkpoint(path, *, n_keypoints: int | None = None, keypoint_dim: int | None = None,
                    keypoint_names=None) -> dict:
    """Read a checkpoint written by :func:`save_checkpoint` and check it.

    Parameters
    ----------
    path : str or Path
    n_keypoints, keypoint_dim, keypoint_names : optional
        If given, the checkpoint's keypoint layout must match them
        (see :func:`check_keypoint_layout`).

    Returns
    -------
    dict with the keys listed in the module docstring.

    Raises
    ------
    FileNotFoundError
        No file at ``path``.
    ValueError
        Not an smf_lite checkpoint, a corrupted file, or a mismatched keypoint layout.
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"checkpoint not found: {path}")
    try:
        payload = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:  # torch raises several types for a damaged file
        raise ValueError(f"could not read checkpoint {path}: {exc}") from exc
    if isinstance(payload, dict) and payload.get("format") == FORMAT_1:
        raise ValueError(f"{path} is a format-1 checkpoint (an older smf_lite); rewrite it "
                         f"with `python -m smf_lite upgrade {path} NEW.pt`")
    if not isinstance(payload, dict) or payload.get("format") != FORMAT:
        got = payload.get("format") if isinstance(payload, dict) else type(payload).__name__
        raise ValueError(f"{path} is not an smf_lite checkpoint (format {FORMAT!r} expected, "
                         f"got {got!r})")
    for key in ("config", "state_dict"):
        if key not in payload:
            raise ValueError(f"checkpoint {path} lacks the {key!r} entry")
    for key in ("n_keypoints", "keypoint_dim"):
        if key not in payload["config"]:
            raise ValueError(f"checkpoint {path} lacks the config's {key!r} (keypoint layout)")
    check_keypoint_layout(payload, n_keypoints=n_keypoints, keypoint_dim=keypoint_dim,
                          keypoint_names=keypoint_names, source=str(path))
    payload["config"] = current_config(payload["config"])
    return payload


def current_config(d: dict) -> dict:
    """A checkpoint's config dict in :class:`~smf_lite.models.SMFConfig`'s fields:
    ``use_correction`` (a switch beside the correction's config) becomes ``correction``
    (its config, the defaults if none, or None); a missing ``kinetic.image_scale`` is
    False: the model read pixels; a missing ``deformation.rig_prior`` is False: f_D
    turned its faces by their bone's swing, without the rig. Idempotent."""
    d = dict(d)
    if "use_correction" in d:
        d["correction"] = (d.get("correction") or {}) if d.pop("use_correction") else None
    if isinstance(d.get("kinetic"), dict):
        d["kinetic"] = {"image_scale": False, **d["kinetic"]}
    if isinstance(d.get("deformation"), dict):
        d["deformation"] = {"rig_prior": False, **d["deformation"]}
    return d


def check_keypoint_layout(payload: dict, *, n_keypoints=None, keypoint_dim=None,
                          keypoint_names=None, source: str = "checkpoint") -> None:
    """Raise ValueError if a checkpoint's keypoint layout differs from the given one."""
    config = payload["config"]
    layout = {"n_keypoints": config["n_keypoints"], "keypoint_dim": config["keypoint_dim"],
              "names": config.get("keypoint_names")}
    if n_keypoints is not None and int(n_keypoints) != layout["n_keypoints"]:
        raise ValueError(
            f"{source} was trained with K = {layout['n_keypoints']} keypoints, but the data "
            f"has K = {n_keypoints}; use keypoints in the checkpoint's layout "
            f"({layout['names'] or 'names not stored'})"
        )
    if keypoint_dim is not None and int(keypoint_dim) != layout["keypoint_dim"]:
        raise ValueError(
            f"{source} was trained with D = {layout['keypoint_dim']} keypoint dimensions, "
            f"but the data has D = {keypoint_dim}"
        )
    if keypoint_names is not None and layout["names"] is not None:
        names = [str(n) for n in keypoint_names]
        if names != layout["names"]:
            diff = [(i, a, b) for i, (a, b) in enumerate(zip(layout["names"], names)) if a != b]
            raise ValueError(
                f"{source} expects the keypoint order {layout['names']}, got {names} "
                f"(first differences: {diff[:3]})"
            )


ASSETS = Path(__file__).resolve().parents[1] / "assets"


def shipped_checkpoint(name: str = "smf_small_rig") -> Path:
    """Path of a pretrained checkpoint shipped in ``smf_lite/assets`` (see the README).

    ``"smf_small_rig"``: f_D on the keypoint rig with bone-heat weights and the screened
    solve (``train --rig --rig-weights heat --rig-screen 0.3 --volume-weight 0.3``; it
    reads the rest keypoints of the character too): the default here and of ``animate``
    and ``demo``, the most accurate model shipped. The paper's configuration:
    ``"smf_small_full"``, f_D with kinetic codes plus the temporal correction (``train
    --correction``); ``"smf_small"``, the same f_D per frame; ``"smf_small_nocodes"``,
    the NJF-style baseline (raw keypoint displacements); ``"smf_small_2d"``, f_D with
    kinetic codes reading 2D keypoints (``--keypoint-dim 2``, the model of ``animate
    --video``). All trained by ``python -m smf_lite train --preset small``.
    """
    path = ASSETS / f"{name}.pt"
    if not path.is_file():
        have = sorted(p.stem for p in ASSETS.glob("*.pt")) if ASSETS.is_dir() else []
        raise FileNotFoundError(f"no shipped checkpoint {name!r} in {ASSETS} (have: {have})")
    return path
