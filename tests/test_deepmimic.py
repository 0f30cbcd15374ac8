"""DeepMimic clip parsing, resampling, forward kinematics and the missing-pybullet hint."""

import json
import sys

import numpy as np
import pytest

from data_tools import deepmimic


def test_missing_pybullet_gives_the_install_hint(monkeypatch):
    monkeypatch.setitem(sys.modules, "pybullet_data", None)  # import now raises ImportError
    with pytest.raises(ImportError, match=r'pip install "smf_lite\[mocap\]"'):
        deepmimic.load_clip("walk")
    with pytest.raises(ImportError, match="smf_lite"):
        deepmimic.joint_offsets.__wrapped__()
    # Listing motions needs neither pybullet nor anny.
    from data_tools.motions import list_motions

    assert "mocap_walk" in list_motions() and "proc_walk" in list_motions()


pytest.importorskip("pybullet_data")


def test_every_clip_loads_at_one_rate():
    for name in deepmimic.CLIP_NAMES:
        raw = json.loads(deepmimic.clip_path(name).read_text())["Frames"]
        durations = np.array([f[0] for f in raw])
        clip = deepmimic.load_clip(name, fps=30.0)
        assert clip.fps == 30.0
        assert clip.n_frames == int(np.floor(durations[:-1].sum() * 30 + 0.05)) + 1
        for q in [clip.root_rotation, *clip.rotations.values()]:
            np.testing.assert_allclose(np.linalg.norm(q, axis=1), 1.0, atol=1e-9)
        assert set(clip.rotations) | set(clip.angles) == {j for j, _, _ in deepmimic.JOINTS}
        assert 0.05 < clip.root_position[0, 1] < 1.0  # pelvis height (lying in getup), metres
    assert len(deepmimic.CLIP_NAMES) == 15


def test_resampling_at_the_native_rate_reproduces_the_frames():
    raw = np.array(json.loads(deepmimic.clip_path("walk").read_text())["Frames"])
    durations, parts = deepmimic.parse_frames(raw)
    native = 1.0 / durations[0]
    out = deepmimic.resample(durations, parts, native)
    assert len(out["root_position"]) == len(raw)
    np.testing.assert_allclose(out["root_position"], raw[:, 1:4], atol=1e-5)
    q = out["left_shoulder"]
    ref = parts["left_shoulder"] / np.linalg.norm(parts["left_shoulder"], axis=1, keepdims=True)
    np.testing.assert_allclose(np.abs(np.sum(q * ref, 1)), 1.0, atol=1e-6)  # q or -q


def test_slerp_quaternions_halfway_and_shortest_arc():
    identity = np.array([1.0, 0, 0, 0])
    z90 = np.array([np.cos(np.pi / 4), 0, 0, np.sin(np.pi / 4)])
    half = deepmimic.slerp_quaternions(identity, z90, np.array(0.5))
    np.testing.assert_allclose(half, [np.cos(np.pi / 8), 0, 0, np.sin(np.pi / 8)], atol=1e-12)
    flipped = deepmimic.slerp_quaternions(identity, -z90, np.array(0.5))  # same rotation
    np.testing.assert_allclose(flipped, half, atol=1e-12)
    R = deepmimic.quaternion_to_matrix(z90)
    np.testing.assert_allclose(R @ [1, 0, 0], [0, 1, 0], atol=1e-12)


def test_skeleton_and_forward_kinematics():
    offsets = deepmimic.joint_offsets()
    np.testing.assert_allclose(offsets["right_knee"], [0, -1.686184 * 0.25, 0])
    assert offsets["right_hip"][2] > 0 > offsets["left_hip"][2]  # right side is +z
    assert 0.04 < offsets["sole"] < 0.06
    clip = deepmimic.load_clip("walk")
    _, positions = deepmimic.forward_kinematics(clip)
    # The walk goes about 1.24 m along +x.
    assert 1.1 < positions["root"][-1, 0] - positions["root"][0, 0] < 1.4
    # Rigid links: thigh length constant.
    thigh = np.linalg.norm(positions["left_knee"] - positions["left_hip"], axis=1)
    np.testing.assert_allclose(thigh, np.linalg.norm(offsets["left_knee"]), atol=1e-12)
    # Ankles stay close to the floor (y up) in a walk: sole within a few cm of y = 0.
    lowest = np.minimum(positions["left_ankle"][:, 1], positions["right_ankle"][:, 1])
    assert np.all(np.abs(lowest - offsets["sole"]) < 0.04)


def test_bad_inputs():
    with pytest.raises(ValueError, match="name must be one of"):
        deepmimic.load_clip("moonwalk")
    with pytest.raises(ValueError, match=r"frames must have shape \(F, 44\)"):
        deepmimic.parse_frames(np.zeros((3, 43)))
    with pytest.raises(ValueError, match="fps must be > 0"):
        deepmimic.load_clip("walk", fps=0)
