"""SMF's training stages: the paper's loss and the crops they draw (stage 3 is tested in
test_ablations.py, beside the methods that use it)."""
import numpy as np
import pytest
import torch

from smf_lite.training.data import FrameCrops
from smf_lite.training.losses import velocity_loss, vertex_jacobian_loss, volume_loss


def test_vertex_jacobian_loss_is_the_papers_weighted_sum():
    X, Xg = torch.zeros(2, 5, 3), torch.ones(2, 5, 3)
    J, Jg = torch.zeros(2, 4, 3, 3), torch.full((2, 4, 3, 3), 2.0)
    loss, logs = vertex_jacobian_loss(X, Xg, J, Jg)
    assert logs["vertex"] == pytest.approx(3.0)       # sum over xyz, mean over vertices
    assert logs["jacobian"] == pytest.approx(36.0)    # 9 entries * 4
    assert float(loss) == pytest.approx(3.0 + 0.05 * 36.0)
    assert np.isfinite(float(loss))


def test_stretch_loss_charges_flattening_not_turning():
    """The stretch term compares J^T J: a turned copy of the true Jacobians costs nothing
    (the Jacobian loss charges it), the average of two turned copies, a shrunk face, does;
    the weight adds it to the loss, and without a weight nothing is logged."""
    from scipy.spatial.transform import Rotation

    g = torch.Generator().manual_seed(0)
    Jg = torch.randn(3, 6, 3, 3, generator=g, dtype=torch.float64)
    R = torch.as_tensor(Rotation.from_euler("x", [[40], [-40]], degrees=True).as_matrix())
    X = torch.zeros(3, 5, 3, dtype=torch.float64)
    turned = R[0] @ Jg
    loss, logs = vertex_jacobian_loss(X, X, turned, Jg, stretch_weight=1.0)
    assert logs["stretch"] == pytest.approx(0.0, abs=1e-20) and logs["jacobian"] > 1.0
    average = 0.5 * (R[0] @ Jg + R[1] @ Jg)
    loss, logs = vertex_jacobian_loss(X, X, average, Jg, stretch_weight=2.0)
    assert logs["stretch"] > 0.1
    assert float(loss) == pytest.approx(0.05 * logs["jacobian"] + 2.0 * logs["stretch"])
    assert "stretch" not in vertex_jacobian_loss(X, X, average, Jg)[1]


def test_volume_loss_charges_a_shrunk_body_not_a_turned_one():
    """(V / V_gt - 1)^2 per frame: a turned and moved copy costs nothing, a body shrunk to
    0.9 of its size (0.729 of its volume) costs (0.729 - 1)^2, and only that frame."""
    import trimesh
    from scipy.spatial.transform import Rotation

    s = trimesh.creation.icosphere(subdivisions=3, radius=0.3)
    V = torch.as_tensor(s.vertices)
    R = torch.as_tensor(Rotation.from_euler("z", 70, degrees=True).as_matrix())
    gt = torch.stack([V, V])
    moved = torch.stack([V @ R.T + 0.5, 0.9 * V])
    assert float(volume_loss(gt, gt, s.faces)) == 0.0
    assert float(volume_loss(moved, gt, s.faces)) == pytest.approx((0.729 - 1) ** 2 / 2)


def test_velocity_loss_charges_a_quiver_not_a_still_error():
    """A prediction off by the same vector in every frame has no velocity error; one that
    quivers by +-d about the ground truth costs (2d)^2 per step, and one frame is refused."""
    gt = torch.zeros(4, 5, 3)
    steady = gt + torch.tensor([0.01, -0.02, 0.03])
    assert float(velocity_loss(steady, gt)) == pytest.approx(0.0, abs=1e-12)
    quiver = gt.clone()
    quiver[::2, :, 0] += 0.002
    quiver[1::2, :, 0] -= 0.002
    assert float(velocity_loss(quiver, gt)) == pytest.approx(0.004 ** 2)
    with pytest.raises(ValueError, match="T >= 2 frames, got 1"):
        velocity_loss(gt[:1], gt[:1])


def test_a_velocity_weight_draws_pairs_of_frames():
    """Stage 2 of a 1-frame preset draws 2-frame crops, half as many, with a velocity
    weight; without one, and where crops are already longer, the preset's own."""
    import dataclasses

    from smf_lite.training.recipes import TRAINING_PRESETS

    small = TRAINING_PRESETS["small"]
    assert small.stage2_crops() == (1, 8)
    assert dataclasses.replace(small, velocity_weight=3.0).stage2_crops() == (2, 4)
    longer = dataclasses.replace(small, deformation_crop_frames=16, crops_per_batch=1)
    assert dataclasses.replace(longer, velocity_weight=3.0).stage2_crops() == (16, 1)


def test_frame_crops_several_from_one_group():
    lengths = [10, 20, 30, 40]
    batches = list(FrameCrops(lengths, crop_frames=4, batches=60, seed=0, crops_per_batch=3,
                              groups=[0, 0, 1, 1]))
    assert len(batches) == 60
    for batch in batches:
        assert len(batch) == 3
        assert len({i // 2 for i, _, _ in batch}) == 1          # one group per batch
        assert all(stop - start == 4 and 0 <= start and stop <= lengths[i]
                   for i, start, stop in batch)
    assert {i for b in batches for i, _, _ in b} == {0, 1, 2, 3}
    with pytest.raises(ValueError, match="crops_per_batch"):
        FrameCrops(lengths, crops_per_batch=0)
    with pytest.raises(ValueError, match="groups"):
        FrameCrops(lengths, crops_per_batch=2, groups=[0, 1])
