"""Retargeting DeepMimic clips onto Anny: frames, floor contact, forward motion, left/right,
rigid bones, agreement with DeepMimic's own forward kinematics."""

import numpy as np
import pytest

pytest.importorskip("pybullet_data")

from data_tools import deepmimic
from data_tools.motions import get_motion, reference_rig
from data_tools.posing import pose_body, posed_bone_heads, rest_body
from data_tools.retarget import (
    DEEPMIMIC_TO_ANNY,
    RetargetConfig,
    rest_alignment,
    retarget_clip,
)
from data_tools.rig import posed_heads

BODIES = [{}, {"age": 0.3, "gender": 1.0, "height": 0.2}]  # default adult, short girl


@pytest.fixture(scope="module")
def rig(model):
    return reference_rig(model)


def _bone(model, label):
    return model.bone_labels.index(label)


def _left_axis(model, heads):
    """Body's left direction (T, 3) from hips and shoulders, horizontal part kept."""
    hips = heads[:, _bone(model, "upperleg01.L")] - heads[:, _bone(model, "upperleg01.R")]
    shoulders = heads[:, _bone(model, "upperarm01.L")] - heads[:, _bone(model, "upperarm01.R")]
    left = hips / np.linalg.norm(hips, axis=1, keepdims=True) + shoulders / np.linalg.norm(
        shoulders, axis=1, keepdims=True
    )
    return left / np.linalg.norm(left, axis=1, keepdims=True)


def test_change_of_basis_is_a_rotation_with_the_documented_axes():
    C = DEEPMIMIC_TO_ANNY
    np.testing.assert_allclose(C @ C.T, np.eye(3), atol=1e-12)
    assert np.isclose(np.linalg.det(C), 1.0)
    np.testing.assert_allclose(C @ [1, 0, 0], [0, -1, 0])  # DeepMimic forward -> Anny forward
    np.testing.assert_allclose(C @ [0, 1, 0], [0, 0, 1])  # up -> up
    np.testing.assert_allclose(C @ [0, 0, 1], [-1, 0, 0])  # DeepMimic right -> Anny right (-x)


def test_rest_alignment_hangs_limbs_straight(rig):
    config = RetargetConfig(arm_abduction_deg=0.0)
    align = rest_alignment(rig, config)
    for a, b in [("upperarm01", "lowerarm01"), ("lowerarm01", "wrist"),
                 ("upperleg01", "lowerleg01"), ("lowerleg01", "foot")]:  # fmt: skip
        for side in "LR":
            u = rig.heads[rig.index(f"{b}.{side}")] - rig.heads[rig.index(f"{a}.{side}")]
            d = align[f"{a}.{side}"] @ (u / np.linalg.norm(u))
            np.testing.assert_allclose(d, [0, 0, -1], atol=1e-9)
            R = align[f"{a}.{side}"]
            np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-9)


def test_walk_keeps_feet_on_the_floor_and_moves_forward(model):
    one_cycle = get_motion("mocap_walk", model=model)
    assert one_cycle.fps == 30.0 and one_cycle.n_frames >= 30
    motion = get_motion("mocap_walk", model=model, n_frames=2 * one_cycle.n_frames)  # looped
    foot = [_bone(model, f"foot.{s}") for s in "LR"]
    for body in BODIES:
        rest, _ = rest_body(model, body)
        floor = rest[:, 2].min()
        V = pose_body(model, body, motion)  # (T, n, 3)
        weights = model.vertex_bone_weights.cpu().numpy()
        indices = model.vertex_bone_indices.cpu().numpy()
        on_feet = np.isin(indices, foot + [i for i, l in enumerate(model.bone_labels)
                                           if l.startswith("toe")]) & (weights > 0.5)  # fmt: skip
        feet = on_feet.any(1)
        lowest = V[:, feet, 2].min(1) - floor  # (T,)
        # Walking has no flight phase: some foot touches the rest floor in every frame.
        assert np.all(np.abs(lowest) < 0.03), lowest
        # No other part of the body goes below the floor.
        assert V[:, :, 2].min() > floor - 0.03
        heads = posed_bone_heads(model, body, motion)
        left = _left_axis(model, heads[:1])[0]
        forward = np.cross(left, [0, 0, 1])
        displacement = heads[-1, 0] - heads[0, 0]
        assert displacement @ forward > 0.8, displacement


