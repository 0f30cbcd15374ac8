"""``python -m smf_lite animate``: a user's character mesh + a keypoint motion (or a video)
-> the animated mesh, as .npz, .glb, .mp4 or .gif, with a preview strip.

The order of the work is the user's: every flag, path and output location is checked
first (one line naming the flag), then the mesh is read, then the model is loaded and the
keypoints are read and checked against the mesh (units, up axis, a skeleton that fits the
character), and only then does the long work start: the one-time preparation (a mesh
above the learning resolution is animated coarse-to-fine, see
:mod:`smf_lite.large_mesh`) and the animation. A failed run leaves no output behind.
"""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

from smf_lite.io.checkpoint import ASSETS, shipped_checkpoint
from smf_lite.io.meshes import UP_AXES, InputError, one_line
from smf_lite.units import UNITS

from .common import check_output_path, load_model, warn

__all__ = ["ANIMATE_EPILOG", "SAMPLE_ANNOTATION", "SAMPLE_KEYPOINTS", "SAMPLE_MESH",
           "add_animate_arguments", "add_parser", "run_animate"]

SAMPLE_MESH = ASSETS / "sample_body.obj"
SAMPLE_KEYPOINTS = ASSETS / "sample_walk.npy"
SAMPLE_ANNOTATION = ASSETS / "sample_body_keypoints.json"
LIFT_BANK = ASSETS / "pose_bank_small.npz"  # the poses that choose the lifting's signs

ANIMATE_EPILOG = """\
examples:
  python -m smf_lite animate --sample --out walk.gif          # the shipped sample, a GIF
  python -m smf_lite animate --mesh me.obj --keypoints walk.npy --out me.glb
  python -m smf_lite animate --mesh hero.glb --up y --units cm --keypoints kp.npy --out hero.mp4
  python -m smf_lite animate --list-keypoints                 # the 23 names, in order
  python -m smf_lite animate --mesh me.obj --video dance.mp4 --out me.gif   # the video extra
  python -m smf_lite animate --mesh me.obj --video dance.mp4 --lift --out me.gif  # 3D model
  python -m smf_lite animate --mesh me.obj --video dance.mp4 --world --out me.gif # 3D model

--out picks the format by its suffix: .npz (vertices (T, N, 3) in the mesh file's units,
axes and vertex order, faces, fps), .glb (morph-target animation, y up, metres), .mp4, .gif.
A preview strip PNG is written next to it unless --no-preview.
Meshes: .obj .ply .stl .off .glb .gltf, read in the file's vertex order (UV seams stay
closed), repaired (merged duplicates, dropped degenerate and sliver faces, reported).
Units and up axis are detected (a warning says what was guessed) unless given: --units and
--up for the mesh file, --keypoint-units and --keypoint-up for the keypoint file.
Keypoints: (T, K, 3) .npy, .npz (array 'keypoints') or .json ({"names", "keypoints"}); they
must lie on the character (or pass --annotation to fit them to it).
A mesh above the learning resolution is animated coarse-to-fine (--every-face: f_D on
every face, slow and memory-hungry on a large mesh).
Small separate components (a hat) are bound to the body part they sit on
(--accessories bind; 'solve' lets SMF move them on their own).
Make the sample files again: python -m data_tools.samples --out smf_lite/assets
"""

UNIT_CHOICES = ["auto", *UNITS]
UP_CHOICES = ["auto", *UP_AXES]
LIFT_FOCAL = 800.0 / 512.0  # focal length / frame width of the dataset's camera
NOISY_KEYPOINTS = 0.012     # metres of estimated keypoint noise that earn a --smooth hint
NOISE_CHECK_FRAMES = 600    # ... estimated on the clip's first frames


