"""2D keypoints to 3D by geometry: the target's bone lengths, the camera and a pose bank.

One image of a body is ambiguous in depth, but much less than it looks. The target's rest
keypoints give the length L of every bone; a pinhole camera gives, for each 2D keypoint,
the ray it lies on. Then (`lift_keypoints`):

1. **Depth of the body.** A bone of length L whose ends lie on rays at angle theta fits
   only if its parent end is at most L / sin(theta) from the camera; the bone lying in the
   image plane reaches that bound. The body's own depth is small beside the camera's
   distance, so every bone's bound is taken as a bound on the pelvis depth: the third
   smallest over the bones (the smallest two absorb bones that look longer than their
   rest length, as keypoints on a bending joint do), median-filtered over 9 frames. It
   errs on the far side unless three bones lie in the image plane.
2. **Depth of each keypoint, up to a sign.** Walking the bone tree from the pelvis, the
   child of a bone lies on its ray at one of two depths, ``lam_p cos(theta) +- sqrt(L^2 -
   lam_p^2 sin^2(theta))``: nearer than the point of its ray closest to the parent, or
   farther (the classic foreshortening argument). Where the square root vanishes the
   bone lies across the ray and both choices agree.
3. **The signs**, 22 per frame, are what geometry alone cannot give. Two things choose
   them. A *pose bank* (`PoseBank`: the unit bone directions of the training motions'
   frames) turned about the vertical in 15 degree steps and seen from the camera: for
   each limb (an arm, a leg, the torso, each with the hip and shoulder bones that say
   which way the body faces), the nearest bank poses in the image give, per bone, how
   far the bone points along its child's ray, a cost for each sign. And time: per bone,
   a Viterbi pass over the frames prefers the signs whose bone direction changes with
   the smallest *acceleration*, so a limb that swings through the image plane goes on
   to the other side instead of bouncing back.

Keypoints from a pose estimator (a video) sit elsewhere on a joint than the target's
annotated keypoints, so some bones look longer in the image than any depth allows their
rest length to. ``fit_lengths=True`` first lengthens each such bone to the
`LENGTH_QUANTILE` of the lengths the clip needs of it (at step 1's depth), never
shortens one; on exact projections it costs a little (they need no fit), so it is for
estimated keypoints (``animate --video --lift`` uses it).

A pose estimator that also guesses depth (MediaPipe's 3D world landmarks: metres about the
hips, on the camera's axes) gives a second road, `place_world_keypoints`: keep each bone's
direction, give it the target's rest length (walking the bone tree from the pelvis), and
put the pelvis on its ray at step 1's depth (with ``fit_lengths``: the keypoints are
estimated). The depth comes from the image and the bone lengths, not from the estimated
pose: a pose whose limbs point a little wrong would, fitted to the image as a whole, sit
tens of centimetres too near or too far.

Step 1 alone also places a 2D model's meshes (`CameraPlacedSMF`): a 2D model puts the
mesh at its rest place plus a learned offset, since one image does not say how far away
the body is; the camera and the bone lengths do, so each frame is moved until the mesh's
pelvis (read off its own vertices near the rest pelvis keypoint) sits on the pelvis
pixel's ray at step 1's depth (`pelvis_on_ray`, `place_on_pelvis`).

`LiftedSMF` feeds the lifted keypoints to a 3D model: a 2D input animated by the 3D
model, placed in space by the depth of step 1. It needs what the 2D checkpoint does not:
the camera (focal length, image size, pose) and the keypoints located on the rest mesh.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
import torch
from scipy.ndimage import median_filter

from smf_lite.io.files import atomic_savez
from smf_lite.io.keypoints import HUMANOID_BONES

__all__ = ["CameraPlacedSMF", "LiftedSMF", "PoseBank", "bone_order", "lift_keypoints",
           "pelvis_on_ray", "place_on_pelvis", "place_world_keypoints", "with_rest_lengths"]

DEPTH_RANK = 2          # the pelvis depth is the (DEPTH_RANK + 1)-th smallest bone bound
DEPTH_FILTER = 9        # frames of the median filter on the pelvis depth
HEADING_STEP = 15.0     # degrees between the bank's turns about the vertical
NEIGHBOURS = 10         # bank poses that vote for each limb's signs
PRIOR_WEIGHT = 1.0      # the bank's sign cost against the temporal one
LENGTH_QUANTILE = 0.9   # fit_lengths: the quantile over frames of a bone's needed length
CHUNK = 128             # frames matched against the bank at once
PELVIS_BALL = 0.12      # metres: the rest vertices that say where a mesh's pelvis is
PELVIS_NEAREST = 16     # ... at least this many (the nearest) on a small mesh


def bone_order(names) -> list[tuple[int, int]]:
    """The humanoid bones as (parent, child) keypoint indices into ``names``, every parent
    before its children (from the pelvis), as :data:`HUMANOID_BONES` lists them."""
    names = list(names)
    missing = sorted({n for bone in HUMANOID_BONES for n in bone} - set(names))
    if missing:
        raise ValueError(f"`names`: lifting needs the 23 humanoid keypoints, {missing} missing")
    index = {n: i for i, n in enumerate(names)}
    return [(index[a], index[b]) for a, b in HUMANOID_BONES]


def _limb_groups(names, order) -> list[tuple[list[int], list[int]]]:
    """(bones whose signs a group chooses, bones its bank match reads) per limb: each arm
    and leg below the torso, and the torso; every match also reads the hip and shoulder
    bones, which say which way the body faces."""
    named = [(names[p], names[c]) for p, c in order]
    frame = [i for i, (a, b) in enumerate(named)
             if (a == "pelvis" and b.startswith("hip")) or (a == "chest" and b.startswith("shoulder"))]
    limbs = [[i for i, (a, b) in enumerate(named)
              if b.endswith(side) and a not in ("pelvis", "chest") and b.split(".")[0] in part]
             for side in (".L", ".R")
             for part in (("knee", "ankle", "toe", "heel"), ("elbow", "wrist", "hand"))]
    torso = [i for i in range(len(order)) if not any(i in g for g in limbs)]
    return [(g, sorted(set(g) | set(frame))) for g in limbs + [torso]]


class PoseBank:
    """Unit bone directions of many 3D poses, the prior that chooses the lifting's signs.

    Parameters
    ----------
    directions : (N, B, 3) float array, bone b of pose i as a unit vector (world frame,
        z up), bones in :func:`bone_order` of ``names``
    names : the K keypoint names the bones join
    """

    def __init__(self, directions, names):
        self.names = list(names)
        self.order = bone_order(self.names)
        d = np.asarray(directions, dtype=np.float32)
        if d.ndim != 3 or d.shape[1:] != (len(self.order), 3) or len(d) == 0:
            raise ValueError(f"`directions` should have shape (N, {len(self.order)}, 3), N >= 1, "
                             f"got {d.shape}")
        if not np.isfinite(d).all():
            raise ValueError("`directions` contains NaN or inf")
        self.directions = d

    @classmethod
    def from_keypoints(cls, motions, names, every: int = 2) -> PoseBank:
        """The bank of 3D keypoint motions, each (T, K, 3), one frame in ``every``."""
        order = bone_order(names)
        P, C = np.array(order).T
        out = []
        for X in motions:
            X = np.asarray(X, dtype=np.float64)[::every]
            v = X[:, C] - X[:, P]
            out.append(v / np.maximum(np.linalg.norm(v, axis=-1, keepdims=True), 1e-9))
        return cls(np.concatenate(out), names)

    def save(self, path) -> Path:
        """Write ``path`` (.npz) atomically: the directions (float16) and the names."""
        return atomic_savez(path, directions=self.directions.astype(np.float16),
                            names=np.array(self.names))

    @classmethod
    def load(cls, path) -> PoseBank:
        path = Path(path)
        if not path.is_file():
            raise FileNotFoundError(f"pose bank {path}: no such file")
        with np.load(path) as z:
            if "directions" not in z or "names" not in z:
                raise ValueError(f"pose bank {path}: expected arrays 'directions' and 'names', "
                                 f"got {sorted(z.files)}")
            return cls(z["directions"].astype(np.float32), [str(n) for n in z["names"]])

    def __len__(self):
        return len(self.directions)


def _rays(keypoints_2d: np.ndarray, camera) -> np.ndarray:
    """(T, K, 2) pixels -> (T, K, 3) unit rays in the camera frame (x right, y down, z
    forward; principal point at the image centre)."""
    x = (keypoints_2d[..., 0] - 0.5 * camera.width) / camera.focal
    y = (keypoints_2d[..., 1] - 0.5 * camera.height) / camera.focal
    d = np.stack([x, y, np.ones_like(x)], axis=-1)
    return d / np.linalg.norm(d, axis=-1, keepdims=True)


def _pelvis_depth(d, lengths, order) -> np.ndarray:
    """(T,) distance of the pelvis from the camera: step 1 of the module docstring."""
    bounds = []
    for (p, c), L in zip(order, lengths):
        cos = (d[:, p] * d[:, c]).sum(-1)
        bounds.append(L / np.sqrt(np.maximum(1.0 - cos ** 2, 1e-12)))
    bounds = np.sort(np.stack(bounds, axis=1), axis=1)
    depth = bounds[:, min(DEPTH_RANK, bounds.shape[1] - 1)]
    size = min(DEPTH_FILTER, len(depth) - (1 - len(depth) % 2))  # odd: a centred window
    return median_filter(depth, size=max(size, 1), mode="nearest")


def _sign_costs(bank: PoseBank, d, lengths, depth, camera, groups) -> np.ndarray:
    """(T, B, 2) cost of the near (0) and far (1) depth of each bone's child, from how far
    the nearest bank poses' bone points along the child's ray: a bone pointing away from
    the camera by a share a of its length charges a to the near choice, one pointing
    towards it charges the far one. Frames go in chunks (`CHUNK`) to bound the memory of
    the distance matrix (about 1 MB per frame)."""
    order = bank.order
    P, C = np.array(order).T
    q = d[..., :2] / d[..., 2:]                                  # normalised image coords
    seen = (q[:, C] - q[:, P]) * depth[:, None, None] / lengths[None, :, None]  # (T, B, 2)
    a = np.radians(np.arange(0.0, 360.0, HEADING_STEP))
    turns = np.zeros((len(a), 3, 3))
    turns[:, 0, 0], turns[:, 0, 1] = np.cos(a), -np.sin(a)
    turns[:, 1, 0], turns[:, 1, 1] = np.sin(a), np.cos(a)
    turns[:, 2, 2] = 1.0
    cand = np.einsum("hij,nbj->hnbi", camera.rotation() @ turns, bank.directions)
    cand = cand.reshape(-1, len(order), 3).astype(np.float32)    # (H N, B, 3), camera frame
    T = len(seen)
    along = np.zeros((T, len(order)))
    k = min(NEIGHBOURS, len(cand))
    for chosen, read in groups:
        A = torch.from_numpy(np.ascontiguousarray(cand[:, read, :2]).reshape(len(cand), -1))
        A2 = (A ** 2).sum(1)[None]
        for t in range(0, T, CHUNK):
            Q = torch.from_numpy(seen[t:t + CHUNK, read].reshape(-1, A.shape[1]).astype(np.float32))
            dist = (Q ** 2).sum(1)[:, None] + A2 - 2.0 * Q @ A.T
            nearest = torch.topk(dist, k, largest=False).indices.numpy()      # (t, k)
            along[t:t + CHUNK, chosen] = np.einsum(
                "tkbi,tbi->tb", cand[nearest][:, :, chosen], d[t:t + CHUNK, C[chosen]]) / k
    return PRIOR_WEIGHT * np.stack([np.maximum(along, 0.0), np.maximum(-along, 0.0)], axis=-1)


def _viterbi(unary: np.ndarray, bone: np.ndarray, scale: float) -> np.ndarray:
    """(T,) choices in {0, 1} minimising the unary (T, 2) costs plus the squared
    acceleration of the bone vectors ``bone`` (T, 2, 3) (one per choice) / scale^2."""
    T = len(unary)
    if T < 3:
        return unary.argmin(1)
    # acc[t, s0, s1, s2]: frames t, t+1, t+2 with choices s0, s1, s2
    acc = (bone[2:, None, None, :, :] - 2.0 * bone[1:-1, None, :, None, :]
           + bone[:-2, :, None, None, :])
    trans = (acc ** 2).sum(-1) / scale ** 2                          # (T-2, 2, 2, 2)
    cost = unary[0][:, None] + unary[1][None, :]                     # (s0, s1)
    back = np.zeros((T - 2, 2, 2), dtype=np.int64)
    for t in range(T - 2):
        total = cost[:, :, None] + trans[t]                          # (s0, s1, s2)
        back[t] = total.argmin(0)                                    # best s0 per (s1, s2)
        cost = total.min(0) + unary[t + 2][None, :]
    s1, s2 = np.unravel_index(np.argmin(cost), cost.shape)
    path = [s2, s1]
    for t in range(T - 3, -1, -1):
        path.append(back[t, path[-1], path[-2]])
    return np.array(path[::-1])


def _fitted_lengths(d, lengths, order) -> np.ndarray:
    """Bone lengths lengthened to what the clip needs of them (``fit_lengths``)."""
    depth = _pelvis_depth(d, lengths, order)
    out = lengths.copy()
    for b, ((p, c), L) in enumerate(zip(order, lengths)):
        cos = (d[:, p] * d[:, c]).sum(-1)
        needed = depth * np.sqrt(np.maximum(1.0 - cos ** 2, 0.0))
        out[b] = max(L, float(np.quantile(needed, LENGTH_QUANTILE)))
    return out


def _frames_of(a, name: str, K: int, D: int) -> np.ndarray:
    """``a`` as finite (T, K, D) float64 with T >= 1, or a ValueError naming ``name``."""
    a = np.asarray(a, dtype=np.float64)
    if a.ndim != 3 or a.shape[1:] != (K, D) or len(a) == 0:
        raise ValueError(f"`{name}` should have shape (T, {K}, {D}), got {a.shape}")
    if not np.isfinite(a).all():
        raise ValueError(f"`{name}` contains NaN or inf")
    return a


def _rest_of(rest_keypoints, K: int) -> np.ndarray:
    R = np.asarray(rest_keypoints, dtype=np.float64)
    if R.shape != (K, 3) or not np.isfinite(R).all():
        raise ValueError(f"`rest_keypoints` should be finite with shape ({K}, 3), got {R.shape}")
    return R


def _check_focal(camera) -> None:
    if not camera.focal > 0:
        raise ValueError(f"`camera`: focal length should be > 0 pixels, got {camera.focal!r}")


def lift_keypoints(keypoints_2d, camera, rest_keypoints, bank: PoseBank, *,
                   fit_lengths: bool = False) -> np.ndarray:
    """2D keypoints and a camera -> 3D keypoints with the target's bone lengths (module
    docstring).

    Parameters
    ----------
    keypoints_2d : (T, K, 2) pixels (u right, v down, origin top-left), ``bank.names`` order
    camera : a pinhole camera with ``focal``, ``width``, ``height`` (pixels), ``position``
        (3,) and ``rotation()`` (3, 3) world-to-camera (x right, y down, z forward), as
        ``data_tools.keypoints.Camera``
    rest_keypoints : (K, 3) the keypoints located on the target's rest mesh (metres), in
        ``bank.names`` order
    bank : PoseBank
    fit_lengths : bool
        Lengthen the bones the image says are longer (module docstring); for keypoints
        from a pose estimator.

    Returns
    -------
    (T, K, 3) float32, metres, world frame
    """
    K = len(bank.names)
    kp = _frames_of(keypoints_2d, "keypoints_2d", K, 2)
    R = _rest_of(rest_keypoints, K)
    _check_focal(camera)
    order = bank.order
    lengths = np.array([np.linalg.norm(R[c] - R[p]) for p, c in order])
    if lengths.min() <= 1e-6:
        p, c = order[int(lengths.argmin())]
        raise ValueError(f"`rest_keypoints`: bone ({bank.names[p]!r}, {bank.names[c]!r}) has "
                         "zero length")
    root = bank.names.index("pelvis")
    d = _rays(kp, camera)
    if fit_lengths:
        lengths = _fitted_lengths(d, lengths, order)
    depth = _pelvis_depth(d, lengths, order)
    unary = _sign_costs(bank, d, lengths, depth, camera, _limb_groups(bank.names, order))
    lam = np.zeros(kp.shape[:2])
    lam[:, root] = depth
    T = len(kp)
    for b, ((p, c), L) in enumerate(zip(order, lengths)):
        cos = (d[:, p] * d[:, c]).sum(-1)
        half = np.sqrt(np.maximum(L ** 2 - lam[:, p] ** 2 * (1.0 - cos ** 2), 0.0))
        depths = lam[:, p, None] * cos[:, None] + np.stack([-half, half], axis=1)  # (T, 2)
        bone = depths[..., None] * d[:, c, None, :] - (lam[:, p, None] * d[:, p])[:, None, :]
        choice = _viterbi(unary[:, b], bone, L)
        lam[:, c] = depths[np.arange(T), choice]
    X_cam = lam[..., None] * d
    return (X_cam @ camera.rotation() + np.asarray(camera.position)).astype(np.float32)


def with_rest_lengths(keypoints, rest_keypoints, names) -> np.ndarray:
    """(T, K, 3) keypoints whose every bone keeps its direction and takes its length from
    ``rest_keypoints`` (K, 3), walking :func:`bone_order` from the pelvis, which stays
    where it is."""
    X = np.asarray(keypoints, dtype=np.float64)
    R = np.asarray(rest_keypoints, dtype=np.float64)
    order = bone_order(names)
    out = X.copy()
    for p, c in order:
        bone = X[:, c] - X[:, p]
        norm = np.linalg.norm(bone, axis=-1, keepdims=True)
        if (norm <= 1e-9).any():
            raise ValueError(f"`keypoints`: bone ({names[p]!r}, {names[c]!r}) has zero length "
                             "in some frame, so it has no direction")
        out[:, c] = out[:, p] + np.linalg.norm(R[c] - R[p]) * bone / norm
    return out


def place_world_keypoints(world, keypoints_2d, camera, rest_keypoints, names) -> np.ndarray:
    """3D keypoints about the hips on the camera's axes (a pose estimator's depth guess,
    e.g. MediaPipe's world landmarks) -> keypoints in the scene with the target's bone
    lengths (module docstring).

    Parameters
    ----------
    world : (T, K, 3) metres, camera axes (x right, y down, z forward), any origin
    keypoints_2d : (T, K, 2) pixels of the same frames (u right, v down, origin top-left)
    camera : as for :func:`lift_keypoints`
    rest_keypoints : (K, 3) the keypoints located on the target's rest mesh (metres)
    names : the K keypoint names (the 23 humanoid ones)

    Returns
    -------
    (T, K, 3) float32, metres, world frame
    """
    K = len(names)
    W = _frames_of(world, "world", K, 3)
    kp = _frames_of(keypoints_2d, "keypoints_2d", K, 2)
    if len(W) != len(kp):
        raise ValueError(f"`world` has {len(W)} frames, `keypoints_2d` {len(kp)}")
    _check_focal(camera)
    rest = _rest_of(rest_keypoints, K)
    root = list(names).index("pelvis")
    body = with_rest_lengths(W, rest, names)                     # camera axes, rest lengths
    body = (body - body[:, root:root + 1]) @ camera.rotation()   # about the pelvis, world axes
    pelvis = pelvis_on_ray(kp, camera, rest, names, fit_lengths=True)
    return (body + pelvis[:, None, :]).astype(np.float32)


def pelvis_on_ray(keypoints_2d, camera, rest_keypoints, names, *,
                  fit_lengths: bool = False) -> np.ndarray:
    """(T, 3) the pelvis in the world frame, metres: on its pixel's ray at step 1's depth
    (module docstring), from the image and the target's bone lengths alone."""
    kp = np.asarray(keypoints_2d, dtype=np.float64)
    rest = np.asarray(rest_keypoints, dtype=np.float64)
    order = bone_order(names)
    d = _rays(kp, camera)
    lengths = np.array([np.linalg.norm(rest[c] - rest[p]) for p, c in order])
    if fit_lengths:
        lengths = _fitted_lengths(d, lengths, order)
    depth = _pelvis_depth(d, lengths, order)
    X_cam = depth[:, None] * d[:, list(names).index("pelvis")]
    return X_cam @ camera.rotation() + np.asarray(camera.position)


