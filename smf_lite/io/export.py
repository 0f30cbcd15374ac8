"""Writing an animation to files people can open: GIF, MP4 and glTF binary (GLB).

* :func:`render_frames` renders (T, n, 3) vertices off screen with pyvista, one fixed
  camera that frames every frame, one plotter for the whole sequence.
* :func:`write_gif` and :func:`write_mp4` encode those images with imageio (Pillow for GIF,
  the ffmpeg binary shipped in the ``imageio-ffmpeg`` wheel for MP4, H.264, yuv420p so
  browsers and phones play it; that wheel is the ``export`` extra, about 170 MB).
* :func:`write_glb` stores the rest mesh and one **morph target** per frame (the frame's
  offsets from the rest mesh) with an animation of the morph weights: at time t_k = k / fps
  target k has weight 1 and all others 0, interpolated linearly in between, so a viewer
  (Blender, three.js, the Khronos sample viewer) plays the exact frames at their times.
  glTF is y up in metres: SMF's z-up vertices are turned (x, y, z) -> (x, z, -y).
  :func:`read_glb` reads such a file back (the frames at the key times, the faces, fps).
* :func:`export_animation` picks the writer from the file suffix.

All writes are atomic (:mod:`smf_lite.io`).
"""
from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from smf_lite.io import atomic_path, atomic_write

__all__ = ["EXPORT_SUFFIXES", "export_animation", "read_glb", "render_frames", "write_gif",
           "write_glb", "write_mp4", "write_preview"]

EXPORT_SUFFIXES = (".npz", ".glb", ".mp4", ".gif")
"""Output types of :func:`export_animation` (and ``animate --out``)."""

Z_UP_TO_GLTF = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, -1.0, 0.0]])
"""(x, y, z) z-up -> (x, z, -y) y-up, the glTF convention (a proper rotation)."""


def _check_frames(X, F):
    X = np.asarray(X, dtype=np.float64)
    F = np.asarray(F, dtype=np.int64)
    if X.ndim != 3 or X.shape[2] != 3 or X.shape[0] < 1:
        raise ValueError(f"vertices should have shape (T, n, 3) with T >= 1, got {X.shape}")
    if F.ndim != 2 or F.shape[1] != 3 or len(F) == 0:
        raise ValueError(f"faces should have shape (m, 3), got {F.shape}")
    if F.min() < 0 or F.max() >= X.shape[1]:
        raise ValueError(f"faces index vertices 0..{X.shape[1] - 1}, got range "
                         f"[{F.min()}, {F.max()}]")
    if not np.isfinite(X).all():
        raise ValueError("vertices contain NaN or inf")
    return X, F


def _check_fps(fps):
    if not (isinstance(fps, (int, float)) and np.isfinite(fps) and fps > 0):
        raise ValueError(f"fps should be a positive number, got {fps!r}")
    return float(fps)


def render_frames(X, F, *, window_size=(384, 384), direction=(0.3, -1.0, 0.15),
                  color: str = "lightsteelblue", margin: float = 0.9) -> np.ndarray:
    """Render every frame of an animation with one fixed camera.

    Parameters
    ----------
    X : (T, n, 3) array, vertices in metres, z up
    F : (m, 3) int array
    window_size : (width, height) in pixels (multiples of 16 keep ffmpeg from resizing)
    direction : 3 floats, from the centre towards the camera
    color : str, the mesh colour
    margin : float, see :func:`smf_lite.viz.default_camera`

    Returns
    -------
    frames : (T, height, width, 3) uint8 array
    """
    os.environ.setdefault("VTK_DEFAULT_OPENGL_WINDOW", "vtkEGLRenderWindow")  # headless
    import pyvista as pv

    from smf_lite.viz import default_camera, to_polydata

    X, F = _check_frames(X, F)
    mesh = to_polydata(X[0], F)
    plotter = pv.Plotter(off_screen=True, window_size=list(window_size))
    try:
        plotter.add_mesh(mesh, color=color, smooth_shading=False)
        lo, hi = X.reshape(-1, 3).min(0), X.reshape(-1, 3).max(0)   # all frames
        pad = 0.25 * float(np.linalg.norm(hi - lo))
        floor = pv.Plane(center=(0.5 * (lo[0] + hi[0]), 0.5 * (lo[1] + hi[1]), lo[2]),
                         direction=(0, 0, 1), i_size=hi[0] - lo[0] + pad,
                         j_size=hi[1] - lo[1] + pad)
        plotter.add_mesh(floor, color="#e4e4e4", lighting=False)
        plotter.camera_position = default_camera(X, direction=direction, margin=margin)
        images = []
        for Xk in X:
            mesh.points = Xk
            plotter.reset_camera_clipping_range()  # the mesh moves: keep it inside the range
            plotter.render()
            images.append(plotter.screenshot(return_img=True))
    finally:
        plotter.close()
    return np.stack(images)


