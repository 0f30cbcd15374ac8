"""Stylised figures that are not Anny: one watertight body of the topology asked for,
eyes as separate components, a complete keypoint annotation, and clear errors."""
import dataclasses

import numpy as np
import pytest
import trimesh

from data_tools.characters import CHIBI, FIGURES, HOLE_MAN, build_figure
from data_tools.keypoints import KEYPOINT_NAMES


@pytest.fixture(scope="module")
def built():
    return {name: build_figure(fig) for name, fig in FIGURES.items()}


def test_hole_man_is_one_watertight_body_with_a_hole_and_two_eyes(built):
    c = built["hole_man"]
    body = trimesh.Trimesh(c.vertices, c.faces[:c.body_faces], process=False)
    assert body.is_watertight and body.euler_number == 0  # genus 1: the hole
    assert len(body.split(only_watertight=False)) == 1
    everything = trimesh.Trimesh(c.vertices, c.faces, process=False)
    assert len(everything.split(only_watertight=False)) == 3  # body and two eyes
    assert c.body_faces == HOLE_MAN.n_faces
    assert 1.7 < np.ptp(c.vertices[:, 2]) < 1.9
    assert body.volume > 0  # outward normals


def test_chibi_has_no_hole_and_a_large_head(built):
    c = built["chibi"]
    body = trimesh.Trimesh(c.vertices, c.faces, process=False)
    assert body.is_watertight and body.euler_number == 2 and c.body_faces == len(c.faces)
    K = dict(zip(KEYPOINT_NAMES, c.skeleton))
    head_width = np.ptp(c.vertices[c.vertices[:, 2] > K["neck"][2] + 0.1, 0])
    assert head_width > 0.9 * (K["shoulder.L"][0] - K["shoulder.R"][0])


def test_annotation_places_every_keypoint_near_its_skeleton_point(built):
    """A keypoint is the mean of its faces' centroids: the rings must centre on the
    skeleton, the head and torso points too (the faces nearest a joint low in a big head
    or deep in the torso are a patch on one side, 5-11 cm off)."""
    for name, c in built.items():
        assert list(c.annotation) == list(KEYPOINT_NAMES)
        C = c.vertices[c.faces].mean(1)
        for k, faces in c.annotation.items():
            assert faces.size > 0 and faces.max() < c.body_faces, (name, k)
            p = c.skeleton[KEYPOINT_NAMES.index(k)]
            off = np.linalg.norm(C[faces].mean(0) - p)
            # the hips sit deep in the smooth union of torso and thigh: no cut centres them
            assert off <= (0.06 if k.startswith("hip") else 0.03), (name, k, off)


def test_limb_keypoints_sit_on_their_joints_and_the_spine_inside_hole_man(built):
    """Independent of the annotation rule: the face rings of the limb joints are centred
    on the skeleton, and every skeleton point lies inside the body (the spine below the
    hole, not on its edge)."""
    from data_tools.characters import figure_distance

    for name, c in built.items():
        C = c.vertices[c.faces].mean(1)
        for k in ("elbow.L", "wrist.R", "knee.L", "ankle.R"):
            centre = C[c.annotation[k]].mean(0)
            assert np.linalg.norm(centre - c.skeleton[KEYPOINT_NAMES.index(k)]) < 0.03, (name, k)
        depth = figure_distance(FIGURES[name], c.skeleton)
        assert depth.max() < 0, (name, KEYPOINT_NAMES[int(depth.argmax())], depth.max())
        assert depth[KEYPOINT_NAMES.index("spine")] < -0.02, name


def test_skeleton_mirrors_the_left_side():
    K = dict(zip(KEYPOINT_NAMES, HOLE_MAN.skeleton()))
    for k in KEYPOINT_NAMES:
        if k.endswith(".L"):
            np.testing.assert_array_equal(K[k[:-1] + "R"], K[k] * [-1, 1, 1])


def test_building_is_deterministic():
    a, b = build_figure(CHIBI), build_figure(CHIBI)
    np.testing.assert_array_equal(a.vertices, b.vertices)
    np.testing.assert_array_equal(a.faces, b.faces)


@pytest.mark.parametrize("change, message", [
    ({"joints": {k: v for k, v in HOLE_MAN.joints.items() if k != "knee.L"}},
     r"joints must give .* missing \['knee.L'\]"),
    ({"radii": {**HOLE_MAN.radii, "thigh": 0.0}}, r"radii must be > 0 .* not for \['thigh'\]"),
    ({"hole_radius": -0.1}, "hole_radius must be >= 0"),
    ({"grid": 0.0}, "grid must be > 0"),
    ({"n_faces": 10}, "n_faces must be >= 100"),
])
def test_bad_figures_say_what_is_wrong(change, message):
    with pytest.raises(ValueError, match=message):
        dataclasses.replace(HOLE_MAN, **change)


def test_written_files_load_as_a_users_character(tmp_path, capsys):
    from data_tools.characters import main
    from smf_lite.io.keypoints import load_annotation
    from smf_lite.io.meshes import load_mesh

    assert main(["--out", str(tmp_path), "--figure", "chibi"]) == 0
    assert "chibi_keypoints.json" in capsys.readouterr().out
    mesh = load_mesh(tmp_path / "chibi.obj")
    assert mesh.warnings == [] and mesh.units == "m" and mesh.up == "z"
    c = build_figure(CHIBI)
    np.testing.assert_allclose(mesh.vertices, c.vertices, atol=1e-6)  # the file's order kept
    rest = load_annotation(tmp_path / "chibi_keypoints.json", mesh, KEYPOINT_NAMES)
    assert np.linalg.norm(rest - c.skeleton, axis=1).max() < 0.25  # on the surface around it
    assert sorted(p.name for p in tmp_path.iterdir()) == ["chibi.obj", "chibi_keypoints.json"]
