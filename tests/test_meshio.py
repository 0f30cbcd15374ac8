"""smf_lite.io.meshes: the file's vertex order, the repair report, units and up axis."""
import numpy as np
import pytest
import trimesh

from smf_lite.__main__ import SAMPLE_KEYPOINTS, SAMPLE_MESH, main
from smf_lite.io.meshes import InputError, load_mesh, read_mesh_file, up_rotation


@pytest.fixture(scope="module")
def sample():
    V, F = read_mesh_file(SAMPLE_MESH)
    return V, F


def write_obj(path, V, F, uv=None, uv_faces=None):
    lines = [f"v {float(x)!r} {float(y)!r} {float(z)!r}" for x, y, z in V]
    if uv is None:
        lines += [f"f {a + 1} {b + 1} {c + 1}" for a, b, c in F]
    else:
        lines += [f"vt {float(u)!r} {float(v)!r}" for u, v in uv]
        lines += [" ".join(["f"] + [f"{v + 1}/{t + 1}" for v, t in zip(f, ft)])
                  for f, ft in zip(F, uv_faces)]
    path.write_text("\n".join(lines) + "\n")
    return path


def seam_uvs(V, F):
    """Cylindrical UVs with a seam at the back: faces across it get their own u > 1 copies."""
    u = (np.arctan2(V[:, 0], V[:, 1]) / (2 * np.pi)) % 1.0           # (n,)
    uv, uv_faces = [], []
    for f in F:
        uu = u[f].copy()
        if uu.max() - uu.min() > 0.5:
            uu[uu < 0.5] += 1.0
        uv_faces.append([len(uv), len(uv) + 1, len(uv) + 2])
        uv += [(a, V[c, 2]) for a, c in zip(uu, f)]
    return np.asarray(uv), np.asarray(uv_faces)


def test_uv_seam_obj_keeps_the_files_vertices(sample, tmp_path):
    V, F = sample
    uv, uv_faces = seam_uvs(V, F)
    path = write_obj(tmp_path / "seam.obj", V, F, uv, uv_faces)
    # the file really has a seam: trimesh's default read splits it into more vertices
    assert len(trimesh.load(path, force="mesh").vertices) > len(V)
    mesh = load_mesh(path)
    assert mesh.vertices.shape == V.shape and mesh.report.components == 1
    np.testing.assert_allclose(mesh.vertices, V, atol=1e-12)     # same order, nothing moved
    np.testing.assert_array_equal(mesh.faces, F)
    assert not mesh.report.changed and mesh.warnings == []


def test_uv_seam_obj_animates_like_the_same_mesh_without_uvs(sample, tmp_path):
    V, F = sample
    uv, uv_faces = seam_uvs(V, F)
    seam = write_obj(tmp_path / "seam.obj", V, F, uv, uv_faces)
    plain = write_obj(tmp_path / "plain.obj", V, F)
    outs = []
    for mesh in (seam, plain):
        out = tmp_path / f"{mesh.stem}.npz"
        assert main(["animate", "--mesh", str(mesh), "--keypoints", str(SAMPLE_KEYPOINTS),
                     "--out", str(out), "--no-preview"]) == 0
        outs.append(np.load(out)["vertices"])
    assert outs[0].shape == (90, len(V), 3)
    np.testing.assert_allclose(outs[0], outs[1], atol=1e-6)


def test_y_up_centimetre_obj_is_detected_and_mapped_back(sample, tmp_path):
    V, F = sample
    R = up_rotation("y")                                         # y-up file -> z-up
    V_file = (V @ R) * 100.0                                     # z-up metres -> y-up cm
    path = write_obj(tmp_path / "yup_cm.obj", V_file, F)
    mesh = load_mesh(path)
    assert (mesh.up, mesh.units) == ("y", "cm")
    assert len(mesh.warnings) == 2
    assert "--up z" in mesh.warnings[0] and "--units m" in mesh.warnings[1]
    np.testing.assert_allclose(mesh.vertices, V, atol=1e-9)
    np.testing.assert_allclose(mesh.to_file(mesh.vertices[None])[0], V_file, atol=1e-9)
    # flags override the guesses; where the shape contradicts them a warning says both
    forced = load_mesh(path, units="m", up="z")
    assert (forced.up, forced.units) == ("z", "m")
    assert len(forced.warnings) == 2
    assert "--up z as given" in forced.warnings[0] and "detected: y-up" in forced.warnings[0]
    assert "--units m as given" in forced.warnings[1] and "0.341 m in cm" in forced.warnings[1]
    assert load_mesh(path, units="cm", up="y").warnings == []
    # end to end: the same motion as the z-up metre mesh, handed back in the file's frame
    outs = {}
    for name, mesh_path in (("yup", path), ("zup", write_obj(tmp_path / "zup.obj", V, F))):
        out = tmp_path / f"{name}.npz"
        assert main(["animate", "--mesh", str(mesh_path), "--keypoints", str(SAMPLE_KEYPOINTS),
                     "--out", str(out), "--no-preview"]) == 0
        outs[name] = np.load(out)["vertices"]
    back = (outs["yup"] / 100.0) @ R.T                          # file frame -> metres, z up
    np.testing.assert_allclose(back, outs["zup"], atol=1e-5)