def add_animate_arguments(p):
    p.add_argument("--checkpoint", default=None, metavar="CKPT",
                   help="trained model (default: the shipped smf_small_rig.pt, with --video "
                        "smf_small_2d.pt)")
    p.add_argument("--mesh", default=None, metavar="REST",
                   help="the character's rest mesh: .obj .ply .stl .off .glb .gltf")
    p.add_argument("--keypoints", default=None, metavar="KP.npy",
                   help="(T, K, D) keypoints in the checkpoint's order (see --list-keypoints);"
                        " .npy, .npz or .json")
    p.add_argument("--video", default=None, metavar="IN.mp4",
                   help="a video of a person instead of --keypoints: MediaPipe's 2D keypoints "
                        "(the video extra) animate with a 2D checkpoint (default "
                        "smf_lite/assets/smf_small_2d.pt), and each frame is placed where "
                        "the camera saw the person (smf_lite.models.lifting.pelvis_on_ray: "
                        "the character's bone lengths, rest keypoints as for --lift)")
    p.add_argument("--lift", action="store_true",
                   help="with --video: lift the 2D keypoints to 3D by geometry (the "
                        "character's bone lengths, the camera, a pose bank; "
                        "smf_lite.models.lifting) and animate with a 3D checkpoint (default "
                        "smf_small_rig.pt); the character's rest keypoints come from "
                        "--annotation, else are placed from the sample body's")
    p.add_argument("--world", action="store_true",
                   help="with --video: MediaPipe's own 3D landmarks instead, given the "
                        "character's bone lengths and placed by the camera "
                        "(smf_lite.models.lifting.place_world_keypoints), animated with a 3D "
                        "checkpoint (default smf_small_rig.pt); rest keypoints as for --lift")
    p.add_argument("--focal", type=float, default=None, metavar="PIXELS",
                   help="with --video: the video camera's focal length in pixels (default "
                        f"{LIFT_FOCAL:g} x the frame width, the dataset camera's lens)")
    p.add_argument("--smooth", default=None, metavar="auto|NOISE",
                   help="smooth noisy keypoints before animating (a zero-lag Kalman "
                        "smoother, smf_lite.models.smoothing): 'auto' estimates their noise, "
                        "a number gives it (cm for 3D keypoints, pixels for a 2D model's); "
                        "for a video's or markers' jitter, not for clean motion capture")
    p.add_argument("--sample", action="store_true",
                   help="use the shipped sample character and walk (smf_lite/assets)")
    p.add_argument("--annotation", default=None, metavar="KP.json|auto",
                   help="the character's rest keypoints (faces or points per name), or "
                        "'auto' to place them from the sample body's (humanoids in an "
                        "A-pose, facing -y once loaded); a keypoint file's motion is scaled, "
                        "turned about the vertical and moved to fit them; with --video they "
                        "give the bone lengths that place the body (and, for --lift and "
                        "--world, shape its skeleton)")
    p.add_argument("--out", default=None, metavar="OUT.npz|.glb|.mp4|.gif",
                   help="output file; its suffix picks the format")
    p.add_argument("--units", default="auto", choices=UNIT_CHOICES,
                   help="length unit of the mesh file (default: detected)")
    p.add_argument("--up", default="auto", choices=UP_CHOICES,
                   help="up axis of the mesh file (default: detected)")
    p.add_argument("--keypoint-units", default="auto", choices=UNIT_CHOICES,
                   help="length unit of the keypoint file (default: detected)")
    p.add_argument("--keypoint-up", default="auto", choices=UP_CHOICES,
                   help="up axis of the keypoint file (default: detected from pelvis -> head)")
    p.add_argument("--every-face", action="store_true",
                   help="run f_D on every face of a large mesh instead of coarse-to-fine "
                        "(slower, far more memory)")
    p.add_argument("--accessories", default="bind", choices=["bind", "solve"],
                   help="small separate components: bind them rigidly to the body part "
                        "they sit on (default), or let SMF move them on their own")
    p.add_argument("--accessory-area", type=float, default=0.1, metavar="FRACTION",
                   help="a component smaller than this fraction of the largest one's area "
                        "is an accessory (default 0.1)")
    p.add_argument("--fps", type=float, default=30.0, help="frames per second of the output")
    p.add_argument("--preview", default=None, metavar="PNG",
                   help="preview strip file (default: OUT with _preview.png)")
    p.add_argument("--no-preview", action="store_true", help="write no preview strip")
    p.add_argument("--preview-frames", type=int, default=6, help="frames in the preview strip")
    p.add_argument("--list-keypoints", action="store_true",
                   help="print the checkpoint's keypoint names in order and exit")
    p.add_argument("--threads", type=int, default=None,
                   help="torch threads (default: torch's own, one per core)")


def _three_d(args) -> bool:
    """Whether a --video goes to a 3D checkpoint (--lift or --world) or to a 2D one."""
    return bool(args.lift or args.world)


