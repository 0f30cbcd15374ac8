"""The video path on videos the repo renders itself: keypoint error in pixels, then the 2D
model's animation against the ground truth.

    python benchmarks/video.py [--data tiny] [--checkpoint smf_lite/assets/smf_small_2d.pt]
                               [--out benchmarks/results]

For every held-out sequence of the ``tiny`` dataset (its unseen motions and unseen
bodies: kicks, a motion category the shipped checkpoints, trained on ``small``, never saw;
shaking arms, one of ``small``'s training categories, here other random draws of it; the
child's and a heavy body's walks and jumping jacks, bodies none saw), the body is
posed at full resolution and rendered through the sequence's own camera
(`data_tools.camera_video`, 512 x 512 pixels), written as an MP4 file and read back
(what a user gives ``animate --video``); `smf_lite.io.video.video_keypoints` turns it into
keypoints, scored against the sequence's projected keypoints (``keypoints_2d``): RMS
pixel distance over frames and keypoints. Then the 2D checkpoint animates the
sequence's rest mesh from the video's keypoints and, for comparison, from the true
projected keypoints (and the video's animation placed by the camera as ``animate --video``
places it: `smf_lite.models.lifting.pelvis_on_ray` with ``fit_lengths``, here with the
sequence's camera), and the 3D checkpoint from the true 3D keypoints: L2-V in cm
against the ground-truth vertices, as placed by each model (the 2D one puts the mesh's
centroid at the rest centroid plus a learned offset: it cannot see how far the body
moved towards the camera), and with each frame's vertex mean moved onto the ground
truth's (the shape alone). Beside them the second road (``animate --video --lift``): the
video's keypoints, and the true 2D ones, lifted to 3D by geometry with the sequence's
camera and the body's rest keypoints (`smf_lite.models.lifting`; the video's with
``fit_lengths``, as the command line does) and animated by the 3D checkpoint. And the
third (``animate --video --world``): MediaPipe's own 3D world landmarks from the same pass,
given the body's bone lengths and placed by the sequence's camera
(`smf_lite.models.lifting.place_world_keypoints`), animated by the 3D checkpoint; their
keypoint error (cm, centred on the pelvis and placed) is in the file too.

Writes ``<out>/video_<data>.json``: each sequence's figures, their means over the
sequences, and the roads from the video compared pairwise (`COMPARED`) on L2-V and on
the shape error (95% bootstrap over the sequences). Needs the ``video`` extra.
"""
from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

SPLITS = ("unseen_motion", "unseen_shape")
ROADS = ("2d_from_video", "2d_placed_from_video", "2d_from_true_2d", "3d_from_true_3d",
         "lifted_from_video", "lifted_from_true_2d", "world_from_video")
COMPARED = (("world_from_video", "lifted_from_video"), ("world_from_video", "2d_from_video"),
            ("lifted_from_video", "2d_from_video"), ("2d_placed_from_video", "2d_from_video"),
            ("world_from_video", "2d_placed_from_video"))


def _centred(X, gt):
    """X moved, frame by frame, so that its vertex mean is the ground truth's: the shape
    error without the placement (a single view does not say how far away the body is)."""
    X = np.asarray(X, dtype=np.float64)
    return X - X.mean(1, keepdims=True) + np.asarray(gt, dtype=np.float64).mean(1, keepdims=True)


def _means(rows) -> dict:
    """Means over the sequences of the keypoint error and each road's L2-V."""
    return {"rms_px": float(np.mean([r["rms_px"] for r in rows])),
            **{key: {k: float(np.mean([r[key][k] for r in rows])) for k in ROADS}
               for key in ("l2v_cm", "l2v_centred_cm")}}


def _compared(rows) -> list:
    """The roads of `COMPARED`, paired on each sequence's L2-V and shape error
    (`paired_difference`)."""
    from smf_lite.evaluation.ranking import paired_difference

    one_run = {0: {"methods": {k: {"per_sequence": [
        {"L2-V": r["l2v_cm"][k], "Shape": r["l2v_centred_cm"][k]} for r in rows]}
        for k in ROADS}}}
    return [paired_difference(one_run, a, b, m) for m in ("L2-V", "Shape") for a, b in COMPARED]


