"""The whole model's configuration: :class:`SMFConfig` and its three parts.

``SMFConfig`` holds the keypoint layout (K, D, the names) and the switches an instructor
turns (kinetic codes, canonical rotation, correction); its parts configure the kinetic-code
autoencoder (:class:`~smf_lite.models.kinetic_codes.KineticCodeConfig`), f_D
(:class:`~smf_lite.models.deformation.DeformationConfig`) and the temporal correction
(:class:`~smf_lite.models.correction.CorrectionConfig`).
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field

import numpy as np

from .correction import CorrectionConfig
from .deformation import DeformationConfig
from .kinetic_codes import KineticCodeConfig

__all__ = ["SMFConfig"]


@dataclass
class SMFConfig:
    """The whole model: the keypoint layout, the instructor's switches and the three parts.

    Every value has one place: the keypoint layout (K, D, names) is here and is handed to
    the parts' modules when they are built; the canonical rotation is the kinetic codes'
    switch (``kinetic.canonical_rotation``, 3D keypoints only)."""

    n_keypoints: int = 23                 # K, keypoints per frame (data_tools annotates 23)
    keypoint_dim: int = 3                 # D, 3 (3D keypoints) or 2 (image keypoints)
    keypoint_names: list | None = None    # the documented keypoint order (length K)
    use_kinetic_codes: bool = True        # False: f_D reads raw displacements (NJF-style)
    kinetic: KineticCodeConfig = field(default_factory=KineticCodeConfig)
    deformation: DeformationConfig = field(default_factory=DeformationConfig)
    correction: CorrectionConfig | None = None  # the ANODE temporal
    # correction (Sec. 3.4), its sizes and switches; None: the per-frame model

    def __post_init__(self):
        for name in ("n_keypoints", "keypoint_dim"):  # numpy ints too, stored as int
            value = getattr(self, name)
            if isinstance(value, (int, np.integer)) and not isinstance(value, bool):
                setattr(self, name, int(value))
        if not isinstance(self.n_keypoints, int) or self.n_keypoints < 1:
            raise ValueError(f"SMFConfig.n_keypoints must be a positive int, got "
                             f"{self.n_keypoints!r}")
        if self.keypoint_dim not in (2, 3):
            raise ValueError(f"SMFConfig.keypoint_dim must be 2 or 3, got {self.keypoint_dim!r}")
        if self.keypoint_names is not None:
            self.keypoint_names = [str(n) for n in self.keypoint_names]
            if len(self.keypoint_names) != self.n_keypoints:
                raise ValueError(f"SMFConfig.keypoint_names has {len(self.keypoint_names)} "
                                 f"names, expected n_keypoints = {self.n_keypoints}")
        if isinstance(self.kinetic, dict):
            self.kinetic = KineticCodeConfig(**self.kinetic)
        if isinstance(self.deformation, dict):
            self.deformation = DeformationConfig(**self.deformation)
        if not isinstance(self.kinetic, KineticCodeConfig):
            raise TypeError(f"SMFConfig.kinetic must be a KineticCodeConfig, got "
                            f"{type(self.kinetic).__name__}")
        if not isinstance(self.deformation, DeformationConfig):
            raise TypeError(f"SMFConfig.deformation must be a DeformationConfig, got "
                            f"{type(self.deformation).__name__}")
        if self.keypoint_dim == 2 and self.kinetic.canonical_rotation:
            # an image has no rotation to factor out: the switch means nothing for D = 2,
            # and a 2D checkpoint stores it off
            self.kinetic = dataclasses.replace(self.kinetic, canonical_rotation=False)
        if self.deformation.keypoint_swing and self.keypoint_dim != 3:
            raise ValueError("SMFConfig: deformation.keypoint_swing=True needs 3D keypoints "
                             f"(keypoint_dim = 3), got {self.keypoint_dim}")
        if isinstance(self.correction, dict):
            self.correction = CorrectionConfig(**self.correction)
        if self.correction is not None and not isinstance(self.correction, CorrectionConfig):
            raise TypeError(f"SMFConfig.correction must be a CorrectionConfig or None, got "
                            f"{type(self.correction).__name__}")

    def to_dict(self) -> dict:
        d = {f.name: getattr(self, f.name) for f in dataclasses.fields(self)}
        d["kinetic"] = dataclasses.asdict(self.kinetic)
        d["deformation"] = dataclasses.asdict(self.deformation)
        d["correction"] = (dataclasses.asdict(self.correction)
                           if self.correction is not None else None)
        d["keypoint_names"] = list(self.keypoint_names) if self.keypoint_names else None
        return d

    def mismatches(self, d: dict) -> list[str]:
        """Fields a config dict (a checkpoint's) sets differently from this one, as
        ``"field: checkpoint X, model Y"`` lines (the keypoint names are not compared:
        the checkpoint's layout check names them). Fields it does not name are newer than
        it (:meth:`from_dict` fills them in)."""
        d = _current(d)
        mine, theirs = _flatten(self.to_dict()), _flatten(d)
        lines = [f"{k}: checkpoint {theirs.get(k)!r}, model {mine.get(k)!r}"
                 for k in sorted(theirs) if mine.get(k) != theirs.get(k) and k != "keypoint_names"]
        if (d.get("correction") is None) != (self.correction is None):  # not one flat key
            have = {True: "none", False: "one"}
            lines.insert(0, f"correction: checkpoint {have[d.get('correction') is None]}, "
                            f"model {have[self.correction is None]}")
        return lines

    @classmethod
    def from_dict(cls, d: dict) -> SMFConfig:
        """The config :meth:`to_dict` wrote (a checkpoint's); unknown fields are named.

        Older checkpoints' fields are read as they were meant (:func:`_current`)."""
        d = _current(d)
        for _, part, part_cls in config_parts(d):
            known = {f.name for f in dataclasses.fields(part_cls)}
            unknown = set(part) - known
            if unknown:
                raise ValueError(f"unknown {part_cls.__name__} fields {sorted(unknown)}; "
                                 f"known: {sorted(known)}")
        return cls(**d)


def _current(d: dict) -> dict:
    """A config dict (a checkpoint's) in the current SMFConfig fields.

    - ``use_correction`` (a switch beside the correction's config): when true, the
      correction it configures (the defaults if none); when false, ``correction`` is None
      (the sizes it kept for the switch are dropped);
    - ``kinetic.image_scale`` absent (written before the 2D inputs were read in body
      units): what it was trained with, pixels.
    """
    d = dict(d)
    if "use_correction" in d:
        d["correction"] = (d.get("correction") or {}) if d.pop("use_correction") else None
    if isinstance(d.get("kinetic"), dict):
        d["kinetic"] = {"image_scale": False, **d["kinetic"]}
    return d


def config_parts(d: dict):
    """(name, dict, dataclass) of a config dict (``SMFConfig.to_dict``) and of each of its
    parts it holds: ``("", d, SMFConfig)``, ``("kinetic", ..., KineticCodeConfig)``, ..."""
    yield "", d, SMFConfig
    for name, part_cls in (("kinetic", KineticCodeConfig), ("deformation", DeformationConfig),
                           ("correction", CorrectionConfig)):
        if isinstance(d.get(name), dict):
            yield name, d[name], part_cls


def _flatten(d: dict, prefix="") -> dict:
    out = {}
    for k, v in d.items():
        if isinstance(v, dict):
            out.update(_flatten(v, f"{prefix}{k}."))
        else:
            out[f"{prefix}{k}"] = v
    return out
