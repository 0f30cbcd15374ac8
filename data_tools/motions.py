"""Motions on the Anny rig: a registry, looping and blending.

Every motion -- retargeted DeepMimic mocap (:mod:`data_tools.retarget`), procedural
(:mod:`data_tools.procedural`) or a blend of both -- is a :class:`~data_tools.motion.Motion`
(its own module, re-exported here): per-frame world
rotations of Anny's 104 bones relative to their rest orientations plus the pelvis
displacement, in the convention of :mod:`data_tools.rig` (Anny's frame: metres, z up,
facing -y, left on +x). Motions are body independent; :func:`data_tools.posing.pose_body`
turns one into vertices of any Anny body.

Registry names
--------------
``list_motions()`` gives ``"mocap_<clip>"`` for the 15 DeepMimic clips (``mocap_walk``,
``mocap_run``, ..., needs the ``[mocap]`` extra) and ``"proc_<category>"`` for the
procedural categories (``proc_walk``, ``proc_jumping_jacks``, ...). A motion's
``category`` is the bare name (``"walk"`` for both ``mocap_walk`` and ``proc_walk``), the
unit to hold out for an unseen-motion split. All motions are at ``DEFAULT_FPS`` = 30 fps
unless asked otherwise.
"""

from __future__ import annotations

from dataclasses import replace
from functools import lru_cache

import numpy as np

from data_tools import deepmimic
from data_tools.motion import DEFAULT_FPS, Motion  # re-exported: the registry's record
from data_tools.procedural import CATEGORIES, generate
from data_tools.retarget import retarget_clip
from data_tools.rig import (
    AnnyRig,
    anny_rig,
    local_from_world,
    matrix_to_rotvec,
    rotvec_to_matrix,
    world_from_local,
)

# --------------------------------------------------------------------------- reference rig

_RIG_CACHE: dict = {}


def reference_rig(model=None) -> AnnyRig:
    """Rest rig of Anny's default phenotype (every phenotype value 0.5), the body motions
    are made for. Builds ``anny.Anny()`` on first use unless ``model`` is given; cached."""
    if "rig" not in _RIG_CACHE:
        if model is None:
            import anny

            model = anny.Anny()
        _RIG_CACHE["rig"] = anny_rig(model, {})
    return _RIG_CACHE["rig"]


# --------------------------------------------------------------------------- registry


def list_motions(source: str | None = None) -> list[str]:
    """Registry names, optionally only those of one source (``"mocap"`` or ``"procedural"``).

    Listing needs neither pybullet nor Anny.
    """
    if source not in (None, "mocap", "procedural"):
        raise ValueError(f"source must be None, 'mocap' or 'procedural'; got {source!r}")
    names = []
    if source in (None, "mocap"):
        names += [f"mocap_{c}" for c in deepmimic.CLIP_NAMES]
    if source in (None, "procedural"):
        names += [f"proc_{c}" for c in CATEGORIES]
    return names


@lru_cache(maxsize=64)
def _mocap(clip: str, fps: float) -> Motion:
    motion = retarget_clip(deepmimic.load_clip(clip, fps=fps), reference_rig())
    motion = replace(motion, name=f"mocap_{clip}", segments=[])
    motion.rotations.setflags(write=False)  # shared by every caller of the cache
    motion.root_translation.setflags(write=False)
    return motion


