"""Train every method of `smf_lite.ablations` on one dataset preset and produce the tables.

    python benchmarks/ablation_table.py --preset small --out runs/ablations

1. trains the six methods (`smf_lite.ablations.SWITCHES`) with shared early stages
   (`train_methods`) and writes one checkpoint per method, ``OUT/<method>.pt``;
2. runs the evaluation command on them, exactly as a user would::

       python -m smf_lite evaluate --checkpoint OUT/<method>.pt ... --split unseen-motion \\
           --json OUT/unseen_motion.json --markdown OUT/unseen_motion.md
       ... --split unseen-shape ...
       ... --split long --long-frames 4000 --drift-plot OUT/drift.png

3. prints the wall time of each part (``OUT/timings.json``);
4. measures what the correction does (``OUT/correction_effect.json``): for each SMF method
   beside its per-frame twin (same trunk, same stage-3 crops) the mean stage-3 loss over
   the last 50 steps, and on the first unseen-motion sequence the mean norm of the
   correctives beside f_D's Jacobian error.

Interrupted runs resume (every stage checkpoints under ``OUT/stages``). Uses one torch
thread by default: the machine this was written on has 2 cores shared with others.
On two cores, train two groups of methods at once (groups that share no stage), then
evaluate them all::

    python benchmarks/ablation_table.py --no-eval --methods njf_per_frame smf_no_codes smf_2d &
    python benchmarks/ablation_table.py --no-eval --methods per_frame_codes smf_3d \
        smf_3d_state_feedback
    wait
    python benchmarks/ablation_table.py --skip-train
"""
from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import time
from pathlib import Path

import torch

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from smf_lite.ablations import SWITCHES, StageSteps, train_methods
from smf_lite.io import atomic_write_text


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--preset", default="small", help="dataset preset (tiny, small, full)")
    p.add_argument("--data", default=None, help="dataset folder (default: the preset's cache)")
    p.add_argument("--out", default="runs/ablations", help="output folder")
    p.add_argument("--methods", nargs="+", default=list(SWITCHES), choices=list(SWITCHES))
    p.add_argument("--kinetic-steps", type=int, default=StageSteps.kinetic)
    p.add_argument("--deformation-steps", type=int, default=StageSteps.deformation)
    p.add_argument("--end-to-end-steps", type=int, default=StageSteps.end_to_end)
    p.add_argument("--end-to-end-frames", type=int, default=StageSteps.end_to_end_frames)
    p.add_argument("--long-frames", type=int, default=4000)
    p.add_argument("--skip-train", action="store_true", help="evaluate existing checkpoints")
    p.add_argument("--no-eval", action="store_true", help="train and save checkpoints only")
    p.add_argument("--threads", type=int, default=1)
    args = p.parse_args(argv)
    torch.set_num_threads(args.threads)

    from data_tools.dataset import load_dataset
    from smf_lite.__main__ import main as smf_main

    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    timings = {}
    steps = StageSteps(kinetic=args.kinetic_steps, deformation=args.deformation_steps,
                       end_to_end=args.end_to_end_steps, end_to_end_frames=args.end_to_end_frames)
    if not args.skip_train:
        dataset = load_dataset(args.data or args.preset)
        train = list(dataset.split("train"))
        t0 = time.perf_counter()
        models = train_methods(args.methods, train, steps=steps, out_dir=out / "stages")
        timings["train_seconds"] = time.perf_counter() - t0
        for name, (model, info) in models.items():
            model.save(out / f"{name}.pt", extra={"method": name, "seconds": info["seconds"],
                                                  "steps": dataclasses.asdict(steps),
                                                  "preset": args.preset})
            timings[f"train_{name}"] = info["seconds"]
        print(f"trained {len(models)} methods in {timings['train_seconds'] / 60:.1f} min")
    if args.no_eval:
        return 0
    if args.skip_train:  # the training times the checkpoints recorded
        from smf_lite.models import SMF

        for name in args.methods:
            _, extra = SMF.load(out / f"{name}.pt", return_extra=True)
            timings[f"train_{name}"] = extra.get("seconds")
            timings["steps"] = extra.get("steps")
    else:
        timings["steps"] = dataclasses.asdict(steps)

    ckpts = [f"{n}={out / f'{n}.pt'}" for n in args.methods]
    common = [a for c in ckpts for a in ("--checkpoint", c)] + ["--preset", args.preset,
                                                                "--threads", str(args.threads)]
    if args.data:
        common += ["--data", args.data]
    for split in ("unseen-motion", "unseen-shape"):
        tag = split.replace("-", "_")
        t0 = time.perf_counter()
        smf_main(["evaluate", *common, "--split", split, "--json", str(out / f"{tag}.json"),
                  "--markdown", str(out / f"{tag}.md")])
        timings[f"evaluate_{tag}_seconds"] = time.perf_counter() - t0
    long_methods = [n for n in ("njf_per_frame", "per_frame_codes", "smf_3d") if n in args.methods]
    t0 = time.perf_counter()
    smf_main(["evaluate", *[a for n in long_methods for a in ("--checkpoint", f"{n}={out / f'{n}.pt'}")],
              "--preset", args.preset, "--threads", str(args.threads), "--split", "long",
              "--long-frames", str(args.long_frames), "--json", str(out / "long.json"),
              "--drift-plot", str(out / "drift.png")])
    timings["evaluate_long_seconds"] = time.perf_counter() - t0
    effect = correction_effect(out, args.methods, args.data or args.preset)
    atomic_write_text(out / "correction_effect.json", json.dumps(effect, indent=1))
    print(json.dumps(effect, indent=1))
    atomic_write_text(out / "timings.json", json.dumps(timings, indent=1))
    print(json.dumps(timings, indent=1))
    return 0