def _check_arguments(args) -> tuple[Path, Path | None]:
    """Every check that needs no file read: flags, combinations, paths that must exist,
    output locations. Returns the output and preview paths."""
    from smf_lite.io.export import EXPORT_SUFFIXES

    if args.video is not None and (args.keypoints is not None or args.sample):
        raise InputError("--video: give either --video or --keypoints/--sample, not both")
    for flag, given in (("--lift", args.lift), ("--world", args.world)):
        if given and args.video is None:
            raise InputError(f"{flag}: turns the keypoints of a --video into 3D; a keypoint "
                             "file is already 3D")
    if args.lift and args.world:
        raise InputError("--lift, --world: two roads from a video to 3D keypoints; give one")
    if args.focal is not None and args.video is None:
        raise InputError("--focal: the video camera's focal length is read with --video only")
    if args.focal is not None and not (np.isfinite(args.focal) and args.focal > 0):
        raise InputError(f"--focal should be a positive number of pixels, got {args.focal}")
    if args.video is not None:
        for flag, given in (("--keypoint-units", args.keypoint_units != "auto"),
                            ("--keypoint-up", args.keypoint_up != "auto")):
            if given:
                raise InputError(f"{flag}: applies to a 3D keypoint file, not to --video "
                                 "(its 2D keypoints are in the video's pixels)")
    if args.preview is not None and args.no_preview:
        raise InputError("--preview: give either --preview PNG or --no-preview, not both")
    if args.sample:
        if args.mesh or args.keypoints:
            raise InputError("--sample: give either --sample or --mesh/--keypoints, not both")
        args.mesh, args.keypoints = str(SAMPLE_MESH), str(SAMPLE_KEYPOINTS)
    for flag, value in (("--mesh", args.mesh), ("--keypoints", args.keypoints or args.video),
                        ("--out", args.out)):
        if value is None:
            raise InputError(f"{flag} is required (or --sample for the shipped mesh and "
                             "keypoints, --list-keypoints for the names)")
    for flag, value in (("--mesh", args.mesh), ("--keypoints", args.keypoints),
                        ("--video", args.video),
                        ("--annotation", None if args.annotation == "auto" else args.annotation)):
        if value is not None and not Path(value).exists():
            raise InputError(f"{flag} {value}: no such file")
    out = Path(args.out)
    if out.suffix.lower() not in EXPORT_SUFFIXES:
        raise InputError(f"--out {out}: unknown output type {out.suffix or '(no suffix)'!r}; "
                         f"expected one of {', '.join(EXPORT_SUFFIXES)}")
    check_output_path(out, "--out")
    if out.suffix.lower() == ".mp4":
        try:
            import imageio_ffmpeg  # noqa: F401  (the ffmpeg binary the MP4 writer needs)
        except ImportError:
            raise InputError(f"--out {out}: MP4 needs the ffmpeg binary of the `export` "
                             "extra (pip install 'smf_lite[export]'), or write a .gif") from None
    if not (np.isfinite(args.fps) and args.fps > 0):
        raise InputError(f"--fps should be a positive number, got {args.fps}")
    if not (0.0 <= args.accessory_area < 1.0):
        raise InputError(f"--accessory-area should be in [0, 1), got {args.accessory_area}")
    if args.preview_frames < 1:
        raise InputError(f"--preview-frames should be >= 1, got {args.preview_frames}")
    if args.threads is not None and args.threads < 1:
        raise InputError(f"--threads should be >= 1, got {args.threads}")
    if args.smooth is not None and args.smooth != "auto":
        try:
            level = float(args.smooth)
        except ValueError:
            level = float("nan")
        if not (np.isfinite(level) and level >= 0):
            raise InputError(f"--smooth: expected 'auto' or a noise level >= 0 (cm for 3D "
                             f"keypoints, pixels for 2D), got {args.smooth!r}")
    png = None
    if not args.no_preview:
        png = Path(args.preview) if args.preview else out.with_name(out.stem + "_preview.png")
        if png.suffix.lower() != ".png":
            raise InputError(f"--preview {png}: a .png file name is expected")
        check_output_path(png, "--preview")
    return out, png


