"""A video of a posed body seen through a dataset camera: the test input of the video path.

Every sequence of a dataset stores its camera (`data_tools.keypoints.Camera`) and the
keypoints projected through it (``keypoints_2d``). `render_through_camera` draws the
full-resolution body through the same pinhole camera with pyvista (the vertical field of
view 2 atan(height / 2 focal), no lens distortion), so a pose estimator run on the frames
can be scored against those projected keypoints, and a 2D model's animation against the
sequence's vertices. `sequence_video` does it for one sequence of a dataset.
"""
from __future__ import annotations

import os

import numpy as np


def render_through_camera(vertices, faces, camera, *, color=(0.85, 0.7, 0.6),
                          background=(0.35, 0.4, 0.45)) -> np.ndarray:
    """(T, n, 3) vertices -> (T, height, width, 3) uint8 frames seen through ``camera``."""
    os.environ.setdefault("VTK_DEFAULT_OPENGL_WINDOW", "vtkEGLRenderWindow")  # headless
    import pyvista as pv

    X = np.asarray(vertices, dtype=np.float64)
    F = np.asarray(faces, dtype=np.int64)
    if X.ndim != 3 or X.shape[-1] != 3:
        raise ValueError(f"vertices should have shape (T, n, 3), got {X.shape}")
    mesh = pv.PolyData(X[0].copy(), np.hstack([np.full((len(F), 1), 3), F]).ravel())
    plotter = pv.Plotter(off_screen=True, window_size=[int(camera.width), int(camera.height)])
    try:
        plotter.add_mesh(mesh, color=color, smooth_shading=False)  # updated in place below
        plotter.set_background(background)
        plotter.camera_position = [camera.position, camera.target, camera.up]
        plotter.camera.view_angle = float(np.degrees(2 * np.arctan(0.5 * camera.height
                                                                   / camera.focal)))
        frames = []
        for Xk in X:
            mesh.points = Xk
            plotter.reset_camera_clipping_range()
            plotter.render()
            frames.append(plotter.screenshot(return_img=True)[..., :3])
    finally:
        plotter.close()
    return np.stack(frames).astype(np.uint8)


def sequence_video(seq, model=None) -> np.ndarray:
    """The frames of one dataset sequence seen through its own camera, the body posed at
    full resolution (skinned, without soft tissue: the keypoints follow the skeleton), all
    frames at once: meant for short clips (a 4,000-frame blend would not fit in memory)."""
    import dataclasses

    from data_tools.bodies import anny_model, full_faces, get_body
    from data_tools.motions import get_motion
    from data_tools.posing import pose_body

    model = anny_model() if model is None else model
    if seq.source == "blend":
        raise ValueError(f"sequence {seq.id}: blends are not rendered (pick a single motion)")
    motion = get_motion(seq.motion, seed=seq.seed, n_frames=seq.n_frames, fps=seq.fps,
                        model=model)
    motion = dataclasses.replace(motion, rotations=np.array(motion.rotations),
                                 root_translation=np.array(motion.root_translation))
    X = pose_body(model, get_body(seq.body).full_phenotype(), motion)
    return render_through_camera(X, full_faces(model), seq.camera)
