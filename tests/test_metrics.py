"""Tests for smf_lite.evaluation.metrics and .quality against hand-computed values and loops."""
import numpy as np
import pytest
import torch
import trimesh

from smf_lite.evaluation.metrics import l2_dv, l2_j, l2_n, l2_v
from smf_lite.evaluation.quality import (
    acceleration_error,
    bone_length_error,
    boundary_loops,
    dynamic_part_error,
    dynamic_regions,
    enclosed_volume,
    face_set_centroids,
    folded_faces,
    foot_contacts,
    foot_sliding,
    lag_frames,
    rigid_fit_residual,
    volume_ratios,
)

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


# ----------------------------------------------------------------------------- beyond the paper


def test_enclosed_volume_of_closed_meshes_and_components():
    box = trimesh.creation.box(extents=(1.0, 2.0, 3.0))
    assert enclosed_volume(box.vertices, box.faces)[0] == pytest.approx(6.0)
    sphere = trimesh.creation.icosphere(subdivisions=3, radius=0.5)
    assert enclosed_volume(sphere.vertices, sphere.faces)[0] == pytest.approx(sphere.volume)
    two = trimesh.util.concatenate([box, sphere.apply_translation([5.0, 0, 0])])
    assert enclosed_volume(two.vertices, two.faces)[0] == pytest.approx(6.0 + sphere.volume)
    # a sequence: frame 1 scaled by 2 in every direction (8x the volume), moved far away
    X = np.stack([box.vertices, 2 * box.vertices + 10.0])
    assert np.allclose(enclosed_volume(torch.tensor(X), box.faces), [6.0, 48.0])


def test_open_mesh_is_capped():
    """A box without its top: capped, the volume is the box's wherever the mesh is."""
    box = trimesh.creation.box(extents=(1.0, 1.0, 1.0))
    top = box.face_normals[:, 2] > 0.5
    F = box.faces[~top]
    loops = boundary_loops(F)
    assert len(loops) == 1 and len(loops[0]) == 4
    for shift in (0.0, 3.0):
        assert enclosed_volume(box.vertices + shift, F)[0] == pytest.approx(1.0)
    # without capping the signed-volume sum would depend on the origin
    V = box.vertices + 3.0
    raw = np.einsum("fi,fi->", V[F[:, 0]], np.cross(V[F[:, 1]], V[F[:, 2]])) / 6
    assert abs(raw - 1.0) > 0.5
    assert boundary_loops(box.faces) == []


def test_volume_ratios_per_frame():
    s = trimesh.creation.icosphere(subdivisions=2)
    gt = np.stack([s.vertices, s.vertices])
    pred = np.stack([s.vertices, 0.5 * s.vertices])
    assert np.allclose(volume_ratios(pred, gt, s.faces), [1.0, 0.125])
    with pytest.raises(ValueError, match="same shape"):
        volume_ratios(pred[:, :5], gt, s.faces)


def test_face_set_centroids_and_bone_lengths():
    V = np.array([[0.0, 0, 0], [3, 0, 0], [0, 3, 0], [0, 0, 3]])
    F = np.array([[0, 1, 2], [0, 1, 3]])
    P = face_set_centroids(V, F, [np.array([0]), np.array([0, 1])])
    assert P.shape == (1, 2, 3)
    assert np.allclose(P[0], [[1, 1, 0], [1, 0.5, 0.5]])  # mean of the corners
    gt = np.random.default_rng(0).normal(size=(4, 5, 3))
    bones = np.array([[0, 1], [1, 2], [2, 3], [3, 4]])
    assert bone_length_error(gt, gt, bones) == pytest.approx(0.0)
    assert bone_length_error(1.1 * gt + 2.0, gt, bones) == pytest.approx(10.0)
    with pytest.raises(ValueError, match=r"`bones` indices should lie in \[0, 5\)"):
        bone_length_error(gt, gt, np.array([[0, 5]]))
    with pytest.raises(ValueError, match=r"`face_sets\[1\]` indices"):
        face_set_centroids(V, F, [np.array([0]), np.array([2])])


def test_foot_contacts_and_sliding():
    T = 10
    gt = np.zeros((T, 2, 3))
    gt[5:, 0, 0] = 0.02 * np.arange(1, 6)   # foot 0 planted for frames 0-5, then walks off
    gt[:, 1, 2] = np.linspace(0.0, 0.5, T)  # foot 1 is still in x, y but rises: no contact
    planted = foot_contacts(gt)
    assert planted.shape == (T - 1, 2)
    assert planted[:, 0].tolist() == [True] * 4 + [False] * 5 and not planted[:, 1].any()
    pred = gt.copy()
    pred[:, 0, 1] = 0.01 * np.arange(T)     # the prediction slides 1 cm per frame
    assert foot_sliding(pred, gt, scale=100) == pytest.approx(1.0)
    assert foot_sliding(gt, gt) == pytest.approx(0.0)
    assert np.isnan(foot_sliding(pred[:, 1:], gt[:, 1:]))  # nothing planted
    # other vertical axis: y up
    assert foot_contacts(gt[..., [0, 2, 1]], up_axis=1)[:, 0].sum() == 4
    with pytest.raises(ValueError, match="up_axis"):
        foot_contacts(gt, up_axis=3)


