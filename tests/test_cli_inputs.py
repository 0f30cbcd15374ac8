"""Bad inputs to ``python -m smf_lite animate`` / ``evaluate``: each gives one line on
stderr that names the argument or file and says what was expected (no traceback), and
exit status 2. The same loaders back the API (smf_lite.io.meshes, smf_lite.io.keypoints)."""
import json
import shutil

import numpy as np
import pytest

from smf_lite.__main__ import SAMPLE_ANNOTATION, SAMPLE_KEYPOINTS, SAMPLE_MESH, main

WALK = np.load(SAMPLE_KEYPOINTS)


def _write(path, content):
    if isinstance(content, bytes):
        path.write_bytes(content)
    else:
        path.write_text(content)
    return path


def _npy(path, array):
    np.save(path, array)
    return path


RANDOM = np.random.default_rng(0).integers(0, 256, 3000, dtype=np.uint8).tobytes()

# name: (function tmp -> extra CLI arguments, substrings the one error line must contain)
CASES = {
    "mesh missing": (lambda d: ["--mesh", str(d / "none.obj")], ["--mesh", "none.obj",
                                                                 "no such file"]),
    "mesh is a folder": (lambda d: ["--mesh", str(d)], ["--mesh", "is not a file"]),
    "mesh unknown suffix": (lambda d: ["--mesh", str(_write(d / "m.txt", "v 0 0 0"))],
                            ["--mesh", "m.txt", "unknown mesh type '.txt'", ".obj"]),
    "mesh empty file": (lambda d: ["--mesh", str(_write(d / "e.obj", ""))],
                        ["--mesh", "e.obj", "the file is empty"]),
    "mesh garbage ply": (lambda d: ["--mesh", str(_write(d / "g.ply", "hello\n"))],
                         ["--mesh", "g.ply", "could not read it as a .ply mesh"]),
    "mesh garbage glb": (lambda d: ["--mesh", str(_write(d / "g.glb", RANDOM))],
                         ["--mesh", "g.glb", "could not read it as a .glb mesh"]),
    "mesh garbage off": (lambda d: ["--mesh", str(_write(d / "g.off", RANDOM))],
                         ["--mesh", "g.off", "could not read"]),
    "mesh garbage stl": (lambda d: ["--mesh", str(_write(d / "g.stl", RANDOM))],
                         ["--mesh", "g.stl", "triangle"]),
    "mesh points only": (lambda d: ["--mesh", str(_write(d / "p.obj", "v 0 0 0\nv 1 0 0\n"
                                                                       "v 0 1 0\n"))],
                         ["--mesh", "p.obj", "no triangles", "no faces"]),
    "mesh face index out of range": (
        lambda d: ["--mesh", str(_write(d / "i.obj", "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 9\n"))],
        ["--mesh", "i.obj", "out of bounds"]),
    "mesh face index out of range (ply)": (
        lambda d: ["--mesh", str(_write(d / "i.ply", "ply\nformat ascii 1.0\nelement vertex 3\n"
                                        "property float x\nproperty float y\nproperty float z\n"
                                        "element face 1\nproperty list uchar int vertex_indices\n"
                                        "end_header\n0 0 0\n1 0 0\n0 1 0\n3 0 1 7\n"))],
        ["--mesh", "i.ply", "face 0", "3 vertices"]),
    "mesh nan vertex": (lambda d: ["--mesh", str(_write(d / "n.obj", "v nan 0 0\nv 1 0 0\n"
                                                                     "v 0 1 0\nf 1 2 3\n"))],
                        ["--mesh", "n.obj", "not finite"]),
    "mesh one triangle": (lambda d: ["--mesh", str(_write(d / "t.obj", "v 0 0 0\nv 1 0 0\n"
                                                                       "v 0 1 0\nf 1 2 3\n"))],
                          ["--mesh", "t.obj", "3 vertices", "need at least", "subdivide"]),
    "mesh all faces degenerate": (
        lambda d: ["--mesh", str(_write(d / "c.obj", "v 0 0 0\nv 1 0 0\nv 2 0 0\nf 1 2 3\n"))],
        ["--mesh", "c.obj", "no face is left"]),
    "keypoints missing": (lambda d: ["--keypoints", str(d / "none.npy")],
                          ["--keypoints", "none.npy", "no such file"]),
    "keypoints text file as .npy": (
        lambda d: ["--keypoints", str(_write(d / "k.npy", "1 2 3\n4 5 6\n"))],
        ["--keypoints", "k.npy", "not a NumPy .npy file", "numpy.save"]),
    "keypoints pickled objects": (
        lambda d: (np.save(d / "k.npy", np.array([{"a": 1}], dtype=object), allow_pickle=True),
                   ["--keypoints", str(d / "k.npy")])[1],
        ["--keypoints", "k.npy", "could not read it as a .npy keypoint file", "(T, K, D)"]),
    "keypoints wrong K": (lambda d: ["--keypoints", str(_npy(d / "k.npy", WALK[:, :5]))],
                          ["--keypoints", "K = 5", "expects K = 23"]),
    "keypoints wrong D": (lambda d: ["--keypoints", str(_npy(d / "k.npy", WALK[..., :2]))],
                          ["--keypoints", "D = 2", "expects D = 3"]),
    "keypoints flat array": (lambda d: ["--keypoints", str(_npy(d / "k.npy",
                                                                WALK.reshape(90, -1)))],
                             ["--keypoints", "shape (T, K, D)", "(90, 69)"]),
    "keypoints nan": (lambda d: ["--keypoints", str(_npy(d / "k.npy", np.where(
        np.arange(90)[:, None, None] == 4, np.nan, WALK)))],
        ["--keypoints", "NaN or inf at frame 4"]),
    "keypoints no frames": (lambda d: ["--keypoints", str(_npy(d / "k.npy", WALK[:0]))],
                            ["--keypoints", "no frames"]),
    "keypoints unknown suffix": (lambda d: ["--keypoints", str(_write(d / "k.csv", "1,2,3"))],
                                 ["--keypoints", "k.csv", "unknown keypoint file type",
                                  ".npy"]),
    "keypoints npz with two arrays": (
        lambda d: (np.savez(d / "k.npz", a=WALK, b=WALK), ["--keypoints", str(d / "k.npz")])[1],
        ["--keypoints", "k.npz", "named 'keypoints'"]),
    "keypoints strings": (lambda d: ["--keypoints", str(_npy(d / "k.npy",
                                                             np.full((2, 23, 3), "a")))],
                          ["--keypoints", "should be numbers"]),
    "keypoints json without keypoints": (
        lambda d: ["--keypoints", str(_write(d / "k.json", json.dumps({"frames": []})))],
        ["--keypoints", "k.json", "'keypoints' list"]),
    "keypoints json lacking names": (
        lambda d: ["--keypoints", str(_write(d / "k.json", json.dumps(
            {"names": ["head"], "keypoints": [[[0, 0, 1]]]})))],
        ["--keypoints", "k.json", "lacks the keypoints", "pelvis"]),
    "checkpoint missing": (lambda d: ["--checkpoint", str(d / "none.pt")],
                           ["--checkpoint", "none.pt", "no such file"]),
    "checkpoint garbage": (lambda d: ["--checkpoint", str(_write(d / "g.pt", RANDOM))],
                           ["--checkpoint", "g.pt", "not a readable smf_lite checkpoint",
                            "smf_lite train"]),
    "out unknown suffix": (lambda d: ["--out", str(d / "o.fbx")],
                           ["--out", "o.fbx", "unknown output type '.fbx'", ".glb"]),
    "units not a unit": (lambda d: ["--units", "feet"], ["--units", "invalid choice", "cm"]),
    "up not an axis": (lambda d: ["--up", "w"], ["--up", "invalid choice", "'y'"]),
    "fps not positive": (lambda d: ["--fps", "0"], ["--fps", "positive"]),
    "accessory area out of range": (lambda d: ["--accessory-area", "1.5"],
                                    ["--accessory-area", "[0, 1)"]),
    "annotation missing names": (
        lambda d: ["--annotation", str(_write(d / "a.json", json.dumps(
            {"format": "smf_lite.annotation/1", "keypoints": {"head": {"faces": [0]}}})))],
        ["--annotation", "a.json", "22 of the 23 keypoints are not placed"]),
    "annotation not json": (lambda d: ["--annotation", str(_write(d / "a.json", "{oops"))],
                            ["--annotation", "a.json", "not a JSON annotation"]),
    "annotation faces out of range": (
        lambda d: ["--annotation", str(_write(d / "a.json", json.dumps(
            {"format": "smf_lite.annotation/1", "keypoints": {
                n: {"faces": [99999]} for n in json.loads(SAMPLE_ANNOTATION.read_text())[
                    "keypoints"]}})))],
        ["--annotation", "a.json", "keypoint 'pelvis'", "faces should be indices"]),
    "keypoints truncated to integers": (
        lambda d: ["--keypoints", str(_npy(d / "k.npy", np.trunc(WALK)))],
        ["--keypoints", "k.npy", "whole number of metres", "truncated to integers"]),
    "keypoints all at one point": (
        lambda d: ["--keypoints", str(_npy(d / "k.npy", np.repeat(WALK.mean(1, keepdims=True),
                                                                  23, axis=1)))],
        ["--keypoints", "k.npy", "frame 0's 23 keypoints all lie within", "skeleton"]),
    "keypoint units make a skeleton of centimetres": (
        lambda d: ["--keypoint-units", "cm"],
        ["--keypoints", "sample_walk.npy", "0.0133 m tall", "--keypoint-units"]),
    "mesh units make a character of millimetres": (
        lambda d: ["--units", "mm"],
        ["--mesh", "sample_body.obj", "0.00134 m tall", "skeleton 1.33 m", "--annotation"]),
    "out parent is a file": (lambda d: ["--out", str(_write(d / "f", "x")) + "/o.npz"],
                             ["--out", "o.npz", "is a file, not a folder"]),
    "out is a folder": (lambda d: (((d / "o.glb").mkdir()), ["--out", str(d / "o.glb")])[1],
                        ["--out", "o.glb", "is a folder"]),
    "out where nothing can be written": (lambda d: ["--out", "/proc/smf_lite_out.npz"],
                                         ["--out", "/proc", "cannot write in /proc"]),
    "threads not positive": (lambda d: ["--threads", "0"], ["--threads", ">= 1"]),
    "smooth not a level": (lambda d: ["--smooth", "lots"],
                           ["--smooth", "'auto' or a noise level", "'lots'"]),
    "smooth negative": (lambda d: ["--smooth", "-1"], ["--smooth", "'auto' or a noise level"]),
    "preview and no preview": (lambda d: ["--preview", str(d / "p.png")],
                               ["--preview", "not both"]),
    "annotation for another mesh": (
        lambda d: ["--annotation", str(_write(d / "a.json", json.dumps(
            {"format": "smf_lite.annotation/1", "n_faces": 7, "keypoints": {}})))],
        ["--annotation", "a.json", "7 faces", "2454"]),
}