def write_gif(path, frames, fps: float = 30.0) -> Path:
    """Encode (T, h, w, 3) uint8 images as a looping GIF (Pillow through imageio)."""
    import imageio.v3 as iio

    fps = _check_fps(fps)
    frames = np.asarray(frames, dtype=np.uint8)
    return atomic_write(path, lambda fh: iio.imwrite(fh, frames, extension=".gif",
                                                     duration=1000.0 / fps, loop=0))


def write_mp4(path, frames, fps: float = 30.0) -> Path:
    """Encode (T, h, w, 3) uint8 images as H.264 MP4 (ffmpeg from ``imageio-ffmpeg``)."""
    import imageio.v2 as iio2

    try:
        import imageio_ffmpeg  # noqa: F401  (the ffmpeg binary)
    except ImportError:
        raise ValueError(f"--out {path}: MP4 needs the ffmpeg binary of the `export` extra "
                         "(pip install 'smf_lite[export]'), or write a .gif") from None
    fps = _check_fps(fps)
    frames = np.asarray(frames, dtype=np.uint8)
    with atomic_path(path) as tmp:
        writer = iio2.get_writer(str(tmp), format="FFMPEG", fps=fps, codec="libx264",
                                 pixelformat="yuv420p", macro_block_size=16,
                                 ffmpeg_log_level="error")
        try:
            for img in frames:
                writer.append_data(img)
        finally:
            writer.close()
    return Path(path)


def write_glb(path, X, F, *, fps: float = 30.0, rest=None) -> Path:
    """Write a GLB with one morph target per frame and an animation that plays them.

    Parameters
    ----------
    path : str or Path
    X : (T, n, 3) array, vertices in metres, z up
    F : (m, 3) int array
    fps : float, frames per second (frame k is shown at time k / fps)
    rest : (n, 3) array, optional
        The base mesh a viewer shows without the animation (default: frame 0).

    Returns
    -------
    Path
    """
    import pygltflib as g

    X, F = _check_frames(X, F)
    fps = _check_fps(fps)
    T, n, _ = X.shape
    base = X[0] if rest is None else np.asarray(rest, dtype=np.float64)
    if base.shape != (n, 3):
        raise ValueError(f"rest should have shape ({n}, 3), got {base.shape}")
    base_g = (base @ Z_UP_TO_GLTF.T).astype(np.float32)                    # (n, 3)
    deltas = ((X @ Z_UP_TO_GLTF.T) - base_g).astype(np.float32)            # (T, n, 3)
    times = (np.arange(T) / fps).astype(np.float32)                       # (T,)
    weights = np.eye(T, dtype=np.float32)                                 # (T keys, T targets)
    indices = F.astype(np.uint32)

    blobs, views, accessors = [], [], []
    offset = 0

    def add(array, comp_type, acc_type, target=None, minmax=False):
        nonlocal offset
        data = np.ascontiguousarray(array).tobytes()
        pad = (-len(data)) % 4
        views.append(g.BufferView(buffer=0, byteOffset=offset, byteLength=len(data),
                                  target=target))
        blobs.append(data + b"\0" * pad)
        offset += len(data) + pad
        count = array.shape[0]
        acc = g.Accessor(bufferView=len(views) - 1, componentType=comp_type, count=count,
                         type=acc_type)
        if minmax:
            flat = array.reshape(count, -1)
            acc.min = [float(v) for v in flat.min(0)]
            acc.max = [float(v) for v in flat.max(0)]
        accessors.append(acc)
        return len(accessors) - 1

    i_idx = add(indices.reshape(-1), g.UNSIGNED_INT, g.SCALAR, g.ELEMENT_ARRAY_BUFFER)
    i_pos = add(base_g, g.FLOAT, g.VEC3, g.ARRAY_BUFFER, minmax=True)
    targets = [g.Attributes(POSITION=add(deltas[k], g.FLOAT, g.VEC3, g.ARRAY_BUFFER,
                                         minmax=True)) for k in range(T)]
    i_time = add(times, g.FLOAT, g.SCALAR, minmax=True)
    i_w = add(weights.reshape(-1), g.FLOAT, g.SCALAR)
    gltf = g.GLTF2(
        asset=g.Asset(version="2.0", generator="smf_lite"),
        scene=0, scenes=[g.Scene(nodes=[0])], nodes=[g.Node(mesh=0, name="character")],
        meshes=[g.Mesh(name="character", weights=[0.0] * T, primitives=[g.Primitive(
            attributes=g.Attributes(POSITION=i_pos), indices=i_idx, material=0,
            targets=targets)], extras={"targetNames": [f"frame{k}" for k in range(T)]})],
        materials=[g.Material(name="skin", doubleSided=True,
                              pbrMetallicRoughness=g.PbrMetallicRoughness(
                                  baseColorFactor=[0.69, 0.77, 0.87, 1.0], metallicFactor=0.0,
                                  roughnessFactor=0.8))],
        animations=[g.Animation(name="smf", samplers=[g.AnimationSampler(
            input=i_time, output=i_w, interpolation="LINEAR")], channels=[g.AnimationChannel(
                sampler=0, target=g.AnimationChannelTarget(node=0, path="weights"))])],
        accessors=accessors, bufferViews=views, buffers=[g.Buffer(byteLength=offset)],
    )
    gltf.set_binary_blob(b"".join(blobs))
    return atomic_write(path, lambda fh: fh.write(b"".join(gltf.save_to_bytes())))


