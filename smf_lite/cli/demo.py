"""``python -m smf_lite demo``: the shipped checkpoint animates an unseen body of the
``tiny`` dataset (built on first use); writes the vertices and a PNG strip (prediction over
ground truth) and prints the paper's four metrics."""
from __future__ import annotations

import os
import time
from pathlib import Path

import numpy as np

from smf_lite.io import atomic_savefig, atomic_savez
from smf_lite.io.checkpoint import shipped_checkpoint

from .common import load_dataset

__all__ = ["add_demo_arguments", "add_parser", "run_demo"]


def add_demo_arguments(p):
    p.add_argument("--checkpoint", default=None, metavar="CKPT",
                   help="trained model (default: the shipped smf_small_rig.pt)")
    p.add_argument("--data", default=None, metavar="DIR",
                   help="dataset folder (default: the tiny preset's cache, built if missing)")
    p.add_argument("--out", default="runs/demo", metavar="DIR",
                   help="writes demo.npz and demo.png here")
    p.add_argument("--sequence", default=None,
                   help="sequence id (default: the first unseen-shape mocap walk)")
    p.add_argument("--frames", type=int, default=6, help="frames in the PNG strip")
    p.add_argument("--threads", type=int, default=1)


def _pick_demo_sequence(dataset, seq_id):
    if seq_id is not None:
        return dataset[seq_id]
    candidates = list(dataset.split("unseen_shape")) or list(dataset.split("unseen_motion"))
    if not candidates:
        raise ValueError(f"the dataset at {dataset.root} has no held-out sequences")
    walks = [s for s in candidates if s.source == "mocap" and "walk" in s.motion]
    return (walks or candidates)[0]


def run_demo(args) -> dict:
    import torch

    from smf_lite.evaluation import sequence_metrics
    from smf_lite.models import SMF

    torch.set_num_threads(max(1, args.threads))
    ckpt = Path(args.checkpoint or shipped_checkpoint())
    if not ckpt.is_file():
        raise ValueError(f"--checkpoint {ckpt}: no such file (train one with "
                         "`python -m smf_lite train --preset small --out CKPT`)")
    model = SMF.load(ckpt)
    dataset = load_dataset(args.data, "tiny", build_if_missing=args.data is None)
    seq = _pick_demo_sequence(dataset, args.sequence)
    kp = seq.keypoints if model.config.keypoint_dim == 3 else seq.keypoints_2d
    t0 = time.perf_counter()
    X = model.animate(seq.rest_vertices, seq.faces, kp, rest_keypoints=seq.rest_keypoints)
    seconds = time.perf_counter() - t0
    m = sequence_metrics(X, seq.vertices, seq.faces, seq.rest_vertices)
    out = Path(args.out)
    atomic_savez(out / "demo.npz", vertices=X, ground_truth=seq.vertices, faces=seq.faces,
                  keypoints=np.asarray(kp))
    png = _frame_strip(X, seq.vertices, seq.faces, out / "demo.png", args.frames)
    report = {"sequence": seq.id, "body": seq.body, "motion": seq.motion, "split": seq.split,
              "frames": int(X.shape[0]), "seconds": seconds,
              **{k: m[k] for k in ("L2-V", "L2-dV", "L2-J", "L2-N")}}
    print(f"animated {seq.id} ({seq.split}: body {seq.body}, motion {seq.motion}) "
          f"{X.shape[0]} frames in {seconds:.2f} s")
    print("L2-V {L2-V:.2f} cm, L2-dV {L2-dV:.3f} cm/frame, L2-J {L2-J:.3f}, "
          "L2-N {L2-N:.2f} deg".format(**report))
    print(f"wrote {out / 'demo.npz'} and {png}")
    return report


def _frame_strip(X, X_gt, F, path, n_frames: int) -> Path:
    """Predicted (top) over ground truth (bottom) at evenly spaced frames, one PNG."""
    os.environ.setdefault("VTK_DEFAULT_OPENGL_WINDOW", "vtkEGLRenderWindow")  # headless
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from smf_lite.viz import default_camera, render_mesh

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    frames = np.linspace(0, len(X) - 1, n_frames).round().astype(int)
    fig, axes = plt.subplots(2, n_frames, figsize=(2.0 * n_frames, 4.4), squeeze=False)
    for col, k in enumerate(frames):
        # one camera per column, framing that frame's prediction and ground truth
        camera = default_camera(np.concatenate([np.asarray(X[k]), np.asarray(X_gt[k])]),
                                direction=(0.3, -1.0, 0.15), margin=0.8)
        for row, (V, title) in enumerate(((X[k], "SMF"), (X_gt[k], "ground truth"))):
            img = render_mesh(V, F, camera=camera, window_size=(300, 360))
            ax = axes[row, col]
            ax.imshow(img)
            ax.set_axis_off()
            ax.set_title(f"{title}, frame {k}", fontsize=8)
    fig.tight_layout()
    try:
        atomic_savefig(fig, path, dpi=100)
    finally:
        plt.close(fig)
    return path


def add_parser(sub):
    """The ``demo`` subcommand on a subparsers object."""
    p = sub.add_parser("demo", help="animate an unseen body with the shipped checkpoint; "
                                    "writes npz + PNG")
    add_demo_arguments(p)
    return p
