"""Kinetic codes: a self-attention autoencoder over keypoint displacements (paper Sec. 3.2).

A motion is given as keypoints over time, gamma_k of shape (K, D) for frames k = 0..T-1
(D = 3 for 3D keypoints, D = 2 for image keypoints). The paper feeds the network the
displacement of every frame from the first one (Eq. 3),

    gamma_k^delta = gamma_k - gamma_0,

and trains a multi-head self-attention autoencoder over the *whole sequence*

    z = E(gamma^delta_1, ..., gamma^delta_T)          (Eq. 4)
    gamma_hat^delta = D(z)                            (Eq. 5)
    L_gamma = sum_k || gamma_hat^delta_k - gamma^delta_k ||^2     (Eq. 6)

so that each per-frame code z_k (the *kinetic code*, K*D numbers like gamma_k) has seen
the whole motion. After this stage the autoencoder is frozen and only z is used.

Translation, as done here (a documented choice beyond the paper): with
``centre_keypoints=True`` every frame's keypoints are first taken relative to their own
centroid c_k = mean_j gamma_k[j], so the displacement is
``(gamma_k - c_k) - (gamma_0 - c_0)``. The codes then describe articulation only and stay
bounded on long walks; the global trajectory c_k is returned separately by
:func:`keypoint_displacements` and used by the deformation model to place the mesh.
With ``canonical_rotation=True`` each frame is also turned back by R_k, the rotation that
best maps a reference layout onto its centred keypoints (Kabsch): with
``rotation_target="reference"`` (default) a layout fitted once on the training data (the
``reference`` buffer, the mean centred first frame), with ``"first_frame"`` the clip's own
frame 0. The displacement is then ``R_k^T (gamma_k - c_k) - R_0^T (gamma_0 - c_0)``, the
codes see a character that turns like one that does not, and the deformation model turns
its Jacobians by the same R_k; with the reference layout, turning the whole input by any
rotation leaves the codes unchanged. Displacements are divided by a scalar ``scale`` (a
buffer fitted once on the training data with :meth:`KineticAutoencoder.fit_scale`) so
that the network sees numbers near 1.

Image keypoints (a choice beyond the paper): pixels depend on how far the camera stands
(the smf_lite data's cameras frame each clip whole, 22 to 260 pixels per metre). With
``image_scale`` every sequence of image keypoints is first divided by the body's size in
that image, :func:`image_size` (the median over its frames of the keypoints' RMS distance
from their centroid), so the inputs are in body units whatever the camera's distance.

Long sequences (a choice beyond the paper): the autoencoder is trained on crops of at most
128 frames. A sequence longer than ``max_context`` frames is encoded in overlapping chunks
of that length, cross-faded in the overlaps (:func:`chunk_bounds`): memory stays bounded
and no frame position exceeds what training saw. Displacements are still taken from the
sequence's own frame 0, so a chunk's codes mean what they mean in a short clip.

Shapes: B sequences in a batch, T frames, K keypoints, D dimensions per keypoint.
"""
from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np
import torch
from torch import nn

from smf_lite.geometry.rotations import kabsch
from smf_lite.units import CM_PER_M

from .encoding import fourier_features, geometric_frequencies
from .inputs import check_keypoints

__all__ = [
    "KineticAutoencoder",
    "KineticCodeConfig",
    "chunk_bounds",
    "frame_rotations",
    "image_size",
    "keypoint_displacements",
    "reconstruction_loss",
    "sinusoidal_encoding",
]


ROTATION_TARGETS = ("first_frame", "reference")


