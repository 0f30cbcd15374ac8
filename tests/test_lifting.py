"""smf_lite.models.lifting: 2D keypoints lifted by bone lengths, a camera and a pose bank."""
import numpy as np
import pytest
import torch

from data_tools.keypoints import KEYPOINT_NAMES, Camera, default_camera, project
from smf_lite.cli.animate import SAMPLE_KEYPOINTS
from smf_lite.io.checkpoint import ASSETS
from smf_lite.io.keypoints import load_keypoints
from smf_lite.models import SMF, SMFConfig
from smf_lite.models.lifting import (
    CameraPlacedSMF,
    LiftedSMF,
    PoseBank,
    _viterbi,
    bone_order,
    lift_keypoints,
    pelvis_on_ray,
    place_on_pelvis,
    place_world_keypoints,
    with_rest_lengths,
)

NAMES = list(KEYPOINT_NAMES)


@pytest.fixture(scope="module")
def walk(sample_body):
    """The sample body's rest keypoints and its own walk (so the bone lengths agree)."""
    mesh, rest = sample_body
    X, _ = load_keypoints(SAMPLE_KEYPOINTS, names=NAMES)
    return mesh, rest, X.astype(np.float64)


@pytest.fixture(scope="module")
def bank():
    return PoseBank.load(ASSETS / "pose_bank_small.npz")


def _turn(X, degrees):
    a = np.radians(degrees)
    Q = np.array([[np.cos(a), -np.sin(a), 0], [np.sin(a), np.cos(a), 0], [0, 0, 1]])
    return X @ Q.T


def _errors(Y, X):
    centred = (Y - Y.mean(1, keepdims=True)) - (X - X.mean(1, keepdims=True))
    return 100 * np.linalg.norm(centred, axis=-1).mean(), 100 * np.linalg.norm(Y - X, axis=-1).mean()


@pytest.mark.parametrize("degrees", [0, 90, 180])
def test_a_walk_seen_by_the_camera_comes_back_in_3d(walk, bank, degrees):
    """The body's own walk, turned and projected: the lifted keypoints are within a few
    centimetres of the truth, in shape and in place (the depth comes from the bone
    lengths alone), while the depth the camera cannot see is tens of centimetres."""
    _, rest, X = walk
    X = _turn(X, degrees)
    cam = default_camera(X)
    Y = lift_keypoints(project(X, cam), cam, rest, bank)
    assert Y.shape == X.shape and Y.dtype == np.float32
    centred, placed = _errors(Y, X)
    assert centred < 5.0 and placed < 10.0, (centred, placed)
    # every bone has the body's rest length (the lifting keeps them exactly, up to
    # a bone that no depth can make long enough)
    for p, c in bone_order(NAMES):
        L = np.linalg.norm(rest[c] - rest[p])
        assert np.median(np.abs(np.linalg.norm(Y[:, c] - Y[:, p], axis=-1) - L)) < 0.01 * L


def test_lifting_reprojects_onto_the_input(walk, bank):
    _, rest, X = walk
    cam = default_camera(X)
    uv = project(X, cam)
    Y = lift_keypoints(uv, cam, rest, bank)
    assert np.abs(project(Y.astype(np.float64), cam) - uv).max() < 0.05  # pixels


def test_fit_lengths_follows_landmarks_that_sit_elsewhere(walk, bank):
    """Hips 4 cm wider on each side than the rest keypoints say (as a pose estimator's
    landmarks can be): lifting with the rest lengths misreads the long-looking bones as
    turns out of the image; fitting the lengths to the clip keeps the shape."""
    _, rest, X = walk
    hl, hr = NAMES.index("hip.L"), NAMES.index("hip.R")
    axis = X[:, hl] - X[:, hr]
    axis /= np.linalg.norm(axis, axis=-1, keepdims=True)
    W = X.copy()
    W[:, hl] += 0.04 * axis
    W[:, hr] -= 0.04 * axis
    cam = default_camera(W)
    plain = _errors(lift_keypoints(project(W, cam), cam, rest, bank), W)[0]
    fitted = _errors(lift_keypoints(project(W, cam), cam, rest, bank, fit_lengths=True), W)[0]
    assert fitted < 5.0 and fitted < plain - 1.0, (fitted, plain)


@pytest.mark.parametrize("frames", [1, 2, 4])
def test_short_clips_lift_frame_by_frame(walk, bank, frames):
    """Too short for the acceleration term (or for the full depth filter): each bone's
    sign comes from the bank, and the result is still the walk."""
    _, rest, X = walk
    X = X[40:40 + frames]
    cam = default_camera(X)
    Y = lift_keypoints(project(X, cam), cam, rest, bank)
    assert Y.shape == X.shape and np.isfinite(Y).all()
    assert _errors(Y, X)[0] < 8.0


