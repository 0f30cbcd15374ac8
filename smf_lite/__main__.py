"""Command line: ``python -m smf_lite {train, animate, evaluate, demo}``.

    python -m smf_lite train --preset tiny|small [--data DIR] [--out CKPT]
    python -m smf_lite animate [--checkpoint CKPT] --mesh REST.obj --keypoints KP.npy \
        --out OUT.npz|.glb|.mp4|.gif [--up y] [--units cm] [--annotation KP.json]
    python -m smf_lite animate --sample --out walk.gif
    python -m smf_lite evaluate --checkpoint CKPT --split unseen-motion|unseen-shape [--json OUT]
    python -m smf_lite demo [--out DIR]

``train``, ``demo`` and ``evaluate`` read a dataset through ``data_tools``, imported here,
at call time: this is the one module of ``smf_lite`` that imports ``data_tools``
(``evaluate``'s table is :mod:`smf_lite.evaluation`, handed the dataset from here).
"""
from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

import numpy as np

from smf_lite.checkpoint import shipped_checkpoint
from smf_lite.cli import animate as animate_command
from smf_lite.cli.animate import SAMPLE_ANNOTATION, SAMPLE_KEYPOINTS, SAMPLE_MESH  # noqa: F401
from smf_lite.cli.common import load_model
from smf_lite.io import atomic_savefig, atomic_savez

SHIPPED_CHECKPOINT = shipped_checkpoint()
"""The pretrained checkpoint the demo and ``animate`` use: the full model, f_D of
``smf_small.pt`` plus the temporal correction (see README: how each was trained)."""


def _load_dataset(data, preset, build_if_missing=False):
    from data_tools.dataset import load_dataset, resolve_dir  # the CLI may read datasets

    if data is not None:
        return load_dataset(data)
    root = resolve_dir(preset)
    if build_if_missing and not (root / "manifest.json").is_file():
        print(f"building the {preset!r} dataset into {root} (once; offline; the tiny preset "
              "takes about 3 minutes the first time, Anny's body model build included, "
              "then about 15 s; progress below)", file=sys.stderr, flush=True)
    return load_dataset(preset, build_if_missing=build_if_missing)


# ----------------------------------------------------------------------------- train
def add_train_arguments(p):
    p.add_argument("--preset", choices=["tiny", "small", "full"], default="tiny",
                   help="dataset preset and matching training length (full: about 5 GB, "
                        "built with python -m data_tools build --preset full)")
    p.add_argument("--data", default=None, metavar="DIR",
                   help="dataset folder (default: the cache folder of --preset, built if missing)")
    p.add_argument("--out", default=None, metavar="CKPT",
                   help="checkpoint to write (default: runs/smf_<preset>.pt)")
    p.add_argument("--work", default=None, metavar="DIR",
                   help="folder for the resumable stage checkpoints (default: <out>.work)")
    p.add_argument("--keypoint-dim", type=int, choices=[2, 3], default=3,
                   help="3D keypoints, or their 2D camera projection")
    p.add_argument("--views", type=int, default=None, metavar="N",
                   help="with --keypoint-dim 2: stages 1-2 see each clip from N sides, the "
                        "motion turned in 360/N degree steps (default: the preset's, 4; "
                        "1: only from the dataset's camera)")
    p.add_argument("--no-kinetic-codes", action="store_true",
                   help="NJF-style baseline: f_D reads raw keypoint displacements")
    p.add_argument("--kinetic-steps", type=int, default=None, help="override stage-1 steps")
    p.add_argument("--deformation-steps", type=int, default=None, help="override stage-2 steps")
    p.add_argument("--correction", action="store_true",
                   help="the full model: after stages 1-2, stage 3 trains the temporal "
                        "correction on the dynamic part (needs a dataset built with soft "
                        "dynamics, the default)")
    p.add_argument("--correction-steps", type=int, default=None,
                   help="override stage-3 steps")
    p.add_argument("--spring-steps", type=int, default=None,
                   help="override the steps of stage 3's springs (fitted first)")
    p.add_argument("--start-from", default=None, metavar="CKPT",
                   help="with --correction: a trained per-frame checkpoint whose stages 1-2 "
                        "are kept; only stage 3 runs (e.g. smf_lite/assets/smf_small.pt)")
    p.add_argument("--threads", type=int, default=1, help="torch threads (shared CPUs: keep 1)")
    p.add_argument("--seed", type=int, default=0,
                   help="seeds the initial weights and the training batches")
    p.add_argument("--quiet", action="store_true", help="no progress bars")


