"""Soft-tissue dynamics: a damped "wobbling mass" per vertex, added to skinned sequences.

Linear blend skinning makes every frame a function of that frame's pose alone, so a model
that corrects per-frame predictions over time (SMF's ANODE correction) would have nothing
to learn from it. This module adds secondary motion that depends on the motion's history,
the way real flesh lags and rings after a jump landing.

The model
---------
Each vertex carries a lag z(t) expressed in the frame of its own skinning rotation R(t)
(the skinning weights' blend of its bones' rotations): with u = R^T s' the skin velocity
seen in that frame,

    z'' + 2 zeta omega z' + omega^2 z = -u',        x = s + g R z

where s is the skinned position, omega = 2 pi f the tissue's natural frequency, zeta its
damping ratio and g in [0, 1] its gain (0: rigid, 1: the vertex lags fully). While the
frame does not rotate this is y'' + 2 zeta omega y' + omega^2 y = -s'' with y = R z, a mass
on a damped spring dragged by the skin. Damping acts on the lag only, so a body in steady
motion has no offset: u is constant in a steady translation and also in a steady rotation
about a fixed axis (the centrifugal load of a steady spin is, like gravity, taken to be in
the rest shape). A spin combined with a drift is not steady in this sense (the drift
velocity turns in the body's frame) and does drive the lag.

Integration is exact for a piecewise-linear path (samples joined by straight lines, the
velocity constant within each frame interval): u' is then a train of impulses at the
frames, the lag oscillates freely between them, and ::

    z[k+1] = a1 z[k] + a2 z[k-1] - b (u[k] - u[k-1]),   u[k] = R[k+1/2]^T (s[k+1] - s[k]) / h
    a1 = 2 exp(-zeta omega h) cos(omega_d h),   a2 = -exp(-2 zeta omega h),
    b = exp(-zeta omega h) sin(omega_d h) / omega_d,   omega_d = omega sqrt(1 - zeta^2)

(h = 1 / fps; with R = I the bracket is (s[k+1] - 2 s[k] + s[k-1]) / h). No numerical
damping is added, so the offsets do not depend on the frame rate (implicit Euler or
Newmark would damp 30-50% more at 30 fps). This is the second-order autoregressive form of
Dyna's soft-tissue model, with coefficients from physics instead of fitted ones.

Details (`SoftTissueConfig` holds every number)
-----------------------------------------------
- The state starts moving with the skin (z = 0 and the path extended at its first
  velocity: no kick at frame 0). A cyclic clip (its last frame is its first moved
  rigidly) is played once before itself to warm up.
- The skinned paths are smoothed in time (a Gaussian of ``drive_smoothing_s`` seconds)
  before they are differentiated, so that motion-capture jitter does not appear, negated,
  in the offsets. The offsets are added to the unsmoothed skin.
- The gain-weighted mean of the lag is removed per frame (``x = s + g (y - c)``, c the
  lag's mean weighted by vertex area times gain): the offsets have no mass-weighted mean,
  which a translation-free Poisson reconstruction could not see anyway, and vertices with
  g = 0 (head, hands, feet) stay exactly on the skin.

Where the body is soft (`soft_tissue`)
--------------------------------------
From Anny's rig at full resolution: g rises from 0 within ``bone_clearance_m`` of the
nearest bone (the segments joining parent and child bone heads) to its full value at
``soft_depth_m``; regions come from the skinning weights and the rest shape: belly (front
torso from below the hips up to the lower chest), chest (front upper torso, away from the
sternum), buttocks (back of the pelvis), thighs, upper arms, and "other" (forearms,
calves, the rest of the torso) with a small gain; head, neck, hands and feet are rigid.
Region weights are smoothed once over the surface, so that neighbours move together.
The phenotype scales the gain by ``1 + weight_scale (weight - 0.5) + muscle_scale
(muscle - 0.5)``. Parameters computed at full resolution are carried to a learning mesh
by its barycentric correspondence (`SoftTissue.on_learning_mesh`), where the oscillators
run (11x fewer vertices; `tests/test_dynamics.py` checks that this agrees with running at
full resolution and carrying the offsets). `learning_soft_tissue` gives the same carried
parameters while computing only the full-resolution vertices the learning mesh reads (and
the neighbours their smoothing reads): what a dataset build uses, once per body.

Cost
----
A build pays, per body, one Anny forward pass and the parameters at about a quarter of the
full-resolution vertices (the phenotype-independent tables of the rig: once per process),
and per sequence the oscillators on the vertices with g > 0. These are vectorised over
vertices and frames, with components first ((3, T, n) arrays, so that every elementwise
operation runs on contiguous memory); only the recursion loops over frames, three in-place
operations on (3, n) slices. Bone quaternions are computed only for the bones that move
the flesh and their ancestors, and their hemisphere signs with one matrix product.
"""
from __future__ import annotations

import dataclasses
import functools
import math

import numpy as np

from smf_lite.models.springs import spring_coefficients

REGIONS = ("belly", "chest", "buttocks", "thighs", "upper_arms", "other")
"""Tissue regions, each with its own frequency, damping and gain; the first five are the
"soft regions" the figures report."""

SOFT_REGIONS = REGIONS[:5]

DYNAMICS = ("none", "soft")
"""Dataset options: ``"none"`` (skinning only) or ``"soft"`` (skinning + this module)."""