def test_viterbi_carries_a_bone_through_the_image_plane():
    """A bone turning at constant speed through the image plane: its two candidates are
    itself and its mirror in depth; only the first frame says which is which, and the
    smallest acceleration goes on through the plane instead of bouncing back."""
    t = np.linspace(-1.0, 1.0, 21)
    true = np.stack([np.cos(t), np.zeros_like(t), np.sin(t)], -1)   # z: depth, crosses 0
    mirror = true * np.array([1.0, 1.0, -1.0])
    near_first = true[:, 2] < 0                                     # candidate 0: the nearer
    bone = np.where(near_first[:, None, None], np.stack([true, mirror], 1),
                    np.stack([mirror, true], 1))
    unary = np.zeros((len(t), 2))
    unary[0, 1] = 1.0                                               # frame 0: the near one
    choice = _viterbi(unary, bone, 1.0)
    chosen = bone[np.arange(len(t)), choice]
    assert np.allclose(chosen, true)


def test_pose_bank_round_trip(tmp_path, walk):
    _, _, X = walk
    bank = PoseBank.from_keypoints([X], NAMES, every=3)
    assert len(bank) == len(X[::3])
    path = bank.save(tmp_path / "bank.npz")
    again = PoseBank.load(path)
    assert again.names == NAMES and np.abs(again.directions - bank.directions).max() < 1e-3
    assert sorted(p.name for p in tmp_path.iterdir()) == ["bank.npz"]  # no temporary left


def test_lifted_smf_animates_2d_keypoints_with_a_3d_model(walk, bank):
    mesh, rest, X = walk
    model = SMF(SMFConfig(n_keypoints=23, keypoint_dim=3, keypoint_names=NAMES, correction=None))
    X = X[:6]
    cam = default_camera(X)
    lifted = LiftedSMF(model.eval(), bank)
    assert lifted.config.keypoint_dim == 2
    Y = lifted.animate(mesh.vertices, mesh.faces, project(X, cam), camera=cam, rest_keypoints=rest)
    assert Y.shape == (6, len(mesh.vertices), 3) and np.isfinite(Y).all()
    with pytest.raises(ValueError, match="`model`: lifting feeds a 3D model"):
        LiftedSMF(SMF(SMFConfig(n_keypoints=23, keypoint_dim=2, keypoint_names=NAMES,
                                correction=None)), bank)


def test_lifted_smf_hands_the_rest_keypoints_to_a_model_on_the_rig(walk, bank):
    """A 3D model on the keypoint rig reads the rest keypoints too: untrained, the lifted
    path is the rig posed by the lifted keypoints."""
    from smf_lite.geometry.keypoint_rig import KeypointRig
    from smf_lite.models.config import DeformationConfig

    mesh, rest, X = walk
    X = X[:6]
    cam = default_camera(X)
    model = SMF(SMFConfig(n_keypoints=23, keypoint_dim=3, keypoint_names=NAMES, correction=None,
                          deformation=DeformationConfig(rig_prior=True, rig_screen=0.3)))
    Y = LiftedSMF(model.eval(), bank).animate(mesh.vertices, mesh.faces, project(X, cam),
                                              camera=cam, rest_keypoints=rest)
    lifted = lift_keypoints(project(X, cam), cam, rest, bank)
    rig = KeypointRig(NAMES).animate(mesh.vertices, mesh.faces, lifted, rest_keypoints=rest)
    assert np.abs(Y - rig).max() < 1e-4


def test_bad_inputs_are_named(walk, bank, tmp_path):
    _, rest, X = walk
    cam = default_camera(X)
    uv = project(X, cam)
    with pytest.raises(ValueError, match=r"`keypoints_2d` should have shape \(T, 23, 2\)"):
        lift_keypoints(X, cam, rest, bank)
    bad = uv.copy()
    bad[3, 4, 0] = np.nan
    with pytest.raises(ValueError, match="`keypoints_2d` contains NaN"):
        lift_keypoints(bad, cam, rest, bank)
    with pytest.raises(ValueError, match=r"`rest_keypoints` should be finite with shape \(23, 3\)"):
        lift_keypoints(uv, cam, rest[:5], bank)
    flat = rest.copy()
    flat[NAMES.index("knee.L")] = flat[NAMES.index("hip.L")]
    with pytest.raises(ValueError, match=r"bone \('hip.L', 'knee.L'\) has zero length"):
        lift_keypoints(uv, cam, flat, bank)
    with pytest.raises(ValueError, match="focal length should be > 0"):
        lift_keypoints(uv, Camera((0, -3, 1), (0, 0, 1), focal=0.0), rest, bank)
    with pytest.raises(ValueError, match=r"`names`: .*\['toe.L'\] missing"):
        bone_order([n for n in NAMES if n != "toe.L"])
    placed = {NAMES.index("pelvis")}  # the bones come parent first
    for p, c in bone_order(NAMES):
        assert p in placed
        placed.add(c)
    with pytest.raises(ValueError, match=r"`directions` should have shape \(N, 22, 3\)"):
        PoseBank(np.zeros((4, 21, 3)), NAMES)
    with pytest.raises(FileNotFoundError, match="pose bank .*nothing.npz: no such file"):
        PoseBank.load(tmp_path / "nothing.npz")
    np.savez(tmp_path / "other.npz", x=np.zeros(3))
    with pytest.raises(ValueError, match="expected arrays 'directions' and 'names', got"):
        PoseBank.load(tmp_path / "other.npz")


