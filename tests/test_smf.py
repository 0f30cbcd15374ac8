"""The assembled SMF model: animate(), placement, full-resolution trick, bad input."""
import dataclasses

import numpy as np
import pytest
import torch
import trimesh

from smf_lite.geometry import FineMesh, fine_solve
from smf_lite.io.checkpoint import current_config
from smf_lite.models import SMF, MotionInputs, SMFConfig
from smf_lite.models.config import CorrectionConfig
from smf_lite.models.deformation import DeformationConfig
from smf_lite.models.kinetic_codes import KineticCodeConfig

K = 4


@pytest.fixture(scope="module")
def mesh():
    m = trimesh.creation.icosphere(subdivisions=2)
    return np.asarray(m.vertices) * np.array([0.2, 0.3, 0.9]), np.asarray(m.faces)


def _model(D=3, randomise=False, **kw):
    torch.manual_seed(0)
    model = SMF(SMFConfig(n_keypoints=K, keypoint_dim=D,
                          deformation=DeformationConfig(n_wks=8, n_eigen=24, hidden=32), **kw))
    if randomise:
        torch.nn.init.normal_(model.deformation.head.weight, std=0.05)
    return model.eval()


def _keypoints(T=6, D=3, seed=0):
    rng = np.random.default_rng(seed)
    kp = rng.normal(size=(1, K, D)) * 0.3 + np.linspace(0, 1, T)[:, None, None]
    return (kp + 0.02 * rng.normal(size=(T, K, D))).astype(np.float32)


def test_animate_shapes_and_types(mesh):
    V, F = mesh
    model = _model(randomise=True)
    X = model.animate(V, F, _keypoints())
    assert isinstance(X, np.ndarray) and X.shape == (6, len(V), 3) and X.dtype == np.float32
    Xt = model.animate(V, F, torch.from_numpy(_keypoints()))
    assert isinstance(Xt, torch.Tensor)
    np.testing.assert_allclose(Xt.numpy(), X, atol=1e-6)


def test_untrained_model_moves_the_rest_mesh_with_the_keypoints(mesh):
    """Untrained f_D returns J0: the rest shape, turned by the keypoints' best-fit rotation
    R_k and placed at the keypoint centroid."""
    from smf_lite.models.kinetic_codes import frame_rotations

    V, F = mesh
    model = _model()
    kp = _keypoints()
    X = model.animate(V, F, kp)
    ctx = model.prepare(V, F)
    w = ctx.vertex_weights.numpy()
    centroid = (X * w[None, :, None]).sum(1)                       # area-weighted
    np.testing.assert_allclose(centroid, kp.mean(1), atol=1e-5)
    rest = V - (V * w[:, None]).sum(0)
    R = frame_rotations(torch.from_numpy(kp)).numpy()              # (T, 3, 3)
    np.testing.assert_allclose(X - centroid[:, None], rest[None] @ R.transpose(0, 2, 1),
                               atol=1e-5)
    plain = _model(kinetic=KineticCodeConfig(canonical_rotation=False)).animate(V, F, kp)  # off
    np.testing.assert_allclose(plain - centroid[:, None], np.broadcast_to(rest, X.shape),
                               atol=1e-5)


@pytest.mark.parametrize("reads_motion", [False, True])
def test_a_walk_anywhere_moves_the_mesh_by_the_same_amount(mesh, reads_motion):
    """3D keypoints: adding a trajectory t_k (a 50 m walk) to every keypoint of frame k
    moves frame k's mesh by exactly t_k, as the offsets read the pose only. An offset head
    that reads c_k - c_0 too extrapolates instead."""
    V, F = mesh
    torch.manual_seed(0)
    model = SMF(SMFConfig(n_keypoints=K, deformation=DeformationConfig(
        n_wks=8, n_eigen=24, hidden=32, offset_reads_centroid_motion=reads_motion or None))).eval()
    torch.nn.init.normal_(model.deformation.head.weight, std=0.05)
    torch.nn.init.normal_(model.deformation.offset[-1].weight, std=0.05)
    kp = _keypoints(T=8)
    walk = np.zeros((8, 1, 3), np.float32)
    walk[:, 0, 0] = np.linspace(0.0, 50.0, 8)
    gap = model.animate(V, F, kp + walk) - model.animate(V, F, kp) - walk
    if reads_motion:
        assert np.abs(gap).max() > 1e-3
    else:
        np.testing.assert_allclose(gap, 0.0, atol=2e-4)


