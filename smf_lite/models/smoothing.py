"""A zero-lag smoother for noisy keypoints (a video's landmarks, markers, a hand-made clip).

SMF reproduces whatever its input does: keypoints that jitter by a centimetre from frame
to frame make a mesh that jitters as much (the per-frame and the full model alike; see
``benchmarks/noisy_input.py``). :func:`smooth_keypoints` is the input filter for that
case, applied to the keypoints before the model reads them.

The model: each coordinate of each keypoint is a position, a velocity and an acceleration
(a constant-acceleration state) pushed by white noise on the jerk, of variance ``q`` per
frame, and observed with white noise of standard deviation ``noise``. A Kalman filter runs
forward over the clip and a Rauch-Tung-Striebel pass runs backward, so every frame is
estimated from the whole clip, before and after it: the output has no lag (a causal filter
trails a fast motion by a few frames). Where the motion changes fast, the acceleration
state follows it instead of averaging it away, which a moving average of the same
strength does not do.

One jerk variance for a whole clip would either blur a kick's impact or let the quiet
frames around it jitter, so the smoother runs three times: after the first pass, each
frame's jerk variance is raised to four times the square of the jerk the pass found
there (the largest of three frames), and the pass is repeated twice. A quiet stretch stays
smoothed, an impact passes (on `small`'s unseen motions this cuts the keypoints'
acceleration error on clean input from 0.44 to 0.27 cm/frame^2, and at 2 cm of noise
from 1.15 to 1.09, against one pass).

``noise="auto"`` picks both levels by maximum likelihood of the clip itself (the
innovations of the forward pass, over a log-spaced grid); with a number, only ``q`` is
picked. The noise is one for the clip; the jerk variance is one per keypoint (a shaking
hand needs a larger one than the pelvis), shared by its coordinates. The grid is relative to
the clip's size (its median per-frame extent), so keypoints in metres, centimetres or
pixels are handled alike; a given ``noise`` is in the keypoints' own units.

What it cannot do: tell a motion's own frame-to-frame detail from noise of the same size.
Clean motion capture with high-frequency content reads as a little noise and is smoothed
a little (``benchmarks/results/noisy_input_small`` measures what that costs on clean input),
so the filter is a choice (``animate --smooth``), not a default.
"""
from __future__ import annotations

import numpy as np
from scipy.ndimage import maximum_filter1d

__all__ = ["estimate_noise", "smooth_keypoints"]

# constant-acceleration transition and the jerk's entry into (position, velocity, acceleration)
_F = np.array([[1.0, 1.0, 0.5], [0.0, 1.0, 1.0], [0.0, 0.0, 1.0]])
_G = np.array([1.0 / 6.0, 0.5, 1.0])
_GG = np.outer(_G, _G)

NOISE_GRID = np.geomspace(2.5e-4, 4e-2, 12)  # noise, as a fraction of the clip's extent
JERK_GRID = np.geomspace(1e-9, 1e-2, 16)     # jerk variance per frame, in extent^2
MIN_FRAMES = 4                               # fewer frames are returned as they came
FOLLOW_PASSES = 2    # passes that let a frame's jerk variance follow the jerk found there
FOLLOW_JERK = 4.0    # ... as this multiple of its square


def _check(keypoints, name: str = "keypoints") -> np.ndarray:
    x = np.asarray(keypoints, dtype=np.float64)
    if x.ndim != 3:
        raise ValueError(f"{name} should have shape (T, K, D), got {x.shape}")
    if not np.isfinite(x).all():
        raise ValueError(f"{name} holds NaN or infinite values")
    return x


def _extent(x: np.ndarray) -> float:
    """Median over frames of the keypoints' bounding-box diagonal (the clip's size)."""
    diag = np.linalg.norm(x.max(axis=1) - x.min(axis=1), axis=-1)
    size = float(np.median(diag))
    return size if size > 0 else 1.0