def _camera_axes(X, cam):
    """World points -> the camera's axes (x right, y down, z forward), about the pelvis
    and moved 30 cm off it: what a pose estimator's world landmarks look like."""
    C = (X - np.asarray(cam.position)) @ cam.rotation().T
    return C - C[:, :1] + 0.3


@pytest.mark.parametrize("degrees", [0, 90, 180])
def test_world_landmarks_are_placed_with_the_targets_bones(walk, degrees):
    """A pose on the camera's axes, wherever its origin: the placed keypoints keep its
    bone directions exactly (turned back into the world by the camera), take the rest
    bone lengths, and the pelvis sits on its pixel's ray, near the true place."""
    _, rest, X = walk
    X = _turn(X, degrees)
    cam = default_camera(X)
    uv = project(X, cam)
    Y = place_world_keypoints(_camera_axes(X, cam), uv, cam, rest, NAMES)
    assert Y.shape == X.shape and Y.dtype == np.float32
    T = with_rest_lengths(X, rest, NAMES)
    np.testing.assert_allclose(Y - Y[:, :1], T - T[:, :1], atol=1e-5)
    for p, c in bone_order(NAMES):
        np.testing.assert_allclose(np.linalg.norm(Y[:, c] - Y[:, p], axis=-1),
                                   np.linalg.norm(rest[c] - rest[p]), rtol=1e-5)
    pelvis = NAMES.index("pelvis")
    assert np.abs(project(Y.astype(np.float64), cam)[:, pelvis] - uv[:, pelvis]).max() < 0.01
    assert 100 * np.linalg.norm(Y[:, pelvis] - X[:, pelvis], axis=-1).mean() < 10.0


def test_world_landmarks_bad_inputs_are_named(walk):
    _, rest, X = walk
    cam = default_camera(X)
    uv, W = project(X, cam), _camera_axes(X, cam)
    with pytest.raises(ValueError, match=r"`world` should have shape \(T, 23, 3\)"):
        place_world_keypoints(uv, uv, cam, rest, NAMES)
    with pytest.raises(ValueError, match=r"`keypoints_2d` should have shape \(T, 23, 2\)"):
        place_world_keypoints(W, W, cam, rest, NAMES)
    with pytest.raises(ValueError, match="`world` has 10 frames, `keypoints_2d`"):
        place_world_keypoints(W[:10], uv, cam, rest, NAMES)
    bad = W.copy()
    bad[2, 3, 1] = np.inf
    with pytest.raises(ValueError, match="`world` contains NaN or inf"):
        place_world_keypoints(bad, uv, cam, rest, NAMES)
    with pytest.raises(ValueError, match=r"`rest_keypoints` should be finite with shape"):
        place_world_keypoints(W, uv, cam, rest[:4], NAMES)
    folded = W.copy()
    folded[:, NAMES.index("knee.L")] = folded[:, NAMES.index("hip.L")]
    with pytest.raises(ValueError, match=r"bone \('hip.L', 'knee.L'\) has zero length"):
        place_world_keypoints(folded, uv, cam, rest, NAMES)


def test_a_2d_model_placed_by_the_camera_stands_where_the_camera_saw_it(walk):
    """The mesh's pelvis, read off its own vertices, lands on the pelvis pixel's ray at the
    depth the bone lengths allow: within centimetres of the true pelvis of the walk, where
    the 2D model alone stays at its rest place."""
    mesh, rest, X = walk
    X = _turn(X, 90)[::8]
    cam = default_camera(X)
    uv = project(X, cam)
    model = SMF(SMFConfig(n_keypoints=23, keypoint_dim=2, keypoint_names=NAMES,
                          correction=None)).eval()
    Y = CameraPlacedSMF(model).animate(mesh.vertices, mesh.faces, uv, camera=cam,
                                       rest_keypoints=rest)
    assert Y.shape == (len(X), len(mesh.vertices), 3) and Y.dtype == np.float32
    pelvis = pelvis_on_ray(uv, cam, rest, NAMES)
    again = place_on_pelvis(Y, mesh.vertices, rest, NAMES, pelvis)  # already there: no move
    np.testing.assert_allclose(again, Y, atol=1e-5)
    truth = X[:, NAMES.index("pelvis")]
    assert 100 * np.linalg.norm(pelvis - truth, axis=-1).mean() < 10.0
    np.testing.assert_allclose(project(pelvis[:, None], cam)[:, 0], uv[:, NAMES.index("pelvis")],
                               atol=0.01)
    with torch.no_grad():
        alone = np.asarray(model.animate(mesh.vertices, mesh.faces, uv))
    assert np.linalg.norm(alone.mean(1) - truth, axis=-1).mean() > \
        3 * np.linalg.norm(Y.mean(1) - truth, axis=-1).mean()
    with pytest.raises(ValueError, match="`model`: camera placement moves a 2D model's"):
        CameraPlacedSMF(SMF(SMFConfig(n_keypoints=23, keypoint_dim=3, keypoint_names=NAMES,
                                      correction=None)))
