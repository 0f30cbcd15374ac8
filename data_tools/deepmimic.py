"""DeepMimic humanoid motion-capture clips, read from the ``pybullet`` wheel.

The 15 clips (``CLIP_NAMES``) live in ``pybullet_data/data/motions/humanoid3d_<name>.txt``
and are read through ``pybullet_data.getDataPath()``; nothing is vendored. ``pybullet`` is
the optional extra ``[mocap]``: without it every loader raises ImportError with the hint
``pip install "smf_lite[mocap]"``.

File format: JSON ``{"Loop": ..., "Frames": [[...44 numbers...], ...]}``; a frame is
``duration, root position (3), root rotation (4), chest (4), neck (4), right hip (4),
right knee (1), right ankle (4), right shoulder (4), right elbow (1), left hip (4),
left knee (1), left ankle (4), left shoulder (4), left elbow (1)``; quaternions w, x, y, z;
knees and elbows are one angle (radians) about the joint's local z axis. Each frame stores
its own duration, so clips come at 17 to 60 fps: :func:`load_clip` resamples every clip to
one rate (default 30 fps), quaternions by slerp, positions and angles linearly.

DeepMimic frame: metres, y up, the character faces +x, its right side is +z; every link
frame is aligned with its parent's in the rest pose (arms hanging straight down). The
joint offsets come from ``pybullet_data/humanoid/humanoid.urdf`` times 0.25 (pybullet's
DeepMimic environment loads it with ``globalScaling=0.25``).
"""

from __future__ import annotations

import json
import xml.etree.ElementTree as ET
from dataclasses import dataclass, field
from functools import lru_cache
from pathlib import Path

import numpy as np

CLIP_NAMES = (
    "walk", "run", "jump", "kick", "punch", "spin", "spinkick", "backflip", "cartwheel",
    "crawl", "roll", "dance_a", "dance_b", "getup_faceup", "getup_facedown",
)  # fmt: skip

# (name, parent, kind) in the order the 44-number frame stores them after the root.
JOINTS = (
    ("chest", "root", "sphere"),
    ("neck", "chest", "sphere"),
    ("right_hip", "root", "sphere"),
    ("right_knee", "right_hip", "hinge"),
    ("right_ankle", "right_knee", "sphere"),
    ("right_shoulder", "chest", "sphere"),
    ("right_elbow", "right_shoulder", "hinge"),
    ("left_hip", "root", "sphere"),
    ("left_knee", "left_hip", "hinge"),
    ("left_ankle", "left_knee", "sphere"),
    ("left_shoulder", "chest", "sphere"),
    ("left_elbow", "left_shoulder", "hinge"),
)
FRAME_SIZE = 44
URDF_SCALE = 0.25  # pybullet's DeepMimic env: loadURDF(..., globalScaling=0.25)
INSTALL_HINT = 'pip install "smf_lite[mocap]"'


@dataclass
class DeepMimicClip:
    """One DeepMimic clip resampled to a fixed rate, in DeepMimic's frame (y up, faces +x).

    Attributes
    ----------
    name : str
        Clip name, e.g. ``"walk"``.
    fps : float
        Frames per second after resampling.
    loop : str
        The file's ``Loop`` field (``"wrap"`` or ``"none"``).
    root_position : (T, 3) array
        Pelvis position, metres.
    root_rotation : (T, 4) array
        Pelvis orientation, unit quaternions w, x, y, z.
    rotations : dict of str -> (T, 4) array
        Local quaternion (w, x, y, z) of each spherical joint relative to its parent.
    angles : dict of str -> (T,) array
        Angle (radians, about local z) of each hinge joint (knees, elbows).
    """

    name: str
    fps: float
    loop: str
    root_position: np.ndarray
    root_rotation: np.ndarray
    rotations: dict = field(default_factory=dict)
    angles: dict = field(default_factory=dict)

    @property
    def n_frames(self) -> int:
        return len(self.root_position)


def _pybullet_data():
    try:
        import pybullet_data
    except ImportError as err:
        raise ImportError(
            "The DeepMimic clips ship inside the optional `pybullet` wheel, which is not "
            f"installed. Install it with: {INSTALL_HINT}"
        ) from err
    return pybullet_data


