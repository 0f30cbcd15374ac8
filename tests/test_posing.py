"""Posing Anny bodies: rest round trip, agreement with Anny's own forward pass, chunking,
root scaling, input validation."""

import numpy as np
import pytest
import torch

from data_tools.motions import Motion, get_motion, reference_rig
from data_tools.posing import (
    pose_bodies,
    pose_body,
    posed_bone_heads,
    rest_body,
    rest_bone_heads,
    world_bone_poses,
)

CHILD = {"age": 0.3, "height": 0.3}


def _still(n_bones, T=3, shift=(0.0, 0.0, 0.0)):
    return Motion(
        name="still", category="still", source="procedural", fps=30.0,
        rotations=np.broadcast_to(np.eye(3), (T, n_bones, 3, 3)).copy(),
        root_translation=np.tile(np.asarray(shift, dtype=np.float32), (T, 1)),
        leg_length=1.0,
    )  # fmt: skip


def test_rest_body_shapes_and_identity_pose_is_the_rest_mesh(model):
    V, F = rest_body(model, CHILD)
    assert V.dtype == np.float32 and V.shape == (13718, 3)
    assert F.shape == (27420, 3) and F.min() == 0 and F.max() == len(V) - 1
    posed = pose_body(model, CHILD, _still(len(model.bone_labels)))
    np.testing.assert_allclose(posed, np.broadcast_to(V, posed.shape), atol=1e-6)
    # A pure root translation moves every vertex by it (scaled by leg length / 1.0).
    moved = pose_body(model, {}, _still(len(model.bone_labels), shift=(0.1, 0.0, 0.0)))
    rest, _ = rest_body(model, {})
    leg = reference_rig(model).leg_length
    np.testing.assert_allclose(
        moved[0] - rest, np.broadcast_to([0.1 * leg, 0, 0], rest.shape), atol=1e-5
    )


def test_pose_body_equals_annys_forward_with_world_poses(model):
    motion = get_motion("proc_jumping_jacks", seed=3, n_frames=6, model=model)
    ours = pose_body(model, CHILD, motion)
    W = world_bone_poses(model, CHILD, motion)  # (T, nb, 4, 4)
    with torch.no_grad():
        theirs = model(W, phenotype_kwargs=CHILD, pose_parameterization="world")["vertices"]
    np.testing.assert_allclose(ours, theirs.float().numpy(), atol=1e-5)


def test_chunking_does_not_change_the_result(model):
    motion = get_motion("proc_shake_arms", seed=1, n_frames=7, model=model)
    a = pose_body(model, {}, motion, batch=1)
    b, heads = pose_body(model, {}, motion, batch=64, return_heads=True)
    np.testing.assert_array_equal(a, b)
    np.testing.assert_allclose(heads, posed_bone_heads(model, {}, motion), atol=1e-6)
    both = pose_bodies(model, [{}, CHILD], motion)
    assert both.shape == (2, 7, 13718, 3)
    np.testing.assert_array_equal(both[0], a)


def test_root_motion_scales_with_leg_length(model):
    motion = get_motion("proc_walk", seed=0, n_frames=40, model=model)
    adult = posed_bone_heads(model, {}, motion)[:, 0]
    child = posed_bone_heads(model, CHILD, motion)[:, 0]
    h_adult, h_child = rest_bone_heads(model, {})[0], rest_bone_heads(model, CHILD)[0]
    from data_tools.posing import body_rig

    ratio = body_rig(model, CHILD).leg_length / body_rig(model, {}).leg_length
    assert 0.6 < ratio < 0.95
    np.testing.assert_allclose(child - h_child, ratio * (adult - h_adult), atol=1e-5)


def test_bad_inputs(model):
    motion = get_motion("proc_knees", n_frames=2, model=model)
    with pytest.raises(ValueError, match="phenotype key must be one of"):
        pose_body(model, {"hight": 0.5}, motion)
    with pytest.raises(ValueError, match=r"must lie in \[0, 1\]"):
        pose_body(model, {"age": 1.5}, motion)
    with pytest.raises(TypeError, match="phenotype must be a dict"):
        pose_body(model, [0.5], motion)
    with pytest.raises(TypeError, match="motion must be a data_tools.motion.Motion"):
        pose_body(model, {}, np.zeros((2, 104, 3, 3)))
    with pytest.raises(ValueError, match="batch must be a positive int"):
        pose_body(model, {}, motion, batch=0)
    with pytest.raises(ValueError, match="must have 104 bones"):
        pose_body(model, {}, _still(50))
