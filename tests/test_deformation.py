"""Per-frame deformation f_D: split first layer, rest pose at init, tangent Jacobians."""
import numpy as np
import pytest
import torch
import trimesh

from smf_lite.models.deformation import DeformationConfig, DeformationNet, prepare_mesh


@pytest.fixture(scope="module")
def ctx():
    m = trimesh.creation.icosphere(subdivisions=2)
    V = np.asarray(m.vertices) * np.array([0.2, 0.3, 0.9])
    return prepare_mesh(V, np.asarray(m.faces), DeformationConfig(n_wks=8, n_eigen=24))


def _net(randomise=False, **kw):
    kw.setdefault("keypoint_swing", False)   # the swing needs a reference layout: see below
    torch.manual_seed(0)
    net = DeformationNet(DeformationConfig(n_wks=8, n_eigen=24, hidden=32, **kw), n_keypoints=4)
    if randomise:  # the head starts at zero; give it weights so the residual is not zero
        torch.nn.init.normal_(net.head.weight, std=0.1)
        torch.nn.init.normal_(net.offset[-1].weight, std=0.1)
    return net


def test_context_holds_features_rest_jacobians_and_weights(ctx):
    m = ctx.n_faces
    assert ctx.features.shape == (m, 6 + 8)
    assert ctx.J0.shape == (m, 3, 3)
    # J0 is the tangent projector I - n n^T: symmetric, idempotent, kills the normal
    n = ctx.features[:, 3:6]
    torch.testing.assert_close(ctx.J0, torch.eye(3) - n[:, :, None] * n[:, None, :],
                               atol=1e-5, rtol=0)
    assert float(ctx.vertex_weights.sum()) == pytest.approx(1.0, abs=1e-6)


def test_untrained_network_returns_the_rest_jacobians(ctx):
    net = _net()
    J, off = net(ctx, torch.randn(5, net.frame_dim), torch.randn(5, 3))
    assert J.shape == (5, ctx.n_faces, 3, 3) and off.shape == (5, 3)
    torch.testing.assert_close(J, ctx.J0.expand_as(J))
    assert torch.all(off == 0)


def test_split_first_layer_equals_one_linear_on_the_concatenation(ctx):
    """W_face a_f + W_frame b_k == W [a_f; b_k]: compare with a naive per-(frame, face) loop."""
    net = _net(randomise=True, jacobian_form="residual", keypoint_heads=0,
               global_frame_input=True)
    T = 3
    frame_inputs = torch.randn(T, net.frame_dim)
    with torch.no_grad():
        J, _ = net(ctx, frame_inputs, torch.zeros(T, 3))
        per_face, _ = net.pointnet(ctx.features)
        C = ctx.features
        freq = torch.pi * 2.0 ** torch.arange(net.config.centroid_frequencies)
        x = C[:, :3, None] * freq                                     # (m, 3, L)
        a = torch.cat([ctx.J0.flatten(-2), per_face, C, x.sin().flatten(1),
                       x.cos().flatten(1)], -1)                        # (m, face_dim)
        assert a.shape[1] == net.config.face_dim
        W = torch.cat([net.face_layer.weight, net.frame_layer.weight], 1)
        for k in range(T):
            for f in (0, 7, ctx.n_faces - 1):
                x = torch.cat([a[f], frame_inputs[k]])
                h = torch.relu(W @ x + net.face_layer.bias)
                R = net.head(net.trunk(h)).view(3, 3)
                torch.testing.assert_close(J[k, f], (ctx.J0[f] + R) @ ctx.J0[f],
                                           atol=1e-5, rtol=0)


@pytest.mark.parametrize("L", [0, 3])
def test_predicted_jacobians_are_tangent(ctx, L):
    net = _net(randomise=True, centroid_frequencies=L)
    with torch.no_grad():
        J, _ = net(ctx, torch.randn(4, net.frame_dim), torch.zeros(4, 3))
    n = ctx.features[:, 3:6]
    assert (J @ n[None, :, :, None]).abs().max() < 1e-5


def test_pointnet_global_feature_is_order_invariant(ctx):
    net = _net(randomise=True)
    perm = torch.randperm(ctx.n_faces)
    with torch.no_grad():
        out, g = net.pointnet(ctx.features)
        out_p, g_p = net.pointnet(ctx.features[perm])
    torch.testing.assert_close(g, g_p)
    torch.testing.assert_close(out[perm], out_p)


def test_face_term_is_computed_once_for_all_chunks(ctx):
    from smf_lite.models import SMF, SMFConfig

    model = SMF(SMFConfig(n_keypoints=4, deformation=DeformationConfig(n_wks=8, n_eigen=24)))
    calls = []
    model.deformation.pointnet.register_forward_hook(lambda *a: calls.append(1))
    kp = torch.randn(10, 4, 3)
    c = model.prepare(ctx.vertices.numpy(), ctx.faces.numpy())
    J, off = model.posed_jacobians(c, model.motion_inputs(kp), chunk=4)
    assert J.shape == (10, c.n_faces, 3, 3) and off.shape == (10, 3)
    assert len(calls) == 1


