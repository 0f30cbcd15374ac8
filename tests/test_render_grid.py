"""The offscreen frame-grid renderer draws bodies (not a blank image) and checks inputs."""

import numpy as np
import pytest

from data_tools.motions import get_motion
from data_tools.posing import pose_body, rest_body
from data_tools.render_grid import render_frame_grid


def test_render_frame_grid_draws_the_body(model, tmp_path):
    import pyvista as pv

    motion = get_motion("proc_jumping_jacks", seed=0, n_frames=8, model=model)
    rest, faces = rest_body(model, {})
    V = pose_body(model, {}, motion)
    out = render_frame_grid(
        [("jacks", V)], faces, tmp_path / "g.png", n_columns=2, panel_size=(160, 220),
        side_colors=True, rest_vertices=rest,
    )  # fmt: skip
    image = pv.read(str(out))
    rgb = np.asarray(image.point_data[image.array_names[0]])[:, :3]
    assert image.dimensions[:2] == (320, 220)
    # The body's red left and blue right halves are both there.
    red = (rgb[:, 0] > 180) & (rgb[:, 2] < 140)
    blue = (rgb[:, 2] > 170) & (rgb[:, 0] < 150)
    assert red.sum() > 100 and blue.sum() > 100, (red.sum(), blue.sum())
    assert not list(tmp_path.glob(".*tmp*"))  # the temp file was renamed away


def test_render_frame_grid_rejects_bad_input(tmp_path):
    with pytest.raises(ValueError, match="rows must be a non-empty list"):
        render_frame_grid([], np.zeros((1, 3), int), tmp_path / "x.png")
    with pytest.raises(ValueError, match=r"faces must have shape \(m, 3\)"):
        render_frame_grid([("a", np.zeros((1, 3, 3)))], np.zeros((1, 4), int), tmp_path / "x.png")
    with pytest.raises(ValueError, match="view must be one of"):
        render_frame_grid([("a", np.zeros((1, 3, 3)))], [[0, 1, 2]], tmp_path / "x.png", view="top")
