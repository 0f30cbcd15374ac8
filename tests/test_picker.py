"""Keypoints placed by clicks: a click on the surface becomes the joint inside the limb,
the faces around it become the keypoint, and nothing is saved until every name is placed."""
import json

import numpy as np
import pytest
import trimesh

from smf_lite.io.keypoints import load_annotation
from smf_lite.io.meshes import InputError, load_mesh
from smf_lite.viz.picker import KeypointPicker, faces_around, front_click, joint_under, ray_hits


@pytest.fixture(scope="module")
def limb():
    """A capsule of radius 0.05 m along z, centred at z = 0.2 (0.5 m long), short edges."""
    m = trimesh.creation.capsule(height=0.4, radius=0.05, count=[32, 32])
    m.apply_translation([0.0, 0.0, 0.2] - m.bounds.mean(0))
    V, F = trimesh.remesh.subdivide_to_size(m.vertices, m.faces, max_edge=0.012)
    return np.asarray(V), np.asarray(F)


def test_ray_hits_a_sphere_twice():
    s = trimesh.creation.icosphere(subdivisions=4, radius=1.0)
    t = ray_hits(s.vertices, s.faces, [0.0, -3.0, 0.0], [0.0, 1.0, 0.0])  # through vertices
    np.testing.assert_allclose(t, [2.0, 4.0], atol=2e-3)
    t = ray_hits(s.vertices, s.faces, [0.01, -3.0, 0.013], [0.0, 1.0, 0.0])
    np.testing.assert_allclose(t, [2.0, 4.0], atol=2e-3)
    assert ray_hits(s.vertices, s.faces, [0.0, -3.0, 2.0], [0.0, 1.0, 0.0]).size == 0


def test_a_click_on_a_limb_becomes_its_axis(limb):
    V, F = limb
    click = front_click(V, F, [0.0, 0.0, 0.2])  # a front view, at mid height
    np.testing.assert_allclose(click, [0.0, -0.05, 0.2], atol=2e-3)
    np.testing.assert_allclose(joint_under(V, F, click), [0.0, 0.0, 0.2], atol=3e-3)
    tip = V[np.argmax(V[:, 2])]  # the end cap: its centre
    np.testing.assert_allclose(joint_under(V, F, tip), [0.0, 0.0, V[:, 2].max() - 0.05],
                               atol=3e-3)


def test_faces_around_the_axis_form_a_ring_centred_on_it(limb):
    V, F = limb
    faces = faces_around(V, F, [0.0, 0.0, 0.2], ring=0.02)
    C = V[F[faces]].mean(1)
    assert len(faces) > 20
    np.testing.assert_allclose(C.mean(0), [0.0, 0.0, 0.2], atol=2e-3)
    assert np.ptp(C[:, 2]) < 0.1 and np.ptp(C[:, 0]) > 0.08  # a band all around


def test_a_point_low_in_a_big_ball_gets_the_ring_through_it_not_the_patch_under_it():
    """A joint low in a big head: the faces nearest it are a cap underneath, whose mean
    lies on the surface 9 cm below; the plane cut through the point is centred on it."""
    s = trimesh.creation.icosphere(subdivisions=4, radius=0.2)
    p = np.array([0.0, 0.0, -0.1])
    C = s.vertices[s.faces].mean(1)
    d = np.linalg.norm(C - p, axis=1)
    assert np.linalg.norm(C[d <= d.min() + 0.02].mean(0) - p) > 0.08  # the nearest: a cap
    faces = faces_around(s.vertices, s.faces, p, ring=0.02)
    np.testing.assert_allclose(C[faces].mean(0), p, atol=5e-3)
    assert np.ptp(C[faces][:, 0]) > 0.3  # a ring all round, as wide as the ball there


def test_clicks_place_names_in_order_and_save_only_when_complete(limb, tmp_path):
    V, F = limb
    names = ["bottom", "middle", "top"]
    picker = KeypointPicker(V, F, names)
    assert picker.current == "bottom" and picker.missing() == names
    assert picker.pick(V[np.argmin(V[:, 2])]) == "bottom"
    assert picker.current == "middle"
    picker.current = "top"  # the user chose another name in the list
    assert picker.pick(V[np.argmax(V[:, 2])]) == "top"
    assert picker.current == "middle" and picker.missing() == ["middle"]
    with pytest.raises(InputError, match=r"1 of the 3 keypoints are not placed yet: \['middle'\]"):
        picker.save(tmp_path / "kp.json")
    assert not (tmp_path / "kp.json").exists()
    picker.pick(front_click(V, F, [0.0, 0.0, 0.2]))
    assert picker.missing() == []
    path = picker.save(tmp_path / "kp.json")
    assert json.loads(path.read_text())["n_faces"] == len(F)
    trimesh.Trimesh(V, F, process=False).export(tmp_path / "limb.obj")
    rest = load_annotation(path, load_mesh(tmp_path / "limb.obj"), names)
    np.testing.assert_allclose(rest[1], [0.0, 0.0, 0.2], atol=3e-3)
    np.testing.assert_allclose(picker.keypoints(), rest, atol=1e-6)
    assert rest[0][2] < V[:, 2].min() + 0.08 and rest[2][2] > V[:, 2].max() - 0.08  # the caps