def _rest_keypoints_from_sample(mesh, names):
    """(K, 3) keypoints placed on the character from the sample body's annotation."""
    from smf_lite.io.keypoints import load_annotation
    from smf_lite.io.meshes import load_mesh
    from smf_lite.viz.picker import KeypointPicker

    sample = load_mesh(SAMPLE_MESH)
    picker = KeypointPicker(mesh.vertices, mesh.faces, names)
    picker.place_automatically(sample.vertices, load_annotation(SAMPLE_ANNOTATION, sample, names))
    return picker.keypoints()


def _character_keypoints(args, mesh, names):
    """(K, 3) rest keypoints of the character and where they came from: ``--annotation``
    (its warnings printed), or placed from the sample body's (``auto``, or no annotation)."""
    from smf_lite.io.keypoints import load_annotation

    if args.annotation in (None, "auto"):
        return _rest_keypoints_from_sample(mesh, names), "keypoints placed from the sample body's"
    notes = []
    rest = load_annotation(args.annotation, mesh, names, warnings=notes)
    warn(notes)
    return rest, Path(args.annotation).name


def _read_motion(args, model, mesh):
    """(T, K, D) keypoints in metres and z up (3D) fitted to the character if asked, the
    mesh (its units possibly settled by the skeleton), a title for the preview, for a
    model on the keypoint rig the (K, 3) keypoints on the character's rest mesh (else
    None): the annotation when one is given, else placed from the sample body's; and for
    a 2D model fed a video, the `_CameraPlacement` that moves its frames (else None)."""
    from smf_lite.io.keypoints import (
        fit_motion_to_rest,
        load_annotation,
        load_keypoints,
        match_mesh_and_motion,
    )

    names = list(model.config.keypoint_names or [])
    if args.video is not None and _three_d(args):
        return _lifted_video_motion(args, model, mesh, names)
    if args.video is not None:
        if model.config.keypoint_dim != 2:
            raise InputError(f"--video gives 2D keypoints, but --checkpoint {args.checkpoint} "
                             "reads 3D; use a checkpoint trained with --keypoint-dim 2")
        from smf_lite.io.video import (
            MODEL_FPS,
            _require_mediapipe,
            frame_size_warning,
            read_video,
            video_keypoints,
        )
        from smf_lite.models.lifting import bone_order

        try:
            bone_order(names)  # placing by the camera needs the humanoid skeleton
        except ValueError as exc:
            raise InputError(f"--checkpoint {args.checkpoint}: {one_line(exc)}") from None
        rest, source = _character_keypoints(args, mesh, names)
        _require_mediapipe()  # before the video is decoded
        frames, video_fps = read_video(args.video)
        warn([w for w in [frame_size_warning(frames, model.config.kinetic.image_scale)] if w])
        camera = _video_camera(args, frames)
        kp = video_keypoints(frames, names, fps=video_fps)
        print(f"{Path(args.video).name}: {len(frames)} frames at {video_fps:g} frames/s -> "
              f"{len(kp)} frames of 2D keypoints at {MODEL_FPS:g} frames/s (MediaPipe), placed "
              f"by the camera with the character's bone lengths ({source}; focal "
              f"{camera.focal:.0f} px)")
        return (kp, mesh, Path(args.video).name, rest if model.needs_rest_keypoints else None,
                _CameraPlacement(camera, rest, names))
    read = {}
    kp, warnings = load_keypoints(args.keypoints, names=names or None,
                                  dim=model.config.keypoint_dim, units=args.keypoint_units,
                                  up=args.keypoint_up, n_keypoints=model.config.n_keypoints,
                                  info=read)
    warn(warnings)
    if args.annotation:
        if model.config.keypoint_dim != 3:
            raise InputError("--annotation: fits 3D keypoints only; this checkpoint reads 2D")
        rest, source = _character_keypoints(args, mesh, names)
        kp, fit = fit_motion_to_rest(kp, rest)
        print(f"fitted the motion to {source}: scale {fit['scale']:.3f}, "
              f"turned {fit['yaw_degrees']:.1f} deg about z")
        return (kp, mesh, Path(args.keypoints).name,
                rest if model.needs_rest_keypoints else None, None)
    rest = None
    if model.config.keypoint_dim == 3:
        mesh, kp, notes = match_mesh_and_motion(
            mesh, kp, names or None,
            keypoint_units=read["units"] if read.get("units_detected") else None)
        warn(notes)
        if model.needs_rest_keypoints and Path(args.mesh).resolve() == SAMPLE_MESH.resolve():
            rest = load_annotation(SAMPLE_ANNOTATION, mesh, names)  # the sample's own
        elif model.needs_rest_keypoints:
            rest = _rest_keypoints_from_sample(mesh, names)
            print("placed the rig's rest keypoints on the character from the sample body's "
                  "(give your own with --annotation KP.json)", file=sys.stderr)
    return kp, mesh, Path(args.keypoints).name, rest, None