def test_config_validation():
    with pytest.raises(ValueError, match="n_layers"):
        DeformationConfig(n_layers=1)
    with pytest.raises(ValueError, match="hidden"):
        DeformationConfig(hidden=0)
    with pytest.raises(TypeError, match="DeformationConfig"):
        DeformationNet({"hidden": 3})


def test_rotation_stretch_output_is_a_rotation_times_a_stretch():
    """Zero output is the rest pose; with S = 0 the Jacobian is an exact rotation on the
    tangent plane (J^T J = J0), whatever the 6D part; S scales it symmetrically."""

    from smf_lite.models.deformation import jacobians_from_output

    m = trimesh.creation.icosphere(subdivisions=1)
    J0 = prepare_mesh(m.vertices, m.faces, DeformationConfig(n_wks=4, n_eigen=8)).J0.double()
    zero = torch.zeros(2, len(m.faces), 12, dtype=torch.float64)
    torch.testing.assert_close(jacobians_from_output(zero, J0, "rotation_stretch"),
                               J0.expand(2, -1, -1, -1))
    out = zero.clone()
    out[..., :6] = torch.randn(2, len(m.faces), 6, dtype=torch.float64)
    J = jacobians_from_output(out, J0, "rotation_stretch")
    torch.testing.assert_close(J.transpose(-1, -2) @ J, J0.expand_as(J))
    out[..., 6:9] = 0.5                                      # S = 0.5 I: a 1.5x stretch
    J = jacobians_from_output(out, J0, "rotation_stretch")
    torch.testing.assert_close(J.transpose(-1, -2) @ J, 2.25 * J0.expand_as(J))


def test_unknown_jacobian_form_is_named():
    with pytest.raises(ValueError, match="jacobian_form"):
        DeformationConfig(jacobian_form="free")


def test_each_face_reads_its_own_mix_of_the_keypoints(ctx):
    """keypoint_heads without the global frame input: a face's Jacobian depends on the
    keypoints only through its attention-weighted keypoints, so moving a keypoint no face
    attends to changes nothing, and moving the one they attend to changes them."""
    net = _net(randomise=True, keypoint_heads=2)
    with torch.no_grad():
        net.attend.weight.zero_()
        bias = torch.full((2, 4), -30.0)
        bias[:, 1] = 30.0                                            # every face reads keypoint 1
        net.attend.bias.copy_(bias.flatten())
        x = torch.randn(1, net.frame_dim)
        y = x.clone()
        y[0, -12:-9] += 1.0                                          # move keypoint 0 only
        z = x.clone()
        z[0, -9:-6] += 1.0                                           # move keypoint 1 only
        J = [net(ctx, v, torch.zeros(1, 3))[0] for v in (x, y, z)]
    torch.testing.assert_close(J[1], J[0], atol=1e-6, rtol=0)
    assert (J[2] - J[0]).abs().max() > 1e-3


def test_bone_swing_turns_the_reference_bone_onto_the_frame_bone():
    from smf_lite.models.deformation import bone_swing

    torch.manual_seed(0)
    d_ref, d = torch.randn(6, 3), torch.randn(2, 6, 3)
    R = bone_swing(d_ref, d, eps=1e-6)
    torch.testing.assert_close(R @ R.transpose(-1, -2), torch.eye(3).expand_as(R),
                               atol=1e-5, rtol=0)
    def unit(x):
        return x / x.norm(dim=-1, keepdim=True)

    torch.testing.assert_close((R @ unit(d_ref)[..., None])[..., 0], unit(d), atol=1e-5, rtol=0)
    # a zero-length bone (uniform attention) gives the identity
    torch.testing.assert_close(bone_swing(torch.zeros(6, 3), d), torch.eye(3).expand_as(R))


def test_keypoint_swing_needs_two_heads_and_the_reference(ctx):
    with pytest.raises(ValueError, match="keypoint_heads"):
        DeformationConfig(keypoint_swing=True, keypoint_heads=1)
    net = _net(keypoint_heads=2, keypoint_swing=True)
    x = torch.randn(2, net.frame_dim)
    with pytest.raises(ValueError, match="reference"):
        net(ctx, x, torch.zeros(2, 3))
    J, _ = net(ctx, x, torch.zeros(2, 3), reference=torch.randn(4, 3))
    torch.testing.assert_close(J, ctx.J0.expand_as(J))          # uniform attention: no bone


def test_local_jacobians_need_keypoint_heads():
    with pytest.raises(ValueError, match="keypoint_heads"):
        DeformationConfig(keypoint_heads=0)
    DeformationConfig(keypoint_heads=0, global_frame_input=True)     # the paper's f_D
