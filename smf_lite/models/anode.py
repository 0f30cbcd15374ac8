"""The ANODE parts of the temporal correction (paper Sec. 3.4, Eqs. 9-13), each one small
piece: the windows a sequence is cut into, the attention encoders E_P and E_C, the rate
f_C of the augmented corrective state and the vector field one window integrates.
:class:`smf_lite.models.correction.TemporalCorrection` puts them together.

Shapes: T frames, m faces, w frames of a window (W at most), A augmented dimensions, d
encoder width.
"""
from __future__ import annotations

import math
from typing import TYPE_CHECKING

import torch
from torch import nn

from .encoding import fourier_features, octave_frequencies

if TYPE_CHECKING:
    from .correction import CorrectionConfig

__all__ = [
    "CorrectiveDynamics",
    "WindowEncoder",
    "WindowField",
    "euler_unrolled",
    "split_windows",
    "stitch_windows",
    "time_encoding",
    "window_bounds",
]


def window_bounds(n_frames: int, window: int) -> list[tuple[int, int]]:
    """Split frames 0..T-1 into consecutive windows of at most W frames.

    Parameters
    ----------
    n_frames : int
        T >= 1, number of frames.
    window : int
        W >= 1, frames per window. The last window holds the T mod W leftover frames.

    Returns
    -------
    list of (start, stop) tuples, ceil(T / W) of them, covering 0..T-1 in order.
    """
    for name, value in (("n_frames", n_frames), ("window", window)):
        if not isinstance(value, int) or isinstance(value, bool) or value < 1:
            raise ValueError(f"{name} must be a positive int, got {value!r}")
    return [(s, min(s + window, n_frames)) for s in range(0, n_frames, window)]


def split_windows(x: torch.Tensor, window: int) -> list[torch.Tensor]:
    """Split a sequence along its first (time) axis into windows (views, no copy).

    Parameters
    ----------
    x : (T, ...) tensor
    window : int
        W, frames per window.

    Returns
    -------
    list of (W_i, ...) tensors, W_i = W except maybe the last.
    """
    if not isinstance(x, torch.Tensor) or x.dim() < 1:
        raise TypeError(f"x must be a tensor with a time axis, got {type(x).__name__}")
    return [x[s:e] for s, e in window_bounds(x.shape[0], window)]


def stitch_windows(windows: list[torch.Tensor]) -> torch.Tensor:
    """Concatenate windows back into one sequence, the inverse of `split_windows`.

    Parameters
    ----------
    windows : list of (W_i, ...) tensors with equal trailing shapes

    Returns
    -------
    (sum W_i, ...) tensor
    """
    if not isinstance(windows, (list, tuple)) or len(windows) == 0:
        raise ValueError("windows must be a non-empty list of tensors")
    tail = windows[0].shape[1:]
    for i, w in enumerate(windows):
        if w.shape[1:] != tail:
            raise ValueError(
                f"windows[{i}] has trailing shape {tuple(w.shape[1:])}, expected {tuple(tail)}"
            )
    return torch.cat(list(windows), dim=0)