def _lifted_video_motion(args, model, mesh, names):
    """``--video --lift`` / ``--video --world``: 3D keypoints from the video with the
    character's bone lengths, seen by a level camera at the origin looking along +y (the
    character faces it, -y) with the ``--focal`` lens: the 2D keypoints lifted by geometry,
    or MediaPipe's 3D world landmarks placed by the camera. The keypoints come out where
    the camera saw the person: metres along +y from it, heights from the camera's (z = 0
    at the lens), so the floor is below z = 0."""
    from smf_lite.io.video import (
        MODEL_FPS,
        _require_mediapipe,
        read_video,
        video_keypoints,
        video_world_keypoints,
    )
    from smf_lite.models.lifting import PoseBank, lift_keypoints, place_world_keypoints

    flag = "--world" if args.world else "--lift"
    if model.config.keypoint_dim != 3:
        raise InputError(f"{flag}: feeds a 3D checkpoint, but --checkpoint {args.checkpoint} "
                         "reads 2D keypoints")
    bank = PoseBank.load(LIFT_BANK)  # its names: the humanoid keypoints both roads need
    if bank.names != names:
        raise InputError(f"--checkpoint {args.checkpoint}: its keypoints {names[:3]}... are not "
                         f"the pose bank's {bank.names[:3]}...")
    rest, source = _character_keypoints(args, mesh, names)
    _require_mediapipe()  # before the video is decoded
    frames, video_fps = read_video(args.video)
    camera = _video_camera(args, frames)
    if args.world:
        kp2, world = video_world_keypoints(frames, names, fps=video_fps)
        kp = place_world_keypoints(world, kp2, camera, rest, names)
        how = "MediaPipe's 3D landmarks given the character's bone lengths"
    else:
        kp2 = video_keypoints(frames, names, fps=video_fps)
        kp = lift_keypoints(kp2, camera, rest, bank, fit_lengths=True)  # estimated landmarks
        how = "lifted to 3D with the character's bone lengths"
    print(f"{Path(args.video).name}: {len(frames)} frames at {video_fps:g} frames/s -> "
          f"{len(kp)} frames of keypoints at {MODEL_FPS:g} frames/s (MediaPipe), {how} "
          f"({source}; focal {camera.focal:.0f} px)")
    return kp, mesh, Path(args.video).name, rest if model.needs_rest_keypoints else None, None


def _video_camera(args, frames):
    """The camera every video road assumes: level at the origin, looking along +y (the
    character faces it, -y), the ``--focal`` lens (default the dataset camera's, scaled to
    the frame width), the principal point at the frame's centre."""
    from data_tools.keypoints import Camera

    height, width = frames.shape[1:3]
    focal = args.focal or LIFT_FOCAL * width
    return Camera((0.0, 0.0, 0.0), (0.0, 1.0, 0.0), focal=float(focal), width=int(width),
                  height=int(height))


class _CameraPlacement:
    """A 2D model's frames moved to where the video's camera saw the person: the mesh's
    pelvis on its pixel's ray at the depth the character's bone lengths allow
    (`smf_lite.models.lifting.pelvis_on_ray` with ``fit_lengths``: the keypoints are a
    pose estimator's), so the output sits in the same frame as --lift's and --world's."""

    def __init__(self, camera, rest_keypoints, names):
        self.camera, self.rest, self.names = camera, rest_keypoints, names

    def __call__(self, vertices, rest_vertices, keypoints_2d):
        from smf_lite.models.lifting import pelvis_on_ray, place_on_pelvis

        pelvis = pelvis_on_ray(keypoints_2d, self.camera, self.rest, self.names,
                               fit_lengths=True)
        return place_on_pelvis(vertices, rest_vertices, self.rest, self.names, pelvis)


