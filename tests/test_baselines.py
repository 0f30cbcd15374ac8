"""Tests for smf_lite.evaluation.baselines: the keypoint rig, standing still and the skinned oracle."""
from dataclasses import dataclass

import numpy as np
import pytest
import torch
import trimesh
from scipy.spatial.transform import Rotation

from smf_lite.evaluation.baselines import (
    TWIST_REFERENCES,
    KeypointRig,
    KeypointRigConfig,
    SkinnedOracle,
    StandingStill,
    point_segment_distances,
)
from smf_lite.io.keypoints import HUMANOID_BONES

NAMES = (
    "pelvis", "spine", "chest", "neck", "head",
    "shoulder.L", "elbow.L", "wrist.L", "hand.L", "hip.L", "knee.L", "ankle.L", "toe.L", "heel.L",
    "shoulder.R", "elbow.R", "wrist.R", "hand.R", "hip.R", "knee.R", "ankle.R", "toe.R", "heel.R",
)
# rest keypoints of an adult body in an A-pose (metres, z up, facing -y), left side +x
_LEFT = {"shoulder": (0.18, -0.03, 0.60), "elbow": (0.34, -0.04, 0.39),
         "wrist": (0.47, -0.17, 0.26), "hand": (0.51, -0.25, 0.19), "hip": (0.14, -0.03, 0.12),
         "knee": (0.15, -0.04, -0.31), "ankle": (0.18, -0.02, -0.74),
         "toe": (0.19, -0.16, -0.80), "heel": (0.18, 0.03, -0.78)}
_CENTRE = {"pelvis": (0, -0.02, 0.12), "spine": (0, -0.04, 0.25), "chest": (0, -0.04, 0.52),
           "neck": (0, -0.02, 0.72), "head": (0, -0.06, 0.83)}


def _rest_keypoints() -> np.ndarray:
    pts = []
    for n in NAMES:
        if n in _CENTRE:
            pts.append(_CENTRE[n])
        else:
            part, side = n.split(".")
            x, y, z = _LEFT[part]
            pts.append((x if side == "L" else -x, y, z))
    return np.array(pts, dtype=np.float64)


P0 = _rest_keypoints()


@pytest.fixture(scope="module")
def body():
    """A closed stand-in body: one cylinder around each bone (22 components)."""
    parts = [trimesh.creation.cylinder(radius=0.035, segment=P0[[NAMES.index(a), NAMES.index(b)]],
                                       sections=10)
             for a, b in HUMANOID_BONES]
    mesh = trimesh.util.concatenate(parts)
    return np.asarray(mesh.vertices), np.asarray(mesh.faces)


def _random_pose(rng, T=5, degrees=50.0) -> np.ndarray:
    """(T, K, 3) keypoints: each bone's subtree turned about its head (forward kinematics)."""
    children = {}
    for a, b in HUMANOID_BONES:
        children.setdefault(a, []).append(b)

    def subtree(n):
        out = [n]
        for c in children.get(n, []):
            out += subtree(c)
        return out

    frames = []
    for _ in range(T):
        P = P0.copy()
        for a, b in HUMANOID_BONES:  # parents come first in HUMANOID_BONES
            R = Rotation.from_rotvec(np.radians(degrees) * rng.uniform(-1, 1, 3)).as_matrix()
            idx = [NAMES.index(n) for n in subtree(b)]
            head = P[NAMES.index(a)]
            P[idx] = (P[idx] - head) @ R.T + head
        frames.append(P)
    return np.stack(frames)


def test_rest_pose_returns_the_rest_mesh(body):
    V, F = body
    X = KeypointRig(NAMES).animate(V, F, P0[None].repeat(3, 0), rest_keypoints=P0)
    assert X.shape == (3, len(V), 3) and X.dtype == np.float32
    assert np.abs(X - V[None]).max() < 1e-6