BASE = {"--mesh": str(SAMPLE_MESH), "--keypoints": str(SAMPLE_KEYPOINTS)}


def _run(argv, capsys):
    with pytest.raises(SystemExit) as exc:
        main(argv)
    err = capsys.readouterr().err
    lines = [x for x in err.splitlines() if x.strip() and not x.startswith("warning:")]
    return exc.value.code, lines


@pytest.mark.parametrize("case", sorted(CASES))
def test_bad_input_gives_one_clear_line(case, tmp_path, capsys):
    make, expected = CASES[case]
    extra = make(tmp_path)
    args = dict(BASE, **{"--out": str(tmp_path / "out.npz")})
    argv = ["animate", "--no-preview"]
    for flag, value in args.items():
        if flag not in extra:
            argv += [flag, value]
    argv += extra
    code, lines = _run(argv, capsys)
    assert code == 2
    assert len(lines) == 1, lines
    assert "Traceback" not in lines[0]
    for text in expected:
        assert text in lines[0], (text, lines[0])
    assert not (tmp_path / "out.npz").exists()


@pytest.mark.parametrize("argv, expected", [
    (["animate", "--keypoints", str(SAMPLE_KEYPOINTS), "--out", "o.npz"],
     ["--mesh is required", "--sample"]),
    (["animate", "--sample"], ["--out is required"]),
    (["animate", "--sample", "--mesh", str(SAMPLE_MESH), "--out", "o.npz"],
     ["--sample", "not both"]),
    (["animate", "--video", "v.mp4", "--keypoints", str(SAMPLE_KEYPOINTS), "--mesh",
      str(SAMPLE_MESH), "--out", "o.npz"], ["--video", "not both"]),
    # (any existing file as the video: the checkpoint's keypoint dimension is checked first)
    (["animate", "--video", str(SAMPLE_MESH), "--checkpoint",
      str(SAMPLE_MESH.parent / "smf_small.pt"),
      "--mesh", str(SAMPLE_MESH), "--out", "o.npz"], ["--video gives 2D keypoints", "reads 3D"]),
    (["animate", "--video", "nothing.mp4", "--mesh", str(SAMPLE_MESH), "--out", "o.npz"],
     ["--video", "nothing.mp4", "no such file"]),
    (["animate", "--sample", "--lift", "--out", "o.npz"], ["--lift", "--video"]),
    (["animate", "--sample", "--world", "--out", "o.npz"], ["--world", "--video"]),
    (["animate", "--video", str(SAMPLE_MESH), "--lift", "--world", "--mesh", str(SAMPLE_MESH),
      "--out", "o.npz"], ["--lift, --world", "give one"]),
    (["animate", "--sample", "--focal", "900", "--out", "o.npz"], ["--focal", "--video only"]),
    (["animate", "--video", str(SAMPLE_MESH), "--lift", "--focal", "-3", "--mesh",
      str(SAMPLE_MESH), "--out", "o.npz"], ["--focal should be a positive number", "-3"]),
    (["animate", "--video", str(SAMPLE_MESH), "--lift", "--checkpoint",
      str(SAMPLE_MESH.parent / "smf_small_2d.pt"), "--mesh", str(SAMPLE_MESH), "--out",
      "o.npz"], ["--lift: feeds a 3D checkpoint", "reads 2D"]),
    (["animate", "--video", str(SAMPLE_MESH), "--world", "--checkpoint",
      str(SAMPLE_MESH.parent / "smf_small_2d.pt"), "--mesh", str(SAMPLE_MESH), "--out",
      "o.npz"], ["--world: feeds a 3D checkpoint", "reads 2D"]),
])
def test_missing_or_conflicting_arguments(argv, expected, capsys):
    code, lines = _run(argv, capsys)
    assert code == 2 and len(lines) == 1
    assert all(t in lines[0] for t in expected), lines[0]


