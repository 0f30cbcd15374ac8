"""f_D on the keypoint rig (DeformationConfig.rig_prior): an untrained model is the rig,
a trained one stays heading-equivariant, and a model without rest keypoints says so."""
import numpy as np
import pytest
import torch

from data_tools.keypoints import KEYPOINT_NAMES
from smf_lite.cli.animate import SAMPLE_KEYPOINTS
from smf_lite.geometry.keypoint_rig import KeypointRig, KeypointRigConfig
from smf_lite.geometry.rotations import axis_angle_matrix
from smf_lite.io.checkpoint import current_config
from smf_lite.models import SMF, SMFConfig
from smf_lite.models.config import DeformationConfig

NAMES = list(KEYPOINT_NAMES)


@pytest.fixture(scope="module")
def body(sample_body):
    mesh, rest = sample_body
    kp = np.load(SAMPLE_KEYPOINTS)[:12].astype(np.float32)
    return mesh.vertices, mesh.faces, rest, kp


def _model(randomise=False, **deformation):
    deformation.setdefault("rig_prior", True)
    torch.manual_seed(0)
    model = SMF(SMFConfig(n_keypoints=23, keypoint_dim=3, keypoint_names=NAMES, correction=None,
                          deformation=DeformationConfig(n_wks=8, n_eigen=24, hidden=32,
                                                        **deformation)))
    if randomise:  # a model whose f_D output is not zero
        torch.nn.init.normal_(model.deformation.head.weight, std=0.05)
        torch.nn.init.normal_(model.deformation.offset[-1].weight, std=0.05)
    return model.eval()


def test_the_rig_is_a_switch_that_replaces_the_bone_swing():
    on = _model()
    assert on.needs_rest_keypoints and not on.deformation.config.keypoint_swing
    off = SMF(SMFConfig(n_keypoints=23, keypoint_dim=3, keypoint_names=NAMES, correction=None))
    assert not off.needs_rest_keypoints and off.deformation.config.keypoint_swing  # the default


@pytest.mark.parametrize("weights", ["distance", "heat"])
def test_an_untrained_model_is_the_keypoint_rig(body, weights):
    V, F, rest, kp = body
    X = _model(rig_weights=weights).animate(V, F, kp, rest_keypoints=rest)
    rig = KeypointRig(NAMES, config=KeypointRigConfig(weights=weights))
    # the model binds its float32 rest mesh (a heat-weight vertex can see another bone
    # when its coordinates move by a rounding step)
    X_rig = rig.animate(V.astype(np.float32), F, kp, rest_keypoints=rest)
    assert np.abs(X - X_rig).max() < 1e-4  # metres: float32 solve of the rig's own gradients
    if weights == "heat":  # and not the distance-weighted rig
        assert np.abs(X - KeypointRig(NAMES).animate(V, F, kp, rest_keypoints=rest)).max() > 1e-3


def test_the_screened_solve_is_the_rig_untrained_and_a_switch(body):
    """rig_screen: an untrained model is still the rig exactly; with f_D's output drawn at
    random it differs from the plain solve's, turns with its input, and the feet (the
    lowest vertices) stay nearer the rig's than the plain solve keeps them."""
    V, F, rest, kp = body
    rig = KeypointRig(NAMES).animate(V, F, kp, rest_keypoints=rest)
    assert np.abs(_model(rig_screen=0.3).animate(V, F, kp, rest_keypoints=rest) - rig).max() < 1e-4
    screened, plain = _model(randomise=True, rig_screen=0.3), _model(randomise=True)
    for m in (screened, plain):
        m.kinetic.fit_scale([kp])
    X_s, X_p = (m.animate(V, F, kp, rest_keypoints=rest) for m in (screened, plain))
    assert np.abs(X_s - X_p).max() > 1e-3
    feet = V[:, 2] < V[:, 2].min() + 0.08
    off_s, off_p = (np.linalg.norm(X[:, feet] - rig[:, feet], axis=-1).mean() for X in (X_s, X_p))
    assert off_s < off_p, (off_s, off_p)
    R = axis_angle_matrix(np.array([0.0, 0.0, 1.0]), np.array(1.1)).astype(np.float32)
    X_turned = screened.animate(V, F, kp @ R.T, rest_keypoints=rest)
    assert np.abs(X_s @ R.T - X_turned).max() < 2e-4
    with pytest.raises(ValueError, match="rig_screen=0.3 screens .* needs rig_prior=True"):
        DeformationConfig(rig_screen=0.3)
    for bad in (0.0, -1.0, float("nan"), True):
        with pytest.raises(ValueError, match="rig_screen should be a length > 0"):
            DeformationConfig(rig_prior=True, rig_screen=bad)


