"""Temporal correction with an augmented neural ODE (paper Sec. 3.4, Eqs. 9-13).

f_D predicts each frame's Jacobians J_k from that frame's pose alone. The correction adds
a corrective J^C_k for what depends on the motion's history (soft tissue that lags and
wobbles), window by window:

1. the T frames are cut into windows of W frames (:func:`~smf_lite.models.anode.window_bounds`);
2. E_P encodes the window's tokens, E_C the previous window's correctives (zeros before
   the first), each into one vector per face;
3. the augmented state hat J^C (9 + A numbers per face) starts at zero (Eq. 11) and
   follows d hat J^C / dt = f_C(J_0, E_P, E_C, t) (Eq. 9), integrated by Euler's method
   (``torchdiffeq.odeint``) at the window's frames (Eq. 10);
4. W_p, linear without bias, reads the corrective off the state (Eq. 12); the caller adds
   it to J_k and solves.

Without state feedback Euler's steps, the leak and W_p are all linear, so W_p hat J^C is
itself the Euler integral of W_p f_C: that field (9 or 3 numbers per face) is integrated
instead of the 9 + A state, the same correctives for far less work.

Beyond the paper (switches of :class:`CorrectionConfig`, explained in docs/model.md): the
tokens carry each face's acceleration, the state runs on through the windows and decays,
W_p reads a displacement whose gradient is the corrective, a bank of damped springs per
face adds a second-order response, and the soft faces take up the net shift.

Shapes: T frames, m faces, w frames of a window (W at most), A augmented dimensions.
"""
from __future__ import annotations

import torch
from torch import nn
from torchdiffeq import odeint

from .anode import CorrectiveDynamics, WindowEncoder, WindowField, window_bounds
from .config import CorrectionConfig
from .springs import SPRING_BANK, bank_response

__all__ = ["CorrectionConfig", "TemporalCorrection"]

DISPLACEMENT_SCALE = 0.01
"""Metres per unit of the "displacement" output: W_p's numbers are centimetres."""