def _join_process_group() -> tuple[int, int]:
    """Under ``torchrun`` (WORLD_SIZE > 1): join the process group (gloo: the stages train
    on CPU tensors) and return (rank, world size); else (0, 1)."""
    import os

    world = int(os.environ.get("WORLD_SIZE", "1"))
    if world <= 1:
        return 0, 1
    import torch.distributed as dist

    if not dist.is_initialized():  # rank 0 may first build a dataset: a long timeout
        import datetime

        dist.init_process_group("gloo", timeout=datetime.timedelta(hours=3))
    from smf_lite.trainer import process_group

    return process_group()


def _leave_process_group() -> None:
    import torch.distributed as dist

    if dist.is_available() and dist.is_initialized():
        dist.destroy_process_group()


def _weight_spread(model) -> float:
    """Largest |weight - rank 0's weight| over all processes (0 when they agree)."""
    import torch
    import torch.distributed as dist

    flat = torch.cat([v.detach().double().flatten() for v in model.state_dict().values()])
    ref = flat.clone()
    dist.broadcast(ref, src=0)
    gap = (flat - ref).abs().max()
    dist.all_reduce(gap, op=dist.ReduceOp.MAX)
    return float(gap)


def run_train(args) -> Path:
    import dataclasses

    import torch

    from smf_lite import __version__
    from smf_lite.ablations import method_name
    from smf_lite.meshio import InputError
    from smf_lite.models import SMF, SMFConfig
    from smf_lite.stages import TRAINING_PRESETS, train_correction, train_smf

    torch.set_num_threads(max(1, args.threads))
    t0 = time.perf_counter()
    rank, world = _join_process_group()
    if world > 1 and rank != 0:  # rank 0 builds a missing dataset, the others then read it
        import torch.distributed as dist

        dist.barrier()
    dataset = _load_dataset(args.data, args.preset,
                            build_if_missing=args.data is None and rank == 0)
    if world > 1 and rank == 0:
        import torch.distributed as dist

        dist.barrier()
    train = list(dataset.split("train"))
    if not train:
        raise ValueError(f"the dataset at {dataset.root} has no training sequences")
    preset = TRAINING_PRESETS[args.preset]
    if args.kinetic_steps is not None:
        preset = dataclasses.replace(preset, kinetic_steps=args.kinetic_steps)
    if args.deformation_steps is not None:
        preset = dataclasses.replace(preset, deformation_steps=args.deformation_steps)
    names = list(dataset.keypoint_names)
    if args.correction_steps is not None:
        preset = dataclasses.replace(preset, correction_steps=args.correction_steps)
    if args.spring_steps is not None:
        preset = dataclasses.replace(preset, spring_steps=args.spring_steps)
    if args.views is not None:
        if args.views < 1:
            raise InputError(f"--views: expected a positive number of sides, got {args.views}")
        preset = dataclasses.replace(preset, views_2d=args.views)
    if world > 1 and preset.correction_crops_per_batch % world:  # one stage-3 crop each
        preset = dataclasses.replace(preset, correction_crops_per_batch=world)
    if world > 1 and (preset.kinetic_batch % world or preset.crops_per_batch % world
                      or (args.correction and preset.spring_clips_per_batch % world)):
        raise ValueError(f"{world} processes: each step's {preset.kinetic_batch} stage-1 "
                         f"sequences, {preset.crops_per_batch} stage-2 crops and "
                         f"{preset.spring_clips_per_batch} spring clips must split evenly; "
                         f"use a number of processes that divides them")
    if args.correction and train[0].skinned_vertices is None:
        raise ValueError(f"--correction: the dataset at {dataset.root} has no skinned_vertices "
                         "(it was built with --dynamics none); stage 3 learns the dynamic part")
    out = Path(args.out or f"runs/smf_{args.preset}.pt")
    work = Path(args.work) if args.work else out.with_suffix(".work")
    if rank == 0:
        print(f"training on {len(train)} sequences of {dataset.root} "
              f"({sum(s.n_frames for s in train)} frames) in {world} process(es); stage "
              f"checkpoints in {work}")
    if args.start_from:  # stages 1-2 are the checkpoint's; stage 3 only
        if not args.correction:
            raise InputError("--start-from: trains stage 3 on a per-frame checkpoint; add "
                             "--correction")
        model = load_model(args.start_from, "--start-from")
        if model.correction is not None:
            raise InputError(f"--start-from: {args.start_from} already has a correction; "
                             f"expected a per-frame checkpoint")
        if list(model.config.keypoint_names) != names:
            raise InputError(f"--start-from: {args.start_from} reads keypoints "
                             f"{model.config.keypoint_names[:3]}...; the dataset has {names[:3]}...")
        config = model.config
        model, third = train_correction(model, train, preset, out_dir=str(work),
                                        progress=not args.quiet, seed=args.seed)
        result = {"kinetic": None, "deformation": None, **third}
    else:
        config = SMFConfig(n_keypoints=len(names), keypoint_dim=args.keypoint_dim,
                           keypoint_names=names, use_kinetic_codes=not args.no_kinetic_codes)
        torch.manual_seed(args.seed)
        model = SMF(config)
        result = train_smf(model, train, preset, out_dir=str(work), progress=not args.quiet,
                           seed=args.seed, correction=args.correction)
        model = result["model"]
    seconds = time.perf_counter() - t0
    method = method_name(model.config) or "custom"
    stages = ("kinetic", "deformation", "springs", "correction")
    extra = {
        "method": method,
        "command": "python -m smf_lite " + " ".join(sys.argv[1:]) if sys.argv else "",
        "preset": args.preset, "seed": args.seed, "dataset": str(dataset.root),
        "train_sequences": len(train), "training_preset": dataclasses.asdict(preset),
        "pose_training_sequences": result.get("pose_sequences"),
        "wall_seconds": seconds,
        "stage_seconds": {k: (v.elapsed if v is not None else 0.0)
                          for k, v in result.items() if k in stages},
        "torch_threads": torch.get_num_threads(), "smf_lite_version": __version__,
        "final_losses": {k: v.history[-1] for k, v in result.items()
                         if k in stages and v is not None and v.history},
        "processes": world,
    }
    if world > 1:  # every process must end with the same weights
        extra["weight_spread_over_processes"] = _weight_spread(model)
        if rank != 0:
            return out
    model.save(out, extra=extra)
    print(f"wrote {out} ({out.stat().st_size / 1e6:.2f} MB) after {seconds:.0f} s")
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
class _Parser(argparse.ArgumentParser):
    """argparse with one-line errors: ``prog: error: what (see prog --help)``."""

    def error(self, message):
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def _fail(prog: str, exc: BaseException) -> None:
    """Print one line for a bad input and exit with status 2."""
    print(f"{prog}: error: {' '.join(str(exc).split())}", file=sys.stderr)
    raise SystemExit(2)