def test_the_screened_solve_reuses_the_rig_pose_of_f_D(body):
    """The rig's posed surface that f_D's Jacobians were built on is handed to the solve
    (posed_jacobians(return_rig=True)); solving without it poses the rig again, with the
    same result; without the rig there is no surface to hand on."""
    V, F, rest, kp = body
    model = _model(randomise=True, rig_screen=0.3)
    model.kinetic.fit_scale([kp])
    ctx = model.prepare(V, F, rest)
    motion = model.motion_inputs(torch.as_tensor(kp))
    with torch.no_grad():
        J, offsets, X_rig = model.posed_jacobians(ctx, motion, chunk=5, return_rig=True)
        assert X_rig.shape == (len(kp), len(V), 3)
        posed = model.rig_pose(ctx, motion.keypoints, motion.rotations)[0]
        assert torch.equal(X_rig, posed)
        X_reused = model.solve(ctx, J, motion, offsets, X_rig)
        assert torch.allclose(X_reused, model.solve(ctx, J, motion, offsets), atol=1e-6)
        assert torch.allclose(model(ctx, motion)[0], X_reused, atol=1e-6)
        plain = _model(rig_prior=False)
        ctx_plain = plain.prepare(V, F)
        assert plain.posed_jacobians(ctx_plain, plain.motion_inputs(torch.as_tensor(kp)),
                                     return_rig=True)[2] is None


def test_rig_weights_need_the_rig():
    with pytest.raises(ValueError, match="rig_weights='heat' chooses .* needs rig_prior=True"):
        DeformationConfig(rig_weights="heat")
    with pytest.raises(ValueError, match="rig_weights"):
        DeformationConfig(rig_prior=True, rig_weights="bones")


def test_turning_the_input_turns_the_output_on_the_rig(body):
    V, F, rest, kp = body
    model = _model(randomise=True)
    model.kinetic.fit_scale([kp])  # the reference layout every frame is turned back onto
    X = model.animate(V, F, kp, rest_keypoints=rest)
    R = axis_angle_matrix(np.array([0.0, 0.0, 1.0]), np.array(1.1)).astype(np.float32)
    X_turned = model.animate(V, F, kp @ R.T, rest_keypoints=rest)
    assert np.abs(X @ R.T - X_turned).max() < 2e-4
    assert np.abs(X - KeypointRig(NAMES).animate(V, F, kp, rest_keypoints=rest)).max() > 1e-3


def test_a_model_on_the_rig_needs_rest_keypoints(body):
    V, F, _, kp = body
    with pytest.raises(ValueError, match=r"rest_keypoints: .*\(23, 3\).*got None"):
        _model().animate(V, F, kp)


def test_rig_prior_switch_errors():
    with pytest.raises(ValueError, match="rig_prior=True and keypoint_swing=True"):
        DeformationConfig(rig_prior=True, keypoint_swing=True)
    with pytest.raises(ValueError, match="rig_prior=True needs 3D keypoints"):
        SMF(SMFConfig(n_keypoints=23, keypoint_dim=2, keypoint_names=NAMES,
                      deformation=DeformationConfig(rig_prior=True)))
    with pytest.raises(ValueError, match="needs SMFConfig.keypoint_names"):
        SMF(SMFConfig(n_keypoints=23, keypoint_dim=3, deformation=DeformationConfig(rig_prior=True)))