def test_2d_keypoints_keep_the_rest_frame(mesh):
    V, F = mesh
    model = _model(D=2)
    X = model.animate(V, F, _keypoints(D=2))
    w = model.prepare(V, F).vertex_weights.numpy()
    np.testing.assert_allclose((X * w[None, :, None]).sum(1),
                               np.broadcast_to((V * w[:, None]).sum(0), (6, 3)), atol=1e-5)
    old = SMFConfig(keypoint_dim=2).to_dict()  # a checkpoint from before image_scale
    del old["kinetic"]["image_scale"]
    assert not SMFConfig.from_dict(current_config(old)).kinetic.image_scale  # pixels, as trained


def test_2d_keypoints_do_not_depend_on_the_camera_distance(mesh):
    """Image keypoints are read in body units: the same motion filmed from twice as far
    (pixels halved about the image centre) animates the mesh the same way."""
    V, F = mesh
    model = _model(D=2, randomise=True)
    torch.nn.init.normal_(model.deformation.offset[-1].weight, std=0.05)
    kp = 100.0 * _keypoints(D=2) + 256.0
    near = model.animate(V, F, kp)
    np.testing.assert_allclose(model.animate(V, F, 0.5 * (kp - 256.0) + 256.0), near, atol=1e-5)
    assert np.abs(near - V[None]).max() > 1e-3  # a model that moves the mesh at all


def test_forward_matches_animate_and_is_differentiable(mesh):
    V, F = mesh
    model = _model(randomise=True)
    ctx = model.prepare(V, F)
    kp = torch.from_numpy(_keypoints())
    X, J = model(ctx, model.motion_inputs(kp))
    assert J.shape == (6, len(F), 3, 3)
    X.pow(2).sum().backward()
    assert model.deformation.head.weight.grad.abs().sum() > 0
    np.testing.assert_allclose(X.detach().numpy(), model.animate(V, F, kp.numpy()), atol=1e-5)


def test_full_resolution_trick_is_exact_for_a_linear_deformation(mesh):
    """Subdivide the mesh (children lie in their parent's plane). If the coarse
    Jacobians are those of a linear map A, the fine solve must reproduce A on the fine mesh,
    placed like the coarse result."""
    V, F = mesh
    Vf, Ff, index = trimesh.remesh.subdivide(V, F, return_index=True)
    parent = np.empty(len(Ff), dtype=np.int64)
    for coarse_face, children in index.items():  # {coarse face: its 4 children}
        parent[children] = coarse_face
    model = _model()
    ctx = model.prepare(V, F)
    A = torch.tensor([[1.1, 0.2, 0.0], [-0.1, 0.9, 0.3], [0.05, 0.0, 1.2]])
    T = 2
    J = (A @ ctx.J0).expand(T, -1, -1, -1)
    # keypoints at the origin, so the offsets alone place the mesh
    motion = MotionInputs(torch.zeros(T, K, 3), None, None, None, None)
    offsets = torch.tensor([[0.0, 0.0, 0.0], [1.0, 2.0, 3.0]])
    Xc = model.solve(ctx, J, motion, offsets)
    fine = FineMesh.prepare(Vf, Ff, parent, ctx.vertices.numpy(), ctx.faces.numpy())
    Xf = fine_solve(fine, J, Xc)
    torch.testing.assert_close(Xc.mean(1)[1] - Xc.mean(1)[0], offsets[1], atol=1e-5, rtol=0)
    expect = torch.as_tensor(Vf, dtype=torch.float32) @ A.T
    for k in range(T):
        got = Xf[k] - Xf[k].mean(0)
        torch.testing.assert_close(got, expect - expect.mean(0), atol=1e-4, rtol=0)
    # fine vertices that are coarse vertices land where the coarse solve put them
    torch.testing.assert_close(Xf[:, : len(V)], Xc, atol=1e-4, rtol=0)


def test_a_fine_mesh_of_another_coarse_mesh_is_named(mesh):
    V, F = mesh
    model = _model()
    other = np.concatenate([V, V + 2.0]), np.concatenate([F, F + len(V)])
    fine = FineMesh.prepare(*other, np.arange(2 * len(F)), *other)
    with pytest.raises(ValueError, match=f"coarse mesh of {2 * len(F)} faces, this mesh has"):
        model.animate(V, F, _keypoints(), fine=fine)


