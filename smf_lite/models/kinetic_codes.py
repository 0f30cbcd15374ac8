"""Kinetic codes: a self-attention autoencoder over keypoint displacements (paper Sec. 3.2).

Each frame's displacement from the first, gamma_k^delta = gamma_k - gamma_0 (Eq. 3), goes
through an encoder that attends over the whole sequence, z = E(gamma^delta) (Eq. 4), and a
decoder, gamma_hat^delta = D(z) (Eq. 5), trained on L_gamma = sum_k ||gamma_hat^delta_k -
gamma^delta_k||^2 (Eq. 6). Each per-frame code z_k (K*D numbers, like gamma_k) has seen the
whole motion; after this stage the autoencoder is frozen and only z is used.

Beyond the paper (switches of :class:`KineticCodeConfig`, explained in docs/model.md):
frames are centred on their centroid and turned back by their best-fit rotation onto a
reference layout, so the codes describe articulation only; image keypoints are read in
body units; sequences longer than ``max_context`` are encoded in cross-faded chunks.

Shapes: B sequences, T frames, K keypoints, D = 2 or 3 values per keypoint.
"""
from __future__ import annotations

import math

import numpy as np
import torch
from torch import nn

from smf_lite.geometry.keypoint_frames import frame_rotations, image_size

from .config import KineticCodeConfig
from .encoding import sinusoidal_encoding
from .inputs import check_keypoints

__all__ = ["KineticAutoencoder", "KineticCodeConfig", "chunk_bounds", "frame_rotations",
           "image_size", "keypoint_displacements"]


def keypoint_displacements(keypoints: torch.Tensor, centre: bool = True,
                           rotation: bool = False, rotations: torch.Tensor | None = None):
    """(T, K, D) or (B, T, K, D) keypoints -> (delta, c): the displacements from frame 0 (Eq. 3),
    (..., T, K, D) and zero at frame 0, and the centroids c_k (..., T, D). ``centre`` first
    subtracts c_k; ``rotation`` (needs ``centre``) also turns each frame back by its
    :func:`frame_rotations` R_k (or the given ``rotations``, (..., T, D, D)), giving
    ``R_k^T (gamma_k - c_k) - R_0^T (gamma_0 - c_0)``, and returns R third."""
    keypoints = check_keypoints(keypoints, batched=True)
    if rotation and not centre:
        raise ValueError("rotation=True needs centre=True")
    R = None
    if rotation:
        R = frame_rotations(keypoints) if rotations is None else rotations
    delta, centroid = _displacements(keypoints, centre, R)
    return (delta, centroid, R) if rotation else (delta, centroid)


def _displacements(keypoints: torch.Tensor, centre: bool, R: torch.Tensor | None):
    centroid = keypoints.mean(dim=-2)                       # (..., T, D)
    rel = keypoints - centroid.unsqueeze(-2) if centre else keypoints
    if R is not None:
        rel = rel @ R                                       # rows: R_k^T x
    return rel - rel[..., :1, :, :], centroid               # (..., T, K, D)


class _AttentionStack(nn.Module):
    """Linear lift + frame encoding + self-attention layers + linear projection."""

    def __init__(self, in_dim: int, out_dim: int, cfg: KineticCodeConfig):
        super().__init__()
        self.d_model = cfg.d_model
        self.period = cfg.time_period
        self.lift = nn.Linear(in_dim, cfg.d_model)
        layer = nn.TransformerEncoderLayer(d_model=cfg.d_model, nhead=cfg.n_heads,
                                           dim_feedforward=cfg.d_ff, dropout=cfg.dropout,
                                           batch_first=True, norm_first=True)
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
    """(start, stop) chunks of ``length`` frames covering 0..T-1, neighbours overlapping by
    ``length // 4`` frames, the last ending at T; just [(0, T)] when T <= length."""
    if n_frames <= length:
        return [(0, n_frames)]
    hop = length - length // 4
    starts = list(range(0, n_frames - length, hop)) + [n_frames - length]
    return [(s, s + length) for s in starts]