def test_all_clips_left_stays_left_and_limbs_follow_deepmimic(model, rig):
    """Every clip, two bodies: the left wrist is on the body's left in the first frame, and
    every limb of Anny points where the same limb of the DeepMimic skeleton points."""
    C = DEEPMIMIC_TO_ANNY
    # (Anny segment, DeepMimic segment, least cosine): the arms rest 8 degrees out; other
    # bodies than the reference differ by their own A-pose (up to 4 degrees here).
    limbs = [("upperarm01", "lowerarm01", "shoulder", "elbow", np.cos(np.deg2rad(10))),
             ("lowerarm01", "wrist", "elbow", "wrist", np.cos(np.deg2rad(10))),
             ("upperleg01", "lowerleg01", "hip", "knee", np.cos(np.deg2rad(6))),
             ("lowerleg01", "foot", "knee", "ankle", np.cos(np.deg2rad(6)))]  # fmt: skip
    for name in deepmimic.CLIP_NAMES:
        clip = deepmimic.load_clip(name)
        motion = retarget_clip(clip, rig)
        _, dm = deepmimic.forward_kinematics(clip)
        for body in BODIES:
            heads = posed_bone_heads(model, body, motion)  # (T, nb, 3)
            left = _left_axis(model, heads[:1])[0]
            chest = heads[0, _bone(model, "spine01")]
            wrist_l = heads[0, _bone(model, "wrist.L")] - chest
            assert wrist_l @ left > 0.05, (name, body, wrist_l @ left)
            for a, b, dm_a, dm_b, least in limbs:
                for side, dm_side in (("L", "left"), ("R", "right")):
                    anny = (
                        heads[:, _bone(model, f"{b}.{side}")]
                        - heads[:, _bone(model, f"{a}.{side}")]
                    )
                    ref = (dm[f"{dm_side}_{dm_b}"] - dm[f"{dm_side}_{dm_a}"]) @ C.T
                    cos = (
                        np.sum(anny * ref, 1)
                        / np.linalg.norm(anny, axis=1)
                        / np.linalg.norm(ref, axis=1)
                    )
                    assert cos.min() > least, (name, side, a, cos.min())


def test_bone_lengths_are_preserved(model, rig):
    for name in ("walk", "cartwheel", "backflip", "crawl"):
        motion = retarget_clip(deepmimic.load_clip(name), rig)
        heads = posed_bone_heads(model, BODIES[1], motion)  # (T, nb, 3)
        parents = np.asarray(model.bone_parents[1:])
        lengths = np.linalg.norm(heads[:, 1:] - heads[:, parents], axis=2)  # (T, nb - 1)
        assert np.abs(lengths - lengths[0]).max() < 1e-4
        # And they are the rest lengths of that body.
        from data_tools.posing import rest_bone_heads

        h = rest_bone_heads(model, BODIES[1])
        np.testing.assert_allclose(
            lengths[0], np.linalg.norm(h[1:] - h[parents], axis=1), atol=1e-5
        )


def test_retarget_rotations_are_rotations_and_numpy_fk_matches(model, rig):
    motion = retarget_clip(deepmimic.load_clip("dance_a"), rig)
    R = motion.rotations.astype(np.float64)
    np.testing.assert_allclose(
        R @ np.swapaxes(R, -1, -2), np.broadcast_to(np.eye(3), R.shape), atol=1e-5
    )
    np.testing.assert_allclose(np.linalg.det(R), 1.0, atol=1e-5)
    ours = posed_heads(rig, R, motion.root_translation.astype(np.float64))
    np.testing.assert_allclose(ours, posed_bone_heads(model, {}, motion), atol=1e-5)


def test_retarget_rejects_bad_inputs(rig):
    with pytest.raises(TypeError, match="clip must be a DeepMimicClip"):
        retarget_clip("walk", rig)
    with pytest.raises(TypeError, match="rig must be an AnnyRig"):
        retarget_clip(deepmimic.load_clip("walk"), None)
