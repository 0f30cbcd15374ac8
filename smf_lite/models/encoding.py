"""The one sinusoidal encoding of the model: sines and cosines of a value at a set of
frequencies. The kinetic codes' frame positions use a transformer's geometric frequencies,
the correction's times and f_D's face centroids octaves (pi 2^j)."""
from __future__ import annotations

import math

import torch

__all__ = ["fourier_features", "geometric_frequencies", "octave_frequencies",
           "sinusoidal_encoding"]


def fourier_features(x: torch.Tensor, frequencies: torch.Tensor) -> torch.Tensor:
    """(..., d) values, (F,) frequencies -> (..., 2 d F): all the sines, then all the
    cosines, of ``x_i f_j`` (i-major)."""
    angles = (x[..., None] * frequencies).flatten(-2)                       # (..., d F)
    return torch.cat([torch.sin(angles), torch.cos(angles)], dim=-1)


def octave_frequencies(n: int, dtype=None, device=None) -> torch.Tensor:
    """(n,) frequencies pi 2^j, j = 0..n-1."""
    return math.pi * 2.0 ** torch.arange(n, dtype=dtype, device=device)


def geometric_frequencies(n: int, period: float = 10000.0, dtype=None,
                          device=None) -> torch.Tensor:
    """(n,) frequencies ``period^(-j/n)``, j = 0..n-1: a transformer's position encoding,
    wavelengths from 2 pi to about 2 pi ``period``."""
    return torch.exp(-math.log(period) * torch.arange(n, dtype=dtype, device=device)
                     / max(n, 1))


def sinusoidal_encoding(positions: torch.Tensor, dim: int, period: float = 10000.0):
    """A transformer's encoding of (fractional) frame positions: (..., T) -> (..., T, dim),
    :func:`geometric_frequencies` of ``dim // 2`` (a zero column pads an odd ``dim``)."""
    if not positions.is_floating_point():
        positions = positions.to(torch.get_default_dtype())
    freq = geometric_frequencies(dim // 2, period, positions.dtype, positions.device)
    enc = fourier_features(positions.unsqueeze(-1), freq)   # (..., T, 2 (dim // 2))
    if dim % 2:
        enc = torch.cat([enc, torch.zeros_like(enc[..., :1])], dim=-1)
    return enc
