"""Keypoints: the committed annotation, centroids, transfer to other meshes, camera, smoothing."""
import json
import math
import os

import anny
import numpy as np
import pytest

from data_tools import bodies as B
from data_tools import keypoints as K
from data_tools.annotate import ASSET, annotate_template

REQUIRED = ["pelvis", "spine", "chest", "neck", "head"] + [
    f"{j}.{s}" for s in "LR" for j in ("shoulder", "elbow", "wrist", "hip", "knee", "ankle", "toe")
]


@pytest.fixture(scope="module")
def template():
    model = B.anny_model()
    return model.template_vertices.double().numpy(), B.full_faces(model)


def test_keypoint_names_cover_the_required_joints():
    assert len(K.KEYPOINT_NAMES) >= 20
    assert set(REQUIRED) <= set(K.KEYPOINT_NAMES)
    ann = K.template_annotation()
    assert ann.names == K.KEYPOINT_NAMES and ann.n_faces == 27420


def test_committed_annotation_is_what_the_script_makes():
    with open(ASSET) as fh:
        committed = json.load(fh)
    fresh = annotate_template()
    assert [k["name"] for k in fresh["keypoints"]] == [k["name"] for k in committed["keypoints"]]
    for a, b in zip(fresh["keypoints"], committed["keypoints"]):
        assert a["faces"] == b["faces"], a["name"]


def test_keypoint_is_the_centroid_of_its_faces(template):
    V, F = template
    ann = K.template_annotation()
    rng = np.random.default_rng(0)
    frames = V[None] + rng.normal(scale=0.01, size=(2,) + V.shape)  # (2, n, 3), any surface
    kp = K.keypoints_from_faces(frames, F, ann)
    assert kp.shape == (2, ann.K, 3)
    for k, faces in enumerate(ann.faces):  # naive loop over faces
        for t in range(2):
            centroids = [(frames[t, F[f, 0]] + frames[t, F[f, 1]] + frames[t, F[f, 2]]) / 3
                         for f in faces]
            assert np.allclose(kp[t, k], np.mean(centroids, axis=0))


def test_template_keypoints_are_symmetric_near_joints_and_left_is_plus_x(template):
    V, F = template
    kp = K.keypoints_from_faces(V, F, K.template_annotation())
    name = {n: i for i, n in enumerate(K.KEYPOINT_NAMES)}
    model = B.anny_model()
    heads = model.template_bone_heads.double().numpy()
    for joint in ("shoulder", "elbow", "wrist", "hip", "knee", "ankle", "toe", "heel", "hand"):
        left, right = kp[name[f"{joint}.L"]], kp[name[f"{joint}.R"]]
        assert left[0] > 0.05 and right[0] < -0.05, joint  # Anny's left is +x
        assert np.allclose(left * [-1, 1, 1], right, atol=2e-3), joint
    for kname, bone in [("elbow.L", "lowerarm01.L"), ("wrist.L", "wrist.L"),
                        ("knee.L", "lowerleg01.L"), ("ankle.L", "foot.L"), ("neck", "neck02"),
                        ("shoulder.L", "upperarm01.L"), ("hip.L", "upperleg01.L")]:
        joint = heads[model.bone_labels.index(bone)]
        assert np.linalg.norm(kp[name[kname]] - joint) < 0.045, kname
    z = kp[:, 2]
    assert z[name["head"]] > z[name["neck"]] > z[name["chest"]] > z[name["spine"]] > z[
        name["pelvis"]] > z[name["knee.L"]] > z[name["ankle.L"]]


@pytest.mark.parametrize("topology, tol", [("collapse10pc", 0.02), ("collapse5pc", 0.035),
                                           ("collapse3pc", 0.05), ("qslim2k", 0.03)])
def test_transfer_to_learning_meshes_lands_near_the_template_keypoints(template, topology, tol):
    V, F = template
    kp = K.keypoints_from_faces(V, F, K.template_annotation())
    mesh = B.learning_mesh(topology)
    Vc = mesh.from_full(V)
    ann = K.learning_annotation(mesh)
    err = np.linalg.norm(K.keypoints_from_faces(Vc, mesh.faces, ann) - kp, axis=1)
    assert err.max() < tol, (K.KEYPOINT_NAMES[err.argmax()], err.max())
    # the general route (closest faces after aligning a moved and scaled copy) agrees
    moved = Vc * 1.7 + np.array([0.3, -2.0, 1.0])
    general = K.transfer_annotation(K.template_annotation(), V, F, moved, mesh.faces)
    err2 = np.linalg.norm(K.keypoints_from_faces(Vc, mesh.faces, general) - kp, axis=1)
    assert err2.max() < tol