@dataclasses.dataclass
class SoftTissueConfig:
    """Every parameter of the soft-tissue model (see the module docstring).

    Frequencies follow the soft-tissue literature (belly and chest about 2.5-4 Hz,
    buttocks 3-5 Hz, thighs and upper arms 4-6 Hz, damping ratios 0.12-0.3).
    ``damping * frequency >= min_decay_hz`` keeps each vertex's memory shorter than a
    32-frame window at 30 fps (the envelope exp(-2 pi zeta f t) falls below 6% in 1.07 s).
    """

    gain_max: float = 0.43          # gain of the softest tissue on an average body (0.5 weight/muscle)
    frequency_hz: dict = dataclasses.field(default_factory=lambda: {
        "belly": 3.0, "chest": 3.0, "buttocks": 4.0, "thighs": 5.0, "upper_arms": 5.0,
        "other": 6.0})              # natural frequency f per region, Hz
    damping: dict = dataclasses.field(default_factory=lambda: {
        "belly": 0.2, "chest": 0.2, "buttocks": 0.2, "thighs": 0.2, "upper_arms": 0.2,
        "other": 0.25})             # damping ratio zeta per region, in [0, 1)
    relative_gain: dict = dataclasses.field(default_factory=lambda: {
        "belly": 1.0, "chest": 1.0, "buttocks": 0.8, "thighs": 0.6, "upper_arms": 0.6,
        "other": 0.2})              # gain per region as a fraction of gain_max, in [0, 1]
    weight_scale: float = 0.5       # phenotype: gain x (1 + weight_scale (weight - 0.5) + ...)
    muscle_scale: float = -0.5      # ... + muscle_scale (muscle - 0.5)); more muscle, firmer
    bone_clearance_m: float = 0.015  # gain is exactly 0 this close to the nearest bone
    soft_depth_m: float = 0.06      # distance to the nearest bone at which the gain is full
    front_margin_m: float = 0.02    # torso vertices this far in front of the spine start to count as front
    edge_m: float = 0.04            # width of the smooth edges of the region windows
    smoothing_passes: int = 1       # neighbour-averaging passes over the region weights
    drive_smoothing_s: float = 0.025  # temporal Gaussian (std, seconds) on the skin before differentiating; 0: off
    cyclic_tolerance_m: float = 0.01  # a clip is cyclic (warm-up loop) if its ends differ by less, after a translation
    min_decay_hz: float = 0.45      # lower bound on damping * frequency, Hz
    remove_mean: bool = True        # remove the gain-weighted mean lag per frame

    def __post_init__(self):
        validate_config(self)

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, d: dict) -> SoftTissueConfig:
        return cls(**d)


def _check_scalar(name, value, lo=None, hi=None, lo_open=False, hi_open=False):
    if isinstance(value, bool) or not isinstance(value, (int, float, np.floating, np.integer)) \
            or not math.isfinite(float(value)):
        raise ValueError(f"{name} must be a finite number, got {value!r}")
    v = float(value)
    if lo is not None and (v < lo or (lo_open and v == lo)):
        raise ValueError(f"{name} must be {'>' if lo_open else '>='} {lo}, got {value!r}")
    if hi is not None and (v > hi or (hi_open and v == hi)):
        raise ValueError(f"{name} must be {'<' if hi_open else '<='} {hi}, got {value!r}")


def validate_config(config: SoftTissueConfig) -> None:
    """Raise ``ValueError`` naming the first bad parameter of a `SoftTissueConfig`."""
    for name in ("frequency_hz", "damping", "relative_gain"):
        table = getattr(config, name)
        if not isinstance(table, dict) or set(table) != set(REGIONS):
            got = sorted(table) if isinstance(table, dict) else type(table).__name__
            raise ValueError(f"{name} must be a dict with the keys {REGIONS}, got {got}")
    for r in REGIONS:
        f, z = config.frequency_hz[r], config.damping[r]
        _check_scalar(f"frequency_hz[{r!r}]", f, lo=0.0, lo_open=True)
        _check_scalar(f"damping[{r!r}]", z, lo=0.0, hi=1.0, hi_open=True)
        _check_scalar(f"relative_gain[{r!r}]", config.relative_gain[r], lo=0.0, hi=1.0)
        if z * f < config.min_decay_hz:
            raise ValueError(
                f"damping[{r!r}] * frequency_hz[{r!r}] must be >= min_decay_hz = "
                f"{config.min_decay_hz} Hz (memory shorter than one window), got "
                f"{z} * {f} = {z * f:.3f} Hz")
    _check_scalar("gain_max", config.gain_max, lo=0.0, hi=1.0)
    _check_scalar("weight_scale", config.weight_scale)
    _check_scalar("muscle_scale", config.muscle_scale)
    _check_scalar("bone_clearance_m", config.bone_clearance_m, lo=0.0)
    _check_scalar("soft_depth_m", config.soft_depth_m, lo=config.bone_clearance_m, lo_open=True)
    _check_scalar("front_margin_m", config.front_margin_m, lo=0.0)
    _check_scalar("edge_m", config.edge_m, lo=0.0, lo_open=True)
    _check_scalar("drive_smoothing_s", config.drive_smoothing_s, lo=0.0)
    _check_scalar("cyclic_tolerance_m", config.cyclic_tolerance_m, lo=0.0)
    _check_scalar("min_decay_hz", config.min_decay_hz, lo=0.0)
    if not (isinstance(config.smoothing_passes, int) and config.smoothing_passes >= 0):
        raise ValueError(f"smoothing_passes must be an int >= 0, got {config.smoothing_passes!r}")


# ----------------------------------------------------------------------------- the oscillator