def _smoothed(kp, smooth: str, dim: int):
    """``--smooth``: the keypoints through `smf_lite.models.smoothing.smooth_keypoints`, with
    what was used printed (the noise in cm for 3D keypoints in metres, pixels for 2D)."""
    from smf_lite.models.smoothing import MIN_FRAMES, estimate_noise, smooth_keypoints

    kp = np.asarray(kp, np.float32)
    unit, per_unit = ("cm", 100.0) if dim == 3 else ("px", 1.0)
    if len(kp) < MIN_FRAMES:
        print(f"--smooth: {len(kp)} frames, too few to smooth (at least {MIN_FRAMES}); "
              "the keypoints are used as they came", file=sys.stderr)
        return kp
    noise = None if smooth == "auto" else float(smooth) / per_unit
    if noise == 0:
        return kp
    if noise is None:
        noise = estimate_noise(kp)[0]
        print(f"--smooth auto: keypoint noise estimated at {noise * per_unit:.2f} {unit}")
    return smooth_keypoints(kp, noise=noise)


def _noise_warning(kp, flag: str) -> str | None:
    """One line when 3D keypoints (metres) shake by `NOISY_KEYPOINTS` or more from frame
    to frame: the mesh follows its keypoints, noise included, and ``--smooth auto`` takes
    most of it out. The noise is `smf_lite.models.smoothing.estimate_noise`'s, read on the
    first `NOISE_CHECK_FRAMES` frames. Fast clean motion reads as noise too (on `small`'s 250
    clean clips 0.1 to 1.1 cm, running the most), so the line needs more than that: 2 cm
    of added noise reads as about 2.2 cm."""
    from smf_lite.models.smoothing import MIN_FRAMES, estimate_noise

    if len(kp) < MIN_FRAMES:
        return None
    noise = estimate_noise(np.asarray(kp[:NOISE_CHECK_FRAMES], np.float64))[0]
    if noise < NOISY_KEYPOINTS:
        return None
    return (f"{flag}: the keypoints shake by about {100 * noise:.1f} cm from "
            "frame to frame, and the mesh follows them, noise included; --smooth auto takes "
            "most of it out")


def _component_warning(mesh, area_fraction: float, path) -> str | None:
    """One line when the mesh has several large parts (each at least ``area_fraction``
    of the largest one's area, the accessory rule): SMF moves every part from the one
    skeleton, so a second character or a large prop goes wrong."""
    from smf_lite.geometry.accessories import component_areas

    V = mesh.vertices
    labels, area = component_areas(V, mesh.faces)
    large = [c for c in np.argsort(-area) if area[c] >= area_fraction * area.max()]
    if len(large) < 2:
        return None
    listed = "; ".join(f"{int((labels == c).sum())} vertices, {np.ptp(V[labels == c, 2]):.2f} m "
                       f"tall, {area[c] / area.max():.0%} of the largest's area"
                       for c in large[:4])
    more = "; ..." if len(large) > 4 else ""
    return (f"--mesh {Path(path).name}: {len(large)} large separate parts ({listed}{more}): "
            "each is moved by the one skeleton, so a second character or a large prop goes "
            "wrong; keep one character per file, or bind a prop to the body with "
            "--accessories bind and --accessory-area above its share of the area")