def test_transfer_to_an_independent_triangulation(template):
    """Anny's 'notoes' mesh: 12,272 vertices, its own quads split here, no toes."""
    V, F = template
    path = os.path.join(os.path.dirname(anny.__file__), "data", "topology", "notoes.obj")
    yup, polys = B._load_obj_polygons(path)
    c, s = math.cos(math.pi / 2), math.sin(math.pi / 2)
    other = yup @ np.array([[1, 0, 0], [0, c, -s], [0, s, c]]).T
    other_faces = B._triangulate(other, polys)
    ann = K.transfer_annotation(K.template_annotation(), V, F, other * 0.5, other_faces)
    kp = K.keypoints_from_faces(V, F, K.template_annotation())
    err = np.linalg.norm(K.keypoints_from_faces(other, other_faces, ann) - kp, axis=1)
    assert err.max() < 0.03, (K.KEYPOINT_NAMES[err.argmax()], err.max())


def test_padded_round_trip_and_validation():
    ann = K.template_annotation()
    back = K.KeypointAnnotation.from_padded(ann.padded(), ann.n_faces)
    assert all(np.array_equal(a, b) for a, b in zip(ann.faces, back.faces))
    with pytest.raises(ValueError, match="must index"):
        K.KeypointAnnotation(("a",), (np.array([5]),), n_faces=3)
    with pytest.raises(ValueError, match="annotation is for a mesh with"):
        K.keypoints_from_faces(np.zeros((4, 3)), np.zeros((2, 3), int), ann)


def test_projection_pinhole_geometry():
    cam = K.Camera(position=(0.0, -5.0, 1.0), target=(0.0, 0.0, 1.0), focal=800.0, width=640,
                   height=480)
    uv = K.project(np.array([[0.0, 0.0, 1.0], [0.5, 0.0, 1.0], [0.0, 0.0, 1.5]]), cam)
    assert np.allclose(uv[0], [320, 240])  # on the optical axis: the principal point
    assert np.allclose(uv[1], [320 + 800 * 0.5 / 5.0, 240])  # +x is to the right
    assert np.allclose(uv[2], [320, 240 - 800 * 0.5 / 5.0])  # up is up in the image (v down)
    assert np.allclose(K.Camera.from_array(cam.to_array()).to_array(), cam.to_array())
    with pytest.raises(ValueError, match="in front of the camera"):
        K.project(np.array([0.0, -6.0, 1.0]), cam)
    with pytest.raises(ValueError, match="points must have shape"):
        K.project(np.zeros((3, 2)), cam)


def test_default_camera_keeps_a_moving_body_in_the_image():
    t = np.linspace(0, 1, 50)
    kp = np.zeros((50, 3, 3))
    kp[:, :, 1] = -4.0 * t[:, None]  # walks 4 m towards -y
    kp[:, 1, 2], kp[:, 2, 2] = 0.9, 1.8
    cam = K.default_camera(kp)
    uv = K.project(kp, cam)
    assert np.all(uv > 0.05 * cam.width) and np.all(uv < 0.95 * cam.width)
    assert np.ptp(uv, axis=(0, 1)).max() > 0.6 * cam.width  # as near as the image allows
    with pytest.raises(ValueError, match="fill"):
        K.default_camera(kp, fill=0.0)


def test_savgol_smoothing_removes_noise_and_keeps_quadratics():
    t = np.linspace(0, 2, 61)
    clean = np.stack([100 + 40 * np.sin(2 * t), 200 + 30 * np.cos(3 * t)], -1)[:, None]
    noisy = K.add_noise_2d(clean, sigma_px=3.0, seed=1)
    smooth = K.smooth_keypoints_2d(noisy, window=9, polyorder=2)
    assert smooth.shape == noisy.shape
    assert np.abs(smooth - clean).mean() < 0.6 * np.abs(noisy - clean).mean()
    quad = np.stack([t**2, 3 * t - 1], -1)[:, None]
    assert np.allclose(K.smooth_keypoints_2d(quad, window=7, polyorder=2), quad)
    with pytest.raises(ValueError, match="window must be an odd"):
        K.smooth_keypoints_2d(noisy, window=8)
    with pytest.raises(ValueError, match="keypoints_2d must have shape"):
        K.smooth_keypoints_2d(noisy[:, 0])
