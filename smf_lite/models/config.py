"""The model's sizes and switches, in one place: :class:`SMFConfig` and its three parts.

A switch's default is smf_lite's recipe; :meth:`SMFConfig.paper` sets every switch to the
paper's reading. ``docs/model.md`` explains each choice beyond the paper and what it buys.
Each field is checked once, here, when the config is made.
"""
from __future__ import annotations

import dataclasses
import math
from dataclasses import asdict, dataclass, field

import numpy as np

from smf_lite.geometry.keypoint_rig import RIG_WEIGHTS

__all__ = ["CorrectionConfig", "DeformationConfig", "KineticCodeConfig", "SMFConfig"]

ROTATION_TARGETS = ("first_frame", "reference")
JACOBIAN_FORMS = {"residual": 9, "rotation_stretch": 12}
"""f_D's output form -> numbers per face (`deformation.jacobians_from_output`)."""
OUTPUTS = ("jacobian", "displacement")
DRIVE_SOURCES = ("surface", "keypoints")


def _ints(cfg, *names, minimum: int = 1) -> None:
    for name in names:
        v = getattr(cfg, name)
        if isinstance(v, np.integer):  # numpy ints are stored as int
            setattr(cfg, name, v := int(v))
        if not isinstance(v, int) or isinstance(v, bool) or v < minimum:
            raise ValueError(f"{type(cfg).__name__}.{name} must be an int >= {minimum}, "
                             f"got {v!r}")


def _bools(cfg) -> None:
    """Every field whose default is a bool must be one (numpy bools are stored as bool)."""
    for f in dataclasses.fields(cfg):
        v = getattr(cfg, f.name)
        if isinstance(f.default, bool):
            if isinstance(v, np.bool_):
                setattr(cfg, f.name, v := bool(v))
            if not isinstance(v, bool):
                raise TypeError(f"{type(cfg).__name__}.{f.name} must be True or False, "
                                f"got {v!r}")


def _one_of(cfg, name: str, choices) -> None:
    v = getattr(cfg, name)
    if not any(v is c or (type(v) is type(c) and v == c) for c in choices):
        raise ValueError(f"{type(cfg).__name__}.{name} must be one of {list(choices)}, "
                         f"got {v!r}")


def _fail(cfg, message: str) -> None:
    raise ValueError(f"{type(cfg).__name__}: {message}")


@dataclass
class KineticCodeConfig:
    """The kinetic-code autoencoder (paper Sec. 3.2)."""

    d_model: int = 64                 # width of the attention layers
    n_heads: int = 4                  # attention heads (must divide d_model)
    n_layers: int = 2                 # self-attention layers in the encoder and in the decoder
    d_ff: int = 128                   # hidden width of each layer's feed-forward block
    dropout: float = 0.0              # small data: dropout hurt more than it helped
    time_period: float = 10000.0      # longest period of the sinusoidal frame encoding
    # ours (docs/model.md, "Kinetic codes"):
    centre_keypoints: bool = True     # keypoints relative to their per-frame centroid
    canonical_rotation: bool = True   # each frame turned back by its best-fit rotation (3D)
    rotation_target: str = "reference"  # onto a layout fitted on the data, or "first_frame"
    max_context: int | None = 128     # frames attended at once (longer: chunks); None: all
    image_scale: bool = True          # 2D keypoints divided by the body's size in the image

    def __post_init__(self):
        _ints(self, "d_model", "n_heads", "n_layers", "d_ff")
        _bools(self)
        if self.d_model % self.n_heads:
            _fail(self, f"d_model ({self.d_model}) must be divisible by n_heads ({self.n_heads})")
        _one_of(self, "rotation_target", ROTATION_TARGETS)
        if not 0.0 <= self.dropout < 1.0:
            _fail(self, f"dropout must be in [0, 1), got {self.dropout}")
        if not self.time_period > 0:
            _fail(self, f"time_period must be > 0, got {self.time_period!r}")
        if self.max_context is not None:
            _ints(self, "max_context", minimum=8)  # or None: the whole sequence at once


