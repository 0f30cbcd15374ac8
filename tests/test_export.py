"""smf_lite.io.export: GLB morph-target animation read back frame-exact, GIF and MP4 frame
counts, the preview strip, and the CLI's --out by suffix."""
import imageio.v2 as iio2
import imageio.v3 as iio
import numpy as np
import pytest
import trimesh
from PIL import Image

from smf_lite.__main__ import main
from smf_lite.io.export import (
    export_animation,
    read_glb,
    render_frames,
    write_gif,
    write_glb,
    write_mp4,
    write_preview,
)


@pytest.fixture(scope="module")
def animation():
    """A box that turns and walks: (T, n, 3) vertices, faces."""
    box = trimesh.creation.box(extents=(0.4, 0.3, 1.6))
    V, F = np.asarray(box.vertices), np.asarray(box.faces)
    T = 12
    X = []
    for t in range(T):
        a = 0.2 * t
        R = np.array([[np.cos(a), -np.sin(a), 0], [np.sin(a), np.cos(a), 0], [0, 0, 1]])
        X.append(V @ R.T + [0.05 * t, 0.0, 0.8])
    return np.asarray(X), F


def test_glb_plays_back_frame_exact(animation, tmp_path):
    X, F = animation
    path = write_glb(tmp_path / "a.glb", X, F, fps=24.0, rest=X[3])
    Y, F2, fps = read_glb(path)
    assert Y.shape == X.shape and fps == pytest.approx(24.0, rel=1e-5)
    np.testing.assert_array_equal(F2, F)
    np.testing.assert_allclose(Y, X, atol=1e-6)                 # float32 storage
    # the file is a standard glTF scene that trimesh also opens (the rest mesh, y up)
    scene = trimesh.load(path)
    geom = next(iter(scene.geometry.values()))
    np.testing.assert_allclose(np.asarray(geom.vertices)[:, 1], X[3][:, 2], atol=1e-6)


def test_gif_and_mp4_have_every_frame(animation, tmp_path):
    X, F = animation
    frames = render_frames(X, F, window_size=(128, 160))
    assert frames.shape == (len(X), 160, 128, 3)
    # consecutive frames differ (a GIF writer merges identical ones, losing frames)
    assert all((frames[i] != frames[i + 1]).any() for i in range(len(X) - 1))
    gif = write_gif(tmp_path / "a.gif", frames, fps=10)
    assert Image.open(gif).n_frames == len(X)
    assert iio.imread(gif).shape[0] == len(X)
    mp4 = write_mp4(tmp_path / "a.mp4", frames, fps=10)
    reader = iio2.get_reader(str(mp4))
    try:
        assert reader.count_frames() == len(X)
        assert reader.get_meta_data()["fps"] == pytest.approx(10.0)
    finally:
        reader.close()


def test_preview_strip_is_an_image(animation, tmp_path):
    X, F = animation
    png = write_preview(tmp_path / "p.png", X, F, n_frames=3, title="box")
    img = iio.imread(png)
    assert img.ndim == 3 and img.shape[1] > img.shape[0]       # a strip, wider than tall
    assert img.std() > 5                                        # something is drawn


def test_export_animation_picks_the_format_by_suffix(animation, tmp_path):
    X, F = animation
    export_animation(tmp_path / "a.npz", X, F, fps=5, rest=X[0])
    z = np.load(tmp_path / "a.npz")
    np.testing.assert_allclose(z["vertices"], X, atol=1e-6)
    assert float(z["fps"]) == 5.0
    with pytest.raises(ValueError, match=r"--out .*a\.fbx: unknown output type '\.fbx'"):
        export_animation(tmp_path / "a.fbx", X, F)
    with pytest.raises(ValueError, match=r"vertices should have shape \(T, n, 3\)"):
        export_animation(tmp_path / "b.glb", X[0], F)
    with pytest.raises(ValueError, match="faces index vertices"):
        export_animation(tmp_path / "b.glb", X, F + 100)
    with pytest.raises(ValueError, match="fps should be a positive number"):
        write_glb(tmp_path / "b.glb", X, F, fps=0)


@pytest.mark.parametrize("suffix", [".glb", ".mp4", ".gif"])
def test_cli_writes_each_format_and_a_preview(tmp_path, suffix, capsys):
    out = tmp_path / f"walk{suffix}"
    assert main(["animate", "--sample", "--out", str(out), "--fps", "30"]) == 0
    assert out.stat().st_size > 1000
    assert (tmp_path / "walk_preview.png").stat().st_size > 1000
    if suffix == ".glb":
        X, _, fps = read_glb(out)
        assert X.shape == (90, 1229, 3) and fps == pytest.approx(30.0, rel=1e-5)
    elif suffix == ".gif":
        assert Image.open(out).n_frames == 90
    else:
        reader = iio2.get_reader(str(out))
        assert reader.count_frames() == 90
        reader.close()