def test_evaluate_names_the_dataset_it_needs(tmp_path, monkeypatch, capsys):
    monkeypatch.setenv("SMF_DATA_DIR", str(tmp_path / "nothing"))
    code, lines = _run(["evaluate", "--checkpoint", str(SAMPLE_MESH.parent / "smf_small.pt")],
                       capsys)
    assert code == 2 and len(lines) == 1, lines
    assert "'small' dataset is not built" in lines[0]
    assert "python -m data_tools build --preset small" in lines[0] and "--preset tiny" in lines[0]


def test_evaluate_bad_checkpoint_is_one_line(tmp_path, capsys):
    code, lines = _run(["evaluate", "--checkpoint", str(tmp_path / "none.pt")], capsys)
    assert code == 2 and len(lines) == 1 and "--checkpoint" in lines[0]


def test_animate_help_names_only_real_flags(capsys):
    with pytest.raises(SystemExit):
        main(["animate", "--help"])
    text = capsys.readouterr().out
    import re

    from smf_lite.__main__ import build_parser

    parser = build_parser()
    animate = parser._subparsers._group_actions[0].choices["animate"]
    real = {s for a in animate._actions for s in a.option_strings}
    mentioned = set(re.findall(r"(?<![\w-])--[a-z][a-z-]*", text))
    assert mentioned <= real, mentioned - real
    assert "--list-keypoints" in real