@dataclass
class DeformationConfig:
    """f_D and its per-face PointNet (paper Sec. 3.3)."""

    n_wks: int = 16                   # E, Wave Kernel Signature energies in C
    n_eigen: int = 64                 # Laplacian eigenpairs behind the WKS
    pointnet_width: int = 64          # per-face MLP width of the PointNet
    pointnet_out: int = 32            # per-face and global feature size of the PointNet
    hidden: int = 128                 # width of f_D's MLP (per face, per frame)
    n_layers: int = 3                 # Linear layers of f_D (first split, last the output)
    offset_hidden: int = 64           # width of the global-offset head
    # ours (docs/model.md, "Per-frame deformation"):
    use_first_frame: bool = True      # the centred first-frame keypoints as a context
    centroid_frequencies: int = 6     # L octaves of Fourier features of the centroid (0: off)
    keypoint_heads: int = 8           # per-face attention heads over the keypoints (0: off)
    global_frame_input: bool = False  # every face also reads the whole code (the paper's f_D)
    keypoint_swing: bool | None = None  # faces turned by their bone; None: 3D with >= 2 heads
    offset_reads_centroid_motion: bool | None = None  # offsets read c_k - c_0; None: 2D only
    jacobian_form: str = "rotation_stretch"  # J = Q (I + S) J0; "residual": (J0 + R) J0
    rig_prior: bool = False           # J = J_rig Q (I + S) J0 on a keypoint rig (3D, named keypoints)
    joint_inputs: bool = True         # with the rig: faces also read their keypoints' joint rotations
    keypoint_positions: bool = True   # faces read their keypoints' canonical positions
    rig_weights: str = "distance"     # the rig's skinning weights: "distance" or "heat" (on the surface)
    keep_area: bool = False           # f_D's Q (I + S) keeps each face's area (a shape change only)
    rig_screen: float | None = None   # with the rig: the screened solve's length in metres (None: off)

    def __post_init__(self):
        _ints(self, "pointnet_width", "pointnet_out", "hidden", "offset_hidden", "n_eigen")
        _bools(self)
        _ints(self, "n_layers", minimum=2)
        _ints(self, "n_wks", "keypoint_heads", "centroid_frequencies", minimum=0)
        if not self.keypoint_positions and not (self.rig_prior and self.joint_inputs):
            _fail(self, "keypoint_positions=False leaves the faces the rig's joint rotations only: "
                        "it needs rig_prior=True and joint_inputs=True")
        if not self.global_frame_input and self.keypoint_heads < 1:
            _fail(self, "with global_frame_input=False the Jacobians need keypoint_heads >= 1 "
                        "(else they would read no motion)")
        _one_of(self, "keypoint_swing", (None, True, False))
        _one_of(self, "offset_reads_centroid_motion", (None, True, False))
        if self.keypoint_swing and self.keypoint_heads < 2:
            _fail(self, f"keypoint_swing=True needs keypoint_heads >= 2, got "
                        f"keypoint_heads={self.keypoint_heads}")
        _one_of(self, "jacobian_form", JACOBIAN_FORMS)
        _one_of(self, "rig_weights", RIG_WEIGHTS)
        if self.rig_weights != "distance" and not self.rig_prior:
            _fail(self, f"rig_weights={self.rig_weights!r} chooses the keypoint rig's skinning "
                        "weights: it needs rig_prior=True")
        if self.rig_screen is not None:
            if not self.rig_prior:
                _fail(self, f"rig_screen={self.rig_screen!r} screens the solve toward the keypoint "
                            "rig's surface: it needs rig_prior=True")
            if isinstance(self.rig_screen, bool) or not isinstance(self.rig_screen, (int, float)) \
                    or not 0 < self.rig_screen < float("inf"):
                _fail(self, f"rig_screen should be a length > 0 in metres or None, got "
                            f"{self.rig_screen!r}")
        if self.rig_prior and self.keypoint_swing:
            _fail(self, "rig_prior=True and keypoint_swing=True both turn every face; the rig's "
                        "rotations replace the swing, so set keypoint_swing to None or False")

    def resolved(self, keypoint_dim: int) -> DeformationConfig:
        """This config with its automatic switches (None) decided for D = ``keypoint_dim``:
        the offsets read the centroid motion for 2D keypoints only, faces turn by their
        bone's swing for 3D keypoints with two heads or more, unless f_D starts from the
        keypoint rig (``rig_prior``). The model resolves when it is built; the config keeps
        None, so a copy with another D decides anew."""
        reads, swing = self.offset_reads_centroid_motion, self.keypoint_swing
        return dataclasses.replace(
            self, offset_reads_centroid_motion=keypoint_dim == 2 if reads is None else reads,
            keypoint_swing=(keypoint_dim == 3 and self.keypoint_heads >= 2
                            and not self.rig_prior) if swing is None else swing)

    @property
    def feature_dim(self) -> int:
        """Per-face features C: centroid 3 + normal 3 + E WKS values."""
        return 6 + self.n_wks

    @property
    def face_dim(self) -> int:
        """The first layer's face part: J0 (9), PointNet (2P) and, with L > 0, C and its
        6L Fourier features."""
        L = self.centroid_frequencies
        return 9 + 2 * self.pointnet_out + (self.feature_dim + 6 * L if L > 0 else 0)


