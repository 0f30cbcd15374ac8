"""smf_lite.io.keypoints: keypoint files, their units and up axis, annotations, the fit."""
import json

import numpy as np
import pytest

from smf_lite.__main__ import SAMPLE_ANNOTATION, SAMPLE_KEYPOINTS, SAMPLE_MESH, main
from smf_lite.io.keypoints import (
    fit_motion_to_rest,
    load_annotation,
    load_keypoints,
    save_annotation,
)
from smf_lite.io.meshes import InputError, load_mesh, up_rotation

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


# ------------------------------------------------------- a skeleton, and one that fits the mesh
def test_the_standing_height_does_not_depend_on_the_pose(walk):
    from smf_lite.io.keypoints import skeleton_height

    h = skeleton_height(walk, NAMES)
    per_frame = [skeleton_height(walk[t:t + 1], NAMES) for t in range(len(walk))]
    assert abs(h - 1.32) < 0.02 and np.ptp(per_frame) < 0.02 * h
    mesh = load_mesh(SAMPLE_MESH)
    assert 0.95 < h / np.ptp(mesh.vertices[:, 2]) < 1.02


def test_a_frame_at_one_point_is_named_and_whole_centimetres_are_fine(walk):
    from smf_lite.io.keypoints import check_skeleton

    broken = walk.copy()
    broken[7] = broken[7].mean(0)
    with pytest.raises(InputError, match="frame 7's 23 keypoints all lie within"):
        check_skeleton(broken, NAMES, label="k")
    with pytest.raises(InputError, match="whole number of metres"):
        check_skeleton(np.trunc(walk), NAMES, label="k", whole_numbers=True)
    assert check_skeleton(np.round(walk * 100) / 100, NAMES, label="k", units="cm",
                          whole_numbers=True) == []
    assert check_skeleton(walk, NAMES) == []


def test_the_skeleton_settles_a_guessed_unit_and_refuses_a_given_wrong_one(walk, tmp_path):
    import trimesh

    from smf_lite.io.keypoints import match_mesh_and_motion

    V = load_mesh(SAMPLE_MESH).vertices
    F = load_mesh(SAMPLE_MESH).faces
    trimesh.Trimesh(V / 0.0254, F, process=False).export(tmp_path / "in.obj")
    guessed = load_mesh(tmp_path / "in.obj")
    assert guessed.units == "cm" and guessed.units_detected
    settled, _, notes = match_mesh_and_motion(guessed, walk, NAMES)
    assert settled.units == "in" and len(notes) == 1 and "taken as in" in notes[0]
    np.testing.assert_allclose(settled.vertices, V, atol=1e-9)
    assert not any("taken as cm" in w for w in settled.warnings)
    given = load_mesh(tmp_path / "in.obj", units="cm")              # given: not revised
    kept, _, notes = match_mesh_and_motion(given, walk, NAMES)     # 0.53 m against 1.32 m
    assert kept.units == "cm" and "keypoints must lie on this character" in notes[0]
    with pytest.raises(InputError, match="keypoints must lie on this character"):
        match_mesh_and_motion(load_mesh(tmp_path / "in.obj", units="mm"), walk, NAMES)
    same, _, notes = match_mesh_and_motion(load_mesh(SAMPLE_MESH), walk, NAMES)
    assert notes == [] and same.units == "m"
    # a layout without a heel-to-head chain (a custom model) is not compared
    assert match_mesh_and_motion(given, walk[:, :4], NAMES[:4])[2] == []


def test_a_library_error_is_cut_at_its_first_sentence():
    from smf_lite.io.meshes import one_line

    text = one_line(ValueError("Could not load meta information: x.mp4 has no moov atom "
                               "(its index). The recording was probably interrupted."))
    assert text == "Could not load meta information: x.mp4 has no moov atom (its index)"
    long = one_line(ValueError("word " * 100), limit=30)
    assert long.endswith(" ...") and len(long) <= 34 and "wor ..." not in long


def test_the_skeleton_settles_the_keypoints_guessed_unit(walk):
    """Metre mesh, keypoints in inches (read as cm from their height): taken as inches."""
    from smf_lite.io.keypoints import match_mesh_and_motion

    mesh = load_mesh(SAMPLE_MESH)
    as_cm = walk / 0.0254 * 0.01                          # inches read as centimetres
    _, kp, notes = match_mesh_and_motion(mesh, as_cm, NAMES, keypoint_units="cm")
    assert len(notes) == 1 and "taken as in" in notes[0] and "--keypoint-units" in notes[0]
    np.testing.assert_allclose(kp, walk, rtol=1e-5)
    _, _, notes = match_mesh_and_motion(mesh, as_cm, NAMES)      # given: only a warning
    assert len(notes) == 1 and "--keypoint-units" in notes[0]


def test_doubtful_skeletons_are_warned(walk):
    from smf_lite.io.keypoints import check_skeleton

    small = check_skeleton(walk * 0.1, NAMES, label="k")          # 13 cm: a toy?
    assert len(small) == 1 and "0.133 m tall" in small[0] and "--keypoint-units" in small[0]
    collapsed = walk.copy()
    collapsed[:, NAMES.index("toe.L")] = collapsed[:, NAMES.index("ankle.L")]
    notes = check_skeleton(collapsed, NAMES, label="k")
    assert any("ankle.L and toe.L are at one point" in w for w in notes), notes
    noisy = walk + np.random.default_rng(0).normal(0, 0.01, walk.shape)   # 1 cm of noise
    assert check_skeleton(noisy, NAMES, label="k") == []
    with pytest.raises(InputError, match="16 m|0.2 to 4 m"):
        check_skeleton(walk * 1000, NAMES, label="k", whole_numbers=True)  # mm read as m