def place_on_pelvis(vertices, rest_vertices, rest_keypoints, names, pelvis) -> np.ndarray:
    """(T, n, 3) vertices moved, frame by frame, so that the mesh's pelvis sits at
    ``pelvis`` (T, 3). The mesh's pelvis is read off the vertices themselves: the mean of
    the rest vertices within `PELVIS_BALL` of the rest pelvis keypoint (the nearest
    `PELVIS_NEAREST` if fewer), less that mean's rest offset from the keypoint."""
    X = np.asarray(vertices, dtype=np.float64)
    V0 = np.asarray(rest_vertices, dtype=np.float64)
    p0 = np.asarray(rest_keypoints, dtype=np.float64)[list(names).index("pelvis")]
    dist = np.linalg.norm(V0 - p0, axis=1)
    near = np.flatnonzero(dist < PELVIS_BALL)
    if len(near) < PELVIS_NEAREST:
        near = np.argsort(dist)[:PELVIS_NEAREST]
    own = X[:, near].mean(1) - (V0[near].mean(0) - p0)                    # (T, 3)
    return (X + (np.asarray(pelvis, dtype=np.float64) - own)[:, None, :]).astype(np.float32)


class LiftedSMF:
    """A 3D model animated from 2D keypoints: :func:`lift_keypoints`, then ``model``.

    ``animate(rest_vertices, faces, keypoints_2d, camera=, rest_keypoints=)``; on a
    dataset sequence (``evaluate_methods``) ``animate_sequence`` reads the sequence's
    camera and rest keypoints.
    """

    per_frame = True

    def __init__(self, model, bank: PoseBank):
        if model.config.keypoint_dim != 3:
            raise ValueError("`model`: lifting feeds a 3D model, got one that reads "
                             f"{model.config.keypoint_dim}D keypoints")
        names = list(model.config.keypoint_names or [])
        if names != bank.names:
            raise ValueError(f"`bank`: its keypoints {bank.names[:3]}... differ from the model's "
                             f"{names[:3]}...")
        self.model, self.bank = model, bank
        self.config = _TwoD()

    def animate(self, rest_vertices, faces, keypoints_2d, *, camera, rest_keypoints,
                fit_lengths: bool = False, **kwargs):
        X = lift_keypoints(keypoints_2d, camera, rest_keypoints, self.bank,
                           fit_lengths=fit_lengths)
        if self.model.needs_rest_keypoints:  # a model on the keypoint rig reads them too
            kwargs.setdefault("rest_keypoints", rest_keypoints)
        with torch.no_grad():
            return np.asarray(self.model.animate(rest_vertices, faces, X, **kwargs))

    def animate_sequence(self, sequence, keypoints=None):
        kp = sequence.keypoints_2d if keypoints is None else keypoints
        return self.animate(sequence.rest_vertices, sequence.faces, kp,
                            camera=sequence.camera, rest_keypoints=sequence.rest_keypoints)