SEVERAL_REFERENCES = {  # the thighs read the knee bend first, then the foot; no arm twist
    **{k: v for k, v in TWIST_REFERENCES.items() if not k.startswith(("elbow", "wrist"))},
    "knee.L": (("knee.L", "ankle.L"), ("heel.L", "toe.L")),
    "knee.R": (("knee.R", "ankle.R"), ("heel.R", "toe.R")),
}


@pytest.mark.parametrize("seed, refs", [(0, None), (1, None), (2, None),
                                        (3, SEVERAL_REFERENCES)])
def test_rigid_motion_of_all_keypoints_moves_the_mesh_rigidly(body, seed, refs):
    V, F = body
    rng = np.random.default_rng(seed)
    rig = KeypointRig(NAMES, twist_references=refs)
    pose = _random_pose(rng, T=4)
    X = rig.animate(V, F, pose, rest_keypoints=P0).astype(np.float64)
    R = Rotation.random(random_state=seed).as_matrix()
    t = rng.normal(size=3)
    X_moved = rig.animate(V, F, pose @ R.T + t, rest_keypoints=P0)
    assert np.abs(X_moved - (X @ R.T + t)).max() < 1e-5
    # and the rest pose moved rigidly gives the rest mesh moved rigidly
    X_rest = rig.animate(V, F, (P0 @ R.T + t)[None], rest_keypoints=P0)[0]
    assert np.abs(X_rest - (V @ R.T + t)).max() < 1e-5


def test_swing_alone_does_not_turn_the_body_about_the_vertical(body):
    """Turning the whole body by 90 degrees about z: the twist is what turns the torso
    (its bones are vertical, so their swing is the identity)."""
    V, F = body
    R = Rotation.from_euler("z", 90, degrees=True).as_matrix()
    kp = (P0 @ R.T)[None]
    full = KeypointRig(NAMES).animate(V, F, kp, rest_keypoints=P0)[0]
    swing = KeypointRig(NAMES, config=KeypointRigConfig(twist=False)).animate(
        V, F, kp, rest_keypoints=P0)[0]
    assert np.abs(full - V @ R.T).max() < 1e-5
    assert np.abs(swing - V @ R.T).max() > 0.03  # the cylinders are 3.5 cm thick


def test_bones_follow_their_keypoints(body):
    """A vertex on a bone axis (weight 1 there) lands at the same place on the posed bone."""
    V, F = body
    rig = KeypointRig(NAMES)
    a, b = NAMES.index("elbow.L"), NAMES.index("wrist.L")
    on_bone = 0.5 * (P0[a] + P0[b])
    pose = _random_pose(np.random.default_rng(3), T=2)
    X = rig.animate(np.vstack([V, on_bone]), F, pose, rest_keypoints=P0)
    assert np.abs(X[:, -1] - 0.5 * (pose[:, a] + pose[:, b])).max() < 1e-5


def test_skinning_weights(body):
    V, _ = body
    rig = KeypointRig(NAMES, config=KeypointRigConfig(top_k=4, power=4.0))
    bind = rig.bind(V, P0)
    assert bind.bone_index.shape == (len(V), 4) and np.allclose(bind.weights.sum(1), 1.0)
    heads = P0[[NAMES.index(p) for p, _ in rig.bones]]
    tails = P0[[NAMES.index(c) for _, c in rig.bones]]
    d = point_segment_distances(V, heads, tails)
    # the four nearest bones, weights proportional to d^-4 (a naive loop for vertex 7)
    i = 7
    near = np.argsort(d[i])[:4]
    assert set(bind.bone_index[i]) == set(near)
    w = d[i, near] ** -4.0
    assert np.allclose(np.sort(bind.weights[i]), np.sort(w / w.sum()))


