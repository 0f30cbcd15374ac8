"""Temporal correction with an augmented neural ODE (paper Sec. 3.4, Eqs. 9-13).

The per-frame network f_D predicts posed Jacobians J_k one frame at a time, a function of
the current pose only. This module adds a corrective Jacobian J^C_k to each of them for
what depends on the motion's history (in our data: soft tissue that lags and wobbles):

1. The T frames are split into windows of W frames (`window_bounds`).
2. E_P encodes the current window's tokens (with positional time encoding) into one
   vector per face; E_C does the same for the previous window's correctives J^C_{k-W:k}
   (zeros for the first window).
3. The augmented corrective state hat J^C in R^{9 + A} per face starts at zero (Eq. 11)
   and follows d hat J^C / dt = f_C(J_0, E_P, E_C, t) (Eq. 9), integrated with Euler's
   method by `torchdiffeq.odeint` at the window's frames (Eq. 10).
4. A learned linear map W_p (no bias, so a zero state gives a zero corrective) reads the
   corrective off the state (Eq. 12).
5. The final Jacobians J_k + J^C_k go to the Poisson solve (done by the caller).

Where this implementation goes beyond the paper (each a `CorrectionConfig` switch; the
paper's reading is ``drive=False, face_features=False, carry_state=False, leak=0,
output="jacobian", balance=False, spring=False``). The paper's Jacobians carry no translation, so a
landing, the whole body decelerating, is invisible to them; a window that restarts at
zero puts a jump in the corrective at every border; and a correction that moves the soft
parts also moves the centroid, which the placement puts back by shifting every face, the
rigid head and feet too. By default:

- ``drive``: a face's token at frame k is its posed Jacobian J_k (9 numbers) and its
  *drive* (3 numbers), the acceleration of the face (on f_D's own
  per-frame surface, ``drive_source="surface"``, or of the keypoints it attends to in f_D,
  ``"keypoints"``), in cm/frame^2 (`smf_lite.models.springs.DRIVE_SCALE`); f_C also reads the
  token of the frame it steps from, and adds a per-face 3x3 gain times the drive (the gain
  from the face's rest features: how much that part of the body lags), fed into the state
  by a learned map. The rate can then follow the motion frame by frame.
- ``face_features``: f_C reads the face's rest-mesh features C (where on the body it is).
- ``balance``: the displacement's area-weighted mean (its net shift, which the placement
  would take off every face alike) is removed in proportion to a learned per-face
  softness s_f in (0, 1): d_f - s_f sum_g a_g d_g / sum_g a_g s_g. The soft parts take up
  their own net displacement, and a face with s_f = 0 stays exactly where f_D put it, as
  bones do under flesh. (The ground truth's soft tissue is built the same way: its
  offsets have no mass-weighted mean and vanish on the bones.)
- ``carry_state`` with ``leak``: one trajectory through the sequence; each window takes
  one more Euler step with its own field to bring the state into the next window's first
  frame, so a border step is an ordinary step (no jump); the state also decays,
  d hat J^C / dt = f_C - lambda hat J^C, so |hat J^C| <= max |f_C| / lambda on sequences of
  any length (no drift), and it forgets in about W / lambda frames, like soft tissue.
- ``output="displacement"``: W_p reads a displacement per face (in cm), averaged onto the
  vertices by the caller (``displacement_jacobians``); the corrective is that field's
  gradient, integrable by construction, so the Poisson solve returns the displacement
  itself. With ``output="jacobian"`` W_p reads a free 3x3 per face, applied in the rest
  frame, J^C_k = (W_p hat J^C_k) J_0 (J_0 is the tangent projector: ``J n = 0``).

- ``spring``: every face also carries a small bank of damped springs
  (:mod:`smf_lite.models.springs`) driven by its velocity changes seen in its own frame
  on f_D's surface; a 3 x 3S gain per face, from its rest features (J_0, C) alone, mixes
  their responses into a displacement added to W_p's. The bank is fixed, so with f_D
  frozen the responses of a training clip are computed once and the gains fitted cheaply
  (``smf_lite.training.stages.spring_stage``).

Other choices where the paper is silent:

- Encoders work **per face**: each face's W tokens; one multi-head self-attention layer
  mixes them over time, then one learned query token, shared by all faces, pools them
  into a single vector (attention pooling). The cost is O(m W^2 d) per window, linear in
  the number of faces m. Each face also receives the mean of all faces' encodings (a
  global "whole-body motion" summary).
- In the paper's Eq. 9 f_C does not read its own state: the A augmented dimensions are
  then only integrated and projected. ``state_feedback=True`` lets f_C read the state as
  in Dupont et al.'s ANODE (dy/dt = f(t, y)); it is the ablation ``smf_3d_state_feedback``.
- Without state feedback, Euler's steps, the leak and W_p are linear, so W_p hat J^C is
  itself the Euler integral of W_p f_C. ``TemporalCorrection(fold_projection=True)`` (default) integrates that
  field (9 or 3 numbers) instead of the 9 + A state: the same correctives, much less work
  in f_C's last layer. The full state is integrated whenever it is read (state feedback)
  or requested (``return_states=True``).
- Memory is bounded for any T: only the current window's states and the previous
  window's correctives are kept. With ``detach_between_windows=True`` the carried state
  and correctives are detached at each window boundary (truncated back-propagation
  through time, one window deep), so training memory does not grow with T either.
- Time inside a window is t = (k - k_start) / W in [0, 1); the previous window's
  correctives are encoded at t - 1, in [-1, 0).

Shapes: T frames, m faces, W window, A augmented dimensions, d encoder width.
"""
from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import torch
from torch import nn
from torchdiffeq import odeint

