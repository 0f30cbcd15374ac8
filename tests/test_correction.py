"""Tests for smf_lite.models.correction (the ANODE temporal correction, paper Sec. 3.4)."""

import pytest
import torch

from smf_lite.models.correction import DISPLACEMENT_SCALE, CorrectionConfig, TemporalCorrection
from smf_lite.models.springs import bank_response

TINY = {"window": 4, "augment": 3, "width": 4, "heads": 2, "hidden": 8, "depth": 2, "time_features": 4,
        "drive": False, "spring": False, "balance": False, "face_features": False, "leak": 0.0,
         "output": "jacobian"}  # the paper


def _random_last_layer(model, scale=0.3, seed=0):
    g = torch.Generator().manual_seed(seed)
    last = model.dynamics.rest[-1]
    with torch.no_grad():
        last.weight.copy_(torch.randn(last.weight.shape, generator=g) * scale)
        last.bias.copy_(torch.randn(last.bias.shape, generator=g) * scale)


def _posed(T, m, dtype=torch.float32, seed=0):
    g = torch.Generator().manual_seed(seed)
    J0 = torch.eye(3, dtype=dtype).expand(m, 3, 3) + 0.1 * torch.randn(m, 3, 3, generator=g, dtype=dtype)
    J = J0 + 0.2 * torch.randn(T, m, 3, 3, generator=g, dtype=dtype)
    return J, J0


@pytest.mark.parametrize("T", [1, 5, 9])
@pytest.mark.parametrize("feedback", [False, True])
def test_zero_dynamics_returns_per_frame_jacobians(T, feedback):
    torch.manual_seed(0)
    model = TemporalCorrection(CorrectionConfig(**TINY, state_feedback=feedback))
    with torch.no_grad():  # a random projection W_p: only the dynamics are zero
        model.project.weight.normal_()
        model.dynamics.rest[-1].weight.zero_()
        model.dynamics.rest[-1].bias.zero_()
    J, J0 = _posed(T, 6)
    assert torch.count_nonzero(model(J, J0)) == 0