def test_preview_problems_name_the_flag_and_leave_nothing(tmp_path, capsys):
    out = tmp_path / "o.npz"
    base = ["animate", "--mesh", str(SAMPLE_MESH), "--keypoints", str(SAMPLE_KEYPOINTS),
            "--out", str(out)]
    for extra, expected in ((["--preview", str(tmp_path / "p.jpg")], ["--preview", ".png"]),
                            (["--preview", str(_write(tmp_path / "f", "x")) + "/p.png"],
                             ["--preview", "is a file, not a folder"])):
        code, lines = _run(base + extra, capsys)
        assert code == 2 and len(lines) == 1, lines
        assert all(t in lines[0] for t in expected), lines[0]
        assert not out.exists()


def test_a_file_that_is_no_video_is_named_in_one_whole_line(tmp_path, capsys):
    pytest.importorskip("imageio_ffmpeg")
    video = _write(tmp_path / "v.mp4", "this is text, not a video")
    code, lines = _run(["animate", "--mesh", str(SAMPLE_MESH), "--video", str(video), "--out",
                        str(tmp_path / "o.npz"), "--no-preview"], capsys)
    assert code == 2 and len(lines) == 1, lines
    assert "--video" in lines[0] and "not a video imageio can read" in lines[0]
    inner = lines[0][lines[0].index("read (") + 6:-1]               # the library's words
    assert lines[0].endswith(")") and (inner.endswith("...") or "." not in inner[-3:])
    assert not inner.endswith(" ") and inner.split()[-1].isprintable(), lines[0]


