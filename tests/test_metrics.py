"""Tests for smf_lite.metrics against hand-computed values and naive loops."""
import numpy as np
import pytest
import torch

from smf_lite.metrics import l2_dv, l2_j, l2_n, l2_v

V = np.array([[0.0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]])
F = np.array([[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]])


def test_l2_v_hand_value_and_scale():
    gt = np.stack([V, V])  # (T=2, n=4, 3)
    pred = gt.copy()
    pred[0, 0] += [3.0, 4.0, 0.0]  # one vertex 5 away
    assert l2_v(pred, gt) == pytest.approx(5.0 / 8)
    assert l2_v(torch.tensor(pred), torch.tensor(gt), scale=100.0) == pytest.approx(500.0 / 8)
    assert l2_v(pred[0], gt[0]) == pytest.approx(5.0 / 4)  # a single frame


def test_l2_dv_ignores_constant_offset_and_matches_loop():
    rng = np.random.default_rng(0)
    gt = rng.normal(size=(6, 4, 3))
    assert l2_dv(gt + 0.3, gt) == pytest.approx(0.0, abs=1e-12)  # same velocities
    pred = gt + rng.normal(size=gt.shape)
    loop = np.mean([np.linalg.norm((pred[k + 1] - pred[k]) - (gt[k + 1] - gt[k]), axis=1).mean()
                    for k in range(5)])
    assert l2_dv(pred, gt) == pytest.approx(loop)
    with pytest.raises(ValueError, match="T >= 2"):
        l2_dv(pred[:1], gt[:1])


def test_l2_j_frobenius():
    gt = np.zeros((3, 5, 3, 3))
    pred = gt.copy()
    pred[1, 2] = np.eye(3)  # Frobenius norm sqrt(3) on one of 15 faces
    assert l2_j(pred, gt) == pytest.approx(np.sqrt(3) / 15)


def test_l2_n_degrees():
    assert l2_n(V, V, F) == pytest.approx(0.0, abs=1e-6)
    # rotate everything 90 degrees about z: the normals of faces 0 (-z) and 3 (along
    # (1,1,1)) do not all rotate by 90; compute the reference by a naive loop
    R = np.array([[0.0, -1, 0], [1, 0, 0], [0, 0, 1]])
    X = V @ R.T

    def normal(P, f):
        n = np.cross(P[f[1]] - P[f[0]], P[f[2]] - P[f[0]])
        return n / np.linalg.norm(n)

    ref = np.mean([np.degrees(np.arccos(np.clip(normal(X, f) @ normal(V, f), -1, 1))) for f in F])
    assert l2_n(X, V, torch.tensor(F)) == pytest.approx(ref)
    assert 0.0 < ref < 90.0


def test_l2_n_flipped_and_collapsed_faces():
    Vf = np.array([[0.0, 0, 0], [1, 0, 0], [0, 1, 0]])
    Ff = np.array([[0, 1, 2]])
    assert l2_n(Vf, Vf, Ff) == pytest.approx(0.0, abs=1e-6)
    assert l2_n(Vf[[0, 2, 1]], Vf, Ff) == pytest.approx(180.0)  # swapped corners: flipped
    collapsed = np.array([[0.0, 0, 0], [1, 0, 0], [2, 0, 0]])
    assert l2_n(collapsed, Vf, Ff) == pytest.approx(90.0)  # zero normal counts as 90 degrees


@pytest.mark.parametrize(
    "fn, args, message",
    [
        (l2_v, (np.zeros((2, 4, 3)), np.zeros((2, 5, 3))), "same shape"),
        (l2_v, (np.zeros((2, 4, 2)), np.zeros((2, 4, 2))),
         "`pred` should have shape \\(T, n, 3\\)"),
        (l2_j, (np.zeros((2, 4, 3)), np.zeros((2, 4, 3))), "\\(T, m, 3, 3\\)"),
        (l2_n, (V, V, F.astype(float)), "integer"),
        (l2_n, (V, V, F + 1), "indices should lie in \\[0, 4\\)"),
    ],
)
def test_bad_inputs(fn, args, message):
    with pytest.raises(ValueError, match=message):
        fn(*args)
