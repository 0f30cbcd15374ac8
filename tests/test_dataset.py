"""Reading a built dataset: arrays, keypoints on the posed mesh, splits, clear file errors."""
import dataclasses
import json
import shutil

import numpy as np
import pytest

from data_tools import build as Bd
from data_tools.bodies import learning_mesh
from data_tools.dataset import DatasetFileError, load_dataset
from data_tools.keypoints import KEYPOINT_NAMES, project
from data_tools.presets import Preset

MICRO = Preset(
    name="micro",
    train_bodies=("m_average", "f_curvy"),
    unseen_bodies=("child", "heavy_coarse"),
    motions=("mocap_walk", "mocap_punch", "proc_shake_hips"),
    held_out_categories=("punch",),
    n_frames=10,
    unseen_shape_motions=("mocap_walk",),
)


@pytest.fixture(scope="module")
def root(tmp_path_factory):
    out = tmp_path_factory.mktemp("micro_ds")
    Bd.build(MICRO, out=out, progress=False)
    return out


@pytest.fixture()
def copy(root, tmp_path):
    dst = tmp_path / "ds"
    shutil.copytree(root, dst)
    return dst


def test_sequences_expose_the_arrays(root):
    ds = load_dataset(root)
    assert len(ds) == 2 * 2 + 2 * 1 + 2 * 1 and len(list(ds)) == len(ds)
    assert ds.keypoint_names == KEYPOINT_NAMES
    K = len(KEYPOINT_NAMES)
    for s in ds:
        T, n, m = s.n_frames, s.mesh.n_vertices, s.mesh.n_faces
        assert s.vertices.shape == (T, n, 3) and s.vertices.dtype == np.float32
        assert s.faces.shape == (m, 3) and s.faces.dtype == np.int64
        assert s.rest_vertices.shape == (n, 3)
        assert s.keypoints.shape == (T, K, 3) and s.keypoints_2d.shape == (T, K, 2)
        assert s.root_translation.shape == (T, 3)
        assert s.fps == 30.0 and s.source in ("mocap", "procedural")
        assert np.array_equal(s.faces, learning_mesh(s.topology).faces)
        assert np.isfinite(s.vertices).all()
        # a posed body, not the rest pose, and a body-sized one
        assert np.abs(s.vertices - s.rest_vertices).max() > 0.05
        assert 1.0 < np.ptp(s.rest_vertices[:, 2]) < 2.3
    assert {s.topology for s in ds} == {"collapse10pc", "collapse5pc"}


def test_keypoints_are_centroids_of_annotated_faces_on_the_skinned_mesh(root):
    for s in load_dataset(root):
        assert s.dynamics == "soft" and s.skinned_vertices.shape == s.vertices.shape
        V, F, ann = s.skinned_vertices.astype(np.float64), s.faces, s.annotation
        for k in range(len(KEYPOINT_NAMES)):
            tri = F[ann.faces[k]]  # (L, 3)
            naive = V[:, tri].mean(axis=2).mean(axis=1)  # (T, 3): mean of face centroids
            assert np.allclose(s.keypoints[:, k], naive, atol=1e-5), (s.id, k)


def test_2d_keypoints_are_the_camera_projection(root):
    for s in load_dataset(root):
        assert np.allclose(s.keypoints_2d, project(s.keypoints, s.camera), atol=1e-3)
        assert (s.keypoints_2d > 0).all() and (s.keypoints_2d < s.camera.width).all()


def test_left_wrist_is_on_the_left_in_the_first_frame(root):
    i_wl, i_wr = KEYPOINT_NAMES.index("wrist.L"), KEYPOINT_NAMES.index("wrist.R")
    for s in load_dataset(root):
        kp = s.keypoints[0]
        # the body's left in the first frame from its hips: hip.R -> hip.L
        left = kp[KEYPOINT_NAMES.index("hip.L")] - kp[KEYPOINT_NAMES.index("hip.R")]
        assert np.dot(kp[i_wl] - kp[i_wr], left) > 0, s.id


def test_splits_are_disjoint_by_category_and_body(root):
    ds = load_dataset(root)
    train, motion, shape = (ds.split(n) for n in ("train", "unseen_motion", "unseen_shape"))
    assert len(train) == 4 and len(motion) == 2 and len(shape) == 2
    assert not {s.category for s in train} & {s.category for s in motion}
    assert not {s.body for s in train} & {s.body for s in shape}
    assert {s.category for s in motion} == {"punch"}
    assert sum(len(ds.split(n)) for n in ds.splits) == len(ds)
    rows = {r["split"]: r for r in ds.summary()}
    assert rows["unseen_shape"]["bodies"] == ["child", "heavy_coarse"]
    with pytest.raises(ValueError, match="name must be one of"):
        ds.split("test")
    # a split of a split still reaches the shared meshes
    assert ds.split("train").split("train")[0].mesh.n_faces == 2454