def run_animate(args):
    import torch

    from smf_lite.geometry.accessories import animate_with_accessories, bind_accessories, body_mesh
    from smf_lite.io.export import export_animation, write_preview
    from smf_lite.io.meshes import load_mesh
    from smf_lite.large_mesh import prepare_large

    if args.list_keypoints:
        model = load_model(args.checkpoint or shipped_checkpoint(
            "smf_small_2d" if args.video and not _three_d(args) else "smf_small_rig"))
        names = list(model.config.keypoint_names or [])
        for i, n in enumerate(names or [f"keypoint {k}" for k in range(model.config.n_keypoints)]):
            print(f"{i:2d} {n}")
        return None
    out, png = _check_arguments(args)
    if args.checkpoint is None:
        name = "smf_small_2d" if args.video and not _three_d(args) else "smf_small_rig"
        args.checkpoint = str(shipped_checkpoint(name))
    mesh = load_mesh(args.mesh, units=args.units, up=args.up)
    warn(mesh.warnings)
    if args.threads is not None:
        torch.set_num_threads(args.threads)
    model = load_model(args.checkpoint)
    need = model.config.deformation.n_eigen + 2
    if len(mesh.vertices) < need:
        raise InputError(f"--mesh {args.mesh}: {len(mesh.vertices)} vertices; this checkpoint's "
                         f"shape features need at least {need} (subdivide the mesh, e.g. "
                         "trimesh `subdivide()`)")
    kp, mesh, motion_name, rest_keypoints, placement = _read_motion(args, model, mesh)
    if args.smooth is not None:
        kp = _smoothed(kp, args.smooth, model.config.keypoint_dim)
    elif args.keypoints is not None and model.config.keypoint_dim == 3:
        flag = "--sample" if args.sample else f"--keypoints {Path(args.keypoints).name}"
        warn([w for w in [_noise_warning(kp, flag)] if w])
    area = args.accessory_area if args.accessories == "bind" else 0.0
    binding = bind_accessories(mesh.vertices, mesh.faces, max_area_fraction=area)
    if binding.parts:
        print(f"bound {len(binding.parts)} small component(s) to the body surface "
              "(--accessories solve to let SMF move them)", file=sys.stderr)
    warn([w for w in [_component_warning(mesh, args.accessory_area or 0.1, args.mesh)] if w])
    Vb, Fb = mesh.vertices[binding.body], body_mesh(binding, mesh.faces)
    t0 = time.perf_counter()
    try:  # the one-time mesh preparation: validation, Laplacian eigenpairs, Poisson factor
        context, fine, info = prepare_large(model, Vb, Fb, every_face=args.every_face,
                                            rest_keypoints=rest_keypoints)
    except (RuntimeError, ValueError, np.linalg.LinAlgError) as exc:
        raise InputError(f"--mesh {args.mesh}: SMF could not prepare this mesh "
                         f"({one_line(exc)}); a closed, evenly triangulated surface is "
                         "expected") from None
    if info.get("undecimated_faces"):
        warn([(f"--mesh {Path(args.mesh).name}: {info['undecimated_faces']} faces in parts "
               "with non-manifold edges could not be decimated, so f_D runs on each of them "
               "(slow and memory-hungry on a large mesh); repair those edges to animate it "
               "coarse-to-fine")])
    prepared = time.perf_counter() - t0
    X = animate_with_accessories(model, mesh.vertices, mesh.faces, kp, binding=binding,
                                 context=context, fine=fine)
    if placement is not None:  # a 2D model from a video: put each frame where it was seen
        X = placement(X, mesh.vertices, kp)
    seconds = time.perf_counter() - t0 - prepared
    X_model = mesh.file_order(X)                                 # (T, N, 3) metres, z up
    F = mesh.file_faces
    written = []
    try:
        if out.suffix.lower() == ".npz":
            export_animation(out, mesh.from_model(X_model), F, fps=args.fps,
                             rest=mesh.file_vertices,
                             extra={"keypoints": kp, "units": np.str_(mesh.units),
                                    "up": np.str_(mesh.up)})
        else:
            export_animation(out, X_model, F, fps=args.fps, rest=mesh.file_order(mesh.vertices))
        written.append(out)
        if png is not None:
            write_preview(png, X_model, F, n_frames=args.preview_frames,
                          title=f"{Path(args.mesh).name} + {motion_name}")
            written.append(png)
    except OSError as exc:
        for path in written:
            path.unlink(missing_ok=True)
        flag = "--preview" if written else "--out"
        target = png if written else out
        raise InputError(f"{flag} {target}: could not write it "
                         f"({exc.strerror or one_line(exc)})") from None
    except BaseException:
        for path in written:
            path.unlink(missing_ok=True)
        raise
    how = (f"coarse-to-fine: f_D on {info['coarse_faces']} of {info['fine_faces']} faces"
           if fine is not None else f"f_D on all {info['fine_faces']} faces")
    print(f"wrote {out}: {X.shape[0]} frames of a {X_model.shape[1]}-vertex mesh "
          f"({how}; preparation {prepared:.1f} s, then {X.shape[0] / seconds:.1f} frames/s)")
    if png is not None:
        print(f"wrote {png} (preview strip)")
    return out


def add_parser(sub) -> argparse.ArgumentParser:
    """The ``animate`` subcommand on a subparsers object."""
    p = sub.add_parser(
        "animate", help="animate a rest mesh with keypoints; writes .npz/.glb/.mp4/.gif",
        description="Animate a character's rest mesh with a keypoint motion.",
        epilog=ANIMATE_EPILOG, formatter_class=argparse.RawDescriptionHelpFormatter)
    add_animate_arguments(p)
    return p