# ---------------------------------------------------------------- doubtful inputs: warned
SHORT = WALK[:12]


def _animate(tmp_path, capsys, *args, keypoints=None):
    """Run animate on 12 frames; (vertices in the file's units, warning lines)."""
    kp = _npy(tmp_path / "walk12.npy", SHORT if keypoints is None else keypoints)
    out = tmp_path / "o.npz"
    argv = ["animate", "--keypoints", str(kp), "--out", str(out), "--no-preview", *args]
    if "--mesh" not in args:
        argv += ["--mesh", str(SAMPLE_MESH)]
    assert main(argv) == 0
    err = capsys.readouterr().err
    return np.load(out)["vertices"], [x for x in err.splitlines() if x.startswith("warning:")]


def _walk_on(d, mesh):
    """The 12-frame walk animated on ``mesh`` by the default command, in folder ``d``."""
    out = d / "o.npz"
    kp = _npy(d / "walk12.npy", SHORT)
    assert main(["animate", "--mesh", str(mesh), "--keypoints", str(kp), "--out",
                 str(out), "--no-preview"]) == 0
    return np.load(out)["vertices"]


@pytest.fixture(scope="module")
def sample_result(tmp_path_factory):
    return _walk_on(tmp_path_factory.mktemp("sample"), SAMPLE_MESH)


@pytest.fixture(scope="module")
def copy_result(tmp_path_factory):
    """The sample walk on a copy of the sample body: a mesh that is not the sample's file
    gets the rig's rest keypoints placed from the sample's (as the converted copies of the
    tests below do), which differ from the sample's own annotation by millimetres."""
    d = tmp_path_factory.mktemp("copy")
    shutil.copy(SAMPLE_MESH, d / "sample_copy.obj")
    return _walk_on(d, d / "sample_copy.obj")


def _sample_mesh():
    import trimesh

    return trimesh.load(SAMPLE_MESH, process=False, maintain_order=True)


def test_mesh_units_do_not_touch_metre_keypoints(tmp_path, capsys, copy_result):
    """--units cm is the mesh's: a centimetre mesh with a metre walk moves like the sample."""
    mesh = _sample_mesh()
    mesh.vertices *= 100.0
    mesh.export(tmp_path / "cm.obj")
    X, warnings = _animate(tmp_path, capsys, "--mesh", str(tmp_path / "cm.obj"), "--units", "cm")
    np.testing.assert_allclose(X / 100.0, copy_result, atol=2e-4)
    assert warnings == []