@dataclass
class CorrectionConfig:
    """The temporal correction, an augmented neural ODE (paper Sec. 3.4)."""

    window: int = 32                  # W, frames per window (the paper's 32)
    augment: int = 256                # A, extra state dimensions (the paper's 256)
    width: int = 32                   # d, token width of the encoders E_P and E_C
    heads: int = 4                    # attention heads of E_P and E_C (must divide width)
    hidden: int = 64                  # width of f_C's hidden layers
    depth: int = 2                    # hidden layers of f_C
    time_features: int = 8            # sinusoidal features of the time t (even)
    state_feedback: bool = False      # f_C reads its own state (Dupont's ANODE); False: Eq. 9
    detach_between_windows: bool = True  # truncate gradients at window borders
    # ours (docs/model.md, "Temporal correction"):
    carry_state: bool = True          # one trajectory through the windows; False: reset each
    leak: float = 10.0                # lambda, the state's decay per window (0: Eq. 9)
    drive: bool = True                # E_P and f_C read each face's acceleration
    drive_source: str = "surface"     # of f_D's own surface, or "keypoints" (3D, with heads)
    face_features: bool = True        # f_C reads the face's rest features C
    output: str = "displacement"      # W_p reads a displacement (cm); "jacobian": Eq. 12
    balance: bool = True              # soft faces take up the displacement's net shift
    spring: bool = True               # a bank of damped springs per face, gains learned

    def __post_init__(self):
        _ints(self, "window", "width", "heads", "hidden", "depth", "time_features")
        _bools(self)
        _ints(self, "augment", minimum=0)
        if self.width % self.heads:
            _fail(self, f"heads must divide width, got width={self.width}, heads={self.heads}")
        if self.time_features % 2:
            _fail(self, f"time_features must be even (sin and cos pairs), got "
                        f"{self.time_features}")
        if (not isinstance(self.leak, (int, float)) or isinstance(self.leak, bool)
                or not math.isfinite(self.leak) or not 0 <= self.leak < self.window):
            _fail(self, f"leak must be a number in [0, window), got {self.leak!r}")
        _one_of(self, "output", OUTPUTS)
        _one_of(self, "drive_source", DRIVE_SOURCES)
        for name in ("balance", "spring"):
            if getattr(self, name) and self.output == "jacobian":
                _fail(self, f"{name} acts on a displacement: it needs output='displacement', "
                            f"got output='jacobian'")

    @property
    def state_dim(self) -> int:
        """9 + A, the augmented corrective state per face (Eq. 11)."""
        return 9 + self.augment


