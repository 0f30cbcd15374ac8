"""smf_lite.geometry.rotations: the Kabsch fit, the smallest rotation, axis-angle."""
import numpy as np
import torch

from smf_lite.geometry import rotation_matrix
from smf_lite.geometry.rotations import axis_angle_matrix, kabsch, smallest_rotation


def test_kabsch_recovers_a_rotation_and_never_reflects():
    gen = torch.Generator().manual_seed(0)
    P = torch.randn(4, 10, 3, generator=gen, dtype=torch.float64)
    P = P - P.mean(-2, keepdim=True)
    R = torch.stack([rotation_matrix([1.0, 2.0, 3.0], d) for d in (10.0, 95.0, 180.0, -60.0)])
    torch.testing.assert_close(kabsch(P, P @ R.transpose(-1, -2)), R)
    mirrored = P * torch.tensor([1.0, 1.0, -1.0], dtype=P.dtype)     # a reflection of P
    Q = kabsch(P, mirrored)
    torch.testing.assert_close(torch.linalg.det(Q), torch.ones(4, dtype=P.dtype))
    flat = torch.randn(6, 2, generator=gen)                          # D = 2, float32 kept
    turn = torch.tensor([[0.0, -1.0], [1.0, 0.0]])
    fit = kabsch(flat - flat.mean(0), (flat - flat.mean(0)) @ turn.T)
    assert fit.dtype == torch.float32
    torch.testing.assert_close(fit, turn, atol=1e-5, rtol=0)


def test_smallest_rotation_including_opposite_directions():
    from scipy.spatial.transform import Rotation

    rng = np.random.default_rng(1)
    for u, v in [rng.normal(size=(2, 3)) for _ in range(5)] + [
        (np.array([0, 0, 1.0]), np.array([0, 0, -3.0])),
        (np.array([1.0, 2, 3]), np.array([2.0, 4, 6])),
    ]:
        R = smallest_rotation(u, v)
        np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-12)
        np.testing.assert_allclose(R @ (u / np.linalg.norm(u)), v / np.linalg.norm(v),
                                   atol=1e-12)
        # smallest: the rotation angle is the angle between the directions
        cos = u @ v / np.linalg.norm(u) / np.linalg.norm(v)
        angle = np.linalg.norm(Rotation.from_matrix(R).as_rotvec())
        assert np.isclose(angle, np.arccos(np.clip(cos, -1, 1)))
    many = smallest_rotation(rng.normal(size=(7, 3)), rng.normal(size=(4, 1, 3)))
    assert many.shape == (4, 7, 3, 3)


def test_axis_angle_matrix_is_rodrigues():
    axis = np.array([1.0, 2.0, 3.0]) / np.sqrt(14.0)
    np.testing.assert_allclose(axis_angle_matrix(axis, np.deg2rad(30.0)),
                               rotation_matrix(axis, 30.0).numpy(), atol=1e-12)