def _big_head_body():
    """The cylinder body with a head sphere (radius 20 cm) instead of the neck: the
    sphere's lower rim is nearer the collar bones, through the air, than the neck bone."""
    parts = [trimesh.creation.cylinder(radius=0.035, sections=10,
                                       segment=P0[[NAMES.index(a), NAMES.index(b)]])
             for a, b in HUMANOID_BONES if "neck" not in (a, b)]
    head = trimesh.creation.icosphere(subdivisions=3, radius=0.2)
    head.vertices += [0.0, -0.04, 0.80]
    mesh = trimesh.util.concatenate(parts + [head])
    return np.asarray(mesh.vertices), np.asarray(mesh.faces), len(head.vertices)


def test_heat_weights_keep_a_big_head_with_its_own_bones():
    V, F, n_head = _big_head_body()
    head = slice(len(V) - n_head, None)
    elsewhere = {}
    for weights in ("distance", "heat"):
        rig = KeypointRig(NAMES, config=KeypointRigConfig(weights=weights))
        bind = rig.bind(V, P0, F)
        assert np.allclose(bind.weights.sum(1), 1.0) and bind.weights.min() >= 0.0
        own = np.isin(bind.bone_index[head],
                      [rig.bones.index(("chest", "neck")), rig.bones.index(("neck", "head"))])
        elsewhere[weights] = (bind.weights[head] * ~own).sum(1).max()
    assert elsewhere["distance"] > 0.5      # the rim follows a shoulder
    assert elsewhere["heat"] < 1e-6         # inside the sphere only the neck and head are seen


@pytest.mark.parametrize("seed", [0, 1])
def test_heat_weights_move_rigidly_with_the_keypoints(body, seed):
    V, F = body
    rng = np.random.default_rng(seed)
    rig = KeypointRig(NAMES, config=KeypointRigConfig(weights="heat"))
    assert np.abs(rig.animate(V, F, P0[None], rest_keypoints=P0)[0] - V).max() < 1e-6
    pose = _random_pose(rng, T=3)
    X = rig.animate(V, F, pose, rest_keypoints=P0).astype(np.float64)
    R = Rotation.random(random_state=seed).as_matrix()
    X_moved = rig.animate(V, F, pose @ R.T + 0.3, rest_keypoints=P0)
    assert np.abs(X_moved - (X @ R.T + 0.3)).max() < 1e-5


def test_heat_weights_need_the_faces(body):
    V, F = body
    rig = KeypointRig(NAMES, config=KeypointRigConfig(weights="heat"))
    with pytest.raises(ValueError, match="`faces`: .*needs the faces, got None"):
        rig.bind(V, P0)
    with pytest.raises(ValueError, match=r"`faces` should have shape \(m, 3\)"):
        rig.bind(V, P0, F[:, :2])
    with pytest.raises(ValueError, match="weights should be 'distance' or 'heat', got 'bones'"):
        KeypointRigConfig(weights="bones")


def test_point_segment_distances_hand_values():
    heads, tails = np.array([[0.0, 0, 0]]), np.array([[1.0, 0, 0]])
    pts = np.array([[0.5, 2, 0], [-3, 0, 4], [1, 0, 0]])
    assert np.allclose(point_segment_distances(pts, heads, tails)[:, 0], [2, 5, 0])


def test_torch_in_torch_out(body):
    V, F = body
    pose = _random_pose(np.random.default_rng(4), T=2)
    rig = KeypointRig(NAMES)
    X = rig.animate(torch.tensor(V), torch.tensor(F), torch.tensor(pose),
                    rest_keypoints=torch.tensor(P0))
    assert isinstance(X, torch.Tensor) and X.dtype == torch.float32
    assert np.allclose(X.numpy(), rig.animate(V, F, pose, rest_keypoints=P0))


def test_standing_still_moves_with_the_keypoint_centroid(body):
    V, F = body
    pose = _random_pose(np.random.default_rng(5), T=3) + np.array([0.3, -0.2, 0.1])
    X = StandingStill().animate(V, F, pose, rest_keypoints=P0)
    shift = pose.mean(1) - P0.mean(0)
    assert np.abs(X - (V[None] + shift[:, None])).max() < 1e-6


