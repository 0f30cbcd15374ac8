"""Command line: ``python -m smf_lite {train, animate, evaluate, demo}``.

    python -m smf_lite train --preset tiny|small [--data DIR] [--out CKPT]
    python -m smf_lite animate --checkpoint CKPT --mesh REST.obj --keypoints KP.npy --out OUT.npz
    python -m smf_lite evaluate --checkpoint CKPT --split unseen-motion|unseen-shape [--json OUT]
    python -m smf_lite demo [--out DIR]

``train`` and ``demo`` read a dataset through ``data_tools`` (imported here, at call time,
never by the models); ``evaluate`` is :mod:`smf_lite.evaluation`.
"""
from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

import numpy as np

from smf_lite.checkpoint import ASSETS
from smf_lite.io import atomic_savefig, atomic_savez

SHIPPED_CHECKPOINT = ASSETS / "smf_small.pt"
"""The pretrained checkpoint shipped with the package (see README: how it was trained)."""


def _load_dataset(data, preset, build_if_missing=False):
    from data_tools.dataset import load_dataset  # the CLI is allowed to read datasets

    if data is not None:
        return load_dataset(data)
    return load_dataset(preset, build_if_missing=build_if_missing)


# ----------------------------------------------------------------------------- train
def add_train_arguments(p):
    p.add_argument("--preset", choices=["tiny", "small"], default="tiny",
                   help="dataset preset and matching training length")
    p.add_argument("--data", default=None, metavar="DIR",
                   help="dataset folder (default: the cache folder of --preset, built if missing)")
    p.add_argument("--out", default=None, metavar="CKPT",
                   help="checkpoint to write (default: runs/smf_<preset>.pt)")
    p.add_argument("--work", default=None, metavar="DIR",
                   help="folder for the resumable stage checkpoints (default: <out>.work)")
    p.add_argument("--keypoint-dim", type=int, choices=[2, 3], default=3,
                   help="3D keypoints, or their 2D camera projection")
    p.add_argument("--no-kinetic-codes", action="store_true",
                   help="NJF-style baseline: f_D reads raw keypoint displacements")
    p.add_argument("--kinetic-steps", type=int, default=None, help="override stage-1 steps")
    p.add_argument("--deformation-steps", type=int, default=None, help="override stage-2 steps")
    p.add_argument("--threads", type=int, default=1, help="torch threads (shared CPUs: keep 1)")
    p.add_argument("--seed", type=int, default=0,
                   help="seeds the initial weights and the training batches")
    p.add_argument("--quiet", action="store_true", help="no progress bars")


def run_train(args) -> Path:
    import dataclasses

    import torch

    from smf_lite import __version__
    from smf_lite.models import SMF, SMFConfig
    from smf_lite.training import TRAINING_PRESETS, train_smf

    torch.set_num_threads(max(1, args.threads))
    t0 = time.perf_counter()
    dataset = _load_dataset(args.data, args.preset, build_if_missing=args.data is None)
    train = list(dataset.split("train"))
    if not train:
        raise ValueError(f"the dataset at {dataset.root} has no training sequences")
    preset = TRAINING_PRESETS[args.preset]
    if args.kinetic_steps is not None:
        preset = dataclasses.replace(preset, kinetic_steps=args.kinetic_steps)
    if args.deformation_steps is not None:
        preset = dataclasses.replace(preset, deformation_steps=args.deformation_steps)
    names = list(dataset.keypoint_names)
    config = SMFConfig(n_keypoints=len(names), keypoint_dim=args.keypoint_dim,
                       keypoint_names=names, use_kinetic_codes=not args.no_kinetic_codes)
    torch.manual_seed(args.seed)
    model = SMF(config)
    out = Path(args.out or f"runs/smf_{args.preset}.pt")
    work = Path(args.work) if args.work else out.with_suffix(".work")
    print(f"training on {len(train)} sequences of {dataset.root} "
          f"({sum(s.n_frames for s in train)} frames); stage checkpoints in {work}")
    result = train_smf(model, train, preset, out_dir=str(work), progress=not args.quiet,
                       seed=args.seed)
    seconds = time.perf_counter() - t0
    extra = {
        "method": "per_frame_codes" if config.use_kinetic_codes else "njf_per_frame",
        "command": "python -m smf_lite " + " ".join(sys.argv[1:]) if sys.argv else "",
        "preset": args.preset, "seed": args.seed, "dataset": str(dataset.root),
        "train_sequences": len(train), "training_preset": dataclasses.asdict(preset),
        "wall_seconds": seconds,
        "stage_seconds": {k: (v.elapsed if v is not None else 0.0)
                          for k, v in result.items() if k in ("kinetic", "deformation")},
        "torch_threads": torch.get_num_threads(), "smf_lite_version": __version__,
        "final_losses": {k: v.history[-1] for k, v in result.items()
                         if k in ("kinetic", "deformation") and v is not None and v.history},
    }
    model.save(out, extra=extra)
    print(f"wrote {out} ({out.stat().st_size / 1e6:.2f} MB) after {seconds:.0f} s")
    return out