from .anode import (
    CorrectiveDynamics,
    WindowEncoder,
    WindowField,
    euler_unrolled,
    stitch_windows,
    window_bounds,
)
from .springs import SPRING_BANK, bank_response

__all__ = ["CorrectionConfig", "CorrectionOutput", "TemporalCorrection"]


INTEGRATORS = ("odeint", "unrolled")
OUTPUTS = ("jacobian", "displacement")
DRIVE_SOURCES = ("surface", "keypoints")
DISPLACEMENT_SCALE = 0.01
"""Metres per unit of the "displacement" output: W_p's numbers are centimetres."""


@dataclass
class CorrectionConfig:
    """Sizes and switches of the temporal correction (paper Sec. 3.4)."""

    window: int = 32  # W, frames per window (the paper's W = 32)
    augment: int = 256  # A, extra state dimensions starting at zero (the paper's A = 256)
    width: int = 32  # d, token width of the attention encoders E_P and E_C
    heads: int = 4  # attention heads in E_P and E_C (must divide width)
    hidden: int = 64  # width of f_C's hidden layers
    depth: int = 2  # number of hidden layers of f_C
    time_features: int = 8  # sinusoidal features of t (positional encoding, f_C's t input)
    state_feedback: bool = False  # f_C reads its own state (Dupont's ANODE); False = Eq. 9
    carry_state: bool = True  # True: one trajectory through the sequence, each window
    # continuing the previous window's last state (no jump at window borders; bounded by
    # ``leak``); False: every window's ODE starts at zero (the literal Eqs. 10-11), a
    # sawtooth that resets at every border
    leak: float = 10.0  # lambda: the state also decays, d hat J^C / dt = f_C - lambda hat J^C
    # (per window of time; 10 = 1/e in W/10 frames, soft tissue's own memory), so
    # |hat J^C| <= max |f_C| / lambda for any sequence length; 0 = Eq. 9 as written
    drive: bool = True  # E_P also reads each face's acceleration on f_D's own (uncorrected)
    # surface, what drives secondary motion; False: the posed Jacobians only (the paper)
    spring: bool = True  # every face also carries a bank of damped springs
    # (SPRING_BANK) driven by its velocity changes seen in its own frame on f_D's surface,
    # mixed by a per-face gain from its rest features into a displacement added to W_p's
    # (see the module docstring); needs output="displacement"; False: W_p's output only
    drive_source: str = "surface"  # what the drive is the acceleration of: "surface", each
    # face on f_D's own (uncorrected) surface; "keypoints", the keypoints the face attends
    # to in f_D (3D keypoints with keypoint heads only; otherwise the surface is used)
    balance: bool = True  # the soft parts take up their own net displacement: the
    # displacement's area-weighted mean is removed in proportion to a learned per-face
    # softness, so that it does not move the centroid, which the placement would undo by
    # moving every face, rigid ones too; False: the placement's uniform shift
    face_features: bool = True  # f_C also reads the face's rest-mesh features C (where on
    # the body it is); False: J_0 only (the paper)
    output: str = "displacement"  # what W_p reads off the state: "jacobian", a free 3x3
    # corrective per face (the paper's Eq. 12); "displacement", a displacement per face
    # (in cm), averaged onto the vertices, whose gradient is the corrective Jacobian: an
    # integrable corrective, so the Poisson solve returns exactly that displacement
    detach_between_windows: bool = True  # truncate gradients at window borders
    def __post_init__(self):
        for name in ("window", "width", "heads", "hidden", "depth", "time_features"):
            value = getattr(self, name)
            if not isinstance(value, int) or isinstance(value, bool) or value < 1:
                raise ValueError(f"CorrectionConfig.{name} must be a positive int, got {value!r}")
        if not isinstance(self.augment, int) or isinstance(self.augment, bool) or self.augment < 0:
            raise ValueError(f"CorrectionConfig.augment must be an int >= 0, got {self.augment!r}")
        if self.width % self.heads != 0:
            raise ValueError(
                f"CorrectionConfig.heads must divide width, got width={self.width}, "
                f"heads={self.heads}"
            )
        if not isinstance(self.leak, (int, float)) or isinstance(self.leak, bool) \
                or not math.isfinite(self.leak) or not 0 <= self.leak < self.window:
            raise ValueError(f"CorrectionConfig.leak must be a number in [0, window), got "
                             f"{self.leak!r}")
        if self.output not in OUTPUTS:
            raise ValueError(f"CorrectionConfig.output must be one of {OUTPUTS}, got "
                             f"{self.output!r}")
        if self.drive_source not in DRIVE_SOURCES:
            raise ValueError(f"CorrectionConfig.drive_source must be one of {DRIVE_SOURCES}, "
                             f"got {self.drive_source!r}")
        if self.balance and self.output == "jacobian":
            raise ValueError("CorrectionConfig.balance acts on a displacement: it needs "
                             "output='displacement', got output='jacobian'")
        if self.spring and self.output == "jacobian":
            raise ValueError("CorrectionConfig.spring adds a displacement: it needs "
                             "output='displacement', got output='jacobian'")
        if self.time_features % 2 != 0:
            raise ValueError(
                f"CorrectionConfig.time_features must be even (sin and cos pairs), "
                f"got {self.time_features}"
            )

    @property
    def state_dim(self) -> int:
        """9 + A, the size of the augmented corrective state per face (Eq. 11)."""
        return 9 + self.augment

    def to_dict(self) -> dict:
        return asdict(self)