@pytest.mark.parametrize("args, message", [
    ((np.zeros((3, 2)), [[0, 1, 2]], ["a"]), r"vertices should have shape \(n, 3\)"),
    ((np.eye(3), np.zeros((0, 3), int), ["a"]), r"faces should have shape \(m, 3\) with m >= 1"),
    ((np.eye(3), [[0, 1, 2]], ["a", "a"]), "names should be distinct"),
])
def test_bad_pickers(args, message):
    with pytest.raises(ValueError, match=message):
        KeypointPicker(*args)


def test_bad_placements(limb):
    picker = KeypointPicker(*limb, ["a"])
    with pytest.raises(ValueError, match="name should be one of"):
        picker.place("b", [0.0, 0.0, 0.0])
    with pytest.raises(ValueError, match="surface_point should be 3 finite numbers"):
        picker.place("a", [0.0, np.nan, 0.0])


def test_the_scene_draws_the_character_and_the_placed_keypoints(limb):
    V, F = limb
    picker = KeypointPicker(V, F, ["a", "b"])
    plotter = picker.scene(off_screen=True, window_size=(200, 300))
    before = plotter.screenshot(return_img=True).astype(int)
    picker.pick(front_click(V, F, [0.0, 0.0, 0.2]))  # redraws: a red marker appears
    after = plotter.screenshot(return_img=True).astype(int)
    plotter.close()
    reddish = lambda img: (img[..., 0] > img[..., 1] + 30).sum()  # the marker, seen through the skin
    assert reddish(before) == 0 and reddish(after) > 20


def test_automatic_placement_carries_a_reference_by_its_bounding_box(limb):
    from smf_lite.viz.picker import _inside, automatic_joints

    V, F = limb
    reference_joints = np.array([[0.0, 0.0, 0.2], [0.0, 0.0, V[:, 2].max() - 0.05]])
    stretched = V * [1.5, 1.5, 2.0] + [1.0, 0.0, 0.0]           # wider, taller, moved
    guess = automatic_joints(stretched, V, reference_joints)
    np.testing.assert_allclose(guess, reference_joints * [1.5, 1.5, 2.0] + [1.0, 0.0, 0.0],
                               atol=1e-9)
    assert _inside(stretched, F, guess[0]) and not _inside(stretched, F, [2.0, 0.0, 0.2])
    picker = KeypointPicker(stretched, F, ["middle", "top"])
    picker.place_automatically(V, reference_joints)
    assert picker.missing() == []
    np.testing.assert_allclose(picker.joints["middle"], guess[0])  # inside: kept as guessed
    np.testing.assert_allclose(picker.keypoints()[0], guess[0], atol=5e-3)


def test_an_inward_wound_mesh_finds_the_same_joints(limb):
    V, F = limb
    click = front_click(V, F, [0.0, 0.0, 0.2])
    outward = KeypointPicker(V, F, ["a"])
    inward = KeypointPicker(V, F[:, ::-1], ["a"])
    np.testing.assert_allclose(inward.place("a", click), outward.place("a", click))
    np.testing.assert_allclose(inward.joints["a"], [0.0, 0.0, 0.2], atol=3e-3)


def test_a_mesh_with_a_fin_face_finds_the_same_joints(limb):
    """A face on an edge that already has two (a non-manifold edge) leaves a boundary no
    cap closes: the winding comes from the faces' signed volume about the centroid."""
    V, F = limb
    a, b = F[0, :2]
    Vf = np.vstack([V, V[[a, b]].mean(0) + [0.0, 0.0, 0.005]])
    Ff = np.vstack([F, [[a, b, len(V)]]])
    click = front_click(V, F, [0.0, 0.0, 0.2])
    for faces in (Ff, Ff[:, ::-1]):
        fin = KeypointPicker(Vf, faces, ["a"])
        fin.place("a", click)
        np.testing.assert_allclose(fin.joints["a"], [0.0, 0.0, 0.2], atol=3e-3)


def test_a_guess_outside_the_body_moves_to_the_joint_under_the_nearest_skin(limb):
    V, F = limb
    picker = KeypointPicker(V, F, ["beside"])
    outside = np.array([[0.1, 0.0, 0.2]])  # 5 cm beside the limb, at mid height
    picker.place_automatically(V, outside)  # the reference is the limb itself
    np.testing.assert_allclose(picker.joints["beside"], [0.0, 0.0, 0.2], atol=5e-3)
    with pytest.raises(ValueError, match=r"reference_joints should have shape \(1, 3\)"):
        picker.place_automatically(V, np.zeros((2, 3)))


def test_a_new_view_replaces_the_last_ones_callbacks(limb):
    V, F = limb
    picker = KeypointPicker(V, F, ["a", "b"])
    for _ in range(3):
        picker.scene(off_screen=True, window_size=(100, 100)).close()
    assert len(picker._on_change) == 1
    picker.view()  # static in the test suite: a picture, no callbacks left behind
    assert picker._on_change == []