def test_evaluate_methods_lists_the_rig_as_a_method(body):
    from smf_lite.evaluation import evaluate_methods
    from smf_lite.evaluation.results import quality_table

    @dataclass
    class Seq:
        vertices: np.ndarray
        faces: np.ndarray
        rest_vertices: np.ndarray
        rest_keypoints: np.ndarray
        keypoints: np.ndarray
        motion: str = "dance"
        body: str = "cylinders"

    V, F = body
    rig = KeypointRig(NAMES)
    pose = _random_pose(np.random.default_rng(6), T=6, degrees=30)
    seq = Seq(rig.animate(V, F, pose, rest_keypoints=P0), F, V, P0, pose)
    res = evaluate_methods({"keypoint_rig": rig, "standing_still": StandingStill()}, [seq],
                           progress=False)
    assert res["methods"]["keypoint_rig"]["mean"]["L2-V"] < 1e-4  # its own data: exact
    assert res["methods"]["standing_still"]["mean"]["L2-V"] > 1.0
    assert res["methods"]["keypoint_rig"]["mean"]["Vol mean"] == pytest.approx(1.0)
    assert "| keypoint_rig |" in quality_table(res)
    with pytest.raises(ValueError, match="rest_keypoints"):
        rig.animate_sequence(Seq(seq.vertices, F, V, None, pose))


def test_bad_inputs_are_named(body):
    V, F = body
    rig = KeypointRig(NAMES)
    pose = P0[None]
    with pytest.raises(ValueError, match=r"`keypoints` should have shape \(T, 23, 3\)"):
        rig.animate(V, F, P0, rest_keypoints=P0)
    with pytest.raises(ValueError, match=r"`keypoints` should have shape"):
        rig.animate(V, F, pose[:, :5], rest_keypoints=P0)
    with pytest.raises(ValueError, match=r"`rest_keypoints` should have shape \(23, 3\)"):
        rig.animate(V, F, pose, rest_keypoints=P0[:22])
    with pytest.raises(ValueError, match=r"`rest_vertices` should have shape \(n, 3\)"):
        rig.animate(V[:, :2], F, pose, rest_keypoints=P0)
    bad = pose.copy()
    bad[0, 3, 1] = np.nan
    with pytest.raises(ValueError, match="`keypoints` contains NaN"):
        rig.animate(V, F, bad, rest_keypoints=P0)
    V_bad = V.copy()
    V_bad[0, 0] = np.inf
    with pytest.raises(ValueError, match="`rest_vertices` contains NaN or inf"):
        rig.animate(V_bad, F, pose, rest_keypoints=P0)
    with pytest.raises(TypeError, match="`keypoints` should be an array"):
        rig.animate(V, F, "walk", rest_keypoints=P0)
    flat = P0.copy()
    flat[NAMES.index("knee.L")] = flat[NAMES.index("hip.L")]
    with pytest.raises(ValueError, match=r"bone \('hip.L', 'knee.L'\) has zero length"):
        rig.animate(V, F, pose, rest_keypoints=flat)
    with pytest.raises(ValueError, match=r"`rest_keypoints` should have shape"):
        StandingStill().animate(V, F, pose, rest_keypoints=P0[:3])


