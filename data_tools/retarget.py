"""Retarget DeepMimic clips onto the Anny rig by transferring global rotations.

Route: the two skeletons have
different rest poses and local frames, so local rotations are not copied. Instead

1. forward kinematics on the DeepMimic skeleton gives each link's *world* rotation
   Q_j(t) (:func:`data_tools.deepmimic.forward_kinematics`); DeepMimic's rest pose has
   every link frame aligned with the world, so Q_j is also its rotation from rest;
2. one change of basis ``DEEPMIMIC_TO_ANNY`` (C) takes DeepMimic's frame (y up, faces +x,
   right +z) to Anny's (z up, faces -y, left +x): G_j = C Q_j C^T;
3. each Anny limb bone first turns from Anny's A-pose to DeepMimic's rest pose (arms
   hanging down, legs straight), a fixed rest alignment A_c built swing-only along the
   chain (swing from the bone direction, twist carried from the parent), then follows
   the DeepMimic link: Delta_c(t) = G_j(t) A_c;
4. DeepMimic's single chest and neck joints are spread evenly over Anny's five spine
   and three neck bones (fractions of the rotation vector); bones without a DeepMimic
   counterpart (pelvis, clavicles, hands, fingers, toes, eyes) follow their parent;
5. root motion: the DeepMimic pelvis (= hip centre) trajectory is rotated by C, scaled
   by the leg-length ratio (Anny's :attr:`~data_tools.rig.AnnyRig.leg_length` over
   DeepMimic's 0.88 m), the DeepMimic floor y = 0 put on Anny's rest floor, and the
   first frame's horizontal position put under the rest pelvis.

The result is an analytic map, a few milliseconds per clip (no optimisation), in the
pose convention of :mod:`data_tools.rig`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from data_tools import deepmimic
from data_tools.motion import Motion
from data_tools.rig import AnnyRig, matrix_to_rotvec, rotvec_to_matrix
from smf_lite.geometry.rotations import smallest_rotation

# Columns: DeepMimic's x (forward), y (up), z (right) written in Anny's frame.
DEEPMIMIC_TO_ANNY = np.array([[0.0, 0.0, -1.0], [-1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])

SPINE = ("spine05", "spine04", "spine03", "spine02", "spine01")  # pelvis -> chest
NECK = ("neck01", "neck02", "neck03", "head")


@dataclass
class RetargetConfig:
    """Options of :func:`retarget_clip`."""

    arm_abduction_deg: float = 8.0  # arms rest this far out from straight down (no torso hits)
    leg_abduction_deg: float = 0.0  # legs rest this far out from vertical


def _limb_chains(side_dm: str, side: str, config: RetargetConfig):
    """(DeepMimic joint, Anny bones driven, Anny bone whose head ends the segment, target
    rest direction in Anny's frame) for the four limb segments of one side."""
    sign = 1.0 if side == "L" else -1.0  # left is +x
    arm = np.deg2rad(config.arm_abduction_deg)
    leg = np.deg2rad(config.leg_abduction_deg)
    arm_dir = np.array([sign * np.sin(arm), 0.0, -np.cos(arm)])
    leg_dir = np.array([sign * np.sin(leg), 0.0, -np.cos(leg)])
    return [
        (f"{side_dm}_hip", [f"upperleg01.{side}", f"upperleg02.{side}"], f"lowerleg01.{side}", leg_dir),
        (f"{side_dm}_knee", [f"lowerleg01.{side}", f"lowerleg02.{side}"], f"foot.{side}", leg_dir),
        (f"{side_dm}_shoulder", [f"upperarm01.{side}", f"upperarm02.{side}"], f"lowerarm01.{side}", arm_dir),
        (f"{side_dm}_elbow", [f"lowerarm01.{side}", f"lowerarm02.{side}", f"wrist.{side}"], f"wrist.{side}", arm_dir),
    ]  # fmt: skip


def rest_alignment(rig: AnnyRig, config: RetargetConfig | None = None) -> dict:
    """Fixed rotations A_c turning Anny's A-pose limbs into DeepMimic's rest pose.

    Swing-only along each chain: the thigh (upper arm) turns by the smallest rotation
    taking its rest direction to the target; the shin (forearm) first inherits that
    rotation, then swings its own, so no twist appears at the knee (elbow).

    Returns
    -------
    dict of str -> (3, 3) array
        For every driven limb bone label.
    """
    config = config or RetargetConfig()
    align = {}
    for side_dm, side in (("left", "L"), ("right", "R")):
        chains = _limb_chains(side_dm, side, config)
        for upper, lower in ((chains[0], chains[1]), (chains[2], chains[3])):
            A_parent = np.eye(3)
            for _, bones, end, target in (upper, lower):
                u = rig.heads[rig.index(end)] - rig.heads[rig.index(bones[0])]
                A = smallest_rotation(A_parent @ u, target) @ A_parent
                for b in bones:
                    align[b] = A
                A_parent = A
    return align


def retarget_clip(
    clip: deepmimic.DeepMimicClip, rig: AnnyRig, config: RetargetConfig | None = None
) -> Motion:
    """Retarget a DeepMimic clip onto an Anny rig (the module docstring gives the route).

    Parameters
    ----------
    clip : DeepMimicClip
        From :func:`data_tools.deepmimic.load_clip`.
    rig : AnnyRig
        Rest rig of the body the motion is made for (usually Anny's default phenotype);
        the rotations suit every body, the root motion scales with leg length when posed.
    config : RetargetConfig, optional

    Returns
    -------
    Motion
        ``source="mocap"``, ``category=clip.name``, ``fps=clip.fps``; rotations (T, nb, 3, 3)
        and root translation (T, 3) in the convention of :mod:`data_tools.rig`.
    """
    if not isinstance(clip, deepmimic.DeepMimicClip):
        raise TypeError(f"clip must be a DeepMimicClip; got {type(clip).__name__}")
    if not isinstance(rig, AnnyRig):
        raise TypeError(f"rig must be an AnnyRig; got {type(rig).__name__}")
    config = config or RetargetConfig()
    C = DEEPMIMIC_TO_ANNY
    Q, positions = deepmimic.forward_kinematics(clip)
    G = {name: C @ R @ C.T for name, R in Q.items()}  # (T, 3, 3) each, Anny frame
    T = clip.n_frames

    delta = np.full((T, rig.n_bones, 3, 3), np.nan)
    delta[:, 0] = G["root"]
    # Chest and neck spread over several Anny bones.
    for joint, parent_joint, bones in (("chest", "root", SPINE[:5]), ("neck", "chest", NECK[:3])):
        rel = matrix_to_rotvec(np.swapaxes(G[parent_joint], -1, -2) @ G[joint])  # (T, 3)
        for k, bone in enumerate(bones, start=1):
            delta[:, rig.index(bone)] = G[parent_joint] @ rotvec_to_matrix(rel * k / len(bones))
    delta[:, rig.index("head")] = G["neck"]
    align = rest_alignment(rig, config)
    for side_dm, side in (("left", "L"), ("right", "R")):
        for joint, bones, _, _ in _limb_chains(side_dm, side, config):
            for b in bones:
                delta[:, rig.index(b)] = G[joint] @ align[b]
        delta[:, rig.index(f"foot.{side}")] = G[f"{side_dm}_ankle"]
    for c in range(1, rig.n_bones):  # everything else follows its parent
        if np.isnan(delta[0, c, 0, 0]):
            delta[:, c] = delta[:, rig.parents[c]]

    # Root motion: the DeepMimic pelvis is the hip centre.
    offsets = deepmimic.joint_offsets()
    dm_leg = (
        np.linalg.norm(offsets["right_knee"])
        + np.linalg.norm(offsets["right_ankle"])
        + offsets["sole"]
    )
    scale = rig.leg_length / dm_leg
    hips = [rig.index(f"upperleg01.{s}") for s in ("L", "R")]
    hip_centre = rig.heads[hips].mean(0)
    p = positions["root"] @ C.T  # (T, 3) DeepMimic pelvis in Anny axes, floor at z = 0
    target = scale * p
    target[:, :2] += hip_centre[:2] - target[0, :2]
    target[:, 2] += rig.floor_z
    root = target + G["root"] @ (rig.heads[0] - hip_centre)
    return Motion(
        name=clip.name,
        category=clip.name,
        source="mocap",
        fps=clip.fps,
        rotations=delta.astype(np.float32),
        root_translation=(root - rig.heads[0]).astype(np.float32),
        leg_length=rig.leg_length,
    )
