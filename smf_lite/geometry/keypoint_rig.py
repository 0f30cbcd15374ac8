"""The keypoint rig: linear blend skinning driven by keypoints, the baseline without
learning that a practitioner would reach for (method name ``keypoint_rig``;
:mod:`smf_lite.evaluation.baselines` lists it with the others), and where SMF's f_D
starts (``DeformationConfig.rig_prior``). Pure numpy, per frame.

It needs the keypoints *located on the target's rest mesh* (``rest_keypoints``, (K, 3))
and a *humanoid bone tree* keyed by keypoint names (`smf_lite.io.keypoints.HUMANOID_BONES`),
which the paper's SMF does without. The rig:

1. bones are segments between keypoints (22 bones for the 23 keypoints of the smf_lite
   datasets, a tree rooted at the pelvis);
2. skinning weights from the distance d_vb of each rest vertex v to each rest bone
   segment b: w_vb proportional to d_vb^-4, only the 4 nearest bones kept, normalised to
   sum to one; or (``KeypointRigConfig(weights="heat")``, it needs the faces) diffused
   over the surface from each vertex's nearest bone *seen from inside the body*, the
   "bone heat" of automatic rigging (:func:`heat_weights`): a big head's lower rim, close
   to the collar bones through the air, stays with the head;
3. per bone and frame a rotation R_b = twist * swing: the *swing* is the smallest
   rotation taking the rest bone direction to the posed one; the *twist* about the posed
   bone turns a *reference vector* (the difference of two other keypoints,
   :data:`TWIST_REFERENCES`) so that its component perpendicular to the bone matches the
   posed one. When the reference becomes (nearly) parallel to the bone it says nothing
   about the twist; there the target is blended (a smooth ramp on the sine of the angle,
   see :class:`KeypointRigConfig`) towards the next reference of the bone if it has
   several, and last towards its parent's rotation followed by the smallest turn onto the
   bone (the root bone's "parent" is the best-fit rotation of all keypoints). So the rig
   is continuous and a rigid motion of all keypoints gives exactly a rigid motion of the
   mesh;
4. linear blend skinning: X_v = sum_b w_vb (R_b (x_v - h_b) + h'_b), with h_b and h'_b the
   rest and posed bone heads.

On data made by a rig this does very well (the ground truth here is Anny's own linear
blend skinning, with painted weights); ``python benchmarks/baselines.py --preset small``
measures where it fails (under the armpits with raised arms, the head turning against
the shoulders, the thigh's twist: what no keypoint pins down).

Keypoint names and the bone tree are arguments, so this module does not depend on how a
dataset was built; the defaults are the 23 names and the stick figure of the smf_lite
datasets.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from smf_lite.geometry.keypoint_frames import frame_rotations
from smf_lite.geometry.rotations import axis_angle_matrix, smallest_rotation, unit
from smf_lite.io.keypoints import HUMANOID_BONES

__all__ = [
    "RIG_WEIGHTS",
    "TWIST_REFERENCES",
    "KeypointRig",
    "KeypointRigConfig",
    "RigBinding",
    "animate_on_sequence",
    "as_array",
    "best_fit_rotations",
    "check_shape",
    "closest_points_on_segments",
    "heat_weights",
    "like_input",
    "point_segment_distances",
]


TWIST_REFERENCES = {
    "spine": ("hip.R", "hip.L"),            # pelvis: the hip line
    "chest": ("shoulder.R", "shoulder.L"),  # torso: the shoulder line
    "neck": ("shoulder.R", "shoulder.L"),
    "head": ("shoulder.R", "shoulder.L"),
    "shoulder.L": ("chest", "neck"),        # clavicle: up the torso
    "elbow.L": ("elbow.L", "wrist.L"),      # upper arm: the forearm (elbow bend plane)
    "wrist.L": ("wrist.L", "hand.L"),       # forearm: the hand
    "hand.L": ("elbow.L", "wrist.L"),
    "hip.L": ("pelvis", "spine"),
    # no "knee.L": the thigh follows the pelvis (the foot turns on its own at the ankle,
    # and in the rest pose the shin is parallel to the thigh)
    "ankle.L": ("heel.L", "toe.L"),         # shin: where the foot points
    "toe.L": ("heel.L", "toe.L"),           # foot: its own length
    "heel.L": ("heel.L", "toe.L"),
    "shoulder.R": ("chest", "neck"),
    "elbow.R": ("elbow.R", "wrist.R"),
    "wrist.R": ("wrist.R", "hand.R"),
    "hand.R": ("elbow.R", "wrist.R"),
    "hip.R": ("pelvis", "spine"),
    "ankle.R": ("heel.R", "toe.R"),
    "toe.R": ("heel.R", "toe.R"),
    "heel.R": ("heel.R", "toe.R"),
}
"""Twist reference per bone, keyed by the bone's child keypoint: the vector
``keypoint[b] - keypoint[a]`` fixes the rotation about the bone axis. Chosen on the
``small`` training split: dropping any one of them raises its L2-V (the thighs have no
reference, since a foot reference there raises it)."""


RIG_WEIGHTS = ("distance", "heat")
"""The rig's skinning weights: inverse distance to the bones, or diffused on the surface."""