def test_checkpoints_without_the_field_keep_the_bone_swing():
    d = SMFConfig(n_keypoints=23, keypoint_dim=3, keypoint_names=NAMES,
                  deformation=DeformationConfig(rig_prior=True)).to_dict()
    del d["deformation"]["rig_prior"]
    cfg = SMFConfig.from_dict(current_config(d))
    model = SMF(cfg)
    assert cfg.deformation.rig_prior is False and not model.needs_rest_keypoints
    assert model.deformation.config.keypoint_swing


def test_keep_area_changes_shapes_not_areas(body):
    """With keep_area f_D's factor Q (I + S) J0 keeps each face's area however f_D's
    output is drawn; an untrained model is still the rig, a trained one differs from the
    same weights without the switch."""
    from smf_lite.models.deformation import keep_face_areas

    V, F, rest, kp = body
    ctx = _model().prepare(V, F, rest_keypoints=rest)
    J = (torch.eye(3, dtype=torch.float64)
         + 0.3 * torch.randn(4, len(F), 3, 3, dtype=torch.float64)) @ ctx.J0.double()

    def area(M):  # the product of the two non-zero singular values
        s = torch.linalg.svdvals(M)
        return s[..., 0] * s[..., 1]

    assert (area(J) - 1).abs().max() > 0.1
    assert torch.allclose(area(keep_face_areas(J)), torch.ones(4, len(F), dtype=torch.float64),
                          atol=1e-9)
    rig = KeypointRig(NAMES).animate(V, F, kp, rest_keypoints=rest)
    assert np.abs(_model(keep_area=True).animate(V, F, kp, rest_keypoints=rest) - rig).max() < 1e-4
    kept, free = _model(randomise=True, keep_area=True), _model(randomise=True)
    for m in (kept, free):
        m.kinetic.fit_scale([kp])
    X_kept, X_free = (m.animate(V, F, kp, rest_keypoints=rest) for m in (kept, free))
    assert np.abs(X_kept - X_free).max() > 1e-3


def test_the_shipped_model_on_the_rig_adds_to_the_rig():
    """smf_small_rig.pt (f_D on the rig with bone-heat weights, screened solve, trained on
    small; the default checkpoint) against the distance-weighted rig alone on tiny's
    unseen motions, bodies it has never seen animated by motions it has not trained on:
    lower L2-V, L2-J and L2-N, and no frame below 0.9 of its volume."""
    from data_tools.dataset import load_dataset
    from smf_lite.evaluation import evaluate_methods
    from smf_lite.io.checkpoint import shipped_checkpoint

    model, extra = SMF.load(shipped_checkpoint("smf_small_rig"), return_extra=True)
    assert model.needs_rest_keypoints and model.deformation.config.rig_screen == 0.3
    assert model.deformation.config.rig_weights == "heat"
    assert all(flag in extra["command"] for flag in ("--rig ", "--rig-weights heat",
                                                      "--rig-screen 0.3", "--volume-weight 0.3"))
    assert shipped_checkpoint() == shipped_checkpoint("smf_small_rig")  # the default
    ds = load_dataset("tiny", build_if_missing=True, progress=False)
    found = evaluate_methods({"smf": model, "rig": KeypointRig(NAMES)},
                             list(ds.split("unseen_motion")), progress=False)["methods"]
    smf, rig = found["smf"]["mean"], found["rig"]["mean"]
    for key in ("L2-V", "L2-J", "L2-N"):
        assert smf[key] < rig[key], (key, smf[key], rig[key])
    assert smf["Vol worst"] >= 0.9, smf["Vol worst"]