def get_motion(
    name: str, seed: int = 0, n_frames: int | None = None, fps: float = DEFAULT_FPS, model=None
) -> Motion:
    """One motion from the registry.

    Parameters
    ----------
    name : str
        A name from :func:`list_motions`.
    seed : int
        Seeds the random amplitude, tempo and phase of procedural motions (mocap clips
        are deterministic and ignore it).
    n_frames : int, optional
        Length. Mocap: default the clip's own length; shorter crops, longer loops the
        clip (root motion continued, seams blended, see :func:`concatenate`). Procedural:
        default 120.
    fps : float
        Frame rate (mocap clips are resampled to it).
    model : anny.Anny, optional
        Used to get the reference rig the first time (else ``anny.Anny()`` is built).

    Returns
    -------
    Motion
    """
    if not isinstance(name, str) or name not in list_motions():
        raise ValueError(f"name must be one of {', '.join(list_motions())}; got {name!r}")
    if n_frames is not None and (not isinstance(n_frames, (int, np.integer)) or n_frames < 1):
        raise ValueError(f"n_frames must be a positive int or None; got {n_frames!r}")
    rig = reference_rig(model)
    if name.startswith("mocap_"):
        motion = _mocap(name[len("mocap_") :], float(fps))
        if n_frames is None or n_frames == motion.n_frames:
            return motion
        if n_frames < motion.n_frames:
            return motion.frames(0, n_frames)
        return concatenate([motion], n_frames, order=None, name=name, source="mocap")
    return generate(name[len("proc_") :], rig, n_frames or 120, fps=fps, seed=seed)


# --------------------------------------------------------------------------- blending


def heading(rotations_root: np.ndarray) -> np.ndarray:
    """Heading angle (radians about +z) of the root, from its rotation (T, 3, 3).

    0 when facing -y (Anny's rest). Read from the left axis (stays horizontal in flips and
    lying poses) or, where that is near vertical (cartwheels), from the forward axis.
    """
    left = rotations_root[:, :, 0]  # Delta applied to +x
    forward = -rotations_root[:, :, 1]  # Delta applied to -y
    psi_left = np.arctan2(left[:, 1], left[:, 0])
    psi_fwd = np.arctan2(forward[:, 1], forward[:, 0]) + np.pi / 2
    use_left = np.linalg.norm(left[:, :2], axis=1) >= np.linalg.norm(forward[:, :2], axis=1)
    return np.where(use_left, psi_left, psi_fwd)


def _rot_z(angle: float) -> np.ndarray:
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def _aligned(piece: Motion, rotations_end: np.ndarray, root_end: np.ndarray):
    """Turn and move ``piece`` about +z so its first frame has the heading and horizontal
    position of the given end frame. Returns (rotations, root_translation) float64."""
    yaw = heading(rotations_end[None, 0])[0] - heading(piece.rotations[:1, 0].astype(float))[0]
    Rz = _rot_z(yaw)
    rotations = Rz @ piece.rotations.astype(np.float64)  # every bone's world rotation
    root = piece.root_translation.astype(np.float64)
    moved = (root - root[0]) @ Rz.T
    moved[:, :2] += root_end[:2]
    moved[:, 2] = root[:, 2]
    return rotations, moved