def read_glb(path) -> tuple[np.ndarray, np.ndarray, float]:
    """Read a GLB written by :func:`write_glb` and play it back at its key times.

    Returns
    -------
    X : (T, n, 3) float64 array, metres, z up (base + sum_k w_k(t) target_k at each key)
    F : (m, 3) int64 array
    fps : float, from the key times
    """
    import pygltflib as g

    gltf = g.GLTF2().load_binary(str(path))
    blob = gltf.binary_blob()
    dtypes = {g.FLOAT: np.float32, g.UNSIGNED_INT: np.uint32, g.UNSIGNED_SHORT: np.uint16}
    width = {g.SCALAR: 1, g.VEC3: 3}

    def get(i):
        acc = gltf.accessors[i]
        view = gltf.bufferViews[acc.bufferView]
        start = (view.byteOffset or 0) + (acc.byteOffset or 0)
        dt = np.dtype(dtypes[acc.componentType])
        w = width[acc.type]
        a = np.frombuffer(blob, dtype=dt, count=acc.count * w, offset=start)
        return a.reshape(acc.count, w) if w > 1 else a

    prim = gltf.meshes[0].primitives[0]
    base = get(prim.attributes.POSITION).astype(np.float64)
    F = get(prim.indices).astype(np.int64).reshape(-1, 3)
    targets = np.stack([get(t["POSITION"] if isinstance(t, dict) else t.POSITION)
                        for t in prim.targets]).astype(np.float64)
    sampler = gltf.animations[0].samplers[0]
    times = get(sampler.input).astype(np.float64)
    W = get(sampler.output).astype(np.float64).reshape(len(times), len(prim.targets))
    Xg = base[None] + np.einsum("kt,tni->kni", W, targets)                # (T, n, 3)
    fps = float(1.0 / np.diff(times).mean()) if len(times) > 1 else 0.0
    return Xg @ Z_UP_TO_GLTF, F, fps                                       # back to z up


def write_preview(path, X, F, n_frames: int = 6, title: str | None = None) -> Path:
    """A PNG strip of ``n_frames`` evenly spaced frames, each framed on its own.

    Parameters
    ----------
    path : str or Path
    X : (T, n, 3) array, metres, z up
    F : (m, 3) int array
    n_frames : int, at most T
    title : str, optional, written above the strip
    """
    from matplotlib.figure import Figure  # no pyplot: leaves a notebook's backend alone

    from smf_lite.io import atomic_savefig

    X, F = _check_frames(X, F)
    if not (isinstance(n_frames, int) and n_frames >= 1):
        raise ValueError(f"n_frames should be a positive int, got {n_frames!r}")
    ks = np.unique(np.linspace(0, len(X) - 1, min(n_frames, len(X))).round().astype(int))
    fig = Figure(figsize=(2.0 * len(ks), 2.6))
    axes = fig.subplots(1, len(ks), squeeze=False)
    for ax, k in zip(axes[0], ks):
        ax.imshow(render_frames(X[k:k + 1], F, window_size=(256, 320))[0])
        ax.set_axis_off()
        ax.set_title(f"frame {k}", fontsize=8)
    if title:
        fig.suptitle(title, fontsize=9)
    fig.tight_layout()
    return atomic_savefig(fig, path, dpi=100)


def export_animation(path, X, F, *, fps: float = 30.0, rest=None, extra=None,
                     frames=None) -> Path:
    """Write an animation, the format chosen by ``path``'s suffix.

    Parameters
    ----------
    path : str or Path, ending in .npz, .glb, .mp4 or .gif
    X : (T, n, 3) array, vertices (metres, z up for .glb/.mp4/.gif; any frame for .npz)
    F : (m, 3) int array
    fps : float
    rest : (n, 3) array, optional; the GLB base mesh, stored in the .npz
    extra : dict of arrays, optional; more arrays for the .npz
    frames : (T, h, w, 3) uint8 array, optional; already rendered images for .mp4/.gif

    Returns
    -------
    Path
    """
    from smf_lite.io import atomic_savez

    path = Path(path)
    suffix = path.suffix.lower()
    if suffix not in EXPORT_SUFFIXES:
        raise ValueError(f"--out {path}: unknown output type {suffix or '(no suffix)'!r}; "
                         f"expected one of {', '.join(EXPORT_SUFFIXES)}")
    X, F = _check_frames(X, F)
    if suffix == ".npz":
        arrays = {"vertices": X.astype(np.float32), "faces": F, "fps": np.float32(fps)}
        if rest is not None:
            arrays["rest_vertices"] = np.asarray(rest, dtype=np.float32)
        arrays.update(extra or {})
        return atomic_savez(path, **arrays)
    if suffix == ".glb":
        return write_glb(path, X, F, fps=fps, rest=rest)
    images = render_frames(X, F) if frames is None else frames
    return (write_gif if suffix == ".gif" else write_mp4)(path, images, fps)