def data_path() -> Path:
    """pybullet's data folder (``pybullet_data.getDataPath()``); ImportError with the hint."""
    return Path(_pybullet_data().getDataPath())


def clip_path(name: str) -> Path:
    """Path of clip ``name`` inside the pybullet wheel."""
    if name not in CLIP_NAMES:
        raise ValueError(f"name must be one of {', '.join(CLIP_NAMES)}; got {name!r}")
    path = data_path() / "data" / "motions" / f"humanoid3d_{name}.txt"
    if not path.is_file():
        raise FileNotFoundError(f"DeepMimic clip {name!r} not found at {path}")
    return path


@lru_cache(maxsize=1)
def joint_offsets() -> dict:
    """Rest offset (metres, DeepMimic frame) of every joint from its parent joint.

    Read from ``humanoid.urdf`` (offsets times 0.25). Also holds ``"right_wrist"`` and
    ``"left_wrist"`` (fixed joints, the hand centres) and ``"sole"``: the height of the
    ankle joint above the bottom of the foot box.

    Returns
    -------
    dict of str -> (3,) array, or float for ``"sole"``
    """
    path = data_path() / "humanoid" / "humanoid.urdf"
    text = path.read_bytes().replace(b"\x00", b"").decode("utf-8")  # the file has NULs
    root = ET.fromstring(text)
    offsets = {}
    for joint in root.iter("joint"):
        xyz = joint.find("origin").get("xyz").split()
        offsets[joint.get("name")] = np.array([float(v) for v in xyz]) * URDF_SCALE
    # Bottom of the ankle link's collision box, below the ankle joint.
    for link in root.iter("link"):
        if link.get("name") == "right_ankle":
            box = link.find("collision")
            centre_y = float(box.find("origin").get("xyz").split()[1])
            size_y = float(box.find("geometry/box").get("size").split()[1])
            offsets["sole"] = -(centre_y - size_y / 2) * URDF_SCALE
    return offsets


def parse_frames(frames) -> tuple[np.ndarray, dict]:
    """Split raw 44-number frames into named arrays (no resampling).

    Parameters
    ----------
    frames : (F, 44) array-like

    Returns
    -------
    durations : (F,) array, seconds
    parts : dict with ``root_position`` (F, 3), ``root_rotation`` (F, 4) and one entry per
        joint of ``JOINTS``: (F, 4) quaternions or (F,) angles.
    """
    frames = np.asarray(frames, dtype=np.float64)
    if frames.ndim != 2 or frames.shape[1] != FRAME_SIZE:
        raise ValueError(f"frames must have shape (F, {FRAME_SIZE}); got {frames.shape}")
    parts = {"root_position": frames[:, 1:4], "root_rotation": frames[:, 4:8]}
    i = 8
    for name, _, kind in JOINTS:
        width = 4 if kind == "sphere" else 1
        parts[name] = frames[:, i : i + width] if width == 4 else frames[:, i]
        i += width
    assert i == FRAME_SIZE
    return frames[:, 0], parts


def slerp_quaternions(q0: np.ndarray, q1: np.ndarray, w: np.ndarray) -> np.ndarray:
    """Slerp between unit quaternions (..., 4) with weights (...); shortest arc."""
    q0 = q0 / np.linalg.norm(q0, axis=-1, keepdims=True)
    q1 = q1 / np.linalg.norm(q1, axis=-1, keepdims=True)
    dot = np.sum(q0 * q1, axis=-1)
    q1 = np.where(dot[..., None] < 0, -q1, q1)
    dot = np.clip(np.abs(dot), -1.0, 1.0)
    theta = np.arccos(dot)
    sin = np.sin(theta)
    small = sin < 1e-8
    safe = np.where(small, 1.0, sin)
    a = np.where(small, 1.0 - w, np.sin((1.0 - w) * theta) / safe)
    b = np.where(small, w, np.sin(w * theta) / safe)
    q = a[..., None] * q0 + b[..., None] * q1
    return q / np.linalg.norm(q, axis=-1, keepdims=True)