def concatenate(
    motions: list[Motion],
    n_frames: int,
    order=None,
    crossfade: int = 20,
    name: str = "blend",
    source: str = "blend",
    category: str | None = None,
) -> Motion:
    """Play motions one after another until ``n_frames``, blending each seam.

    Each next piece is turned and moved about the vertical axis so that its first frame
    stands where and faces as the sequence's last frame, and it replaces that frame (a
    looping clip's last frame repeats its first). The pose jump left at the seam is taken
    out gradually: every joint rotation (relative to its parent) of the new piece is
    multiplied by the rotation from its first frame to the sequence's last frame, scaled
    from 1 down to 0 with smoothstep over ``crossfade`` frames; the pelvis height likewise.
    No frame of either piece is dropped or overlapped, so gait phases stay intact.

    Parameters
    ----------
    motions : list of Motion, same fps and leg_length, at least 2 frames each
    n_frames : int
    order : sequence of int, optional
        Indices into ``motions`` giving the play order, repeated as needed; default
        cycles through them.
    crossfade : int
        Frames over which a seam's pose difference fades out (>= 1).

    Returns
    -------
    Motion
        Exactly ``n_frames`` frames; ``segments`` lists (name, start, stop) of each piece.
    """
    if not motions:
        raise ValueError("motions must be a non-empty list of Motion")
    fps, leg = motions[0].fps, motions[0].leg_length
    for m in motions:
        if m.fps != fps or abs(m.leg_length - leg) > 1e-6:
            raise ValueError(
                f"motions must share fps and leg_length; got {m.name!r} at {m.fps} fps, "
                f"leg {m.leg_length:.4f} vs {fps} fps, leg {leg:.4f}"
            )
        if m.n_frames < 2:
            raise ValueError(f"motions must have at least 2 frames; {m.name!r} has {m.n_frames}")
    if crossfade < 1:
        raise ValueError(f"crossfade must be >= 1; got {crossfade}")
    order = list(order) if order is not None else list(range(len(motions)))
    parents = reference_rig().parents  # the Anny rig every motion here is made for
    rotations = [motions[order[0]].rotations.astype(np.float64)]
    root = [motions[order[0]].root_translation.astype(np.float64)]
    length = len(root[0])
    segments = [(motions[order[0]].name, 0, length)]
    k = 1
    while length < n_frames:
        piece = motions[order[k % len(order)]]
        k += 1
        R_new, t_new = _aligned(piece, rotations[-1][-1], root[-1][-1])
        fade = min(crossfade, piece.n_frames - 1)
        w = np.arange(fade + 1) / fade
        w = 1.0 - w * w * (3 - 2 * w)  # smoothstep from 1 down to 0
        # Offsets on joint (parent-relative) rotations: world rotations of a raised and a
        # lowered arm can be 180 degrees apart, where a rotation log is ill defined.
        L_new = local_from_world(parents, R_new[: fade + 1])
        L_end = local_from_world(parents, rotations[-1][-1:])[0]
        offset = matrix_to_rotvec(L_end @ np.swapaxes(L_new[0], -1, -2))  # (nb, 3)
        L_new = rotvec_to_matrix(w[:, None, None] * offset) @ L_new
        R_new[: fade + 1] = world_from_local(parents, L_new)
        t_new[: fade + 1, 2] += w * (root[-1][-1, 2] - t_new[0, 2])
        rotations.append(R_new[1:])
        root.append(t_new[1:])
        segments.append((piece.name, length, length + piece.n_frames - 1))
        length += piece.n_frames - 1
    rotations = np.concatenate(rotations)
    root = np.concatenate(root)
    return Motion(
        name=name,
        category=category or (motions[0].category if len(motions) == 1 else "blend"),
        source=source,
        fps=fps,
        rotations=rotations[:n_frames],
        root_translation=root[:n_frames],
        leg_length=leg,
        segments=[(n, a, min(b, n_frames)) for n, a, b in segments if a < n_frames],
    )


def long_sequence(
    names: list[str], n_frames: int = 4000, seed: int = 0, crossfade: int = 20, model=None
) -> Motion:
    """A long sequence (e.g. 4,000+ frames) looping and blending registry motions.

    The play order is drawn with ``numpy.random.default_rng(seed)`` (no motion twice in a
    row when there are several); procedural pieces get their own seeds from it too.

    Parameters
    ----------
    names : list of str
        Registry names (:func:`list_motions`).
    n_frames : int
    seed : int
    crossfade : int
        Frames over which each seam is blended (:func:`concatenate`).

    Returns
    -------
    Motion
        ``source="blend"``, ``name=f"long_{seed}"``; ``segments`` tells which piece plays
        where.
    """
    if not names:
        raise ValueError("names must be a non-empty list of registry names")
    if not isinstance(n_frames, (int, np.integer)) or n_frames < 1:
        raise ValueError(f"n_frames must be a positive int; got {n_frames!r}")
    rng = np.random.default_rng(seed)
    pieces, order, total, last = [], [], 0, None
    while total < n_frames:
        choices = [i for i in range(len(names)) if i != last] if len(names) > 1 else [0]
        i = int(rng.choice(choices))
        name = names[i]
        n = None if name.startswith("mocap_") else int(rng.integers(90, 180))
        piece = get_motion(name, seed=int(rng.integers(2**31)), n_frames=n, model=model)
        pieces.append(piece)
        order.append(len(pieces) - 1)
        total += piece.n_frames - 1
        last = i
    return concatenate(pieces, n_frames, order=order, crossfade=crossfade, name=f"long_{seed}")