@dataclass
class KineticCodeConfig:
    """Hyperparameters of the kinetic-code autoencoder."""

    d_model: int = 64              # width of the attention layers
    n_heads: int = 4               # attention heads (d_model must be divisible by it)
    n_layers: int = 2              # self-attention layers in the encoder and in the decoder
    d_ff: int = 128                # hidden width of each layer's feed-forward block
    dropout: float = 0.0           # small data: dropout hurt more than it helped here
    centre_keypoints: bool = True  # take keypoints relative to their per-frame centroid
    canonical_rotation: bool = True  # also turn each frame back by its best-fit rotation
    # (3D keypoints only: an image has no rotation to factor out)
    rotation_target: str = "reference"  # with canonical_rotation, turn each frame back by
    # its best-fit rotation onto: "first_frame" (frame 0's centred keypoints) or "reference"
    # (a layout fitted on the training data, facing the rest meshes' way: then turning the
    # whole input by any rotation turns the output by the same rotation)
    time_period: float = 10000.0   # longest period of the sinusoidal frame encoding
    max_context: int | None = 128  # frames attended over at once: longer sequences are
    # encoded in overlapping chunks of this length (bounded memory, and frame positions
    # stay in the range seen in training); None: always the whole sequence
    image_scale: bool = True  # D = 2: each sequence's image keypoints are divided by the
    # body's size in that image (`image_size`), so that a far camera and a near one give
    # the same inputs; False: pixels as they come (3D keypoints are never rescaled)

    def __post_init__(self):
        for name in ("d_model", "n_heads", "n_layers", "d_ff"):
            value = getattr(self, name)
            if not isinstance(value, int) or value < 1:
                raise ValueError(f"KineticCodeConfig.{name} must be a positive int, got {value!r}")
        if self.d_model % self.n_heads != 0:
            raise ValueError(
                f"KineticCodeConfig.d_model ({self.d_model}) must be divisible by "
                f"n_heads ({self.n_heads})"
            )
        if self.rotation_target not in ROTATION_TARGETS:
            raise ValueError(f"KineticCodeConfig.rotation_target must be one of "
                             f"{ROTATION_TARGETS}, got {self.rotation_target!r}")
        if not 0.0 <= self.dropout < 1.0:
            raise ValueError(f"KineticCodeConfig.dropout must be in [0, 1), got {self.dropout}")
        if self.max_context is not None and (not isinstance(self.max_context, int)
                                             or isinstance(self.max_context, bool)
                                             or self.max_context < 8):
            raise ValueError(f"KineticCodeConfig.max_context must be None or an int >= 8, "
                             f"got {self.max_context!r}")

    def to_dict(self) -> dict:
        return asdict(self)


def image_size(keypoints: torch.Tensor) -> torch.Tensor:
    """The body's size in a sequence of image keypoints: (..., T, K, D) -> (..., 1, 1, 1),
    the median over the T frames (the lower middle one for an even T) of the keypoints'
    RMS distance from their own centroid (a pose-independent length would need a skeleton;
    the median over a clip is steady)."""
    rel = keypoints - keypoints.mean(-2, keepdim=True)
    radius = rel.pow(2).sum(-1).mean(-1).sqrt()                     # (..., T)
    size = radius.median(-1).values.clamp_min(1e-6)                 # (...,)
    return size[..., None, None, None]


def frame_rotations(keypoints: torch.Tensor, reference: torch.Tensor | None = None
                    ) -> torch.Tensor:
    """Best-fit rotation of a reference layout onto every frame's centred keypoints (Kabsch).

    R_k minimises sum_j || R_k (r_j - r_c) - (gamma_kj - c_k) ||^2 over rotations (det = +1),
    where r is frame 0 (default) or ``reference``; ``R_k^T (gamma_k - c_k)`` is frame k
    turned back to the reference's orientation. With a fixed ``reference``, turning every
    frame by a rotation Q turns every R_k into Q R_k.

    Parameters
    ----------
    keypoints : (..., T, K, D) tensor
    reference : (K, D) tensor, optional (default: each sequence's frame 0)

    Returns
    -------
    R : (..., T, D, D) tensor; without ``reference``, R[..., 0, :, :] is the identity (up to
    round-off).
    """
    if reference is None:
        P = keypoints[..., :1, :, :]                                                # (...,1,K,D)
    else:
        P = reference.to(keypoints).expand(keypoints.shape[:-3] + (1,) + reference.shape)
    P = P - P.mean(-2, keepdim=True)
    Q = keypoints - keypoints.mean(-2, keepdim=True)                                # (...,T,K,D)
    return kabsch(P, Q)                                                             # (...,T,D,D)