def test_bad_inputs_give_clear_errors(mesh):
    V, F = mesh
    model = _model()
    with pytest.raises(ValueError, match="K = 5 keypoints.*K = 4"):
        model.animate(V, F, np.zeros((6, 5, 3), np.float32))
    with pytest.raises(ValueError, match="D = 2 values.*D = 3"):
        model.animate(V, F, np.zeros((6, K, 2), np.float32))
    kp = _keypoints()
    kp[2, 1, 0] = np.nan
    with pytest.raises(ValueError, match="NaN or inf \\(first at frame 2, keypoint 1\\)"):
        model.animate(V, F, kp)
    with pytest.raises(ValueError, match="no faces"):
        model.animate(V, np.zeros((0, 3), dtype=int), _keypoints())
    with pytest.raises(ValueError, match=r"\(T, K, D\)"):
        model.animate(V, F, np.zeros((K, 3), np.float32))
    with pytest.raises(ValueError):
        model.animate(V[:, :2], F, _keypoints())
    with pytest.raises(ValueError, match="n_keypoints"):
        SMFConfig(n_keypoints=3, keypoint_names=["a", "b"])
    with pytest.raises(ValueError, match="keypoint_dim"):
        SMFConfig(keypoint_dim=1)


def test_checkpoint_round_trip_gives_identical_outputs(mesh, tmp_path):
    V, F = mesh
    model = _model(randomise=True, keypoint_names=["a", "b", "c", "d"])
    torch.nn.init.normal_(model.deformation.offset[-1].weight, std=0.05)
    model.kinetic.scale.fill_(0.37)
    path = model.save(tmp_path / "m.pt", extra={"note": "test"})
    loaded, extra = SMF.load(path, return_extra=True)
    assert extra == {"note": "test"}
    assert loaded.config.to_dict() == model.config.to_dict()
    kp = _keypoints()
    np.testing.assert_array_equal(loaded.animate(V, F, kp), model.animate(V, F, kp))


def test_checkpoint_mismatches_are_named(mesh, tmp_path):
    model = _model()
    path = model.save(tmp_path / "m.pt")
    with pytest.raises(ValueError, match="K = 4 keypoints, but the data has K = 7"):
        SMF.load(path, n_keypoints=7)
    with pytest.raises(ValueError, match="D = 3 keypoint dimensions, but the data has D = 2"):
        SMF.load(path, keypoint_dim=2)
    other = SMF(SMFConfig(n_keypoints=K, deformation=DeformationConfig(n_wks=8, n_eigen=24,
                                                                          hidden=16)))
    with pytest.raises(ValueError, match="deformation.hidden: checkpoint 32, model 16"):
        other.load_weights(path)


def test_two_triangulations_of_one_body_get_the_same_motion():
    """The shipped model animates one Anny body on two learning meshes (2,454 and 1,226
    faces) with the same keypoints. Lifted to Anny's full resolution the two animations
    agree to within 3 cm (measured: 0.32 cm on the walk), far below the motion itself and
    below either one's error against the ground truth (about 5 cm)."""
    from data_tools.dataset import load_dataset
    from smf_lite.io.checkpoint import shipped_checkpoint

    model = SMF.load(shipped_checkpoint("smf_small"))
    ds = load_dataset("tiny", build_if_missing=True, progress=False)
    seq = next(s for s in ds.split("unseen_shape") if s.topology != "collapse10pc")
    fine_mesh, coarse_mesh = ds.mesh("collapse10pc"), seq.mesh
    rest_fine = fine_mesh.from_full(seq.full_rest_vertices).astype(np.float32)
    assert len(fine_mesh.faces) != len(coarse_mesh.faces)
    kp = seq.keypoints[:40]
    X_coarse = coarse_mesh.lift_vertices(model.animate(seq.rest_vertices, seq.faces, kp))
    X_fine = fine_mesh.lift_vertices(model.animate(rest_fine, fine_mesh.faces, kp))
    gt = coarse_mesh.lift_vertices(seq.vertices[:40])
    gap = np.linalg.norm(X_coarse - X_fine, axis=-1).mean()
    motion = np.linalg.norm(gt - gt[:1], axis=-1).mean()
    error = min(np.linalg.norm(X_coarse - gt, axis=-1).mean(),
                np.linalg.norm(X_fine - gt, axis=-1).mean())
    assert gap < 0.03, f"the two triangulations differ by {100 * gap:.2f} cm on average"
    assert gap < 0.25 * motion and gap < error, (gap, motion, error)