def test_acceleration_error_matches_a_loop():
    rng = np.random.default_rng(1)
    gt = rng.normal(size=(7, 4, 3))
    k = np.arange(7)[:, None, None]
    assert acceleration_error(gt + 0.3 * k, gt) == pytest.approx(0.0, abs=1e-12)  # velocity
    pred = gt + rng.normal(size=gt.shape)
    loop = np.mean([np.linalg.norm((pred[i + 1] - 2 * pred[i] + pred[i - 1])
                                   - (gt[i + 1] - 2 * gt[i] + gt[i - 1]), axis=1).mean()
                    for i in range(1, 6)])
    assert acceleration_error(pred, gt, scale=100) == pytest.approx(100 * loop)
    assert acceleration_error(gt + 0.5 * k ** 2, gt) == pytest.approx(np.sqrt(3.0))
    with pytest.raises(ValueError, match="T >= 3"):
        acceleration_error(gt[:2], gt[:2])


def _resampled(track, shift, frames):
    """``track`` (T0, n, 3) read at frames t - shift, t = 0 .. frames-1 (linear)."""
    t = np.arange(frames) - shift + 5
    flat = track.reshape(len(track), -1)
    cols = [np.interp(t, np.arange(len(track)), flat[:, j]) for j in range(flat.shape[1])]
    return np.stack(cols, -1).reshape(frames, *track.shape[1:])


@pytest.mark.parametrize("shift", [0.0, 2.0, -3.0, 1.5])
def test_lag_frames_finds_a_known_delay(shift):
    from scipy.ndimage import gaussian_filter1d

    rng = np.random.default_rng(3)
    track = gaussian_filter1d(np.cumsum(rng.normal(size=(130, 20, 3)), 0), 3, axis=0)
    gt = _resampled(track, 0.0, 120)
    assert lag_frames(_resampled(track, shift, 120), gt) == pytest.approx(shift, abs=0.1)


def test_lag_frames_names_bad_input():
    gt = np.zeros((10, 4, 3))
    with pytest.raises(ValueError, match="more than 12 frames"):
        lag_frames(gt, gt)
    with pytest.raises(ValueError, match="max_shift should be >= 1"):
        lag_frames(gt, gt, max_shift=0)


def test_dynamic_regions_and_a_masked_dynamic_part():
    T, n = 20, 50
    rng = np.random.default_rng(4)
    t = np.arange(T, dtype=float)
    skinned = np.zeros((T, n, 3))
    skinned[:, :, 2] = -0.1 * np.minimum(t, 10)[:, None]                    # lands at frame 10
    gt = skinned + 0.001 * rng.normal(size=skinned.shape)
    gt[:, :5, 0] += 0.05 * np.sin(t)[:, None]                               # five soft vertices
    soft, fast = dynamic_regions(gt, skinned, vertex_share=0.1, frame_share=0.1)
    assert soft.shape == (n,) and np.flatnonzero(soft).tolist() == [0, 1, 2, 3, 4]
    assert fast.shape == (T,) and fast.sum() == 2 and fast[10]
    # the masked error is the mean over the selected pairs only
    pred = gt + 0.01
    where = np.zeros((T, n), bool)
    where[:, :5] = True
    err = np.linalg.norm((pred - pred) - (gt - skinned), axis=-1)
    assert dynamic_part_error(pred, gt, skinned, pred_static=pred, where=where) == \
        pytest.approx(err[:, :5].mean())
    with pytest.raises(ValueError, match=r"`where` should be a \(T, n\)"):
        dynamic_part_error(pred, gt, skinned, where=where[:, :3])
    with pytest.raises(ValueError, match="selects no"):
        dynamic_part_error(pred, gt, skinned, where=np.zeros((T, n), bool))
    with pytest.raises(ValueError, match="vertex_share should lie in"):
        dynamic_regions(gt, skinned, vertex_share=0)
    with pytest.raises(ValueError, match="both have shape"):
        dynamic_regions(gt, skinned[:, :3])