def _kalman(z: np.ndarray, r: np.ndarray, q: np.ndarray, smooth: bool):
    """Forward Kalman filter (and with ``smooth`` the backward RTS pass) on every column of
    ``z`` (T, N) at once, column n with measurement variance r[n] and jerk variance q[n]
    (or q[t, n], frame by frame). Returns (states (T, 3, N): position, velocity,
    acceleration; or None without ``smooth``) and the log-likelihood per column (N,), from
    frame 3 on."""
    T, N = z.shape
    q = np.broadcast_to(q, (T, N))
    x = np.stack([z[0], np.zeros(N), np.zeros(N)])
    P = np.zeros((3, 3, N))
    P[0, 0] = r
    # the first frame's velocity and acceleration are unknown: a broad prior
    P[1, 1] = P[2, 2] = np.maximum(r * 1e4, 1e-12)
    loglik = np.zeros(N)
    if smooth:
        xs_f, Ps_f = np.empty((T, 3, N)), np.empty((T, 3, 3, N))
        xs_p, Ps_p = np.empty((T, 3, N)), np.empty((T, 3, 3, N))
    for t in range(T):
        if t:
            x = _F @ x
            P = np.einsum("ij,jkn,lk->iln", _F, P, _F) + _GG[:, :, None] * q[t][None, None]
        if smooth:
            xs_p[t], Ps_p[t] = x, P
        s = P[0, 0] + r
        gain = P[:, 0] / s
        e = z[t] - x[0]
        if t >= 3:
            loglik -= 0.5 * (np.log(2.0 * np.pi * s) + e * e / s)
        x = x + gain * e
        P = P - gain[:, None] * P[0][None]
        if smooth:
            xs_f[t], Ps_f[t] = x, P
    if not smooth:
        return None, loglik
    out = xs_f.copy()
    for t in range(T - 2, -1, -1):
        pred_inv = np.linalg.inv(np.moveaxis(Ps_p[t + 1], -1, 0))          # (N, 3, 3)
        C = np.einsum("ijn,kj,nkl->iln", Ps_f[t], _F, pred_inv)
        out[t] = xs_f[t] + np.einsum("ijn,jn->in", C, out[t + 1] - xs_p[t + 1])
    return out, loglik


def estimate_noise(keypoints, noise: float | None = None) -> tuple[float, np.ndarray]:
    """The clip's noise standard deviation (one for the clip) and each keypoint's jerk
    variance per frame, by maximum likelihood, in the keypoints' units (and units squared);
    with ``noise`` given, only the jerk variances are fitted. (T, K, D) keypoints, T >= 4.

    Returns (noise, (K,) jerk variances): a hand that shakes gets a larger one than the
    pelvis, so it is followed instead of averaged away."""
    x = _check(keypoints)
    if x.shape[0] < MIN_FRAMES:
        raise ValueError(f"keypoints need at least {MIN_FRAMES} frames to estimate their "
                         f"noise, got {x.shape[0]}")
    size = _extent(x)
    T, K, D = x.shape
    z = x.reshape(T, -1)
    noises = NOISE_GRID * size if noise is None else np.array([float(noise)])
    jerks = JERK_GRID * size ** 2
    r = np.repeat(np.repeat(noises ** 2, len(jerks)), K * D)
    q = np.tile(np.repeat(jerks, K * D), len(noises))
    _, loglik = _kalman(np.tile(z, (1, len(noises) * len(jerks))), r, q, smooth=False)
    loglik = loglik.reshape(len(noises), len(jerks), K, D).sum(axis=-1)  # (S, J, K)
    best_noise = int(np.argmax(loglik.max(axis=1).sum(axis=-1)))
    best_jerk = np.argmax(loglik[best_noise], axis=0)                   # (K,)
    return float(noises[best_noise]), jerks[best_jerk]


def smooth_keypoints(keypoints, noise: float | str = "auto") -> np.ndarray:
    """Noisy (T, K, D) keypoints -> smoothed keypoints of the same shape (float32), with no
    lag (see the module docstring).

    Parameters
    ----------
    keypoints : (T, K, D) array, any units (metres, pixels)
    noise : "auto" (estimated from the clip) or the noise's standard deviation per
        coordinate, in the keypoints' units (0 returns the keypoints unchanged)

    A clip of fewer than 4 frames is returned as it came (there is nothing to estimate a
    motion from).
    """
    x = _check(keypoints)
    if isinstance(noise, str):
        if noise != "auto":
            raise ValueError(f"noise should be 'auto' or a standard deviation >= 0, got "
                             f"{noise!r}")
        level = None
    else:
        level = float(noise)
        if not np.isfinite(level) or level < 0:
            raise ValueError(f"noise should be 'auto' or a standard deviation >= 0, got "
                             f"{noise!r}")
        if level == 0:
            return x.astype(np.float32)
    if x.shape[0] < MIN_FRAMES:
        return x.astype(np.float32)
    sigma, jerk = estimate_noise(x, level)
    T, K, D = x.shape
    z, r = x.reshape(T, -1), np.full(K * D, sigma * sigma)
    base = np.repeat(jerk, D)[None]                                    # (1, K * D)
    q = base
    for i in range(1 + FOLLOW_PASSES):
        states, _ = _kalman(z, r, q, smooth=True)
        if i == FOLLOW_PASSES:
            break
        # each frame's jerk variance raised to what the last pass found there (a keypoint's
        # mean over its coordinates, the largest of three frames), scaled by FOLLOW_JERK
        jerk_sq = np.zeros((T, K))
        jerk_sq[1:] = (np.diff(states[:, 2], axis=0) ** 2).reshape(T - 1, K, D).mean(axis=-1)
        jerk_sq = maximum_filter1d(jerk_sq, 3, axis=0)
        q = np.maximum(base, FOLLOW_JERK * np.repeat(jerk_sq, D, axis=1))
    return states[:, 0].reshape(x.shape).astype(np.float32)