def oscillator_coefficients(frequency_hz, damping, fps: float):
    """Coefficients of the exact recursion (module docstring) for a time step 1 / fps.

    Parameters
    ----------
    frequency_hz, damping : (n,) arrays or floats
        f > 0 and 0 <= zeta < 1 per vertex.
    fps : float

    Returns
    -------
    a1, a2, b : (n,) float64 arrays
    """
    f = np.atleast_1d(np.asarray(frequency_hz, dtype=np.float64))
    z = np.atleast_1d(np.asarray(damping, dtype=np.float64))
    _check_scalar("fps", fps, lo=0.0, lo_open=True)
    if not np.all(np.isfinite(f)) or np.any(f <= 0):
        raise ValueError(f"frequency_hz must be > 0 everywhere, got min {f.min()!r}")
    if not np.all(np.isfinite(z)) or np.any(z < 0) or np.any(z >= 1):
        raise ValueError(f"damping must lie in [0, 1) everywhere, got range "
                         f"[{z.min()!r}, {z.max()!r}]")
    h = 1.0 / float(fps)
    # the model's springs' exact step (time in frames), b back in seconds
    a1, a2, b = spring_coefficients(2 * np.pi * f * h, z)
    return a1, a2, b * h


def _rotate(q, v, inverse: bool = False):
    """``quaternion_rotate`` on component-first arrays (contiguous components are about
    twice as fast): q a sequence (x, y, z, w) of equally shaped arrays, v a sequence
    (a, b, c); returns the three rotated components. ``inverse`` rotates by the conjugate
    (R^T v: the same formula with -w)."""
    x, y, z, w = q
    a, b, c = v
    tx = y * c
    tx -= z * b
    tx *= 2  # t = 2 u x v
    ty = z * a
    ty -= x * c
    ty *= 2
    tz = x * b
    tz -= y * a
    tz *= 2
    out = []
    for vi, ti, (p, tq), (r, ts) in ((a, tx, (y, tz), (z, ty)), (b, ty, (z, tx), (x, tz)),
                                     (c, tz, (x, ty), (y, tx))):
        o = w * ti
        if inverse:
            np.subtract(vi, o, out=o)
        else:
            o += vi
        cross = p * tq
        cross -= r * ts
        o += cross  # v + w t + u x t
        out.append(o)
    return out