class CameraPlacedSMF:
    """A 2D model placed by the camera: ``model`` animates the 2D keypoints, and each
    frame is then moved so that the mesh's pelvis sits on its pixel's ray at the depth the
    target's bone lengths allow (:func:`pelvis_on_ray`, :func:`place_on_pelvis`). A 2D
    model alone puts the mesh at its rest place plus a learned offset: one image does not
    say how far away the body is, but the camera and the bone lengths do.

    ``animate(rest_vertices, faces, keypoints_2d, camera=, rest_keypoints=)``; on a
    dataset sequence ``animate_sequence`` reads the sequence's camera and rest keypoints.
    """

    per_frame = True

    def __init__(self, model):
        if model.config.keypoint_dim != 2:
            raise ValueError("`model`: camera placement moves a 2D model's meshes, got one "
                             f"that reads {model.config.keypoint_dim}D keypoints")
        self.names = list(model.config.keypoint_names or [])
        bone_order(self.names)  # the humanoid keypoints, or a ValueError naming those missing
        self.model = model
        self.config = model.config

    def animate(self, rest_vertices, faces, keypoints_2d, *, camera, rest_keypoints,
                fit_lengths: bool = False, **kwargs):
        with torch.no_grad():
            X = np.asarray(self.model.animate(rest_vertices, faces, keypoints_2d, **kwargs))
        pelvis = pelvis_on_ray(keypoints_2d, camera, rest_keypoints, self.names,
                               fit_lengths=fit_lengths)
        return place_on_pelvis(X, rest_vertices, rest_keypoints, self.names, pelvis)

    def animate_sequence(self, sequence, keypoints=None):
        kp = sequence.keypoints_2d if keypoints is None else keypoints
        return self.animate(sequence.rest_vertices, sequence.faces, kp,
                            camera=sequence.camera, rest_keypoints=sequence.rest_keypoints)


class _TwoD:
    keypoint_dim = 2
