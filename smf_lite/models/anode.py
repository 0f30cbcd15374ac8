"""The ANODE parts of the temporal correction (paper Sec. 3.4, Eqs. 9-13), each one small
piece: the windows a sequence is cut into, the attention encoders E_P and E_C, the rate f_C of
the augmented corrective state and the vector field one window integrates.
:class:`smf_lite.models.correction.TemporalCorrection` puts them together.

Shapes: T frames, m faces, w frames of a window (W at most), A augmented dims, d encoder width.
"""
from __future__ import annotations

import math
from typing import TYPE_CHECKING

import torch
from torch import nn

from .encoding import fourier_features, octave_frequencies

if TYPE_CHECKING:
    from .correction import CorrectionConfig

__all__ = ["CorrectiveDynamics", "WindowEncoder", "WindowField", "query_attention",
           "self_attention", "time_encoding", "window_bounds"]


def window_bounds(n_frames: int, window: int) -> list[tuple[int, int]]:
    """Frames 0..T-1 cut into ceil(T / W) consecutive (start, stop) windows of W frames
    (``window``), the last holding the T mod W leftover frames."""
    for name, value in (("n_frames", n_frames), ("window", window)):
        if not isinstance(value, int) or isinstance(value, bool) or value < 1:
            raise ValueError(f"{name} must be a positive int, got {value!r}")
    return [(s, min(s + window, n_frames)) for s in range(0, n_frames, window)]


def time_encoding(t: torch.Tensor, n_features: int) -> torch.Tensor:
    """(...,) times t (fractions of a window, about [-1, 1]) -> (..., F) positional
    encoding, sin and cos of pi 2^j t for j < F/2 (``n_features`` = F, even)."""
    return fourier_features(t[..., None], octave_frequencies(n_features // 2, t.dtype, t.device))


class WindowEncoder(nn.Module):
    """Multi-head attention over one window of per-face values -> one vector per face.

    Used twice (paper Eq. 13): as E_P over the posed Jacobians of the current window and as E_C
    over the correctives of the previous window. Each face's w frames are w tokens (value
    embedding + positional time encoding); one self-attention layer mixes them; one learned
    query token, shared by all faces, pools them. ``in_dim``: values per face and frame (9 for
    flattened 3x3 Jacobians).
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
        """(m, w, in_dim) values of each face's w frames, (w,) their times (fractions of a
        window) -> (m, 2 d): each face's encoding, then the mean over faces (same for all)."""
        m = values.shape[0]
        x = (self.embed(values)                                            # (m, w, d)
             + self.embed_time(time_encoding(times, self.time_features)))
        x = self.norm(x + self_attention(self.mix, x))                     # (m, w, d)
        pooled = query_attention(self.pool, self.query[0, 0], x)          # (m, d)
        return torch.cat([pooled, pooled.mean(dim=0, keepdim=True).expand(m, -1)], dim=-1)


def self_attention(attn: nn.MultiheadAttention, x: torch.Tensor) -> torch.Tensor:
    """``attn(x, x, x)`` for (m, w, d) tokens, by ``scaled_dot_product_attention`` on its own
    weights: the same numbers, without the module's general-purpose path (for the
    encoders' modules: batch first, one packed in_proj with biases, no dropout)."""
    m, w, d = x.shape
    h = attn.num_heads
    qkv = nn.functional.linear(x, attn.in_proj_weight, attn.in_proj_bias)   # (m, w, 3d)
    q, k, v = qkv.view(m, w, 3, h, d // h).permute(2, 0, 3, 1, 4)          # (m, h, w, d/h)
    out = nn.functional.scaled_dot_product_attention(q, k, v)
    return attn.out_proj(out.transpose(1, 2).reshape(m, w, d))


def query_attention(attn: nn.MultiheadAttention, query: torch.Tensor, x: torch.Tensor
                    ) -> torch.Tensor:
    """``attn(query, x, x)`` for one (d,) query shared by every face's (w, d) tokens, folded:
    a head's scores are x @ (W_k^T q) (q . b_k is the same for every token, so the softmax
    drops it) and, the weights summing to one, its output is W_v (sum_j p_j x_j) + b_v. The
    same numbers as the module, without projecting every token: (m, w, d) -> (m, d)."""
    m, _, d = x.shape
    h = attn.num_heads
    W_q, W_k, W_v = attn.in_proj_weight.view(3, h, d // h, d)
    b_q, _, b_v = attn.in_proj_bias.view(3, h, d // h)
    q = torch.einsum("hed,d->he", W_q, query) + b_q                        # (h, d/h)
    keys = torch.einsum("he,hed->hd", q, W_k) / math.sqrt(d // h)          # (h, d)
    p = torch.softmax(x @ keys.T, dim=1)                                   # (m, w, h)
    mean = torch.einsum("mwh,mwd->mhd", p, x)                              # (m, h, d)
    out = torch.einsum("mhd,hed->mhe", mean, W_v) + b_v                    # (m, h, d/h)
    return attn.out_proj(out.reshape(m, d))


class CorrectiveDynamics(nn.Module):
    """f_C: the rate of change of the augmented corrective state (paper Eq. 9).

    d hat J^C / dt = f_C(J_0, E_P, E_C, t)               (state_feedback=False, Eq. 9)
    d hat J^C / dt = f_C(J_0, E_P, E_C, t, hat J^C)      (state_feedback=True, ANODE)

    The conditioning (J_0, E_P, E_C and the face's ``face_dim`` rest features C) is constant over
    a window, so its share of the first layer is computed once per window (`condition`); each
    Euler step adds only the time term (and the frame token with ``drive``, the state with
    feedback). The output layer starts at zero, so an untrained correction leaves the
    per-frame Jacobians unchanged.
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
        self.first_state = (nn.Linear(config.state_dim, h, bias=False) if config.state_feedback
                            else None)
        layers = []
        for _ in range(config.depth - 1):
            layers += [nn.SiLU(), nn.Linear(h, h)]
        layers += [nn.SiLU(), nn.Linear(h, config.state_dim)]
        self.rest = nn.Sequential(*layers)
        nn.init.zeros_(self.rest[-1].weight)
        nn.init.zeros_(self.rest[-1].bias)
        if config.drive:  # a per-face 3x3 gain on the drive (starts at zero), from the rest
            # features only (where on the body: how much it lags), to the state by a fixed-size map
            self.gain = nn.Sequential(nn.Linear(9 + face_dim, 32), nn.SiLU(), nn.Linear(32, 9))
            nn.init.zeros_(self.gain[-1].weight)
            nn.init.zeros_(self.gain[-1].bias)
            self.gain_in = nn.Linear(3, config.state_dim, bias=False)
        else:
            self.gain = self.gain_in = None

    def condition(self, rest: torch.Tensor, enc_pose: torch.Tensor,
                  enc_correctives: torch.Tensor) -> torch.Tensor:
        """First-layer term of the window's constant inputs: (m, 9 + face_dim) rest, J_0
        flattened (and the face's rest features C); (m, 2 d) E_P of the current window;
        (m, 2 d) E_C of the previous one -> (m, hidden)."""
        return self.first_condition(torch.cat([rest, enc_pose, enc_correctives], -1))

    def forward(self, t: torch.Tensor, state: torch.Tensor, context: torch.Tensor,
                frame: torch.Tensor | None = None) -> torch.Tensor:
        """f_C at () time t (fraction of a window) -> (m, 9 + A) d hat J^C / dt. ``state``:
        (m, 9 + A) hat J^C(t), read only with state_feedback; ``context``: (m, hidden) from
        `condition`; ``frame``: (m, 12) token of the frame at time t, read with ``drive``."""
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
