"""Render posed Anny frames as a PNG grid with pyvista, offscreen.

Regenerate the README figure (3 rows of (clip, body), 5 frames each)::

    python -m data_tools.render_grid --out docs/frames_grid.png

Each panel looks at the body from its front-left (Anny faces -y) with z up and a floor
square under it; ``side_colors=True`` tints the body's left half (rest x > 0) red and the
right half blue, which makes a mirrored retarget obvious.
"""

from __future__ import annotations

import argparse
import os
from pathlib import Path

import numpy as np

VIEWS = {"front-right": (-2.2, -3.8, 0.9), "front": (0.0, -4.4, 0.6), "left": (4.4, 0.0, 0.6)}
LEFT_COLOR, RIGHT_COLOR, PLAIN_COLOR = "#d9826f", "#7f9fd1", "#d8c7b5"


def render_frame_grid(
    rows: list,
    faces: np.ndarray,
    out: str | Path,
    n_columns: int = 5,
    panel_size: tuple = (260, 360),
    side_colors: bool = False,
    rest_vertices: np.ndarray | None = None,
    view: str = "front-right",
) -> Path:
    """Render ``n_columns`` evenly spaced frames of each row into one PNG.

    Parameters
    ----------
    rows : list of (str, (T, n, 3) array)
        A label and a vertex sequence (metres, Anny frame: z up, facing -y) per row.
    faces : (m, 3) int array
        Triangles shared by every row.
    out : path
        PNG written atomically (temp file + rename).
    n_columns : int
    panel_size : (int, int)
        Width and height of one panel in pixels.
    side_colors : bool
        Tint the body's left half red and right half blue (needs ``rest_vertices``).
    rest_vertices : (n, 3) array, optional
        Rest mesh deciding which side a vertex is on.
    view : str
        Camera direction from the body: ``"front-right"``, ``"front"`` or ``"left"``
        (the body's own front and left; it faces -y).

    Returns
    -------
    Path of the PNG.
    """
    os.environ.setdefault("VTK_DEFAULT_OPENGL_WINDOW", "vtkEGLRenderWindow")
    import pyvista as pv

    if not rows:
        raise ValueError("rows must be a non-empty list of (label, vertices)")
    faces = np.asarray(faces, dtype=np.int64)
    if faces.ndim != 2 or faces.shape[1] != 3:
        raise ValueError(f"faces must have shape (m, 3); got {faces.shape}")
    if view not in VIEWS:
        raise ValueError(f"view must be one of {tuple(VIEWS)}; got {view!r}")
    if side_colors and rest_vertices is None:
        raise ValueError("side_colors=True needs rest_vertices (n, 3)")
    cells = np.hstack([np.full((len(faces), 1), 3), faces]).ravel()
    n_rows = len(rows)
    plotter = pv.Plotter(
        off_screen=True,
        shape=(n_rows, n_columns),
        window_size=(panel_size[0] * n_columns, panel_size[1] * n_rows),
        border=False,
    )
    plotter.set_background("white")
    for r, (label, vertices) in enumerate(rows):
        vertices = np.asarray(vertices)
        if vertices.ndim != 3 or vertices.shape[2] != 3:
            raise ValueError(f"rows[{r}] vertices must have shape (T, n, 3); got {vertices.shape}")
        T = vertices.shape[0]
        floor_z = vertices[:, :, 2].min()
        reach = max(1.8, float(np.max(np.ptp(vertices, axis=1))))  # metres
        for c, t in enumerate(np.linspace(0, T - 1, n_columns).round().astype(int)):
            plotter.subplot(r, c)
            mesh = pv.PolyData(vertices[t].astype(np.float64), cells)
            if side_colors:
                left = (np.asarray(rest_vertices)[:, 0] > 0).astype(float)
                plotter.add_mesh(
                    mesh, scalars=left, cmap=[RIGHT_COLOR, LEFT_COLOR], show_scalar_bar=False,
                    smooth_shading=True,
                )  # fmt: skip
            else:
                plotter.add_mesh(mesh, color=PLAIN_COLOR, smooth_shading=True)
            lo, hi = vertices[t].min(0), vertices[t].max(0)
            centre = (lo + hi) / 2
            floor = pv.Plane(
                center=(centre[0], centre[1], floor_z), direction=(0, 0, 1), i_size=1.6, j_size=1.6
            )
            plotter.add_mesh(floor, color="#bbbbbb", opacity=0.6)
            # Same zoom along a row: the camera backs off with the row's largest extent.
            focus = (centre[0], centre[1], max(centre[2], floor_z + 0.5 * reach))
            offset = np.asarray(VIEWS[view]) * reach / 1.8
            plotter.camera.focal_point = focus
            plotter.camera.position = tuple(f + o for f, o in zip(focus, offset))
            plotter.camera.up = (0, 0, 1)
            plotter.camera.view_angle = 36
            plotter.add_text(f"{label}  t={t}", font_size=7, position="upper_left", color="black")
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_name(f".{out.stem}.{os.getpid()}.tmp.png")
    plotter.screenshot(str(tmp))
    plotter.close()
    os.replace(tmp, out)
    return out


def readme_grid(out: str | Path, model=None) -> Path:
    """The README figure: walk, cartwheel and dance_a on three different Anny bodies."""
    from data_tools.motions import get_motion
    from data_tools.posing import pose_body, rest_body

    if model is None:
        import anny

        model = anny.Anny()
    bodies = [
        ("walk, default body", "mocap_walk", {}),
        ("cartwheel, tall man", "mocap_cartwheel", {"gender": 0.0, "muscle": 0.9, "height": 0.9}),
        ("dance_a, girl", "mocap_dance_a", {"age": 0.33, "gender": 1.0}),
    ]  # fmt: skip
    rows = []
    for label, motion_name, phenotype in bodies:
        motion = get_motion(motion_name, model=model)
        rows.append((label, pose_body(model, phenotype, motion)))
    _, faces = rest_body(model)
    return render_frame_grid(rows, faces, out)


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", default="docs/frames_grid.png", help="PNG to write")
    args = parser.parse_args(argv)
    print(readme_grid(args.out))


if __name__ == "__main__":
    main()
