"""``python -m smf_lite train``: stages 1-2 (and with ``--correction`` stage 3) on a
dataset, resumable, seeded, on one process or several under ``torchrun``; writes the
checkpoint with the command and the training record in its ``extra``."""
from __future__ import annotations

import dataclasses
import datetime
import os
import sys
import time
from pathlib import Path

from .common import load_dataset, load_model

__all__ = ["add_parser", "add_train_arguments", "run_train"]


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
    p.add_argument("--rig", action="store_true",
                   help="3D: f_D starts from the keypoint rig (DeformationConfig(rig_prior=True)) "
                        "and learns what the rig gets wrong; animating then needs the rest "
                        "keypoints (--annotation, or placed from the sample body's)")
    p.add_argument("--rig-weights", choices=["distance", "heat"], default="distance",
                   help="with --rig: the rig's skinning weights, inverse distance to the bones "
                        "or diffused over the surface from the bone each vertex sees from "
                        "inside the body (DeformationConfig.rig_weights)")
    p.add_argument("--rig-screen", type=float, default=None, metavar="METRES",
                   help="with --rig: the Poisson solve is screened toward the rig's posed "
                        "surface, which holds it beyond about this length while f_D's "
                        "Jacobians shape it below (DeformationConfig.rig_screen; default off)")
    p.add_argument("--keep-area", action="store_true",
                   help="f_D's rotation and stretch keep each face's area "
                        "(DeformationConfig(keep_area=True)): a shape change only")
    p.add_argument("--stretch-weight", type=float, default=None, metavar="W",
                   help="stage 2 adds W times the stretch loss, each face's metric J^T J "
                        "against the ground truth's (default: the preset's, 0.1 for 2D "
                        "keypoints, 0 for 3D)")
    p.add_argument("--volume-weight", type=float, default=None, metavar="W",
                   help="stage 2 adds W times the volume loss, (V / V_gt - 1)^2 per frame "
                        "(default: the preset's, 0)")
    p.add_argument("--velocity-weight", type=float, default=None, metavar="W",
                   help="stage 2 adds W times the velocity loss, the squared error of each "
                        "vertex's step between consecutive frames; its crops are then pairs "
                        "of frames, half as many per step (default: the preset's, 0)")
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
    world = int(os.environ.get("WORLD_SIZE", "1"))
    if world <= 1:
        return 0, 1
    import torch.distributed as dist

    if not dist.is_initialized():  # rank 0 may first build a dataset: a long timeout
        dist.init_process_group("gloo", timeout=datetime.timedelta(hours=3))
    from smf_lite.training.trainer import process_group

    return process_group()


def leave_process_group() -> None:
    """Leave the process group ``torchrun`` started, if any."""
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
    import torch

    from smf_lite import __version__
    from smf_lite.evaluation.ablations import method_name
    from smf_lite.io.meshes import InputError
    from smf_lite.models import SMF, SMFConfig
    from smf_lite.models.config import DeformationConfig
    from smf_lite.training.recipes import TRAINING_PRESETS, train_correction, train_smf

    if args.rig_weights != "distance" and not args.rig:
        raise InputError(f"--rig-weights {args.rig_weights}: chooses the keypoint rig's "
                         "weights, add --rig")
    if args.rig_screen is not None:
        if not args.rig:
            raise InputError(f"--rig-screen {args.rig_screen}: screens the solve toward the "
                             "keypoint rig's surface, add --rig")
        if not 0 < args.rig_screen < float("inf"):
            raise InputError(f"--rig-screen: expected a length > 0 in metres, got "
                             f"{args.rig_screen}")
    torch.set_num_threads(max(1, args.threads))
    t0 = time.perf_counter()
    rank, world = _join_process_group()
    if world > 1 and rank != 0:  # rank 0 builds a missing dataset, the others then read it
        import torch.distributed as dist

        dist.barrier()
    dataset = load_dataset(args.data, args.preset,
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
    if args.stretch_weight is not None:
        if not args.stretch_weight >= 0:
            raise InputError(f"--stretch-weight: expected a weight >= 0, got "
                             f"{args.stretch_weight}")
        field = "stretch_weight_2d" if args.keypoint_dim == 2 else "stretch_weight_3d"
        preset = dataclasses.replace(preset, **{field: args.stretch_weight})
    if args.volume_weight is not None:
        if not args.volume_weight >= 0:
            raise InputError(f"--volume-weight: expected a weight >= 0, got "
                             f"{args.volume_weight}")
        preset = dataclasses.replace(preset, volume_weight=args.volume_weight)
    if args.velocity_weight is not None:
        if not args.velocity_weight >= 0:
            raise InputError(f"--velocity-weight: expected a weight >= 0, got "
                             f"{args.velocity_weight}")
        preset = dataclasses.replace(preset, velocity_weight=args.velocity_weight)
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
                             f"{model.config.keypoint_names[:3]}...; the dataset has "
                             f"{names[:3]}...")
        config = model.config
        model, third = train_correction(model, train, preset, out_dir=str(work),
                                        progress=not args.quiet, seed=args.seed)
        result = {"kinetic": None, "deformation": None, **third}
    else:
        config = SMFConfig(n_keypoints=len(names), keypoint_dim=args.keypoint_dim,
                           keypoint_names=names, use_kinetic_codes=not args.no_kinetic_codes,
                           deformation=DeformationConfig(rig_prior=args.rig,
                                                         rig_weights=args.rig_weights,
                                                         keep_area=args.keep_area,
                                                         rig_screen=args.rig_screen))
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
    if rank == 0:
        model.save(out, extra=extra)
        print(f"wrote {out} ({out.stat().st_size / 1e6:.2f} MB) after {seconds:.0f} s")
    leave_process_group()
    return out


def add_parser(sub):
    """The ``train`` subcommand on a subparsers object."""
    p = sub.add_parser("train", help="train SMF (stage 1 + 2) on a dataset")
    add_train_arguments(p)
    return p