def test_config_dict_round_trip_one_place_per_value():
    cfg = SMFConfig(n_keypoints=K, keypoint_names=list("abcd"))
    d = cfg.to_dict()
    assert SMFConfig.from_dict(d).to_dict() == d
    # the keypoint layout is in SMFConfig only; the parts' modules are handed it
    assert "n_keypoints" not in d["kinetic"] and "code_size" not in d["deformation"]
    model = SMF(cfg)
    assert model.kinetic.code_size == model.deformation.code_size == K * 3
    assert not model.deformation.reads_centroid_motion and cfg.kinetic.max_context == 128
    assert SMF(SMFConfig(n_keypoints=K, keypoint_dim=2)).deformation.reads_centroid_motion
    # a switch set by the user is the one used (no copy overwrites it)
    off = SMF(SMFConfig(n_keypoints=K, kinetic=KineticCodeConfig(canonical_rotation=False)))
    assert off.kinetic.rotations(torch.randn(5, K, 3)) is None
    assert SMF(SMFConfig(n_keypoints=K, keypoint_dim=2)).kinetic.rotations(
        torch.randn(5, K, 2)) is None  # no rotation to factor out of an image
    with pytest.raises(ValueError, match="unknown SMFConfig fields"):
        SMFConfig.from_dict({**d, "colour": 1})
    with pytest.raises(ValueError, match=r"unknown DeformationConfig fields \['code_size'\]"):
        SMFConfig.from_dict({**d, "deformation": {**d["deformation"], "code_size": 12}})
    with pytest.raises(ValueError, match="keypoint_swing=True needs 3D"):
        SMFConfig(keypoint_dim=2, deformation=DeformationConfig(keypoint_swing=True))


@pytest.mark.parametrize("degrees", [30.0, 90.0, 180.0, -135.0])
def test_turning_the_keypoints_about_the_vertical_turns_the_mesh(mesh, degrees):
    """Equivariance by construction: keypoints turned by any angle about z give the mesh
    turned by the same angle (every frame is turned back onto a fixed reference layout and
    f_D's output is turned forward). With rotations taken relative to frame 0 instead, a
    randomised f_D does not have this property (it reads frame 0's absolute pose)."""
    V, F = mesh
    kp = _keypoints(T=8)
    a = np.radians(degrees)
    Q = np.array([[np.cos(a), -np.sin(a), 0.0], [np.sin(a), np.cos(a), 0.0], [0.0, 0.0, 1.0]],
                 dtype=np.float32)
    gaps = {}
    for target in ("reference", "first_frame"):
        model = _model(randomise=True, kinetic=KineticCodeConfig(rotation_target=target))
        model.kinetic.fit_scale([kp])
        torch.nn.init.normal_(model.deformation.offset[-1].weight, std=0.05)
        gaps[target] = np.abs(model.animate(V, F, kp @ Q.T)
                              - model.animate(V, F, kp) @ Q.T).max()
    assert gaps["reference"] < 2e-5
    assert gaps["first_frame"] > 1e-3


def test_any_rotation_of_the_input_rotates_the_output(mesh):
    from scipy.spatial.transform import Rotation

    V, F = mesh
    kp = _keypoints(T=5)
    model = _model(randomise=True)
    model.kinetic.fit_scale([kp])
    Q = Rotation.from_rotvec([0.3, -1.1, 0.7]).as_matrix().astype(np.float32)
    np.testing.assert_allclose(model.animate(V, F, kp @ Q.T), model.animate(V, F, kp) @ Q.T,
                               atol=2e-5)


def test_frame_rotations_onto_a_reference():
    from scipy.spatial.transform import Rotation

    from smf_lite.models.kinetic_codes import frame_rotations

    kp = torch.from_numpy(_keypoints(T=3))
    ref = kp[0] - kp[0].mean(0)
    Q = torch.as_tensor(Rotation.from_rotvec([0.2, 0.4, -0.9]).as_matrix(), dtype=torch.float32)
    R = frame_rotations(kp @ Q.T, ref)
    torch.testing.assert_close(R[0], Q, atol=1e-5, rtol=0)
    turned = kp @ Q.T
    torch.testing.assert_close(frame_rotations(turned), frame_rotations(turned, turned[0]))