def time_encoding(t: torch.Tensor, n_features: int) -> torch.Tensor:
    """Sinusoidal encoding of times t in about [-1, 1] (positional encoding).

    Parameters
    ----------
    t : (...,) tensor
        Times (fractions of a window).
    n_features : int
        F, even; frequencies pi * 2^j for j = 0..F/2-1.

    Returns
    -------
    (..., F) tensor, [sin(pi 2^j t), cos(pi 2^j t)] for all j.
    """
    return fourier_features(t[..., None], octave_frequencies(n_features // 2, t.dtype, t.device))


# ----------------------------------------------------------------------------- encoders


class WindowEncoder(nn.Module):
    """Multi-head attention over one window of per-face values -> one vector per face.

    Used twice: as E_P over the posed Jacobians of the current window and as E_C over the
    correctives of the previous window (paper Eq. 13). Each face's W frames are W
    tokens (value embedding + positional time encoding); one self-attention layer mixes
    them; one learned query token, shared by all faces, pools them.

    Parameters
    ----------
    in_dim : int
        Values per face and frame (9 for flattened 3x3 Jacobians).
    config : CorrectionConfig
    """

    def __init__(self, in_dim: int, config: CorrectionConfig):
        super().__init__()
        d = config.width
        self.time_features = config.time_features
        self.embed = nn.Linear(in_dim, d)
        self.embed_time = nn.Linear(config.time_features, d)
        self.mix = nn.MultiheadAttention(d, config.heads, batch_first=True)
        self.norm = nn.LayerNorm(d)
        self.query = nn.Parameter(torch.randn(1, 1, d) / math.sqrt(d))
        self.pool = nn.MultiheadAttention(d, config.heads, batch_first=True)

    def forward(self, values: torch.Tensor, times: torch.Tensor) -> torch.Tensor:
        """Encode a window.

        Parameters
        ----------
        values : (m, w, in_dim) tensor
            Per face, the w frames of the window.
        times : (w,) tensor
            Their times (fractions of a window).

        Returns
        -------
        (m, 2 d) tensor: per-face encoding, then the mean over faces (same for all faces).
        """
        m, _w, _ = values.shape
        x = self.embed(values) + self.embed_time(time_encoding(times, self.time_features))  # (m, w, d)
        mixed, _ = self.mix(x, x, x, need_weights=False)  # (m, w, d)
        x = self.norm(x + mixed)
        q = self.query.expand(m, 1, -1)  # (m, 1, d)
        pooled, _ = self.pool(q, x, x, need_weights=False)  # (m, 1, d)
        pooled = pooled[:, 0]  # (m, d)
        return torch.cat([pooled, pooled.mean(dim=0, keepdim=True).expand(m, -1)], dim=-1)


# ----------------------------------------------------------------------------- dynamics


class CorrectiveDynamics(nn.Module):
    """f_C: the rate of change of the augmented corrective state (paper Eq. 9).

    d hat J^C / dt = f_C(J_0, E_P, E_C, t)               (state_feedback=False, Eq. 9)
    d hat J^C / dt = f_C(J_0, E_P, E_C, t, hat J^C)      (state_feedback=True, ANODE)

    The conditioning (J_0, E_P, E_C) is constant over a window, so its share of the first
    layer is computed once per window (`condition`); each Euler step only adds the time
    term (and the state term with feedback). The output layer starts at zero, so an
    untrained correction leaves the per-frame Jacobians unchanged.

    Parameters
    ----------
    config : CorrectionConfig
    """

    def __init__(self, config: CorrectionConfig, face_dim: int = 0):
        super().__init__()
        self.config = config
        d, h = config.width, config.hidden
        # J_0, [C], E_P (face, global), E_C (face, global)
        self.first_condition = nn.Linear(9 + face_dim + 4 * d, h)
        self.first_time = nn.Linear(config.time_features, h, bias=False)
        # with drive: the current frame's token (J_k and the face's acceleration)
        self.first_frame = nn.Linear(12, h, bias=False) if config.drive else None
        self.first_state = (
            nn.Linear(config.state_dim, h, bias=False) if config.state_feedback else None
        )
        layers = []
        for _ in range(config.depth - 1):
            layers += [nn.SiLU(), nn.Linear(h, h)]
        layers += [nn.SiLU(), nn.Linear(h, config.state_dim)]
        self.rest = nn.Sequential(*layers)
        nn.init.zeros_(self.rest[-1].weight)
        nn.init.zeros_(self.rest[-1].bias)
        if config.drive:  # a per-face 3x3 gain on the face's drive, from its rest features
            # only (where on the body: how much it lags), fed into the state by a fixed-size
            # map; the gain starts at zero
            self.gain = nn.Sequential(nn.Linear(9 + face_dim, 32), nn.SiLU(), nn.Linear(32, 9))
            nn.init.zeros_(self.gain[-1].weight)
            nn.init.zeros_(self.gain[-1].bias)
            self.gain_in = nn.Linear(3, config.state_dim, bias=False)
        else:
            self.gain = self.gain_in = None

    def condition(self, rest: torch.Tensor, enc_pose: torch.Tensor,
                  enc_correctives: torch.Tensor) -> torch.Tensor:
        """First-layer term of the window's constant inputs.

        Parameters
        ----------
        rest : (m, 9 + face_dim) tensor, J_0 flattened (and the face's rest features C)
        enc_pose : (m, 2 d) tensor, E_P of the current window
        enc_correctives : (m, 2 d) tensor, E_C of the previous window

        Returns
        -------
        (m, hidden) tensor
        """
        return self.first_condition(torch.cat([rest, enc_pose, enc_correctives], -1))

    def forward(self, t: torch.Tensor, state: torch.Tensor, context: torch.Tensor,
                frame: torch.Tensor | None = None) -> torch.Tensor:
        """Evaluate f_C.

        Parameters
        ----------
        t : () tensor, time (fraction of a window)
        state : (m, 9 + A) tensor, hat J^C(t); read only when state_feedback is on
        context : (m, hidden) tensor from `condition`
        frame : (m, 12) tensor, the token of the frame at time t (read with ``drive``)

        Returns
        -------
        (m, 9 + A) tensor, d hat J^C / dt
        """
        return self.rest[-1](self.features(t, state, context, frame))

    def features(self, t: torch.Tensor, state: torch.Tensor, context: torch.Tensor,
                 frame: torch.Tensor | None = None) -> torch.Tensor:
        """Everything of f_C before its last (output) layer: (m, hidden)."""
        h = context + self.first_time(time_encoding(t.reshape(1), self.config.time_features))
        if self.first_frame is not None:
            h = h + self.first_frame(frame)
        if self.first_state is not None:
            h = h + self.first_state(state)
        for layer in self.rest[:-1]:
            h = layer(h)
        return h


def euler_unrolled(field, y0: torch.Tensor, times: torch.Tensor) -> torch.Tensor:
    """Euler's method written out: y_{i+1} = y_i + (t_{i+1} - t_i) f(t_i, y_i).

    The same steps as ``torchdiffeq.odeint(field, y0, times, method="euler")``.

    Parameters
    ----------
    field : callable f(t, y)
    y0 : (...) tensor, the state at ``times[0]``
    times : (N,) tensor, increasing

    Returns
    -------
    (N, ...) tensor, the state at every time.
    """
    states = [y0]
    for i in range(times.shape[0] - 1):
        states.append(states[-1] + (times[i + 1] - times[i]) * field(times[i], states[-1]))
    return torch.stack(states)


class WindowField(nn.Module):
    """torchdiffeq-style vector field forward(t, y) for one window's fixed context.

    With ``project`` (W_p) it returns W_p f_C: the field of the projected state W_p hat J^C,
    valid only when f_C does not read its state (Eq. 9).
    """

    def __init__(self, dynamics: CorrectiveDynamics, context: torch.Tensor, project=None,
                 leak: float = 0.0, frames: torch.Tensor | None = None, window: int = 1,
                 gains: torch.Tensor | None = None):
        super().__init__()
        self.dynamics = dynamics
        self.context = context
        self.leak = leak  # the decay is linear, so it commutes with the folded W_p
        # the window's per-frame tokens (w, m, 12) at times 0, 1/W, ...: f_C(t) reads frame t
        self.frames, self.window = frames, window
        self.gains = gains  # (m, 3, 3) per-face gains on the drive (tokens[..., 9:12])
        self.folded = None
        gain_in = None if dynamics.gain_in is None else dynamics.gain_in.weight
        if project is not None:  # W_p (W_out h + b) = (W_p W_out) h + W_p b: a 9-row layer
            out = dynamics.rest[-1]
            self.folded = (project.weight @ out.weight, project.weight @ out.bias)
            if gain_in is not None:
                gain_in = project.weight @ gain_in
        self.gain_map = gain_in  # drive -> rate of the (folded) state
    def forward(self, t, y):
        frame = None
        if self.frames is not None:  # Euler evaluates f at the grid's frames
            i = round(float(t) * self.window)
            frame = self.frames[min(max(i, 0), self.frames.shape[0] - 1)]
        if self.folded is None:
            rate = self.dynamics(t, y, self.context, frame)
        else:
            weight, bias = self.folded
            rate = nn.functional.linear(self.dynamics.features(t, y, self.context, frame),
                                        weight, bias)
        if self.gains is not None:
            pushed = torch.einsum("mij,mj->mi", self.gains, frame[:, 9:12])     # (m, 3)
            rate = rate + nn.functional.linear(pushed, self.gain_map)
        return rate - self.leak * y if self.leak else rate