def keypoint_displacements(keypoints: torch.Tensor, centre: bool = True,
                           rotation: bool = False):
    """Displacements of every frame from the first one (paper Eq. 3).

    Parameters
    ----------
    keypoints : (T, K, D) or (B, T, K, D) tensor
        Keypoint positions over time.
    centre : bool
        If True, keypoints are first taken relative to their per-frame centroid, so the
        displacement is ``(gamma_k - c_k) - (gamma_0 - c_0)``.
    rotation : bool
        If True (needs ``centre``), each frame is also turned back by its best-fit
        rotation R_k (:func:`frame_rotations`): ``R_k^T (gamma_k - c_k) - (gamma_0 - c_0)``,
        so a character that turns around has the displacements of one that does not.

    Returns
    -------
    delta : (..., T, K, D) tensor
        gamma_k^delta; frame 0 is all zeros.
    centroid : (..., T, D) tensor
        c_k, the mean keypoint of every frame (the global trajectory).
    R : (..., T, D, D) tensor, only if ``rotation``
    """
    keypoints = check_keypoints(keypoints, batched=True)
    if rotation and not centre:
        raise ValueError("rotation=True needs centre=True")
    centroid = keypoints.mean(dim=-2)                       # (..., T, D)
    rel = keypoints - centroid.unsqueeze(-2) if centre else keypoints
    if rotation:
        R = frame_rotations(keypoints)                      # (..., T, D, D)
        rel = rel @ R                                       # rows: R^T x
    delta = rel - rel[..., :1, :, :]                        # (..., T, K, D)
    return (delta, centroid, R) if rotation else (delta, centroid)