def test_mesh_up_axis_does_not_turn_z_up_keypoints(tmp_path, capsys, copy_result):
    from smf_lite.io.meshes import up_rotation

    mesh = _sample_mesh()
    mesh.vertices = mesh.vertices @ up_rotation("y")          # the file: y up
    mesh.export(tmp_path / "yup.obj")
    X, warnings = _animate(tmp_path, capsys, "--mesh", str(tmp_path / "yup.obj"), "--up", "y")
    np.testing.assert_allclose(X @ up_rotation("y").T, copy_result, atol=2e-4)
    assert warnings == []


def test_an_inch_mesh_is_told_from_centimetres_by_the_skeleton(tmp_path, capsys, copy_result):
    mesh = _sample_mesh()
    mesh.vertices /= 0.0254
    mesh.export(tmp_path / "inch.obj")
    X, warnings = _animate(tmp_path, capsys, "--mesh", str(tmp_path / "inch.obj"))
    np.testing.assert_allclose(X * 0.0254, copy_result, atol=2e-4)
    assert len(warnings) == 2, warnings                      # the guess, then its revision
    assert "taken as cm (0.53 m)" in warnings[0] and "--units in if inches" in warnings[0]
    assert "taken as in (1.34 m)" in warnings[1]
    assert "keypoints' 1.32 m skeleton" in warnings[1]


def test_given_values_the_shape_contradicts_are_warned(tmp_path, capsys):
    mesh = _sample_mesh()
    mesh.vertices *= 100.0
    mesh.export(tmp_path / "cm.obj")
    _, warnings = _animate(tmp_path, capsys, "--mesh", str(tmp_path / "cm.obj"),
                           "--units", "cm", "--keypoint-up", "y")
    assert any("--keypoint-up y as given" in w and "along z" in w for w in warnings), warnings
    with pytest.raises(SystemExit):
        main(["animate", "--mesh", str(SAMPLE_MESH), "--keypoints", str(SAMPLE_KEYPOINTS),
              "--up", "y", "--no-preview", "--out", str(tmp_path / "o.npz")])
    err = capsys.readouterr().err.splitlines()
    assert any(x.startswith("warning:") and "--up y as given" in x for x in err), err
    assert "keypoints' skeleton" in err[-1] and "error" in err[-1], err


def test_two_bodies_in_one_file_are_warned(tmp_path, capsys):
    import trimesh

    mesh = _sample_mesh()
    other = mesh.copy()
    other.vertices += [0.9, 0.0, 0.0]
    trimesh.util.concatenate([mesh, other]).export(tmp_path / "two.obj")
    _, warnings = _animate(tmp_path, capsys, "--mesh", str(tmp_path / "two.obj"))
    assert any("2 large separate parts (1229 vertices, 1.34 m tall, 100% of the largest's "
               "area; 1229 vertices" in w and "one character per file" in w
               for w in warnings), warnings


def test_a_large_prop_is_warned_and_binds_when_asked(tmp_path, capsys):
    import trimesh

    staff = trimesh.creation.box(extents=[0.1, 0.1, 1.2])
    staff.apply_translation([0.5, 0.0, 0.0])
    body_and_staff = trimesh.util.concatenate([_sample_mesh(), staff.subdivide().subdivide()])
    body_and_staff.export(tmp_path / "staff.glb")
    _, warnings = _animate(tmp_path, capsys, "--mesh", str(tmp_path / "staff.glb"))
    assert any("2 large separate parts" in w and "--accessory-area" in w for w in warnings)
    X, warnings = _animate(tmp_path, capsys, "--mesh", str(tmp_path / "staff.glb"),
                           "--accessory-area", "0.6")
    assert not any("separate parts" in w for w in warnings), warnings
    n = len(_sample_mesh().vertices)
    length = np.linalg.norm(X[:, n] - X[:, -1], axis=-1)             # a rigid staff
    np.testing.assert_allclose(length, length[0], rtol=1e-4)