def test_lift_to_full_resolution(root):
    s = load_dataset(root).split("train")[0]
    full_rest = s.full_rest_vertices
    assert full_rest.shape == (13718, 3)
    lifted = s.lift(s.rest_vertices)
    err = np.linalg.norm(lifted - full_rest, axis=1)
    assert np.median(err) < 0.005
    assert s.lift().shape == (s.n_frames, 13718, 3)


def test_missing_file_error_names_the_file(copy):
    ds = load_dataset(copy)
    victim = ds[1].path
    victim.unlink()
    with pytest.raises(DatasetFileError, match=f"missing: {victim}"):
        _ = load_dataset(copy)[1].vertices
    assert load_dataset(copy)[0].vertices.shape[0] == MICRO.n_frames  # others still load


def test_corrupted_file_error_names_the_file(copy):
    ds = load_dataset(copy)
    victim = ds[2].path
    data = victim.read_bytes()
    victim.write_bytes(data[:1000])
    with pytest.raises(DatasetFileError, match=f"corrupted: {victim}"):
        _ = load_dataset(copy)[2].keypoints
    mesh_file = copy / "meshes" / "collapse10pc.npz"
    mesh_file.write_bytes(b"not a zip file")
    with pytest.raises(DatasetFileError, match=str(mesh_file)):
        _ = load_dataset(copy)[0].mesh


def test_missing_or_bad_manifest(copy, tmp_path):
    with pytest.raises(DatasetFileError, match=str(tmp_path / "nothing" / "manifest.json")):
        load_dataset(tmp_path / "nothing")
    manifest = copy / "manifest.json"
    data = json.loads(manifest.read_text())
    data["version"] = 999
    manifest.write_text(json.dumps(data))
    with pytest.raises(DatasetFileError, match="version 999"):
        load_dataset(copy)
    manifest.write_text("{broken")
    with pytest.raises(DatasetFileError, match="corrupted"):
        load_dataset(copy)
    with pytest.raises(TypeError, match="dir_or_preset"):
        load_dataset(3)


def test_preset_name_uses_the_cache_dir(monkeypatch, tmp_path):
    monkeypatch.setenv("SMF_DATA_DIR", str(tmp_path))
    with pytest.raises(DatasetFileError, match=str(tmp_path / "tiny")):
        load_dataset("tiny")


def test_build_if_missing_builds_once(monkeypatch, tmp_path):
    from data_tools import presets

    auto = dataclasses.replace(MICRO, name="micro_auto", train_bodies=("m_average",),
                               unseen_bodies=(), motions=("mocap_walk", "mocap_punch"), n_frames=4)
    monkeypatch.setitem(presets.PRESETS, "micro_auto", auto)
    monkeypatch.setenv("SMF_DATA_DIR", str(tmp_path))
    ds = load_dataset("micro_auto", build_if_missing=True, progress=False)
    assert ds.root == tmp_path / "micro_auto" and len(ds) == 2
    stamps = [s.path.stat().st_mtime_ns for s in ds]
    again = load_dataset("micro_auto", build_if_missing=True, progress=False)
    assert [s.path.stat().st_mtime_ns for s in again] == stamps  # nothing rebuilt
    with pytest.raises(ValueError, match="needs a preset name"):
        load_dataset(tmp_path / "micro_auto", build_if_missing=True)


def test_rest_keypoints_match_the_rest_mesh(root):
    s = load_dataset(root)[0]
    assert s.rest_keypoints.shape == (len(KEYPOINT_NAMES), 3)
    # the root translation is the pelvis keypoint's displacement from rest
    assert np.allclose(s.root_translation, s.keypoints[:, 0] - s.rest_keypoints[0], atol=1e-5)


def test_soft_dynamics_on_top_of_the_skinning_only_ground_truth(root, tmp_path):
    """Soft (default) vs ``dynamics="none"``: the skinned vertices are the same, the
    ground truth differs by centimetres on the soft tissue and not at all on the head."""
    one = dataclasses.replace(MICRO, name="micro_none", train_bodies=("f_curvy",),
                              unseen_bodies=(), motions=("mocap_punch",),
                              held_out_categories=(), unseen_shape_motions=None,
                              dynamics="none")
    Bd.build(one, out=tmp_path, progress=False)
    plain = load_dataset(tmp_path)
    assert plain.manifest["dynamics"] == {"model": "none", "parameters": None}
    (p,) = list(plain)
    assert p.dynamics == "none" and p.skinned_vertices is None
    soft = next(s for s in load_dataset(root) if s.body == "f_curvy" and s.motion == "mocap_punch")
    assert np.array_equal(soft.skinned_vertices, p.vertices)
    assert np.array_equal(soft.keypoints, p.keypoints)
    offsets = np.linalg.norm(soft.vertices - soft.skinned_vertices, axis=-1)  # (T, n)
    assert 0.002 < offsets.max() < 0.1
    head = soft.rest_vertices[:, 2] > 0.70  # the head does not move
    assert offsets[:, head].max() < 1e-4
    params = load_dataset(root).manifest["dynamics"]
    assert params["model"] == "soft" and params["parameters"]["frequency_hz"]["belly"] == 3.0