def sinusoidal_encoding(positions: torch.Tensor, dim: int, period: float = 10000.0):
    """Transformer sinusoidal encoding of (fractional) frame positions.

    Parameters
    ----------
    positions : (T,) or (B, T) tensor
        Frame indices (or times).
    dim : int
        Encoding width (even).

    Returns
    -------
    (..., T, dim) tensor, same dtype and device as ``positions`` (float).
    """
    positions = positions.to(torch.get_default_dtype()) if not positions.is_floating_point() \
        else positions
    freq = geometric_frequencies(dim // 2, period, positions.dtype, positions.device)
    enc = fourier_features(positions.unsqueeze(-1), freq)   # (..., T, 2 (dim // 2))
    if dim % 2:
        enc = torch.cat([enc, torch.zeros_like(enc[..., :1])], dim=-1)
    return enc


class _AttentionStack(nn.Module):
    """Linear lift + frame encoding + self-attention layers + linear projection."""

    def __init__(self, in_dim: int, out_dim: int, cfg: KineticCodeConfig):
        super().__init__()
        self.d_model = cfg.d_model
        self.period = cfg.time_period
        self.lift = nn.Linear(in_dim, cfg.d_model)
        layer = nn.TransformerEncoderLayer(
            d_model=cfg.d_model, nhead=cfg.n_heads, dim_feedforward=cfg.d_ff,
            dropout=cfg.dropout, batch_first=True, norm_first=True,
        )
        self.layers = nn.TransformerEncoder(layer, cfg.n_layers, enable_nested_tensor=False)
        self.norm = nn.LayerNorm(cfg.d_model)
        self.project = nn.Linear(cfg.d_model, out_dim)

    def forward(self, x: torch.Tensor, padding_mask: torch.Tensor | None) -> torch.Tensor:
        T = x.shape[1]                                      # x: (B, T, in_dim)
        frames = torch.arange(T, device=x.device, dtype=x.dtype)
        h = self.lift(x) + sinusoidal_encoding(frames, self.d_model, self.period)  # (B, T, d)
        h = self.layers(h, src_key_padding_mask=padding_mask)                       # (B, T, d)
        return self.project(self.norm(h))                                            # (B, T, out)


def chunk_bounds(n_frames: int, length: int) -> list[tuple[int, int]]:
    """Overlapping chunks (start, stop) of ``length`` frames covering 0..T-1.

    Neighbours overlap by ``length // 4`` frames; the last chunk ends at T. One chunk
    (0, T) when T <= length.
    """
    if n_frames <= length:
        return [(0, n_frames)]
    hop = length - length // 4
    starts = list(range(0, n_frames - length, hop)) + [n_frames - length]
    return [(s, s + length) for s in starts]


def _chunked(stack, x: torch.Tensor, length: int) -> torch.Tensor:
    """Apply an attention stack to (B, T, C) unpadded inputs in overlapping chunks of
    ``length`` frames.

    Each chunk is encoded on its own (frame positions restart at 0, as in the training
    crops); in an overlap the two chunks' outputs are cross-faded linearly.
    """
    T = x.shape[1]
    overlap = length // 4
    out, total = None, x.new_zeros(T)
    for s, e in chunk_bounds(T, length):
        y = stack(x[:, s:e], None)                                  # (B, L, out)
        k = torch.arange(e - s, dtype=x.dtype, device=x.device)
        w = torch.ones_like(k)
        if s > 0:
            w = torch.minimum(w, (k + 1) / (overlap + 1))
        if e < T:
            w = torch.minimum(w, (e - s - k) / (overlap + 1))
        if out is None:
            out = x.new_zeros(x.shape[0], T, y.shape[-1])
        out[:, s:e] += y * w[None, :, None]
        total[s:e] += w
    return out / total[None, :, None]


class KineticAutoencoder(nn.Module):
    """Self-attention autoencoder whose per-frame latents are the kinetic codes.

    ``encode`` maps keypoints (T, K, D) or (B, T, K, D) to codes of the same shape;
    ``decode`` maps codes back to (scaled back) displacements gamma^delta.
    Batches of sequences of different lengths are padded at the end and described by
    ``lengths`` (B,) or a boolean ``padding_mask`` (B, T), True at padded frames; padded
    frames never influence valid ones (they are masked out of every attention).

    Parameters
    ----------
    config : KineticCodeConfig
    n_keypoints, keypoint_dim : K and D of the keypoints (``SMF`` passes its own)
    """

    def __init__(self, config: KineticCodeConfig, n_keypoints: int = 23, keypoint_dim: int = 3):
        super().__init__()
        if not isinstance(config, KineticCodeConfig):
            raise TypeError(f"config must be a KineticCodeConfig, got {type(config).__name__}")
        if not isinstance(n_keypoints, int) or isinstance(n_keypoints, bool) or n_keypoints < 1:
            raise ValueError(f"n_keypoints must be a positive int, got {n_keypoints!r}")
        if keypoint_dim not in (2, 3):
            raise ValueError(f"keypoint_dim must be 2 or 3, got {keypoint_dim!r}")
        self.config = config
        self.n_keypoints, self.keypoint_dim = n_keypoints, keypoint_dim
        self.code_size = KD = n_keypoints * keypoint_dim  # one frame's code: K * D numbers
        self.encoder = _AttentionStack(KD, KD, config)
        self.decoder = _AttentionStack(KD, KD, config)
        # scalar displacement scale (metres for 3D data); fitted by fit_scale, saved with weights
        self.register_buffer("scale", torch.ones(()))
        # (K, D) centred reference layout of rotation_target "reference"; fitted by fit_scale
        self.register_buffer("reference", torch.zeros(n_keypoints, keypoint_dim))

    @property
    def uses_reference(self) -> bool:
        """Whether frames are turned back onto the fitted ``reference`` layout."""
        return self.rotates and self.config.rotation_target == "reference"

    @property
    def rotates(self) -> bool:
        """Whether frames are turned back at all (``canonical_rotation``, which needs
        ``centre_keypoints`` and 3D keypoints)."""
        c = self.config
        return bool(c.canonical_rotation and c.centre_keypoints and self.keypoint_dim == 3)

    def rotations(self, keypoints: torch.Tensor) -> torch.Tensor | None:
        """(..., T, K, D) keypoints -> (..., T, D, D) rotations R_k of the canonical frame
        (see ``canonical_rotation`` and ``rotation_target``), or None when switched off."""
        if not self.rotates:
            return None
        # an autoencoder whose reference was never fitted (all zeros: no training data seen
        # yet) turns frames back onto frame 0, so an untrained model is a rigid copy
        fitted = self.uses_reference and bool(self.reference.any())
        return frame_rotations(keypoints, self.reference if fitted else None)

    # ------------------------------------------------------------------ helpers
    @staticmethod
    def padding_mask_from_lengths(lengths, T: int, device=None) -> torch.Tensor:
        """(B,) lengths -> (B, T) boolean mask, True at padded frames."""
        lengths = torch.as_tensor(lengths, device=device)
        if lengths.dim() != 1:
            raise ValueError(f"lengths should have shape (B,), got {tuple(lengths.shape)}")
        if (lengths < 1).any() or (lengths > T).any():
            raise ValueError(f"lengths must lie in [1, {T}], got {lengths.tolist()}")
        return torch.arange(T, device=lengths.device)[None, :] >= lengths[:, None]

    def _prepare(self, keypoints, lengths, padding_mask):
        keypoints = check_keypoints(keypoints, self.n_keypoints, self.keypoint_dim, batched=True)
        single = keypoints.dim() == 3
        kp = keypoints.unsqueeze(0) if single else keypoints          # (B, T, K, D)
        B, T = kp.shape[:2]
        if lengths is not None and padding_mask is not None:
            raise ValueError("give either lengths or padding_mask, not both")
        if lengths is not None:
            padding_mask = self.padding_mask_from_lengths(lengths, T, device=kp.device)
        if padding_mask is not None:
            if padding_mask.shape != (B, T) or padding_mask.dtype != torch.bool:
                raise ValueError(
                    f"padding_mask should be a bool tensor of shape {(B, T)}, got "
                    f"{padding_mask.dtype} {tuple(padding_mask.shape)}"
                )
            if padding_mask[:, 0].any():
                raise ValueError("padding_mask marks frame 0 as padding; pad at the end")
        return kp, single, padding_mask

    def in_body_units(self, keypoints):
        """Whole sequences of keypoints as the model reads them: with ``image_scale`` and
        image keypoints, (..., T, K, 2) divided by their :func:`image_size` (its result
        has size 1, so a second call changes nothing); otherwise unchanged. Takes and
        returns an array or a tensor."""
        if self.keypoint_dim != 2 or not self.config.image_scale:
            return keypoints
        kp = torch.as_tensor(np.asarray(keypoints) if not isinstance(keypoints, torch.Tensor)
                             else keypoints)
        out = kp / image_size(kp)
        return out if isinstance(keypoints, torch.Tensor) else out.numpy()

    @torch.no_grad()
    def fit_scale(self, keypoint_sequences) -> float:
        """Set ``scale`` to the RMS displacement over a list of (T, K, D) sequences
        (each read :meth:`in_body_units`).

        With ``rotation_target="reference"`` the reference layout (the mean centred first
        frame of the sequences, which face the way their rest meshes face) is fitted first.
        """
        if self.uses_reference:
            firsts = [torch.as_tensor(np.asarray(kp[0]), dtype=torch.float64)
                      for kp in keypoint_sequences if len(kp)]
            if not firsts:
                raise ValueError("fit_scale needs at least one non-empty sequence")
            ref = torch.stack([f - f.mean(0) for f in firsts]).mean(0)
            self.reference.copy_(ref.to(self.reference))
        total, count = 0.0, 0
        for kp in keypoint_sequences:
            kp = self.in_body_units(torch.as_tensor(np.asarray(kp), dtype=torch.float64))
            delta = self._delta(kp)
            total += float((delta ** 2).sum())
            count += delta.numel()
        if count == 0:
            raise ValueError("fit_scale needs at least one non-empty sequence")
        rms = math.sqrt(total / count) if total > 0 else 1.0
        self.scale.fill_(max(rms, 1e-6))
        return float(self.scale)

    # ------------------------------------------------------------------ model
    def _delta(self, keypoints: torch.Tensor, rotations=None) -> torch.Tensor:
        """gamma^delta in the canonical frame: R_k^T (gamma_k - c_k) - R_0^T (gamma_0 - c_0).

        ``rotations``: the (..., T, D, D) :meth:`rotations` of these keypoints when already
        fitted (None: fitted here)."""
        if not self.config.centre_keypoints:
            return keypoint_displacements(keypoints, centre=False)[0]
        rel = keypoints - keypoints.mean(-2, keepdim=True)          # (..., T, K, D)
        R = self.rotations(keypoints) if rotations is None else rotations
        if R is not None:
            rel = rel @ R                                           # rows: R_k^T x
        return rel - rel[..., :1, :, :]

    def displacements(self, keypoints: torch.Tensor, rotations=None) -> torch.Tensor:
        """gamma^delta of (..., T, K, D) keypoints, divided by ``scale``: (..., T, K*D).
        ``rotations`` as in :meth:`_delta`."""
        delta = self._delta(keypoints, rotations)
        return delta.flatten(-2) / self.scale.to(delta)

    def codes(self, displacements: torch.Tensor) -> torch.Tensor:
        """Kinetic codes of one sequence's scaled :meth:`displacements` (T, K*D) -> (T, K*D).
        The inputs are trusted (:meth:`encode` is the checked entry point)."""
        return self._run_stack(self.encoder, displacements[None], None)[0]

    def encode(self, keypoints, lengths=None, padding_mask=None) -> torch.Tensor:
        """Kinetic codes z (Eq. 4).

        Parameters
        ----------
        keypoints : (T, K, D) or (B, T, K, D) tensor
        lengths : (B,) ints, optional
            Valid frames per sequence of a padded batch.
        padding_mask : (B, T) bool tensor, optional
            True at padded frames (alternative to ``lengths``).

        Returns
        -------
        z : (T, K*D) or (B, T, K*D) tensor; rows at padded frames are meaningless.
        """
        kp, single, mask = self._prepare(keypoints, lengths, padding_mask)
        z = self._run_stack(self.encoder, self.displacements(kp), mask)   # (B, T, K*D)
        return z[0] if single else z

    def _run_stack(self, stack, x: torch.Tensor, mask) -> torch.Tensor:
        """Run the encoder or decoder stack, in chunks of ``max_context`` frames if longer."""
        L = self.config.max_context
        if L is None or x.shape[1] <= L:
            return stack(x, mask)
        if mask is None:
            return _chunked(stack, x, L)
        out = x.new_zeros(x.shape[:2] + (self.code_size,))   # one sequence at a time
        for b in range(x.shape[0]):
            n = int((~mask[b]).sum())
            out[b, :n] = _chunked(stack, x[b:b + 1, :n], L)[0]
        return out

    def decode(self, codes: torch.Tensor, padding_mask=None) -> torch.Tensor:
        """Decoded displacements gamma_hat^delta (Eq. 5), in keypoint units.

        codes : (T, K*D) or (B, T, K*D) -> (T, K, D) or (B, T, K, D)
        """
        single = codes.dim() == 2
        c = codes.unsqueeze(0) if single else codes
        out = self._run_stack(self.decoder, c, padding_mask) * self.scale.to(c)  # (B, T, K*D)
        out = out.unflatten(-1, (self.n_keypoints, self.keypoint_dim))
        return out[0] if single else out

    def forward(self, keypoints, lengths=None, padding_mask=None):
        """Encode then decode: returns (codes, reconstructed displacements)."""
        kp, single, mask = self._prepare(keypoints, lengths, padding_mask)
        z = self._run_stack(self.encoder, self.displacements(kp), mask)
        rec = self.decode(z, mask)
        return (z[0], rec[0]) if single else (z, rec)

    def freeze(self) -> None:
        """Stage 2 and later: the autoencoder is fixed (paper Sec. 3.2, last sentence); it
        then stays in eval mode inside an `smf_lite.models.SMF` put in training mode."""
        for p in self.parameters():
            p.requires_grad_(False)
        self.eval()

    def loss(self, keypoints, lengths=None, padding_mask=None) -> torch.Tensor:
        """L_gamma (Eq. 6) per valid frame, in squared scaled units (see reconstruction_loss)."""
        kp, _, mask = self._prepare(keypoints, lengths, padding_mask)
        _, rec = self.forward(kp, padding_mask=mask)
        delta = self._delta(kp)
        s = self.scale.to(delta)
        return reconstruction_loss(rec / s, delta / s, mask)


def reconstruction_loss(decoded, target, padding_mask=None) -> torch.Tensor:
    """Mean over valid frames of sum_j ||decoded_kj - target_kj||^2 (Eq. 6 per frame).

    decoded, target : (B, T, K, D) tensors; padding_mask : (B, T) bool, True = padded.
    """
    if decoded.shape != target.shape:
        raise ValueError(
            f"decoded {tuple(decoded.shape)} and target {tuple(target.shape)} differ in shape"
        )
    per_frame = ((decoded - target) ** 2).sum(dim=(-1, -2))           # (B, T)
    if padding_mask is None:
        return per_frame.mean()
    valid = (~padding_mask).to(per_frame)
    return (per_frame * valid).sum() / valid.sum()


def pad_sequences(sequences):
    """Stack (T_b, K, D) tensors into a zero-padded (B, T_max, K, D) batch and (B,) lengths.

    Padded frames repeat the last valid frame (harmless: they are masked out).
    """
    if len(sequences) == 0:
        raise ValueError("pad_sequences needs at least one sequence")
    lengths = torch.tensor([s.shape[0] for s in sequences])
    T = int(lengths.max())
    out = []
    for s in sequences:
        pad = T - s.shape[0]
        out.append(torch.cat([s, s[-1:].expand(pad, *s.shape[1:])], 0) if pad else s)
    return torch.stack(out), lengths


__all__.append("pad_sequences")


@torch.no_grad()
def reconstruction_error(model: KineticAutoencoder, keypoints) -> float:
    """Mean Euclidean error per keypoint and frame of the decoded displacements.

    Parameters
    ----------
    model : KineticAutoencoder (evaluated in eval mode)
    keypoints : (T, K, D) array or tensor

    Returns
    -------
    float, in the units of the keypoints (metres for the smf_lite data):
    mean_k,j || gamma_hat^delta_kj - gamma^delta_kj ||.
    """
    kp = model.in_body_units(torch.as_tensor(np.asarray(keypoints), dtype=torch.float32))
    was_training = model.training
    model.eval()
    try:
        _, rec = model(kp)
        delta = model._delta(kp)
    finally:
        model.train(was_training)
    return float((rec - delta).norm(dim=-1).mean())


def reconstruction_table(model: KineticAutoencoder, sequences, keypoint_attr: str = "keypoints",
                         scale: float = CM_PER_M) -> dict:
    """Mean :func:`reconstruction_error` per motion category (paper Table 3).

    ``sequences`` are duck-typed (``category`` or ``motion``, and ``keypoint_attr``).
    Returns ``{category: error * scale}`` (scale 100: centimetres for metre data).
    """
    errors: dict = {}
    for s in sequences:
        key = getattr(s, "category", None) or getattr(s, "motion", "?")
        errors.setdefault(key, []).append(reconstruction_error(model, getattr(s, keypoint_attr)))
    return {k: scale * float(np.mean(v)) for k, v in sorted(errors.items())}


__all__ += ["reconstruction_error", "reconstruction_table"]