@dataclass
class SMFConfig:
    """The whole model: the keypoint layout (K, D, names), the kinetic codes switch and the
    three parts. The layout is handed to the parts when they are built."""

    n_keypoints: int = 23                 # K, keypoints per frame (data_tools annotates 23)
    keypoint_dim: int = 3                 # D, 3 (3D keypoints) or 2 (image keypoints)
    keypoint_names: list | None = None    # the documented keypoint order (length K)
    use_kinetic_codes: bool = True        # False: f_D reads raw displacements (NJF-style)
    kinetic: KineticCodeConfig = field(default_factory=KineticCodeConfig)
    deformation: DeformationConfig = field(default_factory=DeformationConfig)
    correction: CorrectionConfig | None = None  # None: the per-frame model

    def __post_init__(self):
        _ints(self, "n_keypoints", "keypoint_dim")
        _one_of(self, "keypoint_dim", (2, 3))
        _bools(self)
        if self.keypoint_names is not None:
            self.keypoint_names = [str(n) for n in self.keypoint_names]
            if len(self.keypoint_names) != self.n_keypoints:
                _fail(self, f"keypoint_names has {len(self.keypoint_names)} names, expected "
                            f"n_keypoints = {self.n_keypoints}")
        for name, part_cls, optional in _PARTS:
            part = getattr(self, name)
            if isinstance(part, dict):
                setattr(self, name, part := part_cls(**part))
            if not isinstance(part, part_cls) and not (optional and part is None):
                raise TypeError(f"SMFConfig.{name} must be a {part_cls.__name__}"
                                f"{' or None' if optional else ''}, got {type(part).__name__}")
        if self.keypoint_dim == 2 and self.kinetic.canonical_rotation:
            # an image has no rotation to factor out: a 2D model stores the switch off
            self.kinetic = dataclasses.replace(self.kinetic, canonical_rotation=False)
        if self.deformation.keypoint_swing and self.keypoint_dim != 3:
            _fail(self, f"deformation.keypoint_swing=True needs 3D keypoints (keypoint_dim "
                        f"= 3), got {self.keypoint_dim}")

    @classmethod
    def paper(cls, **fields) -> SMFConfig:
        """The paper's model as written, every switch beyond it off (sizes stay ours):
        displacements from frame 0 (no centring, no canonical rotation, the whole sequence
        attended at once, pixels as they come); f_D reads J_0, the PointNet of C and the
        frame's code, and predicts a free 3x3 residual (Eq. 8); the ANODE correction's
        windows each start at zero and integrate Eq. 9 as written, and W_p reads a 3x3
        corrective (Eq. 12). ``fields`` override SMFConfig fields (``keypoint_dim=2``)."""
        return cls(**{
            "kinetic": KineticCodeConfig(centre_keypoints=False, canonical_rotation=False,
                                         max_context=None, image_scale=False),
            "deformation": DeformationConfig(use_first_frame=False, centroid_frequencies=0,
                                             keypoint_heads=0, global_frame_input=True,
                                             jacobian_form="residual", rig_prior=False),
            "correction": CorrectionConfig(carry_state=False, leak=0.0, drive=False,
                                           face_features=False, output="jacobian",
                                           balance=False, spring=False),
            **fields})

    def to_dict(self) -> dict:
        d = asdict(self)
        d["keypoint_names"] = list(self.keypoint_names) if self.keypoint_names else None
        return d

    def mismatches(self, d: dict) -> list[str]:
        """Fields a checkpoint's config dict sets differently from this one, as
        ``"field: checkpoint X, model Y"`` lines (keypoint names aside: the checkpoint's
        layout check names them). Fields it lacks are newer than it (:meth:`from_dict`)."""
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
        """The config :meth:`to_dict` wrote (a checkpoint's, read by
        :func:`smf_lite.io.checkpoint.load_checkpoint`); unknown fields are named."""
        for _, part, part_cls in config_parts(d):
            known = {f.name for f in dataclasses.fields(part_cls)}
            unknown = set(part) - known
            if unknown:
                raise ValueError(f"unknown {part_cls.__name__} fields {sorted(unknown)}; "
                                 f"known: {sorted(known)}")
        return cls(**d)


_PARTS = (("kinetic", KineticCodeConfig, False), ("deformation", DeformationConfig, False),
          ("correction", CorrectionConfig, True))


def config_parts(d: dict):
    """(name, dict, dataclass) of a config dict and of each part it holds:
    ``("", d, SMFConfig)``, ``("kinetic", ..., KineticCodeConfig)``, ..."""
    yield "", d, SMFConfig
    for name, part_cls, _ in _PARTS:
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