@dataclass
class KeypointRigConfig:
    """Settings of :class:`KeypointRig`."""

    weights: str = "distance"     # "distance": ~ distance^-power; "heat": diffused on the surface
    power: float = 4.0            # skinning weight of a bone ~ distance^-power
    top_k: int = 4                # bones that influence a vertex (the nearest ones)
    twist: bool = True            # False: swing only (bones never turn about their axis)
    twist_sine_low: float = 0.1   # reference nearly parallel to the bone below this sine:
    twist_sine_high: float = 0.3  # ... parent's twist used; above this: its own; ramp between
    min_distance: float = 1e-4    # metres; distances are clamped here (vertex on a bone)

    def __post_init__(self):
        if self.weights not in RIG_WEIGHTS:
            raise ValueError("KeypointRigConfig.weights should be 'distance' or 'heat', got "
                             f"{self.weights!r}")
        if not self.power > 0:
            raise ValueError(f"KeypointRigConfig.power must be > 0, got {self.power!r}")
        if not isinstance(self.top_k, int) or self.top_k < 1:
            raise ValueError(f"KeypointRigConfig.top_k must be a positive int, got {self.top_k!r}")
        if not 0 <= self.twist_sine_low < self.twist_sine_high <= 1:
            raise ValueError("KeypointRigConfig needs 0 <= twist_sine_low < twist_sine_high <= 1, "
                             f"got {self.twist_sine_low!r}, {self.twist_sine_high!r}")
        if not self.min_distance > 0:
            raise ValueError(f"KeypointRigConfig.min_distance must be > 0, got {self.min_distance!r}")


@dataclass
class RigBinding:
    """What :meth:`KeypointRig.bind` computes once per rest mesh.

    Attributes
    ----------
    rest_vertices : (n, 3) float64
    rest_keypoints : (K, 3) float64
    bone_index : (n, k) int64, the k = ``top_k`` bones of each vertex
    weights : (n, k) float64, their skinning weights (rows sum to one)
    """

    rest_vertices: np.ndarray
    rest_keypoints: np.ndarray
    bone_index: np.ndarray
    weights: np.ndarray


# ----------------------------------------------------------------------------- helpers