def test_an_unknown_annotation_name_and_a_jumping_bone_are_warned(tmp_path, capsys):
    ann = json.loads(SAMPLE_ANNOTATION.read_text())
    ann["keypoints"]["tail_tip"] = {"faces": [0]}
    path = _write(tmp_path / "a.json", json.dumps(ann))
    _, warnings = _animate(tmp_path, capsys, "--annotation", str(path))
    assert any("['tail_tip'] are not among the model's 23" in w for w in warnings), warnings
    jumpy = SHORT.copy()
    jumpy[5, 8] += [0.0, 0.0, 0.3]                                  # hand.L, frame 5
    _, warnings = _animate(tmp_path, capsys, keypoints=jumpy)
    assert any("bone wrist.L-hand.L" in w and "at frame 5" in w for w in warnings), warnings


def test_mp4_without_ffmpeg_is_refused_before_the_animation(tmp_path, capsys, monkeypatch):
    import sys

    monkeypatch.setitem(sys.modules, "imageio_ffmpeg", None)       # the extra not installed
    code, lines = _run(["animate", "--sample", "--out", str(tmp_path / "o.mp4")], capsys)
    assert code == 2 and len(lines) == 1, lines
    assert "--out" in lines[0] and "smf_lite[export]" in lines[0]
    assert not list(tmp_path.iterdir())


def test_video_refuses_the_keypoint_file_flags(tmp_path, capsys):
    for extra in (["--keypoint-units", "cm"], ["--keypoint-up", "y"]):
        code, lines = _run(["animate", "--mesh", str(SAMPLE_MESH), "--video", str(SAMPLE_MESH),
                            "--out", str(tmp_path / "o.npz"), *extra], capsys)
        assert code == 2 and len(lines) == 1, lines
        assert extra[0] in lines[0] and "not to --video" in lines[0], lines[0]


def test_a_preview_that_fails_late_takes_the_output_with_it(tmp_path, capsys):
    """The preview's folder is where --out writes its file: the preview fails after the
    output was written; the error names --preview and the output is removed."""
    out = tmp_path / "o.npz"
    kp = _npy(tmp_path / "walk12.npy", SHORT)
    code, lines = _run(["animate", "--mesh", str(SAMPLE_MESH), "--keypoints", str(kp),
                        "--out", str(out), "--preview", str(out / "p.png")], capsys)
    assert code == 2 and len(lines) == 1, lines
    assert "--preview" in lines[0] and "could not write it" in lines[0], lines[0]
    assert not out.exists() and sorted(p.name for p in tmp_path.iterdir()) == ["walk12.npy"]


def test_keypoints_in_inches_are_settled_by_the_character(tmp_path, capsys, sample_result):
    inch = SHORT / 0.0254                                  # 52 units tall: read as cm
    X, warnings = _animate(tmp_path, capsys, keypoints=inch)
    np.testing.assert_allclose(X, sample_result, atol=2e-4)
    assert any("taken as in" in w and "--keypoint-units" in w for w in warnings), warnings
    X, warnings = _animate(tmp_path, capsys, "--keypoint-units", "in", keypoints=inch)
    np.testing.assert_allclose(X, sample_result, atol=2e-4)
    assert warnings == []