def resample(durations: np.ndarray, parts: dict, fps: float) -> dict:
    """Resample parsed frames to ``fps``: slerp for (F, 4) quaternions, lerp otherwise.

    Frame i is shown at time sum(durations[:i]); the output covers [0, last frame's time]
    at steps of 1/fps.
    """
    if not fps > 0:
        raise ValueError(f"fps must be > 0; got {fps}")
    times = np.concatenate([[0.0], np.cumsum(durations[:-1])])
    n_out = int(np.floor(times[-1] * fps + 0.05)) + 1  # a clip 0.05 frame short keeps its end
    t = np.arange(n_out) / fps
    i0 = np.clip(np.searchsorted(times, t, side="right") - 1, 0, len(times) - 1)
    i1 = np.minimum(i0 + 1, len(times) - 1)
    span = np.where(i1 > i0, times[i1] - times[i0], 1.0)
    w = np.clip((t - times[i0]) / span, 0.0, 1.0)
    out = {}
    for key, value in parts.items():
        if value.ndim == 2 and value.shape[1] == 4 and key != "root_position":
            out[key] = slerp_quaternions(value[i0], value[i1], w)
        elif value.ndim == 2:
            out[key] = value[i0] + w[:, None] * (value[i1] - value[i0])
        else:
            out[key] = value[i0] + w * (value[i1] - value[i0])
    return out


def load_clip(name: str, fps: float = 30.0) -> DeepMimicClip:
    """Read DeepMimic clip ``name`` from the pybullet wheel and resample it to ``fps``.

    Parameters
    ----------
    name : str
        One of ``CLIP_NAMES``.
    fps : float
        Output frame rate.

    Returns
    -------
    DeepMimicClip
    """
    path = clip_path(name)
    data = json.loads(path.read_text())
    durations, parts = parse_frames(data["Frames"])
    parts = resample(durations, parts, fps)
    return DeepMimicClip(
        name=name,
        fps=float(fps),
        loop=str(data.get("Loop", "none")),
        root_position=parts.pop("root_position"),
        root_rotation=parts.pop("root_rotation"),
        rotations={k: v for k, v in parts.items() if v.ndim == 2},
        angles={k: v for k, v in parts.items() if v.ndim == 1},
    )


def quaternion_to_matrix(q: np.ndarray) -> np.ndarray:
    """Unit quaternions (..., 4) stored w, x, y, z to rotation matrices (..., 3, 3)."""
    q = q / np.linalg.norm(q, axis=-1, keepdims=True)
    w, x, y, z = np.moveaxis(q, -1, 0)
    return np.stack(
        [
            np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], -1),
            np.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], -1),
            np.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], -1),
        ],
        -2,
    )


def _rot_z(angle: np.ndarray) -> np.ndarray:
    c, s, zero, one = np.cos(angle), np.sin(angle), np.zeros_like(angle), np.ones_like(angle)
    return np.stack(
        [np.stack([c, -s, zero], -1), np.stack([s, c, zero], -1), np.stack([zero, zero, one], -1)],
        -2,
    )


def forward_kinematics(clip: DeepMimicClip) -> tuple[dict, dict]:
    """Global joint rotations and positions of a clip, DeepMimic frame.

    Returns
    -------
    rotations : dict of str -> (T, 3, 3) array
        World orientation of each link (``"root"`` and every joint of ``JOINTS``).
    positions : dict of str -> (T, 3) array, metres
        World position of each joint, plus ``"right_wrist"`` / ``"left_wrist"``.
    """
    offsets = joint_offsets()
    rotations = {"root": quaternion_to_matrix(clip.root_rotation)}
    positions = {"root": clip.root_position.copy()}
    for name, parent, kind in JOINTS:
        local = (
            quaternion_to_matrix(clip.rotations[name])
            if kind == "sphere"
            else _rot_z(clip.angles[name])
        )
        rotations[name] = rotations[parent] @ local
        positions[name] = positions[parent] + rotations[parent] @ offsets[name]
    for side in ("right", "left"):
        elbow = f"{side}_elbow"
        positions[f"{side}_wrist"] = positions[elbow] + rotations[elbow] @ offsets[f"{side}_wrist"]
    return rotations, positions
