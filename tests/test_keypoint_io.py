"""smf_lite.keypoint_io: keypoint files, their units and up axis, annotations, the fit."""
import json

import numpy as np
import pytest

from smf_lite.__main__ import SAMPLE_ANNOTATION, SAMPLE_KEYPOINTS, SAMPLE_MESH, main
from smf_lite.keypoint_io import (
    fit_motion_to_rest,
    load_annotation,
    load_keypoints,
    save_annotation,
)
from smf_lite.meshio import InputError, load_mesh, up_rotation

NAMES = ["pelvis", "spine", "chest", "neck", "head",
         "shoulder.L", "elbow.L", "wrist.L", "hand.L", "hip.L", "knee.L", "ankle.L", "toe.L",
         "heel.L", "shoulder.R", "elbow.R", "wrist.R", "hand.R", "hip.R", "knee.R", "ankle.R",
         "toe.R", "heel.R"]


@pytest.fixture(scope="module")
def walk():
    return np.load(SAMPLE_KEYPOINTS)


def test_the_sample_reads_as_it_is(walk):
    kp, warnings = load_keypoints(SAMPLE_KEYPOINTS, names=NAMES)
    np.testing.assert_array_equal(kp, walk)
    assert warnings == []


def test_y_up_centimetre_keypoints_are_detected(walk, tmp_path):
    path = tmp_path / "cm.npy"
    np.save(path, (walk @ up_rotation("y")) * 100.0)
    kp, warnings = load_keypoints(path, names=NAMES)
    np.testing.assert_allclose(kp, walk, atol=1e-5)
    assert len(warnings) == 2 and "y-up" in warnings[0] and "cm" in warnings[1]
    kp2, w2 = load_keypoints(path, names=NAMES, units="cm", up="y")
    np.testing.assert_allclose(kp2, walk, atol=1e-5)
    assert w2 == []


def test_named_json_and_npz_are_reordered(walk, tmp_path):
    perm = np.random.default_rng(0).permutation(len(NAMES))
    doc = {"names": [NAMES[i] for i in perm], "keypoints": walk[:, perm].tolist()}
    (tmp_path / "kp.json").write_text(json.dumps(doc))
    kp, _ = load_keypoints(tmp_path / "kp.json", names=NAMES)
    np.testing.assert_allclose(kp, walk, atol=1e-6)
    np.savez(tmp_path / "kp.npz", keypoints=walk[:, perm], names=np.array(doc["names"]))
    kp, _ = load_keypoints(tmp_path / "kp.npz", names=NAMES)
    np.testing.assert_allclose(kp, walk, atol=1e-6)


def test_annotation_gives_the_rest_keypoints_and_all_names():
    mesh = load_mesh(SAMPLE_MESH)
    rest = load_annotation(SAMPLE_ANNOTATION, mesh, NAMES)
    assert rest.shape == (23, 3)
    head, pelvis = rest[NAMES.index("head")], rest[NAMES.index("pelvis")]
    assert head[2] - pelvis[2] > 0.3                             # the head is above the pelvis


def test_annotation_missing_names_are_listed(tmp_path):
    mesh = load_mesh(SAMPLE_MESH)
    save_annotation(tmp_path / "a.json", {"head": np.array([1, 2, 3])}, n_faces=len(mesh.faces))
    with pytest.raises(InputError, match=r"22 of the 23 keypoints are not placed: \['pelvis'"):
        load_annotation(tmp_path / "a.json", mesh, NAMES)


def test_fit_recovers_scale_yaw_and_translation(walk):
    a = np.radians(35.0)
    R = np.array([[np.cos(a), -np.sin(a), 0], [np.sin(a), np.cos(a), 0], [0, 0, 1]])
    rest = 1.3 * walk[0] @ R.T + [0.5, -1.0, 0.2]
    out, fit = fit_motion_to_rest(walk, rest)
    assert fit["scale"] == pytest.approx(1.3) and fit["yaw_degrees"] == pytest.approx(35.0)
    np.testing.assert_allclose(out, 1.3 * walk @ R.T + [0.5, -1.0, 0.2], atol=1e-5)


def test_animate_with_the_sample_annotation(tmp_path, capsys):
    out = tmp_path / "a.npz"
    assert main(["animate", "--sample", "--annotation", str(SAMPLE_ANNOTATION), "--out",
                 str(out), "--no-preview"]) == 0
    assert "fitted the motion to sample_body_keypoints.json" in capsys.readouterr().out
    assert np.load(out)["vertices"].shape == (90, 1229, 3)


def test_list_keypoints_prints_the_checkpoints_order(capsys):
    assert main(["animate", "--list-keypoints"]) == 0
    lines = capsys.readouterr().out.split("\n")
    assert lines[0].split() == ["0", "pelvis"] and len([x for x in lines if x]) == 23