def main(argv=None):
    import torch

    from data_tools.camera_video import sequence_video
    from data_tools.dataset import load_dataset
    from smf_lite.evaluation.metrics import l2_v
    from smf_lite.io import atomic_write
    from smf_lite.io.export import write_mp4
    from smf_lite.io.video import video_world_keypoints
    from smf_lite.models import SMF
    from smf_lite.models.lifting import (
        PoseBank,
        lift_keypoints,
        pelvis_on_ray,
        place_on_pelvis,
        place_world_keypoints,
    )

    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--data", default="tiny", help="dataset preset or folder")
    p.add_argument("--checkpoint", default=str(ROOT / "smf_lite/assets/smf_small_2d.pt"))
    p.add_argument("--checkpoint-3d", default=str(ROOT / "smf_lite/assets/smf_small_rig.pt"))
    p.add_argument("--bank", default=str(ROOT / "smf_lite/assets/pose_bank_small.npz"))
    p.add_argument("--out", default=str(ROOT / "benchmarks" / "results"))
    args = p.parse_args(argv)
    torch.set_num_threads(1)

    ds = load_dataset(args.data, build_if_missing=True)
    model2d, model3d = SMF.load(args.checkpoint), SMF.load(args.checkpoint_3d)
    if model2d.config.keypoint_dim != 2:
        raise SystemExit(f"--checkpoint {args.checkpoint}: a 2D checkpoint is needed, this one "
                         f"reads {model2d.config.keypoint_dim}D keypoints")
    names = model2d.config.keypoint_names
    bank = PoseBank.load(args.bank)
    rows = []
    for split, seq in ((name, s) for name in SPLITS for s in ds.split(name)):
        body, motion = seq.body, seq.motion
        t0 = time.perf_counter()
        frames = sequence_video(seq)
        with tempfile.TemporaryDirectory() as tmp:
            path = Path(tmp) / "video.mp4"
            write_mp4(path, frames, fps=seq.fps)
            t1 = time.perf_counter()
            kp, world = video_world_keypoints(path, names)
            t2 = time.perf_counter()
        gt2d = np.asarray(seq.keypoints_2d, dtype=np.float64)
        err = np.linalg.norm(kp - gt2d, axis=-1)                                # (T, K)
        rest, faces = seq.rest_vertices, seq.faces
        X_video = model2d.animate(rest, faces, kp)
        X_placed = place_on_pelvis(X_video, rest, seq.rest_keypoints, names, pelvis_on_ray(
            kp, seq.camera, seq.rest_keypoints, names, fit_lengths=True))  # as animate does
        X_true2d = model2d.animate(rest, faces, gt2d.astype(np.float32))
        kw = ({"rest_keypoints": seq.rest_keypoints} if model3d.needs_rest_keypoints else {})
        X_3d = model3d.animate(rest, faces, np.asarray(seq.keypoints, dtype=np.float32), **kw)
        lifted = {k: model3d.animate(rest, faces, lift_keypoints(
                      v, seq.camera, seq.rest_keypoints, bank, fit_lengths=fit), **kw)
                  for k, v, fit in (("lifted_from_video", kp, True),
                                    ("lifted_from_true_2d", gt2d, False))}
        placed = place_world_keypoints(world, kp, seq.camera, seq.rest_keypoints, names)
        lifted["world_from_video"] = model3d.animate(rest, faces, placed, **kw)
        true3d = np.asarray(seq.keypoints, dtype=np.float64)
        root = list(names).index("pelvis")
        world_err = {"placed_cm": float(100 * np.linalg.norm(placed - true3d, axis=-1).mean()),
                     "centred_cm": float(100 * np.linalg.norm(
                         (placed - placed[:, root:root + 1]) - (true3d - true3d[:, root:root + 1]),
                         axis=-1).mean())}
        gt = np.asarray(seq.vertices)
        row = {"sequence": seq.id, "split": split, "body": body, "motion": motion,
               "frames": int(seq.n_frames), "image_px": [int(seq.camera.width),
                                                         int(seq.camera.height)],
               "rms_px": float(np.sqrt((err ** 2).mean())),
               "rms_px_per_keypoint": dict(zip(names, np.sqrt((err ** 2).mean(0)).tolist())),
               "l2v_cm": {"2d_from_video": l2_v(X_video, gt, 100.0),
                          "2d_placed_from_video": l2_v(X_placed, gt, 100.0),
                          "2d_from_true_2d": l2_v(X_true2d, gt, 100.0),
                          "3d_from_true_3d": l2_v(X_3d, gt, 100.0),
                          **{k: l2_v(X, gt, 100.0) for k, X in lifted.items()}},
               "l2v_centred_cm": {"2d_from_video": l2_v(_centred(X_video, gt), gt, 100.0),
                                  "2d_placed_from_video": l2_v(_centred(X_placed, gt), gt,
                                                               100.0),
                                  "2d_from_true_2d": l2_v(_centred(X_true2d, gt), gt, 100.0),
                                  "3d_from_true_3d": l2_v(_centred(X_3d, gt), gt, 100.0),
                                  **{k: l2_v(_centred(X, gt), gt, 100.0)
                                     for k, X in lifted.items()}},
               "world_keypoint_error": world_err,
               "seconds": {"render": t1 - t0, "keypoints": t2 - t1}}
        rows.append(row)
        for key in ("l2v_cm", "l2v_centred_cm"):
            print(f"{seq.id}: keypoints {row['rms_px']:.2f} px RMS; {key}: "
                  + ", ".join(f"{k} {row[key][k]:.2f}" for k in ROADS), flush=True)
    out = Path(args.out) / f"video_{Path(str(args.data)).name}.json"
    result = {"checkpoint_2d": Path(args.checkpoint).name, "checkpoint_3d":
              Path(args.checkpoint_3d).name, "dataset": Path(str(ds.root)).name,
              "mean": _means(rows), "compared": _compared(rows), "cases": rows}
    for key in ("l2v_cm", "l2v_centred_cm"):
        print(f"mean over {len(rows)} sequences, {key}: "
              + ", ".join(f"{k} {result['mean'][key][k]:.2f}" for k in ROADS))
    for c in result["compared"]:
        print(f"{c['metric']}: {c['a_name']} - {c['b_name']}: {c['mean']:+.2f} "
              f"[{c['low']:+.2f}, {c['high']:+.2f}] cm, {c['verdict']}")
    atomic_write(out, lambda fh: fh.write(json.dumps(result, indent=1).encode()))
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