def quaternion_rotate(q: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Rotate vectors by unit quaternions (scalar last, scipy's order), broadcasting.

    Parameters
    ----------
    q : (..., 4) array (x, y, z, w)
    v : (..., 3) array

    Returns
    -------
    (..., 3) array
    """
    q, v = np.asarray(q), np.asarray(v)
    return np.stack(_rotate([q[..., i] for i in range(4)], [v[..., i] for i in range(3)]),
                    axis=-1)


def _conjugate(q):
    return np.concatenate([-q[..., :3], q[..., 3:]], axis=-1)


def lag_response(paths, fps: float, frequency_hz, damping, frames=None) -> np.ndarray:
    """The lag y of each vertex (module docstring), exact for piecewise-linear paths.

    Parameters
    ----------
    paths : (T, n, 3) array
        Skinned positions s, metres.
    fps : float
    frequency_hz, damping : (n,) arrays or floats
        f > 0 and 0 <= zeta < 1.
    frames : (T, n, 4) array, optional
        Unit quaternions (x, y, z, w) of each vertex's skinning rotation R per frame (see
        `vertex_frames`); default the identity (a world-frame oscillator).

    Returns
    -------
    (T, n, 3) float64 array: y = R z, with z = 0 at the first two frames (the state starts
    moving with the skin).
    """
    s = np.asarray(paths, dtype=np.float64)
    if s.ndim != 3 or s.shape[-1] != 3 or s.shape[0] < 1:
        raise ValueError(f"paths must have shape (T, n, 3), got {np.shape(paths)}")
    T, n = s.shape[:2]
    q = None
    if frames is not None:
        q = np.asarray(frames, dtype=np.float64)
        if q.shape != (T, n, 4):
            raise ValueError(f"frames must have shape ({T}, {n}, 4), got {q.shape}")
        q = np.ascontiguousarray(q.transpose(2, 0, 1))
    y = _lag(np.ascontiguousarray(s.transpose(2, 0, 1)), fps, frequency_hz, damping, q)
    return np.ascontiguousarray(y.transpose(1, 2, 0))


def _lag(s, fps, frequency_hz, damping, q=None):
    """`lag_response` on component-first arrays: s (3, T, n), q (4, T, n) or None;
    returns y (3, T, n).

    Everything is vectorised over vertices and frames except the recursion itself, a loop
    over frames of three in-place operations on (3, n) arrays."""
    _, T, n = s.shape
    a1, a2, b = (np.broadcast_to(c, (n,)) for c in
                 oscillator_coefficients(frequency_hz, damping, fps))
    if T < 3:
        return np.zeros(s.shape)
    h = 1.0 / float(fps)
    step = np.diff(s, axis=1)
    step /= h  # (3, T-1, n) velocity in each interval
    if q is not None:
        mid = q[:, :-1] + q[:, 1:]  # (4, T-1, n) the rotation half-way through each interval
        mid /= np.sqrt(np.einsum("qtn,qtn->tn", mid, mid))
        step = _rotate(mid, step, inverse=True)  # u = R^T s'
    drive = np.stack([np.diff(u, axis=0) for u in step])  # (3, T-2, n): u[k] - u[k-1], k = 1 .. T-2
    drive *= b
    z = np.zeros((3, T, n))
    for k in range(1, T - 1):  # z[k+1] = a1 z[k] + a2 z[k-1] - b (u[k] - u[k-1])
        zk = z[:, k + 1]
        np.multiply(a1, z[:, k], out=zk)
        zk += a2 * z[:, k - 1]
        zk -= drive[:, k - 1]
    return z if q is None else np.stack(_rotate(q, z))


# ----------------------------------------------------------------------------- frames


@functools.lru_cache(maxsize=8)
def _edge_paths(parents: tuple) -> tuple:
    """For `bone_quaternions`: the child bones c (parent p(c) >= 0 listed before c) and a
    matrix M (len(c), nb) with M[i, j] = 1 when the edge p(c_i) -> c_i lies on the chain
    from bone j up to the root."""
    parents = np.asarray(parents, dtype=np.int64)
    nb = len(parents)
    is_edge = (parents >= 0) & (parents < np.arange(nb))
    child = np.flatnonzero(is_edge)
    row = {int(c): i for i, c in enumerate(child)}
    M = np.zeros((len(child), nb))
    for j in range(nb):
        b = j
        while is_edge[b]:
            M[row[b], j] = 1.0
            b = parents[b]
    return child, M


def bone_quaternions(rotations: np.ndarray, parents) -> np.ndarray:
    """Unit quaternions (T, nb, 4) (x, y, z, w) of bone rotations, each in its parent's
    hemisphere (so that blending neighbouring bones never averages q with -q).

    A bone's sign is flipped once for each edge on its chain to the root where the child's
    quaternion points away from its parent's (counted with one matrix product).

    Parameters
    ----------
    rotations : (T, nb, 3, 3) array
        World rotations of the bones (`data_tools.motion.Motion.rotations`).
    parents : (nb,) ints, parents before children, root -1 (or 0 for itself)
    """
    R = np.asarray(rotations, dtype=np.float64)
    if R.ndim != 4 or R.shape[-2:] != (3, 3):
        raise ValueError(f"rotations must have shape (T, nb, 3, 3), got {R.shape}")
    q = matrix_to_quaternion(R)  # (T, nb, 4)
    child, M = _edge_paths(tuple(int(p) for p in parents))
    parents = np.asarray(parents, dtype=np.int64)
    negative = np.einsum("tcq,tcq->tc", q[:, child], q[:, parents[child]]) < 0  # (T, c)
    flips = negative.astype(np.float64) @ M  # (T, nb) flipped edges up to the root
    return q * (1.0 - 2.0 * (flips % 2.0))[..., None]


def matrix_to_quaternion(R: np.ndarray) -> np.ndarray:
    """Unit quaternions (..., 4) (x, y, z, w) of rotation matrices (..., 3, 3), by the
    largest of the four diagonal combinations (numerically stable for any angle)."""
    m = np.asarray(R, dtype=np.float64)
    m00, m11, m22 = m[..., 0, 0], m[..., 1, 1], m[..., 2, 2]
    cand = np.stack([1 + m00 - m11 - m22, 1 - m00 + m11 - m22, 1 - m00 - m11 + m22,
                     1 + m00 + m11 + m22], axis=-1)  # 4 x^2, 4 y^2, 4 z^2, 4 w^2
    best = cand.argmax(-1)
    d = 0.5 * np.sqrt(np.maximum(np.take_along_axis(cand, best[..., None], -1)[..., 0], 1e-300))
    xy, yx = m[..., 0, 1], m[..., 1, 0]
    xz, zx = m[..., 0, 2], m[..., 2, 0]
    yz, zy = m[..., 1, 2], m[..., 2, 1]
    dd = d * d * 4
    rows = np.stack([  # (x, y, z, w) * 4 d for each choice of the largest component
        np.stack([dd, xy + yx, xz + zx, zy - yz], -1),
        np.stack([xy + yx, dd, yz + zy, xz - zx], -1),
        np.stack([xz + zx, yz + zy, dd, yx - xy], -1),
        np.stack([zy - yz, xz - zx, yx - xy, dd], -1),
    ], -2)  # (..., 4 choices, 4)
    q = np.take_along_axis(rows, best[..., None, None], -2)[..., 0, :] / (4 * d)[..., None]
    return q / np.sqrt(np.einsum("...q,...q->...", q, q))[..., None]


def vertex_frames(bone_quats: np.ndarray, skin_weights) -> np.ndarray:
    """Each vertex's skinning rotation: the normalised blend of its bones' quaternions.

    Parameters
    ----------
    bone_quats : (T, nb, 4) array (`bone_quaternions`)
    skin_weights : (n, nb) array or scipy sparse matrix, rows summing to 1

    Returns
    -------
    (T, n, 4) unit quaternions, continuous in time (q and -q chosen so that consecutive
    frames agree).
    """
    return np.ascontiguousarray(_vertex_frames(bone_quats, skin_weights).transpose(1, 2, 0))


def _vertex_frames(bone_quats, skin_weights):
    """`vertex_frames` component-first: (4, T, n)."""
    T, nb, _ = bone_quats.shape
    W = skin_weights
    if W.shape[1] != nb:
        raise ValueError(f"skin_weights must have {nb} columns (bones), got shape {W.shape}")
    flat = np.ascontiguousarray(bone_quats.transpose(1, 2, 0).reshape(nb, 4 * T))
    q = np.ascontiguousarray(np.asarray(W @ flat).T).reshape(4, T, -1)  # (4, T, n)
    q /= np.maximum(np.sqrt(np.einsum("qtn,qtn->tn", q, q)), 1e-12)
    sign = np.ones(q.shape[1:])
    dots = np.einsum("qtn,qtn->tn", q[:, 1:], q[:, :-1])
    sign[1:] = np.cumprod(np.where(dots < 0, -1.0, 1.0), axis=0)
    q *= sign
    return q


# ----------------------------------------------------------------------------- the drive


def smooth_paths(paths: np.ndarray, fps: float, sigma_s: float) -> np.ndarray:
    """Gaussian smoothing in time (std ``sigma_s`` seconds), ends extended by point
    reflection, so that a path moving at constant velocity is unchanged.

    Parameters
    ----------
    paths : (T, ...) array

    Returns
    -------
    (T, ...) float64 array
    """
    x = np.asarray(paths, dtype=np.float64)
    sigma = sigma_s * fps
    if sigma <= 0 or x.shape[0] < 3:
        return x.copy()
    pad = min(math.ceil(3 * sigma), x.shape[0] - 1)
    kernel = np.exp(-0.5 * (np.arange(-pad, pad + 1) / sigma) ** 2)
    kernel /= kernel.sum()
    head = 2 * x[:1] - x[pad:0:-1]
    tail = 2 * x[-1:] - x[-2:-pad - 2:-1]
    ext = np.concatenate([head, x, tail])
    T = x.shape[0]
    out = kernel[0] * ext[:T]  # a few shifted sums: twice as fast as scipy's correlate1d here
    for j in range(1, kernel.size):
        out += kernel[j] * ext[j:j + T]
    return out


def cyclic_shift(paths: np.ndarray, tolerance: float):
    """The translation d with last frame = first frame + d, if the clip is cyclic.

    A clip is cyclic when every vertex's last position matches its first one moved by d
    to within ``tolerance`` metres, and the seam is no sharper than the clip itself (the
    second difference across it, from the frame before last through the first two, is at
    most the clip's largest second difference plus ``tolerance``).

    Parameters
    ----------
    paths : (T, n, 3) array

    Returns
    -------
    (3,) array or None
    """
    s = np.asarray(paths, dtype=np.float64)
    if s.shape[0] < 4:
        return None
    d = (s[-1] - s[0]).mean(axis=0)
    if np.abs(s[-1] - s[0] - d).max() >= tolerance:
        return None
    seam = np.abs(s[1] - 2 * s[0] + (s[-2] - d)).max()
    inner = np.abs(s[2:] - 2 * s[1:-1] + s[:-2]).max()
    return d if seam <= inner + tolerance else None


# ----------------------------------------------------------------------------- a body


@dataclasses.dataclass
class SoftTissue:
    """Per-vertex soft-tissue parameters of one body on one mesh.

    Attributes
    ----------
    gain : (n,) float64 array in [0, 1]
    frequency_hz : (n,) float64 array
    damping : (n,) float64 array in [0, 1)
    regions : (n, len(REGIONS)) float64 array
        Region weights (rows sum to at most 1; the rest is rigid).
    skin_weights : (n, nb) float64 array
        Anny's skinning weights (rows sum to 1), for each vertex's rotation frame.
    mass : (n,) float64 array
        Lumped vertex area of the rest mesh (m^2), the mass for the mean removal.
    bone_distance : (n,) float64 array
        Rest distance to the nearest bone, metres.
    config : SoftTissueConfig
    """

    gain: np.ndarray
    frequency_hz: np.ndarray
    damping: np.ndarray
    regions: np.ndarray
    skin_weights: np.ndarray
    mass: np.ndarray
    bone_distance: np.ndarray
    config: SoftTissueConfig

    def __post_init__(self):
        g = np.asarray(self.gain, dtype=np.float64)
        if g.ndim != 1 or not np.all(np.isfinite(g)) or g.min() < 0 or g.max() > 1:
            raise ValueError(f"gain must be an (n,) array in [0, 1], got shape {g.shape}, "
                             f"range [{np.nanmin(g)!r}, {np.nanmax(g)!r}]")
        n = g.shape[0]
        for name in ("frequency_hz", "damping", "mass", "bone_distance"):
            if np.shape(getattr(self, name)) != (n,):
                raise ValueError(f"{name} must have shape ({n},), got {np.shape(getattr(self, name))}")
        oscillator_coefficients(self.frequency_hz, self.damping, 30.0)  # validates them
        if np.shape(self.regions) != (n, len(REGIONS)):
            raise ValueError(f"regions must have shape ({n}, {len(REGIONS)}), got {np.shape(self.regions)}")
        if np.shape(self.skin_weights)[0] != n:
            raise ValueError(f"skin_weights must have {n} rows, got {np.shape(self.skin_weights)}")

    @property
    def n_vertices(self) -> int:
        return int(self.gain.shape[0])

    @property
    def soft(self) -> np.ndarray:
        """(n,) bool: vertices of the soft regions (their weights sum to at least 0.5) that
        are not on the bone (gain > 0); the figures report offsets over these."""
        return (self.regions[:, :len(SOFT_REGIONS)].sum(1) >= 0.5) & (self.gain > 0)

    def on_learning_mesh(self, mesh, rest_vertices) -> SoftTissue:
        """These full-resolution parameters carried to a learning mesh.

        Parameters
        ----------
        mesh : data_tools.bodies.LearningMesh
        rest_vertices : (n, 3) array, the body's rest mesh on it (for the masses)
        """
        if mesh.n_full_vertices != self.n_vertices:
            raise ValueError(f"mesh must map to {self.n_vertices} full-resolution vertices, "
                             f"got {mesh.n_full_vertices}")

        def carry(a):
            return np.einsum("nk...,nk->n...", a[mesh.vertex_source], mesh.vertex_weights)

        return SoftTissue(
            gain=np.clip(carry(self.gain), 0.0, 1.0), frequency_hz=carry(self.frequency_hz),
            damping=carry(self.damping), regions=carry(self.regions),
            skin_weights=carry(self.skin_weights), mass=vertex_areas(rest_vertices, mesh.faces),
            bone_distance=carry(self.bone_distance), config=self.config)

    def _moving(self, parents):
        """Indices of the vertices with g > 0 (the others stay on the skin), the bones that
        move them with all their ancestors (`bone_quaternions` needs the chain to the root),
        the parents within that subset and the moving vertices' skinning weights on it as a
        sparse matrix (cached per rig)."""
        key = tuple(int(p) for p in parents)
        cache = self.__dict__.setdefault("_moving_cache", {})
        if key not in cache:
            import scipy.sparse

            moving = np.flatnonzero(self.gain > 0)
            W = self.skin_weights[moving]
            used = set(np.flatnonzero(np.abs(W).sum(0) > 0).tolist())
            for b in list(used):
                while 0 <= key[b] < b:  # parents come before children
                    b = key[b]
                    used.add(b)
            used = np.array(sorted(used), dtype=np.int64)
            pos = {int(b): i for i, b in enumerate(used)}
            sub = [pos[key[b]] if 0 <= key[b] < b else -1 for b in used]
            cache[key] = (moving, used, sub, scipy.sparse.csr_matrix(W[:, used]))
        return cache[key]

    def offsets(self, skinned, bone_rotations, fps: float, parents=None) -> np.ndarray:
        """Soft-tissue offsets x - s of a skinned sequence on this mesh.

        Parameters
        ----------
        skinned : (T, n, 3) array, metres
        bone_rotations : (T, nb, 3, 3) array
            The motion's world bone rotations (`data_tools.motion.Motion.rotations`).
        fps : float
        parents : (nb,) ints, optional
            Bone parents (default Anny's rig, from `data_tools.motions.reference_rig`).

        Returns
        -------
        (T, n, 3) float64 array
        """
        s = np.asarray(skinned)
        if s.ndim != 3 or s.shape[1:] != (self.n_vertices, 3):
            raise ValueError(f"skinned must have shape (T, {self.n_vertices}, 3), got {s.shape}")
        T = s.shape[0]
        if np.shape(bone_rotations)[:1] != (T,) or np.shape(bone_rotations)[1] != self.skin_weights.shape[1]:
            raise ValueError(f"bone_rotations must have shape ({T}, {self.skin_weights.shape[1]}, 3, 3), "
                             f"got {np.shape(bone_rotations)}")
        if self.gain.max() == 0:
            return np.zeros(s.shape)
        if parents is None:
            from data_tools.motions import reference_rig

            parents = reference_rig().parents
        cfg = self.config
        moving, bones, sub, W = self._moving(parents)
        rotations = np.take(bone_rotations, bones, axis=1)  # the bones that move the flesh
        q = _vertex_frames(bone_quaternions(rotations, sub), W)  # (4, T, m)
        path = np.take(s, moving, axis=1).astype(np.float64)
        shift = cyclic_shift(path, cfg.cyclic_tolerance_m)
        warm = 0
        if shift is not None:  # play the previous cycle first
            warm = T - 1
            path = np.concatenate([path[:-1] - shift, path])
            q = np.concatenate([q[:, :-1], q], axis=1)
        drive = smooth_paths(path, fps, cfg.drive_smoothing_s)  # (T', m, 3)
        drive = np.ascontiguousarray(drive.transpose(2, 0, 1))  # components first: (3, T', m)
        y = _lag(drive, fps, self.frequency_hz[moving], self.damping[moving], q)[:, warm:]
        g = self.gain[moving]
        if cfg.remove_mean:
            wgt = self.mass[moving] * g
            y -= (y @ (wgt / wgt.sum()))[..., None]
        out = np.zeros(s.shape)
        out[:, moving] = (g * y).transpose(1, 2, 0)
        return out


def vertex_areas(V, F) -> np.ndarray:
    """Lumped (barycentric) vertex areas (n,) of a triangle mesh, m^2."""
    V = np.asarray(V, dtype=np.float64)
    F = np.asarray(F, dtype=np.int64)
    area = 0.5 * np.linalg.norm(np.cross(V[F[:, 1]] - V[F[:, 0]], V[F[:, 2]] - V[F[:, 0]]), axis=1)
    return np.bincount(F.ravel(), weights=np.repeat(area / 3, 3), minlength=V.shape[0])


def _smoothstep(t):
    t = np.clip(t, 0.0, 1.0)
    return t * t * (3 - 2 * t)


def _window(x, lo, hi, edge):
    """1 inside [lo, hi], falling smoothly to 0 over ``edge`` outside."""
    return _smoothstep((x - lo) / edge + 1) * _smoothstep((hi - x) / edge + 1)


def _segment_distance(P, A, B):
    """Distance (k,) from points P (k, 3) to the nearest of the segments A-B (s, 3)."""
    AB = B - A
    best = np.full(P.shape[0], np.inf)
    for a, ab in zip(A, AB):
        d = P - a
        t = np.clip(d @ ab / max(ab @ ab, 1e-12), 0.0, 1.0)
        d -= t[:, None] * ab
        best = np.minimum(best, np.einsum("ij,ij->i", d, d))
    return np.sqrt(best)


def _adjacency(F, n):
    """Row-normalised (n, n) CSR matrix averaging each vertex with its mesh neighbours
    (itself included)."""
    import scipy.sparse

    F = np.asarray(F, dtype=np.int64)
    i = np.concatenate([F[:, 0], F[:, 1], F[:, 2], np.arange(n)])
    j = np.concatenate([F[:, 1], F[:, 2], F[:, 0], np.arange(n)])
    A = scipy.sparse.coo_matrix((np.ones(i.size), (i, j)), shape=(n, n)).tocsr()
    A = ((A + A.T) > 0).astype(np.float64)
    return (scipy.sparse.diags(1.0 / np.asarray(A.sum(1)).ravel()) @ A).tocsr()


_RIGID_BONES = ("neck", "head", "eye", "wrist", "finger", "metacarpal", "foot", "toe")
_SMALL_BONES = ("finger", "toe", "metacarpal", "eye")  # inside rigid regions (gain 0) anyway


@functools.lru_cache(maxsize=4)
def _rig_tables(model) -> dict:
    """What `soft_tissue` needs from Anny's model that does not depend on the phenotype
    (computed once per model): faces, skinning weights, their sums over bone groups, the
    skeleton's segments and the neighbour-averaging matrix."""
    import scipy.sparse

    labels = list(model.bone_labels)
    parents = [int(p) for p in model.bone_parents]
    F = model.faces.cpu().numpy().astype(np.int64)
    if F.shape[1] != 3:
        F = model.get_triangular_faces().cpu().numpy().astype(np.int64)
    idx = model.vertex_bone_indices.cpu().numpy()
    wts = model.vertex_bone_weights.double().cpu().numpy()
    n, nb = idx.shape[0], len(labels)
    skin = scipy.sparse.coo_matrix((wts.ravel(), (np.repeat(np.arange(n), idx.shape[1]),
                                                  idx.ravel())), shape=(n, nb)).toarray()
    skin /= skin.sum(1, keepdims=True)

    def bones(*names):
        return skin[:, [labels.index(b) for b in names]].sum(1)

    # the skeleton: segments from each bone head to its children's heads
    child = [c for c in range(1, nb) if 0 <= parents[c] < c and not labels[c].startswith(_SMALL_BONES)]
    return {
        "labels": labels, "faces": F, "skin": skin, "n": n,
        "segments": ([parents[c] for c in child], child),
        "adjacency": _adjacency(F, n),
        "torso": bones("root", "pelvis.L", "pelvis.R", "spine05", "spine04", "spine03",
                       "spine02", "spine01"),
        "hips": bones("root", "pelvis.L", "pelvis.R", "spine05", "upperleg01.L", "upperleg01.R"),
        "thigh": bones("upperleg01.L", "upperleg01.R", "upperleg02.L", "upperleg02.R"),
        "upper_arms": bones("upperarm01.L", "upperarm01.R", "upperarm02.L", "upperarm02.R"),
        "limbs": bones("lowerleg01.L", "lowerleg01.R", "lowerleg02.L", "lowerleg02.R",
                       "lowerarm01.L", "lowerarm01.R", "lowerarm02.L", "lowerarm02.R"),
        "rigid": skin[:, [i for i, b in enumerate(labels) if b.startswith(_RIGID_BONES)]].sum(1),
    }


def _rest_of(model, phenotype, config):
    """Checked config, full phenotype, rest vertices (n_full, 3) and bone heads (nb, 3)
    (read-only, shared with the build's rest meshes)."""
    from data_tools.bodies import rest_outputs
    from data_tools.posing import check_phenotype

    config = SoftTissueConfig() if config is None else config
    if not isinstance(config, SoftTissueConfig):
        raise TypeError(f"config must be a SoftTissueConfig, got {type(config).__name__}")
    validate_config(config)
    pheno = {k: 0.5 for k in ("gender", "age", "muscle", "weight", "height", "proportions")}
    pheno.update(check_phenotype(phenotype))
    V, heads = rest_outputs(model, pheno)
    return config, pheno, V, heads


def _tissue_arrays(tables, V, heads, pheno, cfg, rows=None) -> dict:
    """Per-vertex parameters (gain, frequency_hz, damping, regions, skin_weights,
    bone_distance) of the full-resolution vertices ``rows`` (default all), each vertex
    computed exactly as on the whole mesh (only the region smoothing looks at neighbours:
    the rings it needs are computed too)."""
    n = tables["n"]
    rows = np.arange(n) if rows is None else np.asarray(rows, dtype=np.int64)
    A = tables["adjacency"]
    ring = rows  # the vertices the smoothing passes read, rows first
    for _ in range(cfg.smoothing_passes):
        ring = np.union1d(ring, A[ring].indices)
    labels = tables["labels"]
    Vr = V[ring]

    # regions, before smoothing, on the ring
    e = cfg.edge_m
    H = {b: heads[labels.index(b)] for b in ("spine05", "spine02", "spine01", "upperleg01.L",
                                            "upperleg01.R", "neck01")}
    z_hip = 0.5 * (H["upperleg01.L"][2] + H["upperleg01.R"][2])
    spine = np.stack([heads[labels.index(f"spine0{k}")] for k in (5, 4, 3, 2, 1)] + [H["neck01"]])
    y_spine = np.interp(Vr[:, 2], spine[:, 2], spine[:, 1])  # the spine's depth at each height
    x_mid = np.interp(Vr[:, 2], spine[:, 2], spine[:, 0])
    front = _smoothstep((y_spine - Vr[:, 1] - cfg.front_margin_m) / e)  # bodies face -y
    back = _smoothstep((Vr[:, 1] - y_spine - cfg.front_margin_m) / e)
    lateral = _smoothstep((np.abs(Vr[:, 0] - x_mid) - 0.03) / e)  # away from the sternum
    torso, hips, thigh = (tables[k][ring] for k in ("torso", "hips", "thigh"))
    belly = torso * front * _window(Vr[:, 2], z_hip - 0.5 * e, H["spine02"][2], e)
    chest = torso * front * lateral * _window(Vr[:, 2], H["spine02"][2] + e,
                                              H["spine01"][2] + 0.5 * e, e)
    buttocks = hips * back * _window(Vr[:, 2], z_hip - 2.5 * e, H["spine05"][2] + e, e)
    thighs = np.clip(thigh - buttocks, 0.0, None)
    upper_arms = tables["upper_arms"][ring]
    rest_of_torso = np.clip(torso - belly - chest - buttocks, 0.0, None)
    other = tables["limbs"][ring] + rest_of_torso
    regions = np.stack([belly, chest, buttocks, thighs, upper_arms, other], axis=1)
    total = regions.sum(1, keepdims=True)
    regions = regions / np.maximum(total, 1.0)  # at most 1 in all

    # smoothing, back to the rows: each pass keeps the vertices the next one reads
    full = np.zeros((n, len(REGIONS)))
    full[ring] = regions
    for p in range(cfg.smoothing_passes, 0, -1):
        keep = rows
        for _ in range(p - 1):
            keep = np.union1d(keep, A[keep].indices)
        full[keep] = A[keep] @ full
    regions = full[rows] * np.clip(1.0 - 2.0 * tables["rigid"][rows], 0.0, 1.0)[:, None]
    # head, neck, hands, feet: rigid

    a, b = tables["segments"]
    dist = _segment_distance(V[rows], heads[a], heads[b])
    rel = np.array([cfg.relative_gain[r] for r in REGIONS])
    freq = np.array([cfg.frequency_hz[r] for r in REGIONS])
    zeta = np.array([cfg.damping[r] for r in REGIONS])
    wsum = regions.sum(1)
    share = np.where(wsum[:, None] > 0, regions / np.maximum(wsum, 1e-12)[:, None], 0.0)
    share[wsum == 0, REGIONS.index("other")] = 1.0  # rigid vertices: any valid oscillator
    scale = 1 + cfg.weight_scale * (pheno["weight"] - 0.5) + cfg.muscle_scale * (pheno["muscle"] - 0.5)
    depth = _smoothstep((dist - cfg.bone_clearance_m) / (cfg.soft_depth_m - cfg.bone_clearance_m))
    gain = np.clip(cfg.gain_max * max(scale, 0.0) * depth * (regions @ rel), 0.0, 1.0)
    return {"gain": gain, "frequency_hz": share @ freq, "damping": share @ zeta,
            "regions": regions, "skin_weights": tables["skin"][rows], "bone_distance": dist}


def soft_tissue(model, phenotype: dict | None = None,
                config: SoftTissueConfig | None = None) -> SoftTissue:
    """Full-resolution soft-tissue parameters of one Anny body from its rig and phenotype.

    Parameters
    ----------
    model : anny.Anny
    phenotype : dict of str -> float, optional
        Anny phenotype in [0, 1] (missing values 0.5).
    config : SoftTissueConfig, optional

    Returns
    -------
    SoftTissue on Anny's full-resolution mesh (n_full vertices)
    """
    config, pheno, V, heads = _rest_of(model, phenotype, config)
    tables = _rig_tables(model)
    return SoftTissue(**_tissue_arrays(tables, V, heads, pheno, config),
                      mass=vertex_areas(V, tables["faces"]), config=config)


def learning_soft_tissue(model, mesh, phenotype: dict | None = None,
                         config: SoftTissueConfig | None = None) -> SoftTissue:
    """``soft_tissue(model, phenotype, config).on_learning_mesh(mesh, rest)`` (``rest`` the
    body's rest mesh on ``mesh``), computed only at the full-resolution vertices the
    learning mesh interpolates from (about a quarter of them): the same numbers, to float
    round-off, 2-3x faster. What a dataset build uses, once per body.

    Parameters
    ----------
    model : anny.Anny
    mesh : data_tools.bodies.LearningMesh
    phenotype : dict of str -> float, optional
    config : SoftTissueConfig, optional

    Returns
    -------
    SoftTissue on the learning mesh
    """
    config, pheno, V, heads = _rest_of(model, phenotype, config)
    tables = _rig_tables(model)
    if mesh.n_full_vertices != tables["n"]:
        raise ValueError(f"mesh must map to {tables['n']} full-resolution vertices, "
                         f"got {mesh.n_full_vertices}")
    rows, where = np.unique(mesh.vertex_source, return_inverse=True)
    arrays = _tissue_arrays(tables, V, heads, pheno, config, rows)
    where = where.reshape(mesh.vertex_source.shape)

    def carry(a):
        return np.einsum("nk...,nk->n...", a[where], mesh.vertex_weights)

    carried = {k: carry(v) for k, v in arrays.items()}
    carried["gain"] = np.clip(carried["gain"], 0.0, 1.0)
    return SoftTissue(**carried, mass=vertex_areas(mesh.from_full(V), mesh.faces), config=config)