# ----------------------------------------------------------------------------- animate
def add_animate_arguments(p):
    p.add_argument("--checkpoint", default=str(SHIPPED_CHECKPOINT), metavar="CKPT",
                   help="trained model (default: the shipped checkpoint)")
    p.add_argument("--mesh", required=True, metavar="REST.obj",
                   help="the character's rest mesh (any triangle mesh trimesh reads)")
    p.add_argument("--keypoints", required=True, metavar="KP.npy",
                   help="(T, K, D) keypoints in the checkpoint's order (see --list-keypoints)")
    p.add_argument("--out", required=True, metavar="OUT.npz",
                   help="writes vertices (T, n, 3) and faces (m, 3)")
    p.add_argument("--threads", type=int, default=1)


def _read_mesh(path):
    import trimesh

    path = Path(path)
    if not path.is_file():
        raise ValueError(f"--mesh {path}: no such file")
    mesh = trimesh.load(path, process=False, force="mesh")  # keep the vertex order
    V = np.asarray(mesh.vertices, dtype=np.float64)
    F = np.asarray(getattr(mesh, "faces", np.zeros((0, 3))), dtype=np.int64)
    if len(F) == 0:
        raise ValueError(f"--mesh {path}: the file has no faces (a triangle mesh is needed)")
    return V, F


def run_animate(args) -> Path:
    import torch

    from smf_lite.models import SMF

    torch.set_num_threads(max(1, args.threads))
    model = SMF.load(args.checkpoint)
    V, F = _read_mesh(args.mesh)
    kp_path = Path(args.keypoints)
    if not kp_path.is_file():
        raise ValueError(f"--keypoints {kp_path}: no such file")
    kp = np.load(kp_path).astype(np.float32)
    t0 = time.perf_counter()
    X = model.animate(V, F, kp)
    seconds = time.perf_counter() - t0
    out = atomic_savez(args.out, vertices=X.astype(np.float32), faces=F,
                        rest_vertices=V.astype(np.float32))
    print(f"wrote {out}: {X.shape[0]} frames of a {X.shape[1]}-vertex mesh "
          f"({X.shape[0] / seconds:.1f} frames/s including the one-time mesh preparation)")
    return out


# ----------------------------------------------------------------------------- demo
def add_demo_arguments(p):
    p.add_argument("--checkpoint", default=str(SHIPPED_CHECKPOINT), metavar="CKPT")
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
    ckpt = Path(args.checkpoint)
    if not ckpt.is_file():
        raise ValueError(f"--checkpoint {ckpt}: no such file (train one with "
                         "`python -m smf_lite train --preset small --out CKPT`)")
    model = SMF.load(ckpt)
    dataset = _load_dataset(args.data, "tiny", build_if_missing=args.data is None)
    seq = _pick_demo_sequence(dataset, args.sequence)
    kp = seq.keypoints if model.config.keypoint_dim == 3 else seq.keypoints_2d
    t0 = time.perf_counter()
    X = model.animate(seq.rest_vertices, seq.faces, kp)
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


# ----------------------------------------------------------------------------- main
def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="python -m smf_lite",
                                     description="Self-supervised Motion Fields, smf_lite.")
    sub = parser.add_subparsers(dest="command", required=True)
    add_train_arguments(sub.add_parser("train", help="train SMF (stage 1 + 2) on a dataset"))
    add_animate_arguments(sub.add_parser("animate", help="animate a rest mesh with keypoints"))
    ev = sub.add_parser("evaluate", help="the paper's metrics per motion and method",
                        add_help=False)
    ev.add_argument("-h", "--help", action="store_true")
    add_demo_arguments(sub.add_parser("demo", help="animate an unseen body with the shipped "
                                                    "checkpoint; writes npz + PNG"))
    return parser


def main(argv=None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    parser = build_parser()
    if argv and argv[0] == "evaluate":  # its arguments belong to smf_lite.evaluation
        from smf_lite.evaluation import add_evaluate_arguments, run_evaluate

        ev = argparse.ArgumentParser(prog="python -m smf_lite evaluate",
                                     description="L2-V, L2-dV, L2-J, L2-N per motion and method")
        add_evaluate_arguments(ev)
        try:
            run_evaluate(ev.parse_args(argv[1:]))
        except (ValueError, FileNotFoundError) as exc:
            ev.error(str(exc))
        return 0
    args = parser.parse_args(argv)
    run = {"train": run_train, "animate": run_animate, "demo": run_demo}[args.command]
    try:
        result = run(args)
    except (ValueError, FileNotFoundError) as exc:
        parser.error(f"{args.command}: {exc}")
    if isinstance(result, dict):
        print(json.dumps({k: v for k, v in result.items()}, indent=None, default=str))
    return 0


if __name__ == "__main__":
    sys.exit(main())