class TemporalCorrection(nn.Module):
    """E_P, E_C, f_C and W_p: window-by-window corrective Jacobians (paper Sec. 3.4).

    Parameters
    ----------
    config : CorrectionConfig, optional
    face_dim : int
        Size of the rest-mesh face features C that f_C reads (``config.face_features``);
        the model that owns the correction knows it (``DeformationConfig.feature_dim``).
    """

    def __init__(self, config: CorrectionConfig | None = None, face_dim: int = 0):
        super().__init__()
        config = CorrectionConfig() if config is None else config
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

    def displacement(self, rest: torch.Tensor, projected: torch.Tensor | float,
                     responses: torch.Tensor | None, frames: torch.Tensor | None,
                     face_areas: torch.Tensor | None) -> torch.Tensor:
        """The (w, m, 3) displacement in cm: W_p's ``projected`` output (or 0) plus, with
        ``spring``, each face's gain (from ``rest``, :meth:`rest_inputs`) on its (w, m, 3S)
        spring ``responses`` turned by its (w, m, 3, 3) ``frames``; with ``balance``, its
        area-weighted mean then taken off each face in proportion to its learned softness,
        so that it has none."""
        d = projected
        if self.tissue is not None:
            gains = self.tissue(rest).reshape(-1, 3, responses.shape[-1])       # (m, 3, 3S)
            local = torch.einsum("mjk,wmk->wmj", gains, responses)                # (w, m, 3)
            d = d + (frames @ local[..., None])[..., 0]
        if self.softness is not None:  # sum_f area_f d_f = 0
            softness = torch.sigmoid(self.softness(rest))[:, 0]                   # (m,)
            area = face_areas.to(d) / face_areas.sum()
            net = torch.einsum("m,wmd->wd", area, d)
            d = d - softness[None, :, None] * (net / (area * softness).sum())[:, None, :]
        return d

    def forward(self, posed_jacobians: torch.Tensor, rest_jacobians: torch.Tensor,
                drive: torch.Tensor | None = None, face_features: torch.Tensor | None = None,
                displacement_jacobians=None, face_areas: torch.Tensor | None = None,
                spring_drive: torch.Tensor | None = None,
                frames: torch.Tensor | None = None) -> torch.Tensor:
        """The correctives J^C (T, m, 3, 3) of per-frame Jacobians J_k (T, m, 3, 3), window
        by window, given the rest Jacobians J_0 (m, 3, 3) and what the switches read (not
        checked here: :class:`smf_lite.models.SMF` checks its inputs once and builds these):

        - ``drive`` (T, m, 3), with ``drive``: each face's acceleration (cm/frame^2);
        - ``face_features`` (m, face_dim), with ``face_features``: the rest features C;
        - ``displacement_jacobians``, with ``output="displacement"``: (w, m, 3) per-face
          displacements (metres) -> (w, m, 3, 3) Jacobians of that field on the mesh;
        - ``face_areas`` (m,), with ``balance``: for the displacement's area-weighted mean;
        - ``spring_drive`` (T, m, 3) and ``frames`` (T, m, 3, 3), with ``spring``: each
          face's velocity changes in its own frame and the frames that turn them back.

        All in the frame of ``posed_jacobians``.
        """
        J, J0, cfg = posed_jacobians, rest_jacobians, self.config
        T, m = J.shape[:2]
        W = cfg.window
        opts = {"dtype": J.dtype, "device": J.device}
        rest = self.rest_inputs(J0, face_features)
        flat = J.reshape(T, m, 9)
        tokens = torch.cat([flat, drive.to(flat)], -1) if cfg.drive else flat  # E_P's input
        gains = self.dynamics.gain(rest).reshape(m, 3, 3) if cfg.drive else None
        folded = not cfg.state_feedback  # integrate W_p f_C instead of the state
        # hat J^C_0 = 0 (Eq. 11); folded, W_p hat J^C (9 or 3 numbers) is carried instead
        state = torch.zeros(m, self.project.out_features if folded else cfg.state_dim, **opts)
        prev_correctives = torch.zeros(W, 1, 9, **opts)  # none before: zeros, every face alike
        prev_times = (torch.arange(W, **opts) - W) / W  # in [-1, 0)
        spring_state, out = None, []
        bounds = window_bounds(T, W)
        for index, (s, e) in enumerate(bounds):
            w = e - s
            times = torch.arange(w, **opts) / W  # (w,), in [0, 1)
            enc_pose = self.encode_pose(tokens[s:e].transpose(0, 1), times)  # (m, 2d)
            enc_corr = self.encode_correctives(prev_correctives.transpose(0, 1),
                                               prev_times).expand(m, -1)        # (m, 2d)
            context = self.dynamics.condition(rest, enc_pose, enc_corr)  # (m, hidden)
            field = WindowField(self.dynamics, context, self.project if folded else None,
                                leak=cfg.leak, frames=tokens[s:e] if cfg.drive else None,
                                window=W, gains=gains)
            carried = index > 0 and cfg.carry_state
            y0 = state if carried else torch.zeros_like(state)
            # carried: one Euler step more, this window's field taking the state into the
            # next window's first frame, so a border step is an ordinary step
            bridge = cfg.carry_state and index + 1 < len(bounds)
            grid = torch.arange(w + 1, **opts) / W if bridge else times
            states = odeint(field, y0, grid, method="euler")            # (w [+1], m, 9+A)
            state = states[-1]
            projected = states[:w] if folded else self.project(states[:w])  # (w, m, 9 | 3)
            if cfg.output == "jacobian":  # Eq. 12 in the rest frame: (W_p hat J^C_k) J_0
                correctives = torch.einsum("wmij,mjk->wmik", projected.reshape(w, m, 3, 3), J0)
            else:
                responses = window_frames = None
                if self.tissue is not None:  # the springs run on through the window
                    responses, spring_state = bank_response(
                        spring_drive[s:e].to(flat), spring_state if carried else None)
                    window_frames = frames[s:e].to(flat)
                displacement = self.displacement(rest, projected, responses, window_frames,
                                                 face_areas)
                # the gradient of a displacement field: tangent, and integrable
                correctives = displacement_jacobians(displacement * DISPLACEMENT_SCALE)
            correctives = correctives.reshape(w, m, 9)
            out.append(correctives)
            prev_correctives = correctives
            prev_times = (torch.arange(w, **opts) - W) / W
            if cfg.detach_between_windows:
                state, prev_correctives = state.detach(), prev_correctives.detach()
                if spring_state is not None:
                    spring_state = tuple(x.detach() for x in spring_state)
        return torch.cat(out).reshape(T, m, 3, 3)