def _dataset_hint(exc: BaseException, args) -> str:
    """One line naming the dataset a command needs and how to get it; other OS errors
    (a full disk, a permission) are raised as they are."""
    from data_tools.dataset import DatasetFileError

    if not isinstance(exc, DatasetFileError):
        raise exc
    preset = getattr(args, "preset", None)
    if getattr(args, "data", None) is None and preset:
        return (f"the {preset!r} dataset is not built ({' '.join(str(exc).split())}); build "
                f"it with `python -m data_tools build --preset {preset}` or pass --preset "
                "tiny (the dataset `demo` builds) or --data DIR")
    return " ".join(str(exc).split())


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="python -m smf_lite",
                     description="Self-supervised Motion Fields, smf_lite: animate any "
                                 "character mesh from keypoints, no rig, no template.")
    sub = parser.add_subparsers(dest="command", required=True)
    add_train_arguments(sub.add_parser("train", help="train SMF (stage 1 + 2) on a dataset"))
    animate_command.add_parser(sub)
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

        prog = "python -m smf_lite evaluate"
        ev = _Parser(prog=prog, description="L2-V, L2-dV, L2-J, L2-N per motion and method")
        add_evaluate_arguments(ev)
        args = ev.parse_args(argv[1:])
        from data_tools.build import cached_long_sequence

        try:
            run_evaluate(args, lambda: _load_dataset(args.data, args.preset),
                         lambda: cached_long_sequence(args.preset, args.long_frames, args.data))
        except (ValueError, FileNotFoundError) as exc:
            _fail(prog, exc)
        except OSError as exc:  # data_tools' DatasetFileError: a dataset not built
            _fail(prog, _dataset_hint(exc, args))  # (other OS errors are re-raised)
        return 0
    args = parser.parse_args(argv)
    run = {"train": run_train, "animate": animate_command.run_animate,
           "demo": run_demo}[args.command]
    try:
        result = run(args)
        _leave_process_group()
    except (ValueError, FileNotFoundError) as exc:
        _fail(f"{parser.prog} {args.command}", exc)
    except OSError as exc:
        _fail(f"{parser.prog} {args.command}", _dataset_hint(exc, args))
    if isinstance(result, dict):
        print(json.dumps({k: v for k, v in result.items()}, indent=None, default=str))
    return 0


if __name__ == "__main__":
    sys.exit(main())
