"""Motion registry, looping and long blended sequences."""

import numpy as np
import pytest

from data_tools.motions import (
    Motion,
    concatenate,
    get_motion,
    heading,
    list_motions,
    long_sequence,
)
from data_tools.rig import posed_heads, rotvec_to_matrix


def test_registry_lists_mocap_and_procedural():
    mocap, proc = list_motions("mocap"), list_motions("procedural")
    assert len(mocap) == 15 and len(proc) >= 8
    assert list_motions() == mocap + proc
    with pytest.raises(ValueError, match="source must be"):
        list_motions("video")


def test_heading_reads_the_yaw():
    yaw = np.array([0.0, 0.5, -2.0, 3.0])
    R = rotvec_to_matrix(np.stack([np.zeros(4), np.zeros(4), yaw], 1))
    np.testing.assert_allclose(heading(R), yaw, atol=1e-12)
    # A pitched body (lying on its back) keeps its heading.
    lying = R @ rotvec_to_matrix(np.array([np.pi / 2, 0, 0]))
    np.testing.assert_allclose(heading(lying), yaw, atol=1e-12)


def test_long_sequence_of_4000_frames_is_continuous(model):
    pytest.importorskip("pybullet_data")
    names = ["mocap_walk", "mocap_run", "mocap_dance_a", "proc_jumping_jacks", "proc_knees"]
    seq = long_sequence(names, n_frames=4000, seed=7, model=model)
    assert seq.n_frames == 4000 and seq.source == "blend" and seq.fps == 30.0
    assert {s[0] for s in seq.segments} <= set(names) and len(seq.segments) > 10
    starts = [s[1] for s in seq.segments]
    assert starts == sorted(starts) and starts[0] == 0
    R = seq.rotations.astype(np.float64)
    np.testing.assert_allclose(np.linalg.det(R), 1.0, atol=1e-4)
    # No flips: per-frame bone-head motion stays within the clips' own (DeepMimic's run has
    # a 0.46 m hand jump between two of its frames; the seam test below is tighter).
    from data_tools.motions import reference_rig

    heads = posed_heads(reference_rig(model), R, seq.root_translation.astype(np.float64))
    step = np.linalg.norm(np.diff(heads, axis=0), axis=2).max(1)
    assert step.max() < 0.75, step.max()
    assert np.array_equal(seq.rotations, long_sequence(names, 4000, seed=7, model=model).rotations)


def test_get_motion_loops_and_crops(model):
    pytest.importorskip("pybullet_data")
    walk = get_motion("mocap_walk", model=model)
    crop = get_motion("mocap_walk", n_frames=10, model=model)
    np.testing.assert_array_equal(crop.rotations, walk.rotations[:10])
    loop = get_motion("mocap_walk", n_frames=3 * walk.n_frames, model=model)
    assert loop.n_frames == 3 * walk.n_frames and loop.source == "mocap"
    # Looping carries the root on: three cycles go about three times as far.
    forward = -(loop.root_translation[-1, 1] - loop.root_translation[0, 1])
    one = -(walk.root_translation[-1, 1] - walk.root_translation[0, 1])
    assert 2.9 * one < forward < 3.1 * one, (forward, one)


def test_concatenate_turns_the_next_piece_to_the_current_heading(model):
    a = get_motion("proc_walk", seed=0, n_frames=40, model=model)
    turned = Motion(**{**a.__dict__, "rotations": rotvec_to_matrix(np.array([0, 0, 1.0]))[None, None]
                       @ a.rotations, "segments": []})  # fmt: skip
    both = concatenate([turned, a], n_frames=70, crossfade=5)
    h = heading(both.rotations[:, 0].astype(np.float64))
    np.testing.assert_allclose(h[45:], 1.0, atol=0.05)  # the second piece walks on turned


def test_bad_inputs(model):
    with pytest.raises(ValueError, match="name must be one of"):
        get_motion("mocap_moonwalk", model=model)
    with pytest.raises(ValueError, match="n_frames must be a positive int"):
        get_motion("proc_walk", n_frames=0, model=model)
    with pytest.raises(ValueError, match="source must be one of"):
        Motion("x", "x", "video", 30.0, np.zeros((1, 2, 3, 3)), np.zeros((1, 3)), 1.0)
    with pytest.raises(ValueError, match=r"root_translation must have shape \(1, 3\)"):
        Motion("x", "x", "mocap", 30.0, np.zeros((1, 2, 3, 3)), np.zeros((2, 3)), 1.0)
    with pytest.raises(ValueError, match="names must be a non-empty list"):
        long_sequence([], 10)


def _max_step(rig, motion):
    heads = posed_heads(rig, motion.rotations.astype(float), motion.root_translation.astype(float))
    return np.linalg.norm(np.diff(heads, axis=0), axis=2).max(1)  # (T - 1,) metres per frame


def test_a_seam_from_arms_up_to_arms_down_is_smooth(model):
    """Jumping jacks cut with the hands over the head, then a walk (arms down): the seam
    moves no bone faster than the pieces themselves do."""
    from data_tools.motions import reference_rig

    rig = reference_rig(model)
    jacks = get_motion("proc_jumping_jacks", seed=0, n_frames=90, model=model)
    hands = posed_heads(rig, jacks.rotations.astype(float), jacks.root_translation.astype(float))
    top = int(np.argmax(hands[:, rig.index("wrist.L"), 2]))
    jacks = jacks.frames(0, top + 1)
    walk = get_motion("proc_walk", seed=0, n_frames=60, model=model)
    both = concatenate([jacks, walk], n_frames=jacks.n_frames + 50, crossfade=20)
    steps = _max_step(rig, both)
    own = max(_max_step(rig, jacks).max(), _max_step(rig, walk).max())
    assert steps.max() < own + 0.06, (steps.max(), own)
    np.testing.assert_array_equal(both.rotations[: jacks.n_frames], jacks.rotations)