def test_bad_names_and_trees_are_named():
    with pytest.raises(ValueError, match=r"`keypoint_names` lacks 'elbow.L', needed by bone "
                                         r"\('shoulder.L', 'elbow.L'\)"):
        KeypointRig([n for n in NAMES if n != "elbow.L"])
    with pytest.raises(ValueError, match="duplicates"):
        KeypointRig(NAMES + ("head",))
    with pytest.raises(ValueError, match="not a tree"):
        KeypointRig(NAMES, bones=[("pelvis", "spine"), ("chest", "spine")])
    with pytest.raises(ValueError, match="one root"):
        KeypointRig(NAMES, bones=[("pelvis", "spine"), ("chest", "neck")])
    with pytest.raises(ValueError, match="cycle"):
        KeypointRig(NAMES, bones=[("pelvis", "spine"), ("spine", "chest"), ("neck", "head"),
                                  ("head", "neck")])
    with pytest.raises(ValueError, match="twist reference of bone ending at 'spine'"):
        KeypointRig(NAMES, twist_references={"spine": ("hip.L", "tail")})
    with pytest.raises(ValueError, match=r"`twist_references\['spine'\]` should be a \(a, b\)"):
        KeypointRig(NAMES, twist_references={"spine": (("hip.L", "hip.R", "chest"),)})
    with pytest.raises(ValueError, match="top_k"):
        KeypointRigConfig(top_k=0)
    with pytest.raises(ValueError, match="twist_sine_low"):
        KeypointRigConfig(twist_sine_low=0.5, twist_sine_high=0.2)
    # a smaller tree on other names is fine: names are arguments, not a fixed list
    rig = KeypointRig(["root", "tip"], bones=[("root", "tip")], twist_references={})
    V = np.array([[0.0, 0, 0.5], [0.1, 0, 0.2]])
    X = rig.animate(V, None, np.array([[[0.0, 0, 0], [1, 0, 0]]]),
                    rest_keypoints=np.array([[0.0, 0, 0], [0, 0, 1]]))
    assert np.allclose(X[0], [[0.5, 0, 0], [0.2, 0, -0.1]], atol=1e-6)


def test_rig_on_the_tiny_dataset():
    """On real data (Anny's skinning) the rig is within 2 cm on unseen motions, and a
    rigid turn of the keypoints turns its result rigidly."""
    from data_tools.dataset import load_dataset

    ds = load_dataset("tiny", build_if_missing=True, progress=False)
    rig = KeypointRig(ds.keypoint_names)
    seq = next(iter(ds.split("unseen_motion")))
    X = rig.animate_sequence(seq)
    assert np.linalg.norm(X - seq.vertices, axis=-1).mean() < 0.02
    R = Rotation.from_euler("z", 137, degrees=True).as_matrix()
    X_turned = rig.animate_sequence(seq, seq.keypoints @ R.T.astype(np.float32))
    assert np.abs(X_turned - X @ R.T).max() < 1e-4


def test_skinned_oracle_scores_the_dynamic_part_alone():
    """On a soft `tiny` sequence the oracle's errors are the dynamic part's own size: its
    L2-V is the mean offset |x - s|, its L2-dV the mean speed of the offsets, its Dyn-part
    (a per-frame method predicts none) the same as its L2-V; a sequence without skinned
    vertices, or with the wrong shape, is refused by name."""
    from data_tools.dataset import load_dataset
    from smf_lite.evaluation import evaluate_methods

    ds = load_dataset("tiny", build_if_missing=True, progress=False)
    seq = next(iter(ds.split("unseen_motion")))
    offsets = np.asarray(seq.vertices, np.float64) - np.asarray(seq.skinned_vertices, np.float64)
    assert np.abs(offsets).max() > 1e-4  # the dataset has dynamics
    mean = evaluate_methods({"skinned_oracle": SkinnedOracle()}, [seq],
                            progress=False)["methods"]["skinned_oracle"]["mean"]
    assert mean["L2-V"] == pytest.approx(100 * np.linalg.norm(offsets, axis=-1).mean(), rel=1e-4)
    speed = np.linalg.norm(np.diff(offsets, axis=0), axis=-1).mean()
    assert mean["L2-dV"] == pytest.approx(100 * speed, rel=1e-4)
    assert mean["Dyn-part"] == pytest.approx(mean["L2-V"], rel=1e-6)

    @dataclass
    class Bare:
        vertices: np.ndarray
        skinned_vertices: np.ndarray = None

    with pytest.raises(ValueError, match="no skinned_vertices: the skinned oracle needs"):
        SkinnedOracle().animate_sequence(Bare(seq.vertices))
    with pytest.raises(ValueError, match=r"`skinned_vertices` should have shape"):
        SkinnedOracle().animate_sequence(Bare(seq.vertices, seq.skinned_vertices[:-1]))