@pytest.mark.parametrize("up", ["z", "y", "x", "-z", "-y", "-x"])
def test_up_rotations_are_proper_and_send_up_to_z(up):
    R = up_rotation(up)
    axis = np.zeros(3)
    axis["xyz".index(up[-1])] = -1.0 if up.startswith("-") else 1.0
    np.testing.assert_allclose(R @ axis, [0, 0, 1])
    np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-12)
    assert np.isclose(np.linalg.det(R), 1.0)


def test_stl_corners_are_merged_and_mapped_back(tmp_path):
    sphere = trimesh.creation.icosphere(subdivisions=2)
    sphere.vertices *= 0.5
    path = tmp_path / "s.stl"
    sphere.export(path)
    mesh = load_mesh(path)
    assert mesh.report.file_vertices == 3 * len(sphere.faces)   # STL stores each corner
    assert len(mesh.vertices) == len(sphere.vertices)
    assert mesh.report.merged_vertices == 3 * len(sphere.faces) - len(sphere.vertices)
    assert mesh.report.components == 1 and "merged" in mesh.warnings[0]
    # every file corner maps to a repaired vertex at the same place
    np.testing.assert_allclose(mesh.to_file(mesh.vertices[None])[0], mesh.file_vertices,
                               atol=1e-7)


@pytest.mark.parametrize("suffix", [".ply", ".off", ".glb", ".obj"])
def test_formats_keep_the_vertex_order(sample, tmp_path, suffix):
    V, F = sample
    path = tmp_path / f"body{suffix}"
    trimesh.Trimesh(V, F, process=False).export(path)
    mesh = load_mesh(path, up="z", units="m")
    np.testing.assert_allclose(mesh.vertices, V, atol=1e-6)
    np.testing.assert_array_equal(mesh.faces, F)


def needle(n):
    """A floating 10 cm needle triangle 10 nm high (quality 2e-7): it passes validation,
    then makes the Laplacian's factorisation fail ("Factor is exactly singular")."""
    return np.array([[0.5, 0.0, 0.0], [0.6, 0.0, 0.0], [0.55, 0.0, 1e-8]]), \
        np.array([[n, n + 1, n + 2]])


def test_sliver_degenerate_and_duplicate_faces_are_dropped_and_reported(sample, tmp_path):
    V, F = sample
    NV, NF = needle(len(V))
    a, b = F[0, 0], F[0, 1]
    V2 = np.vstack([V, NV])
    F2 = np.vstack([F, NF, [[a, a, b]], F[:1]])                       # needle, repeat, copy
    path = write_obj(tmp_path / "bad.obj", V2, F2)
    mesh = load_mesh(path)
    r = mesh.report
    assert (r.sliver_faces, r.degenerate_faces, r.duplicate_faces, r.unreferenced_vertices) \
        == (1, 1, 1, 3)
    assert len(mesh.vertices) == len(V) and len(mesh.faces) == len(F)
    assert "sliver" in r.summary() and "sliver" in mesh.warnings[-1]
    # the needle's vertices follow their nearest vertex: the output has every file vertex
    out = tmp_path / "bad.npz"
    assert main(["animate", "--mesh", str(path), "--keypoints", str(SAMPLE_KEYPOINTS),
                 "--out", str(out), "--no-preview"]) == 0
    z = np.load(out)
    assert z["vertices"].shape == (90, len(V2), 3)
    np.testing.assert_array_equal(z["faces"], F2)


def test_the_sliver_would_break_the_eigen_solve_without_the_repair(sample):
    """Left in, the needle makes SMF's mesh preparation fail: the repair is what saves it."""
    from smf_lite.models import SMF

    V, F = sample
    NV, NF = needle(len(V))
    model = SMF.load(str(SAMPLE_MESH.parent / "smf_small.pt"))
    with pytest.raises((ValueError, RuntimeError)):
        model.prepare(np.vstack([V, NV]), np.vstack([F, NF]))


def test_units_detection_thresholds():
    from smf_lite.io.meshes import detect_units

    assert [detect_units(h) for h in (0.9, 1.8, 4.9, 170.0, 1700.0)] == \
        ["m", "m", "m", "cm", "mm"]


def test_bad_flags_raise_input_errors(tmp_path):
    with pytest.raises(InputError, match="--units should be"):
        load_mesh(SAMPLE_MESH, units="feet")
    with pytest.raises(InputError, match="--up should be"):
        load_mesh(SAMPLE_MESH, up="w")
    with pytest.raises(InputError, match="up axis should be"):
        up_rotation("up")