@dataclass
class CorrectionOutput:
    """What `TemporalCorrection.forward` returns.

    jacobians : (T, m, 3, 3) final Jacobians J_k + J^C_k
    correctives : (T, m, 3, 3) corrective Jacobians J^C_k (Eq. 12)
    states : (T, m, 9 + A) augmented states hat J^C_k, or None unless requested
    """

    jacobians: torch.Tensor
    correctives: torch.Tensor
    states: torch.Tensor | None = None


class TemporalCorrection(nn.Module):
    """E_P, E_C, f_C and W_p: window-by-window corrective Jacobians (paper Sec. 3.4).

    Parameters
    ----------
    config : CorrectionConfig, optional
    face_dim : int
        Size of the rest-mesh face features C that f_C reads (``config.face_features``);
        the model that owns the correction knows it (``DeformationConfig.feature_dim``).
    """

    def __init__(self, config: CorrectionConfig | None = None, face_dim: int = 0, *,
                 fold_projection: bool = True, integrator: str = "odeint"):
        super().__init__()
        if config is None:
            config = CorrectionConfig()
        if integrator not in INTEGRATORS:
            raise ValueError(f"integrator must be one of {INTEGRATORS}, got {integrator!r}")
        # two ways to compute the same thing (speed only, not part of the model's config):
        # fold_projection: without state feedback, integrate W_p f_C (9 or 3 numbers per
        # face) instead of the 9 + A state, exactly equal (Euler steps, the leak and W_p
        # are linear) and about (9 + A) / 9 times less work in f_C's last layer;
        # integrator: "odeint" (torchdiffeq.odeint, method="euler") or "unrolled" (the
        # same Euler steps written out, equal to float precision, about 2x faster to train:
        # torchdiffeq's solution buffer costs O(W^2) copies in the backward pass)
        self.fold_projection, self.integrator = bool(fold_projection), integrator
        if not isinstance(config, CorrectionConfig):
            raise TypeError(f"config must be a CorrectionConfig, got {type(config).__name__}")
        if not isinstance(face_dim, int) or face_dim < 0 or (config.face_features and not face_dim):
            raise ValueError(f"face_dim must be the size of the face features (an int >= 1 "
                             f"with face_features on, else 0), got {face_dim!r}")
        self.config = config
        self.face_dim = face_dim if config.face_features else 0
        self.encode_pose = WindowEncoder(12 if config.drive else 9, config)  # E_P
        self.encode_correctives = WindowEncoder(9, config)  # E_C
        self.dynamics = CorrectiveDynamics(config, self.face_dim)  # f_C
        out = 9 if config.output == "jacobian" else 3
        self.project = nn.Linear(config.state_dim, out, bias=False)  # W_p (Eq. 12)
        # with balance: each face's softness in (0, 1) from its rest features (J_0, C);
        # it starts at about 1/2 everywhere, a uniform shift, and learns where the body is soft
        self.softness = (nn.Sequential(nn.Linear(9 + self.face_dim, 32), nn.SiLU(),
                                       nn.Linear(32, 1)) if config.balance else None)
        # with spring: each face's 3 x 3S gain on its springs' responses, from its rest
        # features (J_0, C); zero at first, so the correction starts as the per-frame model
        self.tissue = None
        if config.spring:
            k = 3 * len(SPRING_BANK)
            self.tissue = nn.Sequential(nn.Linear(9 + self.face_dim, 64), nn.SiLU(),
                                        nn.Linear(64, 64), nn.SiLU(), nn.Linear(64, 3 * k))
            nn.init.zeros_(self.tissue[-1].weight)
            nn.init.zeros_(self.tissue[-1].bias)

    def rest_inputs(self, rest_jacobians: torch.Tensor, face_features=None) -> torch.Tensor:
        """(m, 9 [+ face_dim]) what the rest-feature heads read: J_0 flattened [and C]."""
        rest = rest_jacobians.reshape(-1, 9)
        if self.face_dim:
            rest = torch.cat([rest, face_features.to(rest)], -1)
        return rest

    def spring_displacement(self, rest: torch.Tensor, responses: torch.Tensor,
                            frames: torch.Tensor) -> torch.Tensor:
        """The springs' displacement (w, m, 3), in cm: each face's gain (from ``rest``, see
        :meth:`rest_inputs`) on its (w, m, 3S) :func:`bank_response`, turned by its
        (w, m, 3, 3) frames."""
        gains = self.tissue(rest).reshape(-1, 3, responses.shape[-1])           # (m, 3, 3S)
        local = torch.einsum("mjk,wmk->wmj", gains, responses)                    # (w, m, 3)
        return (frames @ local[..., None])[..., 0]

    def balanced(self, rest: torch.Tensor, displacement: torch.Tensor,
                 face_areas: torch.Tensor) -> torch.Tensor:
        """``balance``: (w, m, 3) displacement minus its area-weighted mean, taken off each
        face in proportion to its learned softness (from ``rest``), so it has none."""
        softness = torch.sigmoid(self.softness(rest))[:, 0]                       # (m,)
        area = face_areas.to(displacement) / face_areas.sum()
        net = torch.einsum("m,wmd->wd", area, displacement)
        return displacement - softness[None, :, None] * (
            net / (area * softness).sum())[:, None, :]

    def _integrate(self, field, y0, times):
        if self.integrator == "odeint":
            return odeint(field, y0, times, method="euler")
        return euler_unrolled(field, y0, times)

    def forward(self, posed_jacobians: torch.Tensor, rest_jacobians: torch.Tensor,
                drive: torch.Tensor | None = None, face_features: torch.Tensor | None = None,
                displacement_jacobians=None, face_areas: torch.Tensor | None = None,
                spring_drive: torch.Tensor | None = None,
                frames: torch.Tensor | None = None,
                return_states: bool = False) -> CorrectionOutput:
        """Correct a sequence of per-frame Jacobians, window by window. The inputs are not
        checked here: `smf_lite.models.SMF` checks what it is given once and builds them.

        Parameters
        ----------
        posed_jacobians : (T, m, 3, 3) tensor
            J_k from the per-frame network f_D (Eq. 8).
        rest_jacobians : (m, 3, 3) tensor
            J_0 of the rest mesh (same frame convention as `posed_jacobians`).
        drive : (T, m, 3) tensor, needed with ``config.drive``
            Each face's acceleration on the uncorrected surface (see
            `smf_lite.models.springs.surface_acceleration`), in the frame of `posed_jacobians`.
        face_features : (m, face_dim) tensor, needed with ``config.face_features``
            The rest mesh's per-face features C.
        displacement_jacobians : callable, needed with ``config.output = "displacement"``
            (w, m, 3) per-face displacements (metres) -> (w, m, 3, 3) Jacobians of that
            displacement field on the mesh (the owner of the mesh provides it: average
            onto the vertices, then J = G X; see ``SMF.correct``).
        face_areas : (m,) tensor, needed with ``config.balance``
            The faces' areas (any unit), for the area-weighted mean of the displacement.
        spring_drive : (T, m, 3) tensor, needed with ``config.spring``
            Each face's velocity changes seen in its own frame (`smf_lite.models.springs.local_drive`).
        frames : (T, m, 3, 3) tensor, needed with ``config.spring``
            The faces' frames (``smf_lite.geometry.moving_face_frames``) in the frame of
            `posed_jacobians`:
            they turn the springs' displacements back.
        return_states : bool
            Also return the augmented states (T, m, 9 + A); costs T m (9 + A) floats.

        Returns
        -------
        CorrectionOutput
        """
        J, J0, cfg = posed_jacobians, rest_jacobians, self.config
        T, m = J.shape[:2]
        W = cfg.window
        opts = {"dtype": J.dtype, "device": J.device}
        rest = self.rest_inputs(J0, face_features)
        flat = J.reshape(T, m, 9)
        tokens = torch.cat([flat, drive.to(flat)], -1) if cfg.drive else flat  # E_P's input
        gains = None
        if cfg.drive:
            gains = self.dynamics.gain(rest).reshape(m, 3, 3)
        spring_state = None

        folded = self.fold_projection and not cfg.state_feedback and not return_states
        # hat J^C_0 = 0 (Eq. 11); folded, we carry W_p hat J^C (9 or 3 numbers) instead
        state = torch.zeros(m, self.project.out_features if folded else cfg.state_dim, **opts)
        prev_correctives = torch.zeros(W, m, 9, **opts)  # no previous window: zeros
        prev_times = (torch.arange(W, **opts) - W) / W  # in [-1, 0)
        outputs, correctives_all, states_all = [], [], []
        bounds = window_bounds(T, W)
        for index, (s, e) in enumerate(bounds):
            w = e - s
            times = torch.arange(w, **opts) / W  # (w,), in [0, 1)
            enc_pose = self.encode_pose(tokens[s:e].transpose(0, 1), times)  # (m, 2d)
            enc_corr = self.encode_correctives(prev_correctives.transpose(0, 1), prev_times)
            context = self.dynamics.condition(rest, enc_pose, enc_corr)  # (m, hidden)
            field = WindowField(self.dynamics, context, self.project if folded else None,
                                 leak=cfg.leak, frames=tokens[s:e] if cfg.drive else None,
                                 window=W, gains=gains)
            y0 = state if index > 0 and cfg.carry_state else torch.zeros_like(state)
            # carried: one Euler step more, this window's field taking the state into the
            # next window's first frame, so a border step is an ordinary step
            bridge = cfg.carry_state and index + 1 < len(bounds)
            grid = torch.arange(w + 1, **opts) / W if bridge else times
            states = self._integrate(field, y0, grid)                  # (w [+1], m, 9+A)
            state = states[-1]
            states = states[:w]
            # Eq. 12, expressed in the rest frame: J^C_k = (W_p hat J^C_k) J_0 (with J_0 the
            # tangent projector this keeps J n = 0, the ground truth's convention)
            projected = states if folded else self.project(states)  # (w, m, 9 | 3)
            displacement = None if cfg.output == "jacobian" else projected
            if self.tissue is not None:  # the springs run on through the window (or restart)
                responses, spring_state = bank_response(
                    spring_drive[s:e].to(flat),
                    spring_state if index > 0 and cfg.carry_state else None)
                displacement = displacement + self.spring_displacement(
                    rest, responses, frames[s:e].to(flat))
            if cfg.output == "jacobian":
                correctives = torch.einsum("wmij,mjk->wmik", projected.reshape(w, m, 3, 3), J0)
            else:
                correctives = 0
            if displacement is not None and cfg.balance:  # sum_f area_f d_f = 0
                displacement = self.balanced(rest, displacement, face_areas)
            if displacement is not None:  # the gradient of a displacement field: tangent
                correctives = correctives + displacement_jacobians(displacement * DISPLACEMENT_SCALE)
            correctives = correctives.reshape(w, m, 9)  # (einsum: 4x faster than a 3x3 bmm)
            outputs.append(flat[s:e] + correctives)
            correctives_all.append(correctives)
            if return_states:
                states_all.append(states)
            prev_correctives = correctives
            prev_times = (torch.arange(w, **opts) - W) / W
            if cfg.detach_between_windows:
                state, prev_correctives = state.detach(), prev_correctives.detach()
                if spring_state is not None:
                    spring_state = tuple(x.detach() for x in spring_state)

        return CorrectionOutput(
            jacobians=stitch_windows(outputs).reshape(T, m, 3, 3),
            correctives=stitch_windows(correctives_all).reshape(T, m, 3, 3),
            states=stitch_windows(states_all) if return_states else None,
        )