def _chunked(stack, x: torch.Tensor, length: int) -> torch.Tensor:
    """Apply ``stack`` to unpadded (B, T, C) inputs in :func:`chunk_bounds` chunks, each on its
    own (frame positions restart at 0, as in the training crops), cross-faded linearly where
    two overlap."""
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

    ``encode``: (T, K, D) or (B, T, K, D) keypoints -> codes (..., T, K*D); ``decode``: codes ->
    displacements gamma^delta, scaled back. A batch of sequences of different lengths is padded
    at the end and described by ``lengths`` (B,) or a bool ``padding_mask`` (B, T), True at
    padded frames; these are masked out of every attention, so they never influence valid ones.
    ``n_keypoints`` and ``keypoint_dim`` are K and D (``SMF`` passes its own).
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
        """Whether frames are turned back at all: ``canonical_rotation``, which needs
        ``centre_keypoints`` and 3D keypoints."""
        c = self.config
        return bool(c.canonical_rotation and c.centre_keypoints and self.keypoint_dim == 3)

    def rotations(self, keypoints: torch.Tensor) -> torch.Tensor | None:
        """(..., T, K, D) keypoints -> (..., T, D, D) rotations R_k of the canonical frame
        (``canonical_rotation``, ``rotation_target``), or None when switched off."""
        if not self.rotates:
            return None
        # a reference never fitted (all zeros: no training data seen yet) turns frames back
        # onto frame 0 instead, so an untrained model is a rigid copy
        fitted = self.uses_reference and bool(self.reference.any())
        return frame_rotations(keypoints, self.reference if fitted else None)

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
                raise ValueError(f"padding_mask should be a bool tensor of shape {(B, T)}, got "
                                 f"{padding_mask.dtype} {tuple(padding_mask.shape)}")
            if padding_mask[:, 0].any():
                raise ValueError("padding_mask marks frame 0 as padding; pad at the end")
        return kp, single, padding_mask

    def in_body_units(self, keypoints):
        """Keypoints as the model reads them: with ``image_scale``, image keypoints
        (..., T, K, 2) divided by their :func:`image_size` (the result has size 1, so a second
        call changes nothing); otherwise unchanged. Array in, array out; tensor in, tensor out."""
        if self.keypoint_dim != 2 or not self.config.image_scale:
            return keypoints
        kp = torch.as_tensor(np.asarray(keypoints) if not isinstance(keypoints, torch.Tensor)
                             else keypoints)
        out = kp / image_size(kp)
        return out if isinstance(keypoints, torch.Tensor) else out.numpy()

    @torch.no_grad()
    def fit_scale(self, keypoint_sequences) -> float:
        """Set ``scale`` to the RMS displacement over a list of (T, K, D) sequences, each read
        :meth:`in_body_units`. With ``rotation_target="reference"`` first fit ``reference``: the
        mean centred first frame (the sequences face the way their rest meshes face)."""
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
            delta = self.delta(kp)
            total += float((delta ** 2).sum())
            count += delta.numel()
        if count == 0:
            raise ValueError("fit_scale needs at least one non-empty sequence")
        rms = math.sqrt(total / count) if total > 0 else 1.0
        self.scale.fill_(max(rms, 1e-6))
        return float(self.scale)

    def delta(self, keypoints: torch.Tensor, rotations=None) -> torch.Tensor:
        """gamma^delta as the codes read it (centred and turned back as configured);
        ``rotations``: this sequence's :meth:`rotations` when already computed."""
        R = self.rotations(keypoints) if rotations is None else rotations
        return _displacements(keypoints, self.config.centre_keypoints, R)[0]

    def displacements(self, keypoints: torch.Tensor, rotations=None) -> torch.Tensor:
        """(..., T, K, D) keypoints -> (..., T, K*D): :meth:`delta` divided by ``scale``."""
        delta = self.delta(keypoints, rotations)
        return delta.flatten(-2) / self.scale.to(delta)

    def codes(self, displacements: torch.Tensor) -> torch.Tensor:
        """One sequence's scaled :meth:`displacements` (T, K*D) -> kinetic codes (T, K*D), with
        no input checks (:meth:`encode` is the checked entry point)."""
        return self._run_stack(self.encoder, displacements[None], None)[0]

    def encode(self, keypoints, lengths=None, padding_mask=None) -> torch.Tensor:
        """Kinetic codes z (Eq. 4): (T, K, D) or (B, T, K, D) keypoints -> (T, K*D) or
        (B, T, K*D). ``lengths`` (B,) or ``padding_mask`` (B, T) describe a padded batch; rows
        at padded frames are meaningless."""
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
        """Decoded displacements gamma_hat^delta (Eq. 5) in keypoint units: (T, K*D) or
        (B, T, K*D) codes -> (T, K, D) or (B, T, K, D)."""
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
        """L_gamma (Eq. 6): the mean over valid frames of sum_j ||gamma_hat^delta_kj -
        gamma^delta_kj||^2, in squared scaled units."""
        kp, _, mask = self._prepare(keypoints, lengths, padding_mask)
        _, rec = self.forward(kp, padding_mask=mask)
        per_frame = ((rec - self.delta(kp)) / self.scale).pow(2).sum((-1, -2))  # (B, T)
        if mask is None:
            return per_frame.mean()
        valid = (~mask).to(per_frame)
        return (per_frame * valid).sum() / valid.sum()
