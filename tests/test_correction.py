"""Tests for smf_lite.models.correction (ANODE temporal correction, paper Sec. 3.4)."""
import itertools

import pytest
import torch

from smf_lite.geometry import moving_face_frames
from smf_lite.models.correction import (
    DISPLACEMENT_SCALE,
    DRIVE_SCALE,
    SPRING_BANK,
    CorrectionConfig,
    TemporalCorrection,
    bank_response,
    local_drive,
    split_windows,
    spring_coefficients,
    spring_response,
    stitch_windows,
    time_encoding,
    window_bounds,
)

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


@pytest.mark.parametrize("T", [1, 31, 32, 33, 1000])
def test_split_stitch_preserves_order_and_count(T):
    x = torch.arange(T * 2).reshape(T, 2)
    windows = split_windows(x, 32)
    assert len(windows) == -(-T // 32)
    assert all(w.shape[0] == 32 for w in windows[:-1])
    assert windows[-1].shape[0] == T - 32 * (len(windows) - 1)
    assert torch.equal(stitch_windows(windows), x)
    bounds = window_bounds(T, 32)
    assert bounds[0][0] == 0 and bounds[-1][1] == T
    assert all(a[1] == b[0] for a, b in itertools.pairwise(bounds))


def test_window_errors():
    with pytest.raises(ValueError, match="window"):
        window_bounds(10, 0)
    with pytest.raises(ValueError, match="n_frames"):
        window_bounds(0, 32)
    with pytest.raises(ValueError, match="trailing shape"):
        stitch_windows([torch.zeros(2, 3), torch.zeros(2, 4)])


def test_time_encoding_values():
    t = torch.tensor([0.0, 0.5])
    enc = time_encoding(t, 4)
    expected = torch.tensor([[0.0, 0.0, 1.0, 1.0], [1.0, 0.0, 0.0, -1.0]])
    assert torch.allclose(enc, expected, atol=1e-6)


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
    out = model(J, J0, return_states=True)
    assert torch.equal(out.jacobians, J)
    assert torch.count_nonzero(out.states) == 0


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
    out = model(J, J0, return_states=True)
    k = torch.arange(T, dtype=torch.float32)
    start = torch.zeros(T) if carry else (k // W) * W
    expected = ((k - start) / W)[:, None, None] * c  # (T, 1, 9+A)
    assert torch.allclose(out.states, expected.expand(T, 3, -1), atol=1e-5)
    Wp = model.project(out.states).reshape(T, 3, 3, 3)
    assert torch.allclose(out.correctives, Wp @ J0, atol=1e-6)
    assert torch.allclose(out.jacobians, J + out.correctives)


@pytest.mark.parametrize("feedback", [False, True])
def test_state_starts_at_zero(feedback):
    torch.manual_seed(1)
    model = TemporalCorrection(CorrectionConfig(**TINY, state_feedback=feedback))
    _random_last_layer(model)
    J, J0 = _posed(7, 5)
    out = model(J, J0, return_states=True)
    assert torch.count_nonzero(out.states[0]) == 0
    assert torch.count_nonzero(out.correctives[0]) == 0
    assert torch.count_nonzero(out.states[1:]) > 0


def test_euler_matches_a_hand_written_loop():
    """odeint(method='euler') equals y_{i+1} = y_i + dt f(t_i, y_i), written out here."""
    torch.manual_seed(2)
    cfg = CorrectionConfig(**TINY, state_feedback=True, carry_state=False)
    model = TemporalCorrection(cfg)
    _random_last_layer(model)
    J, J0 = _posed(4, 5, seed=3)  # one window
    out = model(J, J0, return_states=True)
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
    assert torch.allclose(out.states, torch.stack(ys), atol=1e-6)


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
        assert torch.allclose(on(J, J0).jacobians, off(J, J0).jacobians, atol=1e-6)
        on.dynamics.first_state.weight.normal_()
        assert not torch.allclose(on(J, J0).jacobians, off(J, J0).jacobians, atol=1e-4)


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
    assert (a.correctives[4:] - b.correctives[4:]).abs().max() > 1e-6
    model.encode_correctives.embed.weight.data.zero_()  # cut E_C's input: no link left
    a, b = model(J, J0), model(J2, J0)
    assert torch.equal(a.correctives[4:], b.correctives[4:])


@pytest.mark.parametrize("feedback", [False, True])
def test_gradcheck_float64(feedback):
    torch.manual_seed(5)
    cfg = CorrectionConfig(**TINY, state_feedback=feedback, detach_between_windows=False)
    model = TemporalCorrection(cfg).double()
    _random_last_layer(model)
    model.double()
    J, J0 = _posed(6, 3, dtype=torch.float64)  # two windows of W = 4
    J.requires_grad_(True)
    assert torch.autograd.gradcheck(lambda x: model(x, J0).jacobians, (J,), eps=1e-6, atol=1e-5,
                                    fast_mode=True)
    # and through the parameters of f_C's time input and W_p, by functional_call
    names = ["dynamics.first_time.weight", "project.weight"]
    params = tuple(dict(model.named_parameters())[n].detach().clone().requires_grad_(True)
                   for n in names)

    def through_params(*ps):
        return torch.func.functional_call(model, dict(zip(names, ps)), (J.detach(), J0)).jacobians

    assert torch.autograd.gradcheck(through_params, params, eps=1e-6, atol=1e-5, fast_mode=True)


def test_gradient_reaches_all_parameters():
    torch.manual_seed(6)
    model = TemporalCorrection(CorrectionConfig(**TINY, state_feedback=True))
    _random_last_layer(model)
    J, J0 = _posed(9, 4)
    model(J, J0).jacobians.square().sum().backward()
    for name, p in model.named_parameters():
        assert p.grad is not None and torch.count_nonzero(p.grad) > 0, name


def test_detach_bounds_the_graph():
    """With detach_between_windows the loss of the last window does not reach frame 0."""
    torch.manual_seed(7)
    model = TemporalCorrection(CorrectionConfig(**TINY))
    _random_last_layer(model)
    J, J0 = _posed(12, 3)
    J.requires_grad_(True)
    model(J, J0).correctives[8:].sum().backward()
    assert torch.count_nonzero(J.grad[:4]) == 0
    assert torch.count_nonzero(J.grad[8:]) > 0


def test_dtype_and_bad_inputs():
    model = TemporalCorrection(CorrectionConfig(**TINY)).double()
    J, J0 = _posed(3, 2, dtype=torch.float64)
    assert model(J, J0).jacobians.dtype == torch.float64
    with pytest.raises(ValueError, match="posed_jacobians must have shape"):
        model(J.reshape(3, 2, 9), J0)
    with pytest.raises(ValueError, match="rest_jacobians must have shape"):
        model(J, J0[:1])
    bad = J.clone()
    bad[0, 0, 0, 0] = float("nan")
    with pytest.raises(ValueError, match="NaN"):
        model(bad, J0)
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
    assert out.correctives.abs().max() > 1e-4
    assert (out.correctives @ n[None, :, :, None]).abs().max() < 1e-6


@pytest.mark.parametrize("feedback", [False, True])
def test_unrolled_integrator_equals_odeint(feedback):
    torch.manual_seed(9)
    a = TemporalCorrection(CorrectionConfig(**TINY, state_feedback=feedback), integrator="odeint")
    _random_last_layer(a)
    b = TemporalCorrection(CorrectionConfig(**TINY, state_feedback=feedback), integrator="unrolled")
    b.load_state_dict(a.state_dict())
    J, J0 = _posed(11, 4)
    J.requires_grad_(True)
    out_a, out_b = a(J, J0, return_states=True), b(J, J0, return_states=True)
    assert torch.allclose(out_a.states, out_b.states, atol=1e-6)
    ga = torch.autograd.grad(out_a.jacobians.square().sum(), J)[0]
    gb = torch.autograd.grad(out_b.jacobians.square().sum(), J)[0]
    assert torch.allclose(ga, gb, atol=1e-5)
    with pytest.raises(ValueError, match="integrator"):
        TemporalCorrection(CorrectionConfig(**TINY), integrator="rk4")


@pytest.mark.parametrize("carry", [True, False])
def test_folded_projection_equals_the_augmented_integral(carry):
    """Eq. 9: integrating W_p f_C (9 numbers) gives the same correctives and gradients as
    integrating the 9 + A state and projecting it. (With detach_between_windows the
    values still agree, but the truncated gradient of W_p differs: the full path also
    differentiates W_p through the carried, detached state.)"""
    torch.manual_seed(10)
    cfg = dict(TINY, augment=16, carry_state=carry, detach_between_windows=False)
    full = TemporalCorrection(CorrectionConfig(**cfg), fold_projection=False)
    _random_last_layer(full)
    folded = TemporalCorrection(CorrectionConfig(**cfg), fold_projection=True)
    folded.load_state_dict(full.state_dict())
    J, J0 = _posed(10, 4)
    a, b = full(J, J0), folded(J, J0)
    assert torch.allclose(a.correctives, b.correctives, atol=1e-6)
    assert a.correctives.abs().max() > 1e-3
    a.jacobians.square().sum().backward()
    b.jacobians.square().sum().backward()
    for (name, pa), (_, pb) in zip(full.named_parameters(), folded.named_parameters()):
        assert torch.allclose(pa.grad, pb.grad, atol=1e-5), name


def test_gradcheck_sees_the_truncation():
    """Window 1's correctives as a function of window 0's frames: gradcheck passes without
    truncation and fails with detach_between_windows (the analytic gradient is then zero
    by design) -- so the gradchecks above can fail."""
    J, J0 = _posed(6, 3, dtype=torch.float64)
    first = J[:4].clone().requires_grad_(True)

    def window1(model):
        return lambda x: model(torch.cat([x, J[4:]]), J0).correctives[4:]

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
    cfg = CorrectionConfig(**dict(TINY, leak=2.0, carry_state=True))
    model = TemporalCorrection(cfg)
    c = torch.linspace(-1, 1, cfg.state_dim)
    with torch.no_grad():
        model.dynamics.rest[-1].weight.zero_()
        model.dynamics.rest[-1].bias.copy_(c)
    J, J0 = _posed(200, 2)
    states = model(J, J0, return_states=True).states
    limit = (c / cfg.leak).abs()
    assert (states.abs() <= limit + 1e-5).all()
    assert torch.allclose(states[-1, 0], c / cfg.leak, atol=1e-3)  # reached
    undamped = TemporalCorrection(CorrectionConfig(**dict(TINY, leak=0.0, carry_state=True)))
    undamped.load_state_dict(model.state_dict())
    assert undamped(J, J0, return_states=True).states.abs().max() > 10 * limit.max()


def test_corrective_is_continuous_across_window_borders():
    """On a smooth clip the corrective's jump at a window border is no larger than its
    largest step inside a window (carried, leaky state); the paper's reset is not."""
    torch.manual_seed(3)
    T, m = 40, 6
    J, J0, drive, features = _smooth_clip(T, m)
    model = TemporalCorrection(CorrectionConfig(**FULL), face_dim=5)
    _random_last_layer(model, scale=0.5)
    C = model(J, J0, drive=drive, face_features=features).correctives
    steps = (C[1:] - C[:-1]).flatten(1).norm(dim=-1)  # step k -> k + 1
    W = FULL["window"]
    border = torch.zeros(T - 1, dtype=torch.bool)
    border[W - 1::W] = True  # from the last frame of a window to the first of the next
    assert steps[border].max() <= steps[~border].max()
    reset = TemporalCorrection(CorrectionConfig(**dict(FULL, carry_state=False)), face_dim=5)
    reset.load_state_dict(model.state_dict())
    C = reset(J, J0, drive=drive, face_features=features).correctives
    steps = (C[1:] - C[:-1]).flatten(1).norm(dim=-1)
    assert steps[border].max() > 1.5 * steps[~border].max()


def test_drive_and_face_features_are_read():
    torch.manual_seed(4)
    J, J0, drive, features = _smooth_clip(9, 4)
    model = TemporalCorrection(CorrectionConfig(**FULL), face_dim=5)
    _random_last_layer(model)
    base = model(J, J0, drive=drive, face_features=features).correctives
    assert not torch.allclose(model(J, J0, drive=-drive, face_features=features).correctives, base)
    assert not torch.allclose(model(J, J0, drive=drive, face_features=-features).correctives, base)


def test_missing_drive_or_features_are_named():
    J, J0, drive, features = _smooth_clip(5, 3)
    model = TemporalCorrection(CorrectionConfig(**FULL), face_dim=5)
    with pytest.raises(ValueError, match="drive must have shape"):
        model(J, J0, face_features=features)
    with pytest.raises(ValueError, match="face_features must have shape"):
        model(J, J0, drive=drive)
    with pytest.raises(ValueError, match="face_dim"):
        TemporalCorrection(CorrectionConfig(**FULL))
    for bad in (-1.0, float("nan"), 4.0):  # window is 4
        with pytest.raises(ValueError, match="leak"):
            CorrectionConfig(**dict(TINY, leak=bad))


def test_surface_acceleration_of_a_parabola():
    from smf_lite.models.correction import DRIVE_SCALE, surface_acceleration

    t = torch.arange(6, dtype=torch.float32)
    V = torch.zeros(6, 3, 3)
    V[:, :, 2] = 0.5 * 0.01 * t[:, None] ** 2  # 1 cm/frame^2 upwards, every vertex
    a = surface_acceleration(V, torch.tensor([[0, 1, 2]]))
    assert torch.allclose(a[..., 2], torch.full((6, 1), 0.01 * DRIVE_SCALE), atol=1e-4)
    assert torch.count_nonzero(surface_acceleration(V[:2], torch.tensor([[0, 1, 2]]))) == 0


# ----------------------------------------------------------------- the spring


def test_spring_impulse_response_is_the_analytic_damped_sine():
    """One impulse at frame 0: u(k) = e^(-zeta omega k) sin(omega_d k) / omega_d, exactly."""
    omega = torch.tensor([0.84, 1.5, 0.3], dtype=torch.float64)
    zeta = torch.tensor([0.2, 0.05, 0.7], dtype=torch.float64)
    a1, a2, b = spring_coefficients(omega, zeta)
    T = 60
    drive = torch.zeros(T, 3, 3, dtype=torch.float64)
    drive[0] = 1.0
    u, _ = spring_response(drive, (a1, a2, b))
    k = torch.arange(T, dtype=torch.float64)[:, None]
    omega_d = omega * torch.sqrt(1 - zeta ** 2)
    analytic = torch.exp(-zeta * omega * k) * torch.sin(omega_d * k) / omega_d
    assert torch.allclose(u[:, :, 0], analytic, rtol=1e-6, atol=1e-12)


def test_spring_is_stable_for_any_parameters():
    grid = torch.cartesian_prod(torch.linspace(0.01, 3.1, 41), torch.linspace(0.0, 0.99, 41))
    a1, a2, b = spring_coefficients(grid[:, 0], grid[:, 1])
    assert torch.isfinite(torch.stack([a1, a2, b])).all()
    # roots of z^2 - a1 z - a2: modulus sqrt(-a2) = e^(-zeta omega) <= 1
    assert (a2 < 0).all() and (-a2 <= 1).all()


def test_bank_response_is_each_spring_in_turn_and_carries_its_state():
    g = torch.Generator().manual_seed(0)
    drive = torch.randn(20, 4, 3, generator=g, dtype=torch.float64)
    whole, _ = bank_response(drive)
    assert whole.shape == (20, 4, 3 * len(SPRING_BANK))
    for s, (omega, zeta) in enumerate(SPRING_BANK):
        c = spring_coefficients(torch.full((4,), omega, dtype=torch.float64),
                                torch.full((4,), zeta, dtype=torch.float64))
        alone, _ = spring_response(drive, c)
        assert torch.allclose(whole[..., 3 * s:3 * s + 3], alone)
    first, state = bank_response(drive[:7])
    rest, _ = bank_response(drive[7:], state)
    assert torch.allclose(torch.cat([first, rest]), whole)


def _spinning_faces(T=12, rate=0.2, drift=None):
    """Two triangles of a rigid body turning steadily about z (optionally also drifting)."""
    V0 = torch.tensor([[1.0, 0, 0], [1.5, 0, 0], [1.0, 0.5, 0], [0, 2, 1], [0, 2.5, 1],
                       [0.5, 2, 1.5]], dtype=torch.float64)
    F = torch.tensor([[0, 1, 2], [3, 4, 5]])
    t = torch.arange(T, dtype=torch.float64)
    c, s = torch.cos(rate * t), torch.sin(rate * t)
    R = torch.zeros(T, 3, 3, dtype=torch.float64)
    R[:, 0, 0], R[:, 0, 1], R[:, 1, 0], R[:, 1, 1], R[:, 2, 2] = c, -s, s, c, 1
    X = torch.einsum("tij,nj->tni", R, V0)
    if drift is not None:
        X = X + t[:, None, None] ** 2 * torch.tensor(drift, dtype=torch.float64)
    return X, F


def test_face_frames_are_rotations_that_turn_with_the_face():
    X, F = _spinning_faces()
    frames = moving_face_frames(X, F)
    eye = torch.eye(3, dtype=X.dtype).expand_as(frames)
    assert torch.allclose(frames.transpose(-1, -2) @ frames, eye, atol=1e-12)
    assert torch.allclose(torch.linalg.det(frames), torch.ones(frames.shape[:2], dtype=X.dtype))
    # between frames the frame turns by the body's own step
    step = frames[1:] @ frames[:-1].transpose(-1, -2)
    assert torch.allclose(step, step[:1, :1].expand_as(step), atol=1e-12)


def test_local_drive_is_zero_for_a_steady_spin_and_sees_a_push():
    """A rigid body turning steadily drives no spring (in world axes its faces accelerate
    towards the axis); a change of velocity does, by its size, turned into the face."""
    X, F = _spinning_faces()
    paths = X[:, F].mean(2)
    frames = moving_face_frames(X, F)
    assert local_drive(paths, frames).abs().max() < 1e-10
    world = paths[2:] - 2 * paths[1:-1] + paths[:-2]
    assert world.norm(dim=-1).min() > 1e-3
    pushed, _ = _spinning_faces(rate=0.0, drift=[0.0, 0.0, 0.005])
    a = local_drive(pushed[:, F].mean(2), moving_face_frames(pushed, F))
    assert a[0].abs().max() == 0 and a[-1].abs().max() == 0
    assert torch.allclose(a[1:-1].norm(dim=-1), torch.full((10, 2), 0.01 * DRIVE_SCALE,
                                                           dtype=a.dtype))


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
        whole = model.spring_displacement(model.rest_inputs(J0, features), responses,
                                          inputs["frames"])
    assert torch.allclose(u, whole, atol=1e-5)
    assert u.abs().max() > 0.01
    reset = _spring_model(carry_state=False)
    with torch.no_grad():
        u = _recorded_displacements(reset, J, J0, drive, features, **inputs)
    W = FULL["window"]
    assert torch.all(u[::W] == 0) and u[1::W].abs().max() > 0


def test_springs_need_a_displacement_and_their_inputs():
    with pytest.raises(ValueError, match="spring adds a displacement"):
        CorrectionConfig(spring=True, balance=False, output="jacobian")
    J, J0, drive, features, inputs = _spring_clip(5, 3)
    with pytest.raises(ValueError, match="displacement_jacobians is needed"):
        _spring_model()(J, J0, drive=drive, face_features=features, **inputs)
    with pytest.raises(ValueError, match=r"frames must have shape \(5, 3, 3, 3\)"):
        _recorded_displacements(_spring_model(), J, J0, drive, features,
                                spring_drive=inputs["spring_drive"])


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


def test_balance_needs_areas_and_a_displacement():
    with pytest.raises(ValueError, match="balance acts on a displacement"):
        CorrectionConfig(balance=True, spring=False, output="jacobian")
    J, J0, drive, features = _smooth_clip(5, 3)
    model = TemporalCorrection(CorrectionConfig(**dict(FULL, output="displacement",
                                                       balance=True)), face_dim=5)
    with pytest.raises(ValueError, match="face_areas must have shape"):
        model(J, J0, drive=drive, face_features=features,
              displacement_jacobians=lambda d: d[..., :, None] * torch.ones(3))