TWINS = {"smf_no_codes": "njf_per_frame", "smf_3d": "per_frame_codes",
         "smf_3d_state_feedback": "per_frame_codes"}
"""SMF method -> the per-frame method trained from the same trunk on the same crops."""


def correction_effect(out: Path, methods, data, last: int = 50) -> dict:
    """Stage-3 loss of each SMF method beside its per-frame twin, and corrective sizes."""
    from data_tools.dataset import load_dataset
    from smf_lite.models import SMF

    def final_loss(name):
        path = out / "stages" / f"{name}_end_to_end_last.pt"
        if not path.is_file():
            return None
        history = torch.load(path, weights_only=False)["history"]
        return float(sum(h["loss"] for h in history[-last:]) / len(history[-last:]))

    def norm(J):  # mean Frobenius norm per face and frame
        return float(J.flatten(-2).norm(dim=-1).mean())

    seq = load_dataset(data).split("unseen_motion")[0]
    report = {"last_steps": last, "sequence": seq.id, "methods": {}}
    for name, twin in TWINS.items():
        if name not in methods or twin not in methods:
            continue
        model = SMF.load(out / f"{name}.pt")
        kp = seq.keypoints if model.config.keypoint_dim == 3 else seq.keypoints_2d
        with torch.no_grad():
            ctx = model.prepare(seq.rest_vertices, seq.faces)
            posed, _ = model.posed_jacobians(ctx, model.check_keypoints(kp))
            corrected = model.correction(posed, ctx.J0)
            gt = ctx.solver.jacobians(torch.as_tensor(seq.vertices, dtype=torch.float32))
        report["methods"][name] = {
            "twin": twin, "loss": final_loss(name), "twin_loss": final_loss(twin),
            "corrective_norm": norm(corrected.correctives),
            "posed_jacobian_error": norm(posed - gt),
            "corrected_jacobian_error": norm(corrected.jacobians - gt)}
    return report


if __name__ == "__main__":
    raise SystemExit(main())
