"""smf_lite.geometry.accessories: a hat stays on the head, the body is animated as if it were alone."""
import numpy as np
import pytest
import trimesh
from scipy.spatial import cKDTree

from smf_lite.__main__ import SAMPLE_ANNOTATION, SAMPLE_KEYPOINTS, SAMPLE_MESH
from smf_lite.geometry.accessories import (
    animate_with_accessories,
    apply_binding,
    bind_accessories,
    rigid_motions,
    split_components,
)
from smf_lite.io.checkpoint import shipped_checkpoint
from smf_lite.io.meshes import read_mesh_file


def body_and_hat():
    V, F = read_mesh_file(SAMPLE_MESH)
    top = V[np.argmax(V[:, 2])]
    hat = trimesh.creation.cylinder(radius=0.07, height=0.05, sections=24)
    hat.apply_translation(top + [0.0, 0.0, 0.01 + 0.025])      # 1 cm above the crown
    Vh, Fh = np.asarray(hat.vertices), np.asarray(hat.faces)
    return V, F, np.vstack([V, Vh]), np.vstack([F, Fh + len(V)])


def angle_deg(R):
    return np.degrees(np.arccos(np.clip((np.trace(R, axis1=-2, axis2=-1) - 1) / 2, -1, 1)))


def test_split_finds_the_hat_only():
    V, _, VH, FH = body_and_hat()
    labels, accessory = split_components(VH, FH)
    assert accessory.tolist() == [False, True]
    assert (labels[len(V):] == 1).all() and (labels[:len(V)] == 0).all()


def test_rigidly_moved_body_carries_the_accessory_exactly():
    V, _, VH, FH = body_and_hat()
    binding = bind_accessories(VH, FH)
    a = 0.7
    R = np.array([[np.cos(a), -np.sin(a), 0], [np.sin(a), np.cos(a), 0], [0, 0, 1]])
    X_body = (V @ R.T + [0.3, -0.2, 0.1])[None]
    X = apply_binding(binding, X_body, len(VH))
    np.testing.assert_allclose(X[0], VH @ R.T + [0.3, -0.2, 0.1], atol=1e-10)


def testrigid_motions_recovers_a_rotation():
    rng = np.random.default_rng(0)
    A = rng.normal(size=(20, 3))
    q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
    q *= np.sign(np.linalg.det(q))
    R, t = rigid_motions(A, (A @ q.T + [1.0, 2.0, 3.0])[None])
    np.testing.assert_allclose(R[0], q, atol=1e-10)
    np.testing.assert_allclose(t[0], [1.0, 2.0, 3.0], atol=1e-10)


@pytest.mark.parametrize("name", ["smf_small_rig", "smf_small_full"])
def test_body_plus_hat_with_the_shipped_checkpoint(name):
    """The hat keeps its 1 cm gap and turns with the head; the body is untouched by it.
    For the default model (on the keypoint rig) and the paper's full model."""
    from smf_lite.io.annotation import load_annotation
    from smf_lite.io.meshes import load_mesh
    from smf_lite.models import SMF

    model = SMF.load(shipped_checkpoint(name))
    kp = np.load(SAMPLE_KEYPOINTS)
    V, F, VH, FH = body_and_hat()
    n = len(V)
    rest = {}
    if model.needs_rest_keypoints:  # the sample body's own annotation
        rest = {"rest_keypoints": load_annotation(SAMPLE_ANNOTATION, load_mesh(SAMPLE_MESH),
                                                  model.config.keypoint_names)}
    alone = model.animate(V, F, kp, **rest)
    bound = animate_with_accessories(model, VH, FH, kp, **rest)
    np.testing.assert_allclose(bound[:, :n], alone, atol=1e-5)  # the hat moves nothing
    head = np.flatnonzero(V[:, 2] > V[:, 2].max() - 0.12)       # the upper head, rest pose
    gaps, turns = [], []
    for t in range(len(kp)):
        gap, _ = cKDTree(bound[t, :n]).query(bound[t, n:])
        gaps.append(gap.min())
        R_head, _ = rigid_motions(V[head], alone[t:t + 1, head])
        R_hat, _ = rigid_motions(VH[n:], bound[t:t + 1, n:])
        turns.append(angle_deg(R_hat[0].T @ R_head[0]))
    gaps, turns = np.asarray(gaps), np.asarray(turns)
    assert np.abs(gaps - 0.01).max() < 0.01, gaps                # within 1 cm of its 1 cm gap
    assert turns.max() < 5.0, turns                              # turns with the head
    # and SMF solving the hat as its own component does worse (it was never trained on hats)
    free = model.animate(VH, FH, kp, **rest)
    free_gap = np.array([cKDTree(free[t, :n]).query(free[t, n:])[0].min()
                         for t in range(len(kp))])
    assert np.abs(free_gap - 0.01).max() > np.abs(gaps - 0.01).max()


@pytest.mark.parametrize("bad", [-0.1, 1.0])
def test_bad_area_fraction(bad):
    _, _, VH, FH = body_and_hat()
    with pytest.raises(ValueError, match="max_area_fraction should be in"):
        split_components(VH, FH, bad)