def test_model_moves_between_devices_and_dtypes():
    """nn.Module.to() works on the whole model (no method shadows nn.Module internals)."""
    model = SMF(SMFConfig(n_keypoints=4))
    model.to(torch.float64)
    assert all(p.dtype == torch.float64 for p in model.parameters())
    model.to("cpu", torch.float32)
    assert all(p.dtype == torch.float32 for p in model.parameters())


def test_review_cases_of_the_one_forward_path(mesh):
    """Public entry points check their input; switches off stay off."""
    from smf_lite.models.correction import CorrectionConfig
    from smf_lite.training.stages import with_correction

    V, F = mesh
    model = _model(randomise=True)
    ctx = model.prepare(V, F)
    motion = model.motion_inputs(_keypoints())                      # numpy in: checked
    J, offsets = model.posed_jacobians(ctx, motion)
    assert model.correct(ctx, J, offsets, motion) is J
    with pytest.raises(ValueError, match="K = 3 keypoints per frame"):
        model.motion_inputs(np.zeros((5, 3, 3), np.float32))
    with pytest.raises(TypeError, match="SMFConfig.correction must be a CorrectionConfig"):
        SMFConfig(n_keypoints=K, correction="junk")
    cfg = SMFConfig(n_keypoints=np.int64(K), keypoint_dim=np.int64(3))
    assert type(cfg.n_keypoints) is int and type(cfg.keypoint_dim) is int
    assert not SMFConfig(n_keypoints=K, keypoint_dim=2).kinetic.canonical_rotation
    small = CorrectionConfig(window=16, augment=4, width=8, heads=2, hidden=8)
    kept = with_correction(SMF(SMFConfig(n_keypoints=K)), small)
    assert kept.correction is not None and kept.config.correction.window == 16
    # a checkpoint's config with the switch it had beside the correction's sizes
    on = SMFConfig(n_keypoints=K, correction=small).to_dict()
    def read(d):
        return SMFConfig.from_dict(current_config(d))

    assert read({**on, "use_correction": False}).correction is None
    assert read({**on, "use_correction": True}).correction == small
    assert read({**on, "use_correction": True, "correction": None}).correction \
        == CorrectionConfig()
    assert SMF(SMFConfig(n_keypoints=K, correction=small)).config.mismatches(
        current_config({**on, "use_correction": True})) == []
    per_frame = SMFConfig(n_keypoints=K)
    assert per_frame.mismatches(on)[0] == "correction: checkpoint one, model none"
    assert SMFConfig(n_keypoints=K, correction=small).mismatches(
        per_frame.to_dict())[0] == "correction: checkpoint none, model one"


@pytest.mark.parametrize("D", [3, 2])
def test_the_papers_configuration_switches_off_every_choice_beyond_it(mesh, D):
    """SMFConfig.paper(): displacements from frame 0 as they come, the paper's f_D (the
    whole code, a free residual) and its correction (windows from zero, Eq. 9, a 3x3
    corrective); every part starts at zero, so an untrained model keeps the rest shape."""
    paper = SMFConfig.paper(n_keypoints=K, keypoint_dim=D)
    k, d, c = paper.kinetic, paper.deformation, paper.correction
    assert not (k.centre_keypoints or k.canonical_rotation or k.image_scale) and k.max_context is None
    assert d.global_frame_input and d.keypoint_heads == 0 and d.jacobian_form == "residual"
    assert d.centroid_frequencies == 0 and not d.use_first_frame
    assert c is not None and c.output == "jacobian" and c.leak == 0.0
    assert not (c.carry_state or c.drive or c.face_features or c.balance or c.spring)
    ours = SMFConfig(n_keypoints=K, keypoint_dim=D, correction=CorrectionConfig())
    assert ours.to_dict() != paper.to_dict()
    V, F = mesh
    model = SMF(dataclasses.replace(paper, deformation=dataclasses.replace(d, n_wks=8, n_eigen=24)))
    X = model.animate(V, F, _keypoints(D=D))
    assert X.shape == (6, len(V), 3) and np.isfinite(X).all()
    np.testing.assert_allclose(X - X.mean(1, keepdims=True),
                               np.broadcast_to(V - V.mean(0), X.shape), atol=1e-4)