def test_coarse_to_fine_with_a_hat_and_a_repaired_mesh(tmp_path, capsys):
    """A large mesh with merged duplicate vertices (an STL-like soup) and a bound hat:
    every file vertex is animated, the hat rigidly, the body coarse-to-fine."""
    import trimesh

    body = _sample_mesh().subdivide()                            # 9,816 faces
    top = body.vertices[np.argmax(body.vertices[:, 2])]
    hat = trimesh.creation.cylinder(radius=0.07, height=0.05, sections=24)
    hat.apply_translation(top + [0.0, 0.0, 0.035])
    both = trimesh.util.concatenate([body, hat])
    soup = trimesh.Trimesh(both.vertices[both.faces.ravel()],
                           np.arange(3 * len(both.faces)).reshape(-1, 3), process=False)
    soup.export(tmp_path / "soup.ply")
    out = tmp_path / "o.npz"
    kp = _npy(tmp_path / "walk12.npy", SHORT)
    assert main(["animate", "--mesh", str(tmp_path / "soup.ply"), "--keypoints", str(kp),
                 "--out", str(out), "--no-preview"]) == 0
    captured = capsys.readouterr()
    assert "coarse-to-fine: f_D on 2500 of 9816 faces" in captured.out, captured.out
    assert "bound 1 small component" in captured.err and "merged" in captured.err
    X = np.load(out)["vertices"]
    assert X.shape == (12, len(soup.vertices), 3)
    corners = X[:, soup.faces]                                  # merged copies move together
    hat_rows = np.arange(3 * len(body.faces), 3 * len(both.faces))
    span = np.linalg.norm(X[:, hat_rows[0]] - X[:, hat_rows[-1]], axis=-1)
    np.testing.assert_allclose(span, span[0], rtol=1e-4)        # the hat stays rigid
    assert np.isfinite(corners).all()


def test_a_large_mesh_that_cannot_be_decimated_is_warned(tmp_path, capsys):
    """One fin face on an edge of the body (three faces at that edge): decimation refuses
    the component, f_D then runs on each of its faces, and a warning says why."""
    import trimesh

    body = _sample_mesh().subdivide()
    a, b = body.faces[0, :2]
    fin = np.vstack([body.vertices, body.vertices[[a, b]].mean(0) + [0.0, 0.0, 0.01]])
    faces = np.vstack([body.faces, [[a, b, len(body.vertices)]]])
    trimesh.Trimesh(fin, faces, process=False).export(tmp_path / "fin.obj")
    _, warnings = _animate(tmp_path, capsys, "--mesh", str(tmp_path / "fin.obj"))
    assert any("9817 faces in parts with non-manifold edges could not be decimated" in w
               for w in warnings), warnings


def test_the_video_camera_convention():
    """Every --video road assumes one camera when the video says nothing of it: level at the
    origin looking along +y, the dataset camera's lens scaled to the frame width unless
    --focal gives it, the principal point at the frame's centre."""
    import argparse

    from smf_lite.cli.animate import LIFT_FOCAL, _video_camera

    frames = np.zeros((2, 480, 640, 3), dtype=np.uint8)
    cam = _video_camera(argparse.Namespace(focal=None), frames)
    assert (cam.width, cam.height) == (640, 480)
    assert cam.focal == pytest.approx(LIFT_FOCAL * 640) and LIFT_FOCAL == 800.0 / 512.0
    R = cam.rotation()  # world to camera: x right, y down, z forward
    np.testing.assert_allclose(R @ [0.0, 1.0, 0.0], [0.0, 0.0, 1.0], atol=1e-12)  # +y ahead
    np.testing.assert_allclose(R @ [0.0, 0.0, 1.0], [0.0, -1.0, 0.0], atol=1e-12)  # z up
    np.testing.assert_allclose(cam.position, 0.0)
    assert _video_camera(argparse.Namespace(focal=900.0), frames).focal == 900.0


def test_shaking_keypoints_get_a_smooth_hint(tmp_path, capsys):
    """3D keypoints with 2 cm of frame-to-frame noise get one line naming the file and
    --smooth auto; the clean walk gets none, and neither does a run that smooths."""
    rng = np.random.default_rng(0)
    noisy = (WALK[:30] + rng.normal(0.0, 0.02, WALK[:30].shape)).astype(np.float32)
    _, warnings = _animate(tmp_path, capsys, keypoints=noisy)
    hints = [w for w in warnings if "--smooth auto" in w]
    assert len(hints) == 1 and "walk12.npy" in hints[0] and "cm from frame to frame" in hints[0]
    _, warnings = _animate(tmp_path, capsys, keypoints=WALK[:30])
    assert not [w for w in warnings if "--smooth" in w], warnings
    _, warnings = _animate(tmp_path, capsys, "--smooth", "auto", keypoints=noisy)
    assert not [w for w in warnings if "--smooth auto takes" in w], warnings