@pytest.mark.parametrize("carry", [True, False])
def test_constant_dynamics_integrate_linearly(carry):
    """f_C = c gives hat J^C(frame k) = c * (k - start) / W: Euler is exact on a constant."""
    cfg = CorrectionConfig(**TINY, carry_state=carry)
    model = TemporalCorrection(cfg)
    c = torch.linspace(-1, 1, cfg.state_dim)
    with torch.no_grad():
        model.dynamics.rest[-1].weight.zero_()
        model.dynamics.rest[-1].bias.copy_(c)
    T, W = 10, cfg.window
    J, J0 = _posed(T, 3)
    k = torch.arange(T, dtype=torch.float32)
    start = torch.zeros(T) if carry else (k // W) * W
    states = ((k - start) / W)[:, None, None] * c  # (T, 1, 9+A)
    with torch.no_grad():
        Wp = model.project(states.expand(T, 3, -1)).reshape(T, 3, 3, 3)
        assert torch.allclose(model(J, J0), Wp @ J0, atol=1e-5)


@pytest.mark.parametrize("feedback", [False, True])
def test_state_starts_at_zero(feedback):
    torch.manual_seed(1)
    model = TemporalCorrection(CorrectionConfig(**TINY, state_feedback=feedback))
    _random_last_layer(model)
    J, J0 = _posed(7, 5)
    out = model(J, J0)
    assert torch.count_nonzero(out[0]) == 0
    assert torch.count_nonzero(out[1:]) > 0


def test_euler_matches_a_hand_written_loop():
    """odeint(method='euler') equals y_{i+1} = y_i + dt f(t_i, y_i), written out here
    (with state feedback: the whole augmented state is integrated, then projected)."""
    torch.manual_seed(2)
    cfg = CorrectionConfig(**TINY, state_feedback=True, carry_state=False)
    model = TemporalCorrection(cfg)
    _random_last_layer(model)
    J, J0 = _posed(4, 5, seed=3)  # one window
    out = model(J, J0)
    W = cfg.window
    times = torch.arange(4.0) / W
    enc_p = model.encode_pose(J.reshape(4, 5, 9).transpose(0, 1), times)
    enc_c = model.encode_correctives(torch.zeros(5, W, 9), (torch.arange(W) - W) / W)
    ctx = model.dynamics.condition(J0.reshape(5, 9), enc_p, enc_c)
    y = torch.zeros(5, cfg.state_dim)
    ys = [y]
    for i in range(3):
        y = y + (times[i + 1] - times[i]) * model.dynamics(times[i], y, ctx)
        ys.append(y)
    expected = model.project(torch.stack(ys)).reshape(4, 5, 3, 3) @ J0
    assert torch.allclose(out, expected, atol=1e-6)


def test_state_feedback_switch():
    """With the state weights at zero, feedback on equals feedback off; non-zero changes it."""
    torch.manual_seed(3)
    off = TemporalCorrection(CorrectionConfig(**TINY, state_feedback=False))
    _random_last_layer(off)
    on = TemporalCorrection(CorrectionConfig(**TINY, state_feedback=True))
    missing = on.load_state_dict(off.state_dict(), strict=False).missing_keys
    assert missing == ["dynamics.first_state.weight"]
    J, J0 = _posed(9, 4)
    with torch.no_grad():
        on.dynamics.first_state.weight.zero_()
        assert torch.allclose(on(J, J0), off(J, J0), atol=1e-6)
        on.dynamics.first_state.weight.normal_()
        assert not torch.allclose(on(J, J0), off(J, J0), atol=1e-4)


def test_previous_window_conditions_the_next():
    """E_C sees the previous window: changing frames of window 0 changes window 1's
    correctives even with carry_state off (only E_C links them)."""
    torch.manual_seed(4)
    model = TemporalCorrection(CorrectionConfig(**TINY, carry_state=False))
    _random_last_layer(model)
    J, J0 = _posed(8, 4)
    J2 = J.clone()
    J2[1] += 3.0
    a, b = model(J, J0), model(J2, J0)
    assert (a[4:] - b[4:]).abs().max() > 1e-6
    model.encode_correctives.embed.weight.data.zero_()  # cut E_C's input: no link left
    a, b = model(J, J0), model(J2, J0)
    assert torch.equal(a[4:], b[4:])


@pytest.mark.parametrize("feedback", [False, True])
def test_gradcheck_float64(feedback):
    torch.manual_seed(5)
    cfg = CorrectionConfig(**TINY, state_feedback=feedback, detach_between_windows=False)
    model = TemporalCorrection(cfg).double()
    _random_last_layer(model)
    model.double()
    J, J0 = _posed(6, 3, dtype=torch.float64)  # two windows of W = 4
    J.requires_grad_(True)
    assert torch.autograd.gradcheck(lambda x: model(x, J0), (J,), eps=1e-6, atol=1e-5,
                                    fast_mode=True)
    # and through the parameters of f_C's time input and W_p, by functional_call
    names = ["dynamics.first_time.weight", "project.weight"]
    params = tuple(dict(model.named_parameters())[n].detach().clone().requires_grad_(True)
                   for n in names)

    def through_params(*ps):
        return torch.func.functional_call(model, dict(zip(names, ps)), (J.detach(), J0))

    assert torch.autograd.gradcheck(through_params, params, eps=1e-6, atol=1e-5, fast_mode=True)


def test_gradient_reaches_all_parameters():
    torch.manual_seed(6)
    model = TemporalCorrection(CorrectionConfig(**TINY, state_feedback=True))
    _random_last_layer(model)
    J, J0 = _posed(9, 4)
    model(J, J0).square().sum().backward()
    for name, p in model.named_parameters():
        assert p.grad is not None and torch.count_nonzero(p.grad) > 0, name


def test_detach_bounds_the_graph():
    """With detach_between_windows the loss of the last window does not reach frame 0."""
    torch.manual_seed(7)
    model = TemporalCorrection(CorrectionConfig(**TINY))
    _random_last_layer(model)
    J, J0 = _posed(12, 3)
    J.requires_grad_(True)
    model(J, J0)[8:].sum().backward()
    assert torch.count_nonzero(J.grad[:4]) == 0
    assert torch.count_nonzero(J.grad[8:]) > 0


def test_dtype_and_bad_configs():
    model = TemporalCorrection(CorrectionConfig(**TINY)).double()
    J, J0 = _posed(3, 2, dtype=torch.float64)
    assert model(J, J0).dtype == torch.float64
    with pytest.raises(ValueError, match="heads must divide width"):
        CorrectionConfig(width=6, heads=4)
    with pytest.raises(ValueError, match="augment"):
        CorrectionConfig(augment=-1)
    with pytest.raises(TypeError, match="CorrectionConfig"):
        TemporalCorrection({"window": 4})


def test_correctives_stay_tangent_when_J0_is_a_projector():
    """With J_0 = I - n n^T (smf_lite's rest Jacobians) the corrective satisfies J^C n = 0."""
    torch.manual_seed(8)
    model = TemporalCorrection(CorrectionConfig(**TINY))
    _random_last_layer(model)
    n = torch.nn.functional.normalize(torch.randn(5, 3), dim=-1)
    P = torch.eye(3) - n[:, :, None] * n[:, None, :]
    J = P + 0.2 * torch.randn(6, 5, 3, 3)
    out = model(J, P)
    assert out.abs().max() > 1e-4
    assert (out @ n[None, :, :, None]).abs().max() < 1e-6


@pytest.mark.parametrize("carry", [True, False])
def test_folded_projection_equals_the_augmented_integral(carry):
    """Eq. 9: integrating W_p f_C (9 numbers) gives the same correctives and gradients as
    integrating the 9 + A state and projecting it (the path state feedback takes, here
    with its state weights at zero). (With detach_between_windows the values still agree,
    but the truncated gradient of W_p differs: the full path also differentiates W_p
    through the carried, detached state.)"""
    torch.manual_seed(10)
    cfg = dict(TINY, augment=16, carry_state=carry, detach_between_windows=False)
    folded = TemporalCorrection(CorrectionConfig(**cfg))
    _random_last_layer(folded)
    full = TemporalCorrection(CorrectionConfig(**cfg, state_feedback=True))
    full.load_state_dict(folded.state_dict(), strict=False)
    with torch.no_grad():
        full.dynamics.first_state.weight.zero_()
    J, J0 = _posed(10, 4)
    a, b = full(J, J0), folded(J, J0)
    assert torch.allclose(a, b, atol=1e-6)
    assert a.abs().max() > 1e-3
    (J + a).square().sum().backward()
    (J + b).square().sum().backward()
    grads = dict(full.named_parameters())
    for name, pb in folded.named_parameters():
        assert torch.allclose(grads[name].grad, pb.grad, atol=1e-5), name


def test_gradcheck_sees_the_truncation():
    """Window 1's correctives as a function of window 0's frames: gradcheck passes without
    truncation and fails with detach_between_windows (the analytic gradient is then zero
    by design) -- so the gradchecks above can fail."""
    J, J0 = _posed(6, 3, dtype=torch.float64)
    first = J[:4].clone().requires_grad_(True)

    def window1(model):
        return lambda x: model(torch.cat([x, J[4:]]), J0)[4:]

    for detach, expected in ((False, True), (True, False)):
        torch.manual_seed(5)
        model = TemporalCorrection(CorrectionConfig(**TINY, detach_between_windows=detach,
                                                    carry_state=True))
        _random_last_layer(model)
        model.double()
        ok = torch.autograd.gradcheck(window1(model), (first,), eps=1e-6, atol=1e-7,
                                      fast_mode=True, raise_exception=False)
        assert ok is expected, detach


# ----------------------------------------------------------------- smf_lite's additions

FULL = dict(TINY, drive=True, face_features=True, leak=2.0, carry_state=True)


def _smooth_clip(T, m, seed=0):
    """Posed Jacobians, drive and face features that vary smoothly over T frames."""
    g = torch.Generator().manual_seed(seed)
    t = torch.arange(T, dtype=torch.float32)[:, None, None]
    phase = torch.rand(1, m, 1, generator=g) * 6.28
    J0 = torch.eye(3).expand(m, 3, 3).clone()
    J = J0 + 0.2 * torch.sin(0.15 * t[..., None] + phase[..., None]) * torch.ones(3, 3)
    drive = torch.cos(0.15 * t + phase) * torch.tensor([0.0, 0.0, 1.0])
    features = torch.randn(m, 5, generator=g)
    return J, J0, drive, features


def test_leak_bounds_the_carried_state():
    """d y / dt = c - lambda y: y tends to c / lambda, never beyond, over any length."""
    cfg = CorrectionConfig(**dict(TINY, leak=2.0, carry_state=True, augment=0))
    model = TemporalCorrection(cfg)
    c = torch.linspace(-1, 1, cfg.state_dim)
    with torch.no_grad():
        model.dynamics.rest[-1].weight.zero_()
        model.dynamics.rest[-1].bias.copy_(c)
        model.project.weight.copy_(torch.eye(9))  # with J_0 = I the correctives are the state
    J, _ = _posed(200, 2)
    J0 = torch.eye(3).expand(2, 3, 3)
    states = model(J, J0).detach().reshape(200, 2, 9)
    limit = (c / cfg.leak).abs()
    assert (states.abs() <= limit + 1e-5).all()
    assert torch.allclose(states[-1, 0], c / cfg.leak, atol=1e-3)  # reached
    undamped = TemporalCorrection(CorrectionConfig(**dict(TINY, leak=0.0, carry_state=True,
                                                          augment=0)))
    undamped.load_state_dict(model.state_dict())
    assert undamped(J, J0).abs().max() > 10 * limit.max()


def test_corrective_is_continuous_across_window_borders():
    """On a smooth clip the corrective's jump at a window border is no larger than its
    largest step inside a window (carried, leaky state); the paper's reset is not."""
    torch.manual_seed(3)
    T, m = 40, 6
    J, J0, drive, features = _smooth_clip(T, m)
    model = TemporalCorrection(CorrectionConfig(**FULL), face_dim=5)
    _random_last_layer(model, scale=0.5)
    C = model(J, J0, drive=drive, face_features=features)
    steps = (C[1:] - C[:-1]).flatten(1).norm(dim=-1)  # step k -> k + 1
    W = FULL["window"]
    border = torch.zeros(T - 1, dtype=torch.bool)
    border[W - 1::W] = True  # from the last frame of a window to the first of the next
    assert steps[border].max() <= steps[~border].max()
    reset = TemporalCorrection(CorrectionConfig(**dict(FULL, carry_state=False)), face_dim=5)
    reset.load_state_dict(model.state_dict())
    C = reset(J, J0, drive=drive, face_features=features)
    steps = (C[1:] - C[:-1]).flatten(1).norm(dim=-1)
    assert steps[border].max() > 1.5 * steps[~border].max()


def test_drive_and_face_features_are_read():
    torch.manual_seed(4)
    J, J0, drive, features = _smooth_clip(9, 4)
    model = TemporalCorrection(CorrectionConfig(**FULL), face_dim=5)
    _random_last_layer(model)
    base = model(J, J0, drive=drive, face_features=features)
    assert not torch.allclose(model(J, J0, drive=-drive, face_features=features), base)
    assert not torch.allclose(model(J, J0, drive=drive, face_features=-features), base)


def test_face_dim_and_leak_are_checked():
    with pytest.raises(ValueError, match="face_dim"):
        TemporalCorrection(CorrectionConfig(**FULL))
    for bad in (-1.0, float("nan"), 4.0):  # window is 4
        with pytest.raises(ValueError, match="leak"):
            CorrectionConfig(**dict(TINY, leak=bad))


def _spring_model(carry_state=True, seed=0, **switches):
    cfg = CorrectionConfig(**dict(FULL, spring=True, output="displacement",
                                  carry_state=carry_state, **switches))
    model = TemporalCorrection(cfg, face_dim=5)
    g = torch.Generator().manual_seed(seed)
    with torch.no_grad():  # a gain per face on its springs; f_C's own rate stays zero
        last = model.tissue[-1]
        last.weight.copy_(torch.randn(last.weight.shape, generator=g))
        last.bias.copy_(torch.randn(last.bias.shape, generator=g))
    return model


def _spring_clip(T, m, seed=0):
    J, J0, drive, features = _smooth_clip(T, m, seed)
    g = torch.Generator().manual_seed(seed + 1)
    frames = torch.linalg.qr(torch.randn(T, m, 3, 3, generator=g))[0]
    return J, J0, drive, features, {"spring_drive": drive.roll(1, -1), "frames": frames}


def _recorded_displacements(model, J, J0, drive, features, **inputs):
    seen = []

    def displacement_jacobians(d):  # any linear map of the displacement will do here
        seen.append(d / DISPLACEMENT_SCALE)
        return d[..., :, None] * torch.ones(3)

    model(J, J0, drive=drive, face_features=features,
          displacement_jacobians=displacement_jacobians, **inputs)
    return torch.cat(seen)


def test_springs_run_on_through_window_borders():
    """Carried, the windows are invisible to the springs: the displacements equal the
    gains on one run of the bank over the whole clip, turned by the frames; reset, each
    window starts at rest."""
    T, m = 19, 4
    J, J0, drive, features, inputs = _spring_clip(T, m)
    model = _spring_model()
    with torch.no_grad():
        u = _recorded_displacements(model, J, J0, drive, features, **inputs)
        responses, _ = bank_response(inputs["spring_drive"])
        whole = model.displacement(model.rest_inputs(J0, features), 0.0, responses,
                                   inputs["frames"], None)
    assert torch.allclose(u, whole, atol=1e-5)
    assert u.abs().max() > 0.01
    reset = _spring_model(carry_state=False)
    with torch.no_grad():
        u = _recorded_displacements(reset, J, J0, drive, features, **inputs)
    W = FULL["window"]
    assert torch.all(u[::W] == 0) and u[1::W].abs().max() > 0


def test_springs_need_a_displacement():
    with pytest.raises(ValueError, match="spring acts on a displacement"):
        CorrectionConfig(spring=True, balance=False, output="jacobian")


def test_springs_start_at_zero():
    """As built, the correction adds nothing: the per-frame model, unchanged."""
    J, J0, drive, features, inputs = _spring_clip(9, 3)
    model = TemporalCorrection(CorrectionConfig(**dict(FULL, spring=True, balance=False,
                                                       output="displacement")), face_dim=5)
    with torch.no_grad():
        assert _recorded_displacements(model, J, J0, drive, features, **inputs).abs().max() == 0


# ----------------------------------------------------------------- balance


def test_balance_keeps_the_centroid_and_shifts_in_proportion_to_softness():
    """The balanced displacement has no area-weighted mean, and what was taken off each
    face is its softness times one shared vector: rigid faces are not moved."""
    T, m = 9, 5
    J, J0, drive, features, inputs = _spring_clip(T, m)
    areas = torch.rand(m, generator=torch.Generator().manual_seed(1)) + 0.5
    raw = _spring_model(balance=False)
    cfg = CorrectionConfig(**dict(FULL, spring=True, output="displacement", balance=True))
    balanced = TemporalCorrection(cfg, face_dim=5)
    missing = balanced.load_state_dict(raw.state_dict(), strict=False).missing_keys
    assert missing and all(k.startswith("softness.") for k in missing)
    with torch.no_grad():
        balanced.softness[-1].bias.fill_(0.3)
        d_raw = _recorded_displacements(raw, J, J0, drive, features, **inputs)

        def run(model):
            seen = []

            def dj(d):
                seen.append(d / DISPLACEMENT_SCALE)
                return d[..., :, None] * torch.ones(3)
            model(J, J0, drive=drive, face_features=features, displacement_jacobians=dj,
                  face_areas=areas, **inputs)
            return torch.cat(seen)
        d_bal = run(balanced)
        rest = torch.cat([J0.reshape(m, 9), features], -1)
        softness = torch.sigmoid(balanced.softness(rest))[:, 0]
    w = areas / areas.sum()
    assert torch.allclose(torch.einsum("m,tmd->td", w, d_bal), torch.zeros(T, 3), atol=1e-5)
    assert torch.einsum("m,tmd->td", w, d_raw).abs().max() > 1e-3  # there was a shift to take
    shift = (d_raw - d_bal) / softness[None, :, None]               # the same for every face
    assert torch.allclose(shift, shift[:, :1].expand_as(shift), atol=1e-4)


def test_balance_needs_a_displacement():
    with pytest.raises(ValueError, match="balance acts on a displacement"):
        CorrectionConfig(balance=True, spring=False, output="jacobian")