def as_array(x, name: str) -> np.ndarray:
    """torch tensor or array-like -> float64 numpy array (named error otherwise)."""
    if hasattr(x, "detach"):  # a torch tensor, on any device
        x = x.detach().cpu().numpy()
    try:
        return np.asarray(x, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise TypeError(f"`{name}` should be an array or tensor of numbers, got "
                        f"{type(x).__name__}") from exc


def check_shape(x: np.ndarray, name: str, shape: str, ok: bool) -> None:
    """A named error unless ``ok`` (the shape is ``shape``) and every value is finite."""
    if not ok:
        raise ValueError(f"`{name}` should have shape {shape}, got {tuple(x.shape)}")
    if not np.isfinite(x).all():
        raise ValueError(f"`{name}` contains NaN or inf ({int((~np.isfinite(x)).sum())} values)")


def _perpendicular(v: np.ndarray, axis: np.ndarray) -> np.ndarray:
    """Component of v perpendicular to the unit ``axis``, (..., 3)."""
    return v - (v * axis).sum(-1, keepdims=True) * axis


def _signed_angle(a: np.ndarray, b: np.ndarray, axis: np.ndarray) -> np.ndarray:
    """Angle turning unit a to unit b about the unit ``axis`` (all (..., 3) across it)."""
    return np.arctan2((np.cross(a, b) * axis).sum(-1), (a * b).sum(-1))


def _ramp(x: np.ndarray, low: float, high: float) -> np.ndarray:
    t = np.clip((x - low) / (high - low), 0.0, 1.0)
    return t * t * (3.0 - 2.0 * t)  # smoothstep: continuous slope at both ends


def best_fit_rotations(rest_points: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Rotation that best maps centred rest points onto centred points (Kabsch), per frame.

    Parameters
    ----------
    rest_points : (K, 3) array
    points : (T, K, 3) array

    Returns
    -------
    (T, 3, 3) proper rotations R minimising sum_j || R (p0_j - c0) - (p_j - c) ||^2.
    """
    R = frame_rotations(torch.as_tensor(np.asarray(points, dtype=np.float64)),
                        torch.as_tensor(np.asarray(rest_points, dtype=np.float64)))
    return R.numpy()


def point_segment_distances(points: np.ndarray, heads: np.ndarray, tails: np.ndarray) -> np.ndarray:
    """Euclidean distance of every point to every segment.

    Parameters
    ----------
    points : (n, 3) array
    heads, tails : (B, 3) arrays, segment end points

    Returns
    -------
    (n, B) array
    """
    return np.linalg.norm(points[:, None, :] - closest_points_on_segments(points, heads, tails),
                          axis=-1)


def closest_points_on_segments(points: np.ndarray, heads: np.ndarray,
                               tails: np.ndarray) -> np.ndarray:
    """(n, 3) points, (B, 3) segment heads and tails -> (n, B, 3): the point of every
    segment nearest to every point."""
    d = tails - heads                                                    # (B, 3)
    t = ((points[:, None, :] - heads[None]) * d[None]).sum(-1)           # (n, B)
    t = np.clip(t / np.maximum((d * d).sum(-1), 1e-24)[None], 0.0, 1.0)
    return heads[None] + t[..., None] * d[None]


def heat_weights(V: np.ndarray, F: np.ndarray, heads: np.ndarray, tails: np.ndarray,
                 candidates: int = 6, samples: int = 8) -> np.ndarray:
    """Skinning weights diffused over the surface ("bone heat"): (n, 3) rest vertices,
    (m, 3) faces, (B, 3) bone heads and tails -> (n, B) weights, rows summing to one.

    Each vertex's bone is the nearest one *visible* from it: the segment from the vertex
    to the bone's closest point stays inside the surface (``samples`` points on it, each
    with winding number above 1/2, among the ``candidates`` nearest bones; the nearest
    bone if none is). Each bone's weight w_b then solves ``(L + A H) w_b = A H p_b``:
    L the cotangent Laplacian, A the vertices' areas, p_b one where b is the vertex's
    bone, H = 1 / d^2 with d the distance to that bone, so the weights follow the bone
    near it and blend smoothly over joints, along the surface, not through the air.
    Scale-free: L and A H are both dimensionless."""
    import igl
    from scipy.sparse import diags
    from scipy.sparse.linalg import splu

    from .grad import laplacian
    from .mesh import vertex_areas

    closest = closest_points_on_segments(V, heads, tails)                      # (n, B, 3)
    d = np.linalg.norm(V[:, None] - closest, axis=-1)                          # (n, B)
    n, B = d.shape
    near = np.argsort(d, axis=1)[:, :min(candidates, B)]                      # (n, c)
    closest = np.take_along_axis(closest, near[..., None], axis=1)            # (n, c, 3)
    f = (np.arange(samples) + 0.5) / samples                                   # along v -> bone
    Q = V[:, None, None] + f[None, None, :, None] * (closest - V[:, None])[:, :, None]
    wn = igl.fast_winding_number(V, F, Q.reshape(-1, 3)).reshape(n, near.shape[1], samples)
    seen = (wn > 0.5).all(-1)                                                  # (n, c)
    pick = np.where(seen.any(1), seen.argmax(1), 0)         # nearest seen, else the nearest
    bone = near[np.arange(n), pick]
    dist = np.maximum(d[np.arange(n), bone], 1e-6 * np.ptp(V, axis=0).max())
    heat = vertex_areas(V, F) / dist ** 2
    solve = splu((laplacian(V, F) + diags(heat)).tocsc()).solve
    rhs = np.zeros((n, B))
    rhs[np.arange(n), bone] = heat
    w = np.clip(solve(rhs), 0.0, None)
    return w / np.maximum(w.sum(1, keepdims=True), 1e-300)


# ----------------------------------------------------------------------------- the rig


class KeypointRig:
    """Linear blend skinning driven by keypoints (method name ``keypoint_rig``).

    Caveat: unlike SMF it needs the keypoints located on the target's rest mesh
    (``rest_keypoints``) and a humanoid bone tree keyed by keypoint names (``bones``).
    See the module docstring for the algorithm.

    Parameters
    ----------
    keypoint_names : sequence of str, length K
        The order of the keypoints this rig reads (``dataset.keypoint_names``).
    bones : sequence of (parent, child) name pairs
        A tree (one parent per child, one root); default :data:`HUMANOID_BONES`.
    twist_references : mapping child name -> (a, b) names or a sequence of them, optional
        Twist reference(s) of each bone (``keypoint[b] - keypoint[a]``), preferred first;
        default :data:`TWIST_REFERENCES`. A bone without one follows its parent's twist.
    config : KeypointRigConfig, optional

    Examples
    --------
    >>> rig = KeypointRig(dataset.keypoint_names)                      # doctest: +SKIP
    >>> X = rig.animate(seq.rest_vertices, seq.faces, seq.keypoints,
    ...                 rest_keypoints=seq.rest_keypoints)             # doctest: +SKIP
    """

    per_frame = True  # no temporal state: its output is its own quasi-static prediction

    def __init__(self, keypoint_names, bones=HUMANOID_BONES, twist_references=None,
                 config: KeypointRigConfig | None = None):
        names = [str(n) for n in keypoint_names]
        if len(set(names)) != len(names):
            raise ValueError(f"`keypoint_names` has duplicates: {names}")
        self.keypoint_names = tuple(names)
        self.config = config if config is not None else KeypointRigConfig()
        refs = TWIST_REFERENCES if twist_references is None else dict(twist_references)
        index = {n: i for i, n in enumerate(names)}
        bones = [tuple(b) for b in bones]
        if not bones:
            raise ValueError("`bones` is empty: the rig needs at least one (parent, child) pair")
        for b in bones:
            if len(b) != 2:
                raise ValueError(f"`bones` entries should be (parent, child) pairs, got {b!r}")
            for n in b:
                if n not in index:
                    raise ValueError(f"`keypoint_names` lacks {n!r}, needed by bone {b!r} "
                                     f"(names given: {names})")
        children = [c for _, c in bones]
        if len(set(children)) != len(children):
            raise ValueError("`bones` is not a tree: a keypoint is the child of two bones")
        parent_of = {c: p for p, c in bones}
        roots = {p for p, _ in bones if p not in parent_of}
        if len(roots) != 1:
            raise ValueError(f"`bones` should form one tree with one root, got roots {sorted(roots)}")
        # bones in tree order (parents first) so each bone can read its parent's rotation
        order, placed = [], set(roots)
        pending = list(bones)
        while pending:
            ready = [b for b in pending if b[0] in placed]
            if not ready:
                raise ValueError(f"`bones` has a cycle among {pending}")
            for b in ready:
                order.append(b)
                placed.add(b[1])
                pending.remove(b)
        self.bones = tuple(order)
        bone_of_child = {c: i for i, (_, c) in enumerate(order)}
        self._head = np.array([index[p] for p, _ in order])
        self._tail = np.array([index[c] for _, c in order])
        self._parent = np.array([bone_of_child.get(p, -1) for p, _ in order])
        self._refs = []  # per bone: list of (i, j) keypoint index pairs, first = preferred
        for _, c in order:
            pairs = refs.get(c) or ()
            if len(pairs) == 2 and all(isinstance(n, str) for n in pairs):
                pairs = (pairs,)  # one pair given
            idx = []
            for pair in pairs:
                if len(pair) != 2:
                    raise ValueError(f"`twist_references[{c!r}]` should be a (a, b) pair of "
                                     f"names or a sequence of pairs, got {refs.get(c)!r}")
                for n in pair:
                    if n not in index:
                        raise ValueError(f"`keypoint_names` lacks {n!r}, needed by the twist "
                                         f"reference of bone ending at {c!r}")
                idx.append((index[pair[0]], index[pair[1]]))
            self._refs.append(idx)

    def __repr__(self):
        return f"KeypointRig({len(self.bones)} bones, {len(self.keypoint_names)} keypoints)"

    # ------------------------------------------------------------------ checks
    def _keypoints(self, keypoints, name: str, frames: bool) -> np.ndarray:
        K = len(self.keypoint_names)
        kp = as_array(keypoints, name)
        shape = f"(T, {K}, 3)" if frames else f"({K}, 3)"
        ok = kp.ndim == (3 if frames else 2) and kp.shape[-2:] == (K, 3)
        check_shape(kp, name, shape + f" in the order {list(self.keypoint_names)}", ok)
        if frames and kp.shape[0] < 1:
            raise ValueError(f"`{name}` has no frames")
        return kp

    # ------------------------------------------------------------------ binding
    def bind(self, rest_vertices, rest_keypoints, faces=None) -> RigBinding:
        """Skinning weights of a rest mesh (inverse distance to the bones, or diffused on
        the surface: ``config.weights``; top k).

        Parameters
        ----------
        rest_vertices : (n, 3) array or tensor
        rest_keypoints : (K, 3) array or tensor, the keypoints located on this rest mesh
        faces : (m, 3) int array or tensor; needed by ``weights="heat"``

        Returns
        -------
        RigBinding
        """
        V = as_array(rest_vertices, "rest_vertices")
        check_shape(V, "rest_vertices", "(n, 3)", V.ndim == 2 and V.shape[1] == 3 and len(V) > 0)
        P = self._keypoints(rest_keypoints, "rest_keypoints", frames=False)
        lengths = np.linalg.norm(P[self._tail] - P[self._head], axis=-1)
        if (lengths < 1e-6).any():
            b = self.bones[int(np.argmin(lengths))]
            raise ValueError(f"`rest_keypoints`: bone {b} has zero length in the rest pose")
        cfg = self.config
        if cfg.weights == "heat":
            if faces is None:
                raise ValueError("`faces`: KeypointRigConfig(weights='heat') diffuses the "
                                 "weights over the surface and needs the faces, got None")
            F = np.asarray(as_array(faces, "faces"), dtype=np.int64)
            check_shape(F, "faces", "(m, 3)", F.ndim == 2 and F.shape[1] == 3 and len(F) > 0)
            w = heat_weights(V, F, P[self._head], P[self._tail])
        else:
            d = point_segment_distances(V, P[self._head], P[self._tail])        # (n, B)
            w = np.maximum(d, cfg.min_distance) ** -cfg.power
        k = min(cfg.top_k, w.shape[1])
        idx = np.argsort(-w, axis=1)[:, :k]                                      # (n, k)
        wk = np.take_along_axis(w, idx, axis=1)
        return RigBinding(V, P, idx, wk / wk.sum(1, keepdims=True))

    # ------------------------------------------------------------------ posing
    def bone_rotations(self, rest_keypoints, keypoints) -> np.ndarray:
        """Per-bone rotations (swing, then twist) of every frame.

        Parameters
        ----------
        rest_keypoints : (K, 3) array
        keypoints : (T, K, 3) array

        Returns
        -------
        (T, B, 3, 3) rotations, bones in ``self.bones`` order.
        """
        P0 = self._keypoints(rest_keypoints, "rest_keypoints", frames=False)
        P = self._keypoints(keypoints, "keypoints", frames=True)
        cfg = self.config
        T, B = P.shape[0], len(self.bones)
        u0 = unit(P0[self._tail] - P0[self._head])                  # (B, 3) rest directions
        u = unit(P[:, self._tail] - P[:, self._head])               # (T, B, 3) posed
        swing = smallest_rotation(u0[None], u)                                  # (T, B, 3, 3)
        if not cfg.twist:
            return swing
        R = np.empty((T, B, 3, 3))
        whole = best_fit_rotations(P0, P)                            # (T, 3, 3)
        for b in range(B):  # tree order: the parent's rotation is ready
            S = swing[:, b]
            # the root's "parent" is the best-fit rotation of all keypoints
            parent = R[:, self._parent[b]] if self._parent[b] >= 0 else whole
            axis = u[:, b]
            # target direction, across the bone, of the swung rest vector r0: from the
            # last-resort parent rotation up through the references in priority order
            pairs = self._refs[b]
            r0 = np.cross(u0[b], [1.0, 0, 0] if abs(u0[b, 0]) < 0.9 else [0, 1.0, 0])  # across
            # the parent's rotation, then the smallest turn onto this bone's direction: it
            # maps u0 onto u, so it keeps r0's component across the bone whatever the pose
            follow = smallest_rotation(np.einsum("tij,j->ti", parent, u0[b]), axis) @ parent
            target = unit(_perpendicular(np.einsum("tij,j->ti", follow, r0), axis))
            for i, j in reversed(pairs):
                q0 = P0[j] - P0[i]                                           # (3,) rest
                q = P[:, j] - P[:, i]                                        # (T, 3) posed
                want = _perpendicular(q, axis)
                sine = np.linalg.norm(want, axis=-1) / np.maximum(np.linalg.norm(q, axis=-1),
                                                                  1e-12)
                sine0 = np.linalg.norm(_perpendicular(q0, u0[b])) / max(np.linalg.norm(q0), 1e-12)
                trust = _ramp(np.minimum(sine, sine0), cfg.twist_sine_low, cfg.twist_sine_high)
                # where this reference is trusted, the rest vector r0 should turn with it:
                # its swung image is turned by the angle that takes q0's swung image to q
                swung = _perpendicular(np.einsum("tij,j->ti", S, q0), axis)
                turn = _signed_angle(unit(swung), unit(want), axis)
                guess = unit(_perpendicular(np.einsum("tij,j->ti", axis_angle_matrix(axis, turn) @ S,
                                                       r0), axis))
                target = unit(trust[:, None] * guess + (1 - trust[:, None]) * target)
            have = unit(_perpendicular(np.einsum("tij,j->ti", S, r0), axis))  # swung rest ref
            R[:, b] = axis_angle_matrix(axis, _signed_angle(have, target, axis)) @ S
        return R

    def pose(self, binding: RigBinding, keypoints, rotations=None) -> np.ndarray:
        """Linear blend skinning of a bound mesh, (T, K, 3) keypoints -> (T, n, 3) float64;
        ``rotations``: the frames' :meth:`bone_rotations`, if already computed."""
        P = self._keypoints(keypoints, "keypoints", frames=True)
        R = (self.bone_rotations(binding.rest_keypoints, P) if rotations is None
             else np.asarray(rotations, dtype=np.float64))                     # (T, B, 3, 3)
        h0 = binding.rest_keypoints[self._head]                                # (B, 3)
        # per bone: x -> R_b x + t_b with t_b = h'_b - R_b h_b
        t = P[:, self._head] - np.einsum("tbij,bj->tbi", R, h0)                # (T, B, 3)
        # blend the affine maps per vertex first (k matrices per vertex), then apply once
        w = binding.weights                                                    # (n, k)
        M = np.einsum("nk,tnkij->tnij", w, R[:, binding.bone_index])           # (T, n, 3, 3)
        c = np.einsum("nk,tnki->tni", w, t[:, binding.bone_index])             # (T, n, 3)
        return np.einsum("tnij,nj->tni", M, binding.rest_vertices) + c

    def joint_rotations(self, rotations, root=None) -> np.ndarray:
        """Each bone's rotation relative to its parent's, ``R_parent^T R_b``, on the bone's
        child keypoint: (T, B, 3, 3) :meth:`bone_rotations` -> (T, K, 3, 3), the identity
        at the root keypoint. ``root`` (T, 3, 3): what the root bones are relative to
        (default the identity, the world)."""
        R = np.asarray(rotations, dtype=np.float64)
        T = R.shape[0]
        eye = np.broadcast_to(np.eye(3), (T, 3, 3))
        root = eye if root is None else np.asarray(root, dtype=np.float64)
        parent = np.concatenate([R, root[:, None]], axis=1)[:, self._parent]    # -1: root
        out = np.broadcast_to(np.eye(3), (T, len(self.keypoint_names), 3, 3)).copy()
        out[:, self._tail] = np.swapaxes(parent, -1, -2) @ R
        return out

    def animate(self, rest_vertices, faces, keypoints, *, rest_keypoints):
        """Animate a rest mesh with a keypoint sequence.

        Parameters
        ----------
        rest_vertices : (n, 3) array or tensor, metres
        faces : (m, 3) int array or tensor (unused by the rig; kept for the common surface)
        keypoints : (T, K, 3) array or tensor in ``keypoint_names`` order
        rest_keypoints : (K, 3) array or tensor, the same keypoints located on the rest mesh

        Returns
        -------
        (T, n, 3) float32 numpy array, or a torch tensor (float32, on the keypoints' device)
        when ``keypoints`` is a tensor.
        """
        binding = self.bind(rest_vertices, rest_keypoints, faces)
        X = self.pose(binding, keypoints).astype(np.float32)
        return like_input(X, keypoints)

    def animate_sequence(self, sequence, keypoints=None):
        """:meth:`animate` reading ``rest_vertices``, ``faces``, ``rest_keypoints`` (and,
        unless given, ``keypoints``) from a dataset sequence; how the evaluation calls it."""
        return animate_on_sequence(self, sequence, keypoints, "the keypoint rig")


def animate_on_sequence(method, sequence, keypoints, what: str):
    """``method.animate`` on a dataset sequence, with its rest keypoints."""
    if getattr(sequence, "rest_keypoints", None) is None:
        raise ValueError(f"`sequence` has no rest_keypoints: {what} needs the keypoints "
                         "located on the rest mesh")
    kp = sequence.keypoints if keypoints is None else keypoints
    return method.animate(sequence.rest_vertices, sequence.faces, kp,
                          rest_keypoints=sequence.rest_keypoints)


def like_input(X: np.ndarray, reference):
    """numpy in, numpy out; a torch tensor in, a tensor out on its device."""
    if hasattr(reference, "detach"):
        return torch.as_tensor(X, device=reference.device)
    return X
