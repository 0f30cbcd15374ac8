"""Turned views: the motion turns as a whole, the rest mesh stays, the 2D is what a camera sees."""
import numpy as np
import pytest

from data_tools.dataset import load_dataset
from data_tools.keypoints import project
from data_tools.views import TurnedSequence, turn_matrix
from smf_lite.training.data import turned_views


@pytest.fixture(scope="module")
def sequences():
    ds = load_dataset("tiny", build_if_missing=True, progress=False)
    return list(ds.split("train"))[:2]


def test_turn_matrix_is_a_rotation_about_up():
    R = turn_matrix(90)
    np.testing.assert_allclose(R @ [1, 0, 0], [0, 1, 0], atol=1e-12)
    np.testing.assert_allclose(R @ [0, 0, 1], [0, 0, 1], atol=1e-12)
    np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-12)


def test_turned_copy_turns_the_motion_rigidly_and_keeps_the_rest_mesh(sequences):
    seq = sequences[0]
    turned = seq.turned(90)
    assert isinstance(turned, TurnedSequence) and turned.turned(-90).degrees == 0
    assert turned.id.endswith("@turn90") and turned.body == seq.body
    assert turned.n_frames == seq.n_frames
    np.testing.assert_array_equal(turned.rest_vertices, seq.rest_vertices)
    np.testing.assert_array_equal(turned.faces, seq.faces)
    # distances within each frame are kept: the whole motion turned as one rigid body
    for a, b in ((turned.vertices, seq.vertices), (turned.keypoints, seq.keypoints)):
        da = np.linalg.norm(a[:, :5, None] - a[:, None, :5], axis=-1)
        db = np.linalg.norm(b[:, :5, None] - b[:, None, :5], axis=-1)
        np.testing.assert_allclose(da, db, atol=1e-5)
    # about the vertical axis through the first pelvis position: heights unchanged, the
    # pelvis's first position fixed, the rest of the body moved
    np.testing.assert_allclose(turned.vertices[..., 2], seq.vertices[..., 2], atol=1e-6)
    np.testing.assert_allclose(turned.keypoints[0, 0, :2], seq.keypoints[0, 0, :2], atol=1e-5)
    assert np.abs(turned.vertices - seq.vertices).max() > 0.1
    # the root's travel turns with the motion, from the same rest position
    travel = seq.keypoints[:, 0] - seq.keypoints[0, 0]
    np.testing.assert_allclose(turned.root_translation - turned.root_translation[0],
                               travel @ turn_matrix(90).T, atol=1e-5)
    np.testing.assert_allclose(turned.root_translation[0], seq.root_translation[0], atol=1e-5)
    # what it cannot turn it refuses, naming what it has
    with pytest.raises(AttributeError, match="a turned sequence has no 'load'"):
        turned.load()
    if seq.skinned_vertices is not None:
        dyn = turned.vertices - turned.skinned_vertices
        ref = (seq.vertices - seq.skinned_vertices) @ turn_matrix(90).T
        np.testing.assert_allclose(dyn, ref, atol=1e-5)


def test_turned_2d_keypoints_are_its_camera_seeing_the_turned_motion(sequences):
    turned = TurnedSequence(sequences[0], 180)
    kp2 = turned.keypoints_2d
    assert kp2.shape == sequences[0].keypoints_2d.shape and kp2.dtype == np.float32
    np.testing.assert_allclose(kp2, project(turned.keypoints, turned.camera), atol=1e-3)
    assert (kp2 > 0).all() and (kp2 < turned.camera.width).all()
    # seen from behind, left and right swap sides in the image
    assert np.abs(kp2 - sequences[0].keypoints_2d).mean() > 5.0


def test_turned_views_counts_and_orders_the_copies(sequences):
    out = turned_views(sequences, 4)
    assert len(out) == 8 and out[:2] == sequences
    assert [s.degrees for s in out[2:5]] == [90.0, 180.0, 270.0]
    assert all(s.original is sequences[0] for s in out[2:5])
    assert turned_views(sequences, 1) == sequences
    for bad in (0, -2, 2.5, True):
        with pytest.raises(ValueError, match="views must be a positive int"):
            turned_views(sequences, bad)
    with pytest.raises(ValueError, match="degrees must be finite"):
        TurnedSequence(sequences[0], float("nan"))


def test_turned_views_name_what_a_sequence_lacks():
    class Clip:  # duck-typed, no turned()
        keypoints = np.zeros((4, 3, 3), np.float32)

    assert turned_views([Clip()], 1)[0].__class__ is Clip
    with pytest.raises(ValueError, match="turned.degrees. method .*got a Clip.*views = 1"):
        turned_views([Clip()], 4)


def test_a_rotation_equivariant_method_scores_the_same_on_a_turned_motion(sequences):
    """The keypoint rig turns with its keypoints, so the turned copy (ground truth turned
    alike) must score what the original does: the copy is a consistent whole."""
    from smf_lite.evaluation import evaluate_methods
    from smf_lite.evaluation.baselines import KeypointRig

    seq = sequences[0]
    rig = {"rig": KeypointRig(list(load_dataset("tiny").keypoint_names))}
    scores = [evaluate_methods(rig, [s], progress=False)["methods"]["rig"]["mean"]
              for s in (seq, seq.turned(90), seq.turned(180))]
    for k in ("L2-V", "L2-N", "Vol mean", "Bone-len"):
        assert scores[1][k] == pytest.approx(scores[0][k], rel=1e-3), k
        assert scores[2][k] == pytest.approx(scores[0][k], rel=1e-3), k
