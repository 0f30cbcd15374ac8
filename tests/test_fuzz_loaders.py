"""Property-based fuzzing (hypothesis) of the mesh and keypoint loaders: random bytes,
corrupted valid files and random arrays either load into a valid result or raise our
InputError naming the file; never any other exception."""
import io
import json

import numpy as np
import pytest
import trimesh
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from smf_lite.io.keypoints import load_keypoints
from smf_lite.io.meshes import MESH_SUFFIXES, InputError, load_mesh

NAMES = [f"k{i}" for i in range(4)]
CASES = {"mesh": 0, "keypoints": 0}
FUZZ = settings(deadline=None, derandomize=True, database=None,
                suppress_health_check=[HealthCheck.function_scoped_fixture,
                                       HealthCheck.too_slow])


def _valid_files():
    mesh = trimesh.creation.icosphere(subdivisions=1)
    files = {}
    for suffix in (".obj", ".ply", ".stl", ".off", ".glb"):
        buf = io.BytesIO()
        mesh.export(buf, file_type=suffix[1:])
        files[suffix] = buf.getvalue()
    files[".ply_ascii"] = trimesh.exchange.ply.export_ply(mesh, encoding="ascii")
    return files


VALID = _valid_files()


def check_mesh(path):
    CASES["mesh"] += 1
    try:
        mesh = load_mesh(path)
    except InputError as exc:
        assert str(path.name) in str(exc) and "\n" not in str(exc)
        return
    n = len(mesh.vertices)
    assert mesh.vertices.shape == (n, 3) and np.isfinite(mesh.vertices).all()
    assert mesh.faces.min() >= 0 and mesh.faces.max() < n
    assert mesh.vertex_map.shape == (len(mesh.file_vertices),)
    assert mesh.vertex_map.min() >= 0 and mesh.vertex_map.max() < n


def check_keypoints(path):
    CASES["keypoints"] += 1
    try:
        kp, _ = load_keypoints(path, names=NAMES, dim=3)
    except InputError as exc:
        assert str(path.name) in str(exc) and "\n" not in str(exc)
        return
    assert kp.dtype == np.float32 and kp.ndim == 3 and kp.shape[1:] == (4, 3)
    assert kp.shape[0] >= 1 and np.isfinite(kp).all()


@settings(FUZZ, max_examples=150)
@given(data=st.binary(max_size=2000), suffix=st.sampled_from(MESH_SUFFIXES))
def test_random_bytes_as_a_mesh(tmp_path, data, suffix):
    path = tmp_path / f"random{suffix}"
    path.write_bytes(data)
    check_mesh(path)


@settings(FUZZ, max_examples=300)
@given(kind=st.sampled_from(sorted(VALID)), cut=st.floats(0.0, 1.0),
       flips=st.lists(st.tuples(st.floats(0.0, 1.0), st.integers(0, 255)), max_size=8),
       insert=st.binary(max_size=40))
def test_corrupted_mesh_files(tmp_path, kind, cut, flips, insert):
    data = bytearray(VALID[kind])
    for where, byte in flips:
        data[min(int(where * len(data)), len(data) - 1)] = byte
    at = int(cut * len(data))
    data = bytes(data[:at]) + insert + (bytes(data[at:]) if insert else b"")
    path = tmp_path / f"corrupt{kind.split('_')[0]}"
    path.write_bytes(data)
    check_mesh(path)


@settings(FUZZ, max_examples=100)
@given(data=st.binary(max_size=600), suffix=st.sampled_from([".npy", ".npz", ".json"]))
def test_random_bytes_as_keypoints(tmp_path, data, suffix):
    path = tmp_path / f"random{suffix}"
    path.write_bytes(data)
    check_keypoints(path)


def _array(shape, dtype, fill):
    with np.errstate(invalid="ignore"):  # NaN/inf cast to integers: any value will do
        return np.full(shape, fill).astype(dtype)


ARRAYS = st.builds(
    _array,
    st.lists(st.integers(0, 5), min_size=0, max_size=4).map(tuple),
    st.sampled_from(["f4", "f8", "i4", "u1", "bool", "c8", "U2"]),
    st.sampled_from([0.0, 1.5, np.nan, np.inf, -3.0]))


@settings(FUZZ, max_examples=150)
@given(array=ARRAYS, as_npz=st.booleans())
def test_random_arrays_as_keypoints(tmp_path, array, as_npz):
    path = tmp_path / ("k.npz" if as_npz else "k.npy")
    if as_npz:
        np.savez(path, keypoints=array)
    else:
        np.save(path, array)
    check_keypoints(path)


JSON = st.recursive(st.none() | st.booleans() | st.floats(allow_nan=False) | st.integers()
                    | st.text(max_size=5),
                    lambda inner: st.lists(inner, max_size=4)
                    | st.dictionaries(st.sampled_from(["keypoints", "names", "x"]), inner,
                                      max_size=3), max_leaves=20)


@settings(FUZZ, max_examples=100)
@given(doc=JSON)
def test_random_json_as_keypoints(tmp_path, doc):
    path = tmp_path / "k.json"
    path.write_text(json.dumps(doc))
    check_keypoints(path)


@pytest.fixture(scope="module", autouse=True)
def report_cases():
    yield
    print(f"\nfuzzed loaders: {CASES['mesh']} mesh files, {CASES['keypoints']} keypoint files")