def test_dynamic_part_error():
    rng = np.random.default_rng(2)
    skinned = rng.normal(size=(5, 6, 3))
    gt = skinned + 0.01 * rng.normal(size=skinned.shape)          # a small dynamic part
    pred = gt + 0.1 * rng.normal(size=gt.shape)
    # with the skinned mesh as the reference it is L2-V, exactly
    assert dynamic_part_error(pred, gt, skinned) == pytest.approx(l2_v(pred, gt))
    # a per-frame method (its own quasi-static part is itself) scores the dynamic part's size
    size = np.linalg.norm(gt - skinned, axis=-1).mean()
    assert dynamic_part_error(pred, gt, skinned, pred_static=pred) == pytest.approx(size)
    # a method that predicts the dynamic part on top of its static part scores 0
    static = skinned + 0.2
    assert dynamic_part_error(static + (gt - skinned), gt, skinned, pred_static=static) == \
        pytest.approx(0.0, abs=1e-12)
    with pytest.raises(ValueError, match="`skinned` should have the shape"):
        dynamic_part_error(pred, gt, skinned[:3])
    with pytest.raises(ValueError, match="`pred_static` should have the shape"):
        dynamic_part_error(pred, gt, skinned, pred_static=pred[:, :2])


@pytest.mark.parametrize(
    "fn, args, message",
    [
        (enclosed_volume, (np.zeros((4, 2)), F), r"`vertices` should have shape \(T, n, 3\)"),
        (enclosed_volume, (np.full((4, 3), np.nan), F), "NaN"),
        (enclosed_volume, (V, F.astype(float)), "integer"),
        (enclosed_volume, (V, F + 1), r"indices should lie in \[0, 4\)"),
        (boundary_loops, (np.array([[0, 1, 2], [0, 3, 4]]),), "non-manifold boundary"),
        (face_set_centroids, (V, F, [np.array([], dtype=int)]), "non-empty"),
        (bone_length_error, (np.zeros((2, 3, 3)), np.zeros((2, 4, 3)), np.array([[0, 1]])),
         "same shape"),
        (foot_sliding, (np.zeros((3, 2, 2)), np.zeros((3, 2, 2))), r"\(T, P, 3\)"),
        (foot_contacts, (np.zeros((1, 2, 3)),), "T >= 2"),
        (rigid_fit_residual, (np.zeros((2, 4, 3)), np.zeros((5, 3)), [0, 1, 2]),
         r"`rest` should have shape \(4, 3\)"),
        (rigid_fit_residual, (np.zeros((2, 4, 3)), np.zeros((4, 3)), [0, 1]), "at least 3"),
        (rigid_fit_residual, (np.zeros((2, 4, 3)), np.zeros((4, 3)), [0, 1, 9]),
         r"indices should lie in \[0, 4\)"),
        (rigid_fit_residual, (np.zeros((2, 4, 3)), np.zeros((4, 3)), np.ones(3, bool)),
         r"as a mask should have shape \(4,\)"),
        (folded_faces, (V, F + 1), r"indices should lie in \[0, 4\)"),
    ],
)
def test_bad_inputs_beyond_the_paper(fn, args, message):
    with pytest.raises(ValueError, match=message):
        fn(*args)


def test_rigid_fit_residual_is_zero_for_a_rigid_motion_and_measures_a_squash():
    from scipy.spatial.transform import Rotation

    sphere = trimesh.creation.icosphere(subdivisions=2)
    V0 = np.asarray(sphere.vertices)
    R = Rotation.from_euler("xyz", [30, -40, 75], degrees=True).as_matrix()
    squash = V0 * [1.0, 1.0, 0.8]
    X = np.stack([V0 @ R.T + [1.0, 2.0, -3.0], squash])
    r = rigid_fit_residual(X, V0, np.arange(len(V0)))
    assert r[0] < 1e-12
    # the best rigid fit of a squash is the identity: the RMS of the z change remains
    assert r[1] == pytest.approx(np.sqrt(((0.2 * V0[:, 2]) ** 2).mean()), rel=1e-9)
    top = V0[:, 2] > 0.5  # a subset given as a mask moves with the rest of its frame
    assert rigid_fit_residual(V0 @ R.T, V0, top)[0] < 1e-12


def test_folded_faces_counts_a_vertex_pushed_through_the_surface():
    sphere = trimesh.creation.icosphere(subdivisions=3)
    V0, F0 = np.asarray(sphere.vertices), np.asarray(sphere.faces)
    pushed = V0.copy()
    pushed[0] = -0.5 * V0[0]  # through the centre, to the other side
    counts = folded_faces(np.stack([V0, 1.7 * V0, pushed]), F0)
    around = np.flatnonzero((F0 == 0).any(1))
    assert counts[0] == 0 and counts[1] == 0  # a sphere, and a bigger one
    assert 1 <= counts[2] <= len(around)  # only faces around the pushed vertex
