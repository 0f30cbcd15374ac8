"""Tests for smf_lite.models.springs (the drives and the damped springs the correction reads)."""
import numpy as np
import torch

from smf_lite.geometry import moving_face_frames
from smf_lite.models.springs import (
    DRIVE_SCALE,
    SPRING_BANK,
    bank_response,
    local_drive,
    spring_coefficients,
    spring_drive,
    spring_response,
    surface_acceleration,
)


def test_surface_acceleration_of_a_parabola():
    t = torch.arange(6, dtype=torch.float32)
    V = torch.zeros(6, 3, 3)
    V[:, :, 2] = 0.5 * 0.01 * t[:, None] ** 2  # 1 cm/frame^2 upwards, every vertex
    a = surface_acceleration(V, torch.tensor([[0, 1, 2]]))
    assert torch.allclose(a[..., 2], torch.full((6, 1), 0.01 * DRIVE_SCALE), atol=1e-4)
    assert torch.count_nonzero(surface_acceleration(V[:2], torch.tensor([[0, 1, 2]]))) == 0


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


def test_spring_coefficients_of_numpy_and_torch_agree():
    """One formula for the data's soft tissue (numpy, float64) and the model's (torch)."""
    omega, zeta = np.array([0.3, 0.84, 1.5]), np.array([0.7, 0.2, 0.05])
    from_numpy = spring_coefficients(omega, zeta)
    from_torch = spring_coefficients(torch.as_tensor(omega), torch.as_tensor(zeta))
    for a, b in zip(from_numpy, from_torch):
        assert isinstance(a, np.ndarray) and isinstance(b, torch.Tensor)
        np.testing.assert_allclose(a, b.numpy(), rtol=1e-15)


def test_spring_drive_is_the_local_drive_of_the_surface_faces():
    X, F = _spinning_faces(rate=0.1, drift=[0.0, 0.01, 0.0])
    drive, frames = spring_drive(X, F)
    assert torch.equal(frames, moving_face_frames(X, F))
    assert torch.equal(drive, local_drive(X[:, F].mean(2), frames))
