"""Inference speed of full SMF (kinetic codes + f_D + ANODE correction + Poisson), on a CPU.

    python benchmarks/inference.py [--checkpoint runs/ablations/smf_3d.pt] [--preset small]
                                   [--frames 256] [--threads 1] [--json OUT]

Measures, in one run, frames per second of

* ``learning, windows``   the learning-resolution mesh (about 2.5k faces), f_D on chunks of
                          W frames, the correction window by window, one Poisson solve with
                          all frames as right-hand-side columns (``SMF.animate``);
* ``learning, per-frame`` the same model in a naive loop: f_D one frame per call and one
                          Poisson solve per frame;
* ``full, direct``        everything on the full-resolution Anny body (27,420 faces);
* ``full, via coarse``    the full-resolution trick: predict the Jacobians on the learning
                          mesh, give each full-resolution face its coarse parent's Jacobian
                          and solve Poisson on the full mesh (``animate(fine_...)``);

the one-time per-mesh preparation (features, WKS, factorisation) separately, the time
per stage (codes, f_D, correction, Poisson) of the batched runs, a torch.profiler
summary of the top operators, and the quality cost of the trick: L2-V at full resolution
against the full-resolution ground truth posed by data_tools (and the lifted
learning-resolution prediction for comparison).

Without ``--checkpoint`` an untrained model with the default sizes is timed (speed does
not depend on the weights; the quality numbers then mean nothing and are skipped).
"""
from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np
import torch

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from smf_lite.evaluation import metrics
from smf_lite.evaluation.ablations import ablation_config
from smf_lite.geometry import FineMesh
from smf_lite.models import SMF, SMFConfig


def _best_of(fn, repeats: int) -> float:
    best = float("inf")
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best


@torch.no_grad()
def stage_times(model: SMF, ctx, kp: torch.Tensor) -> dict:
    """Seconds spent in each stage of one batched forward pass."""
    out = {}
    t0 = time.perf_counter()
    motion = model.motion_inputs(kp)  # codes (or displacements), centroid motion, ...
    out["kinetic codes"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    J, offsets, X_rig = model.posed_jacobians(ctx, motion, return_rig=True)  # X_rig: on the rig
    out["f_D"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    if model.correction is not None:  # with the surface it reads, solved here
        J = model.correct(ctx, J, offsets, motion, rig_surface=X_rig)
    out["correction"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    model.solve(ctx, J, motion, offsets, X_rig)
    out["Poisson + placement"] = time.perf_counter() - t0
    return out


def best_stage_times(model: SMF, ctx, kp: torch.Tensor, repeats: int) -> dict:
    """Milliseconds per frame in each stage: after one warm-up pass, the best of
    ``repeats`` passes, stage by stage."""
    stage_times(model, ctx, kp)
    runs = [stage_times(model, ctx, kp) for _ in range(max(1, repeats))]
    return {k: 1000 * min(r[k] for r in runs) / kp.shape[0] for k in runs[0]}


@torch.no_grad()
def naive_loop(model: SMF, ctx, kp: torch.Tensor) -> torch.Tensor:
    """The per-frame loop: f_D one frame per call, one Poisson solve per frame."""
    motion = model.motion_inputs(kp)
    J, offsets, X_rig = model.posed_jacobians(ctx, motion, chunk=1, return_rig=True)
    if model.correction is not None:  # the correction is window by window in any case
        J = model.correct(ctx, J, offsets, motion, rig_surface=X_rig)
    return torch.cat([model.solve(ctx, J[k:k + 1], motion.crop(k, k + 1), offsets[k:k + 1],
                                  None if X_rig is None else X_rig[k:k + 1])
                      for k in range(kp.shape[0])])


def full_resolution_ground_truth(dataset, seq, n_frames: int) -> np.ndarray | None:
    """(T, n_full, 3) ground truth posed by data_tools at full resolution, or None."""
    from data_tools.bodies import anny_model
    from data_tools.build import make_motion
    from data_tools.posing import pose_body
    from data_tools.presets import get_preset, plan_sequences

    preset = get_preset(dataset.manifest["preset"]["name"])
    spec = next((s for s in plan_sequences(preset) if s.id == seq.id), None)
    if spec is None:
        return None
    model = anny_model()
    motion = make_motion(spec, model).frames(0, n_frames)
    return np.asarray(pose_body(model, spec.body.full_phenotype(), motion), dtype=np.float32)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--checkpoint", default=None)
    p.add_argument("--preset", default="small", help="dataset preset for the test sequence")
    p.add_argument("--frames", type=int, default=256, help="frames animated per run")
    p.add_argument("--repeats", type=int, default=2, help="best of this many runs")
    p.add_argument("--threads", type=int, default=1)
    p.add_argument("--json", default=None)
    args = p.parse_args(argv)
    torch.set_num_threads(args.threads)

    from data_tools.dataset import load_dataset

    dataset = load_dataset(args.preset)
    seq = max(dataset.split("unseen_motion"), key=lambda s: s.n_frames)
    if args.checkpoint:
        model = SMF.load(args.checkpoint)
    else:
        model = SMF(ablation_config("smf_3d", SMFConfig(n_keypoints=seq.keypoints.shape[1],
                                                        keypoint_names=list(dataset.keypoint_names))))
        model.kinetic.fit_scale([seq.keypoints])
    model.eval()
    T = args.frames
    reps = -(-T // seq.n_frames)
    kp = torch.as_tensor(np.concatenate([seq.keypoints] * reps)[:T])  # (T, K, 3)
    mesh = seq.mesh
    V, F = seq.rest_vertices, seq.faces
    Vf, Ff, parent = seq.full_rest_vertices, mesh.full_faces, mesh.face_parent
    report = {"frames": T, "threads": args.threads, "checkpoint": args.checkpoint,
              "learning_faces": int(F.shape[0]), "full_faces": int(Ff.shape[0]), "fps": {},
              "prepare_seconds": {}}

    t0 = time.perf_counter()
    ctx = model.prepare(V, F, seq.rest_keypoints)
    report["prepare_seconds"]["learning mesh"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    ctx_full = model.prepare(Vf, Ff, seq.rest_keypoints)
    report["prepare_seconds"]["full mesh"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    fine = FineMesh.prepare(Vf, Ff, parent, ctx.vertices.numpy(), ctx.faces.numpy())
    report["prepare_seconds"]["full via coarse (fine solver)"] = time.perf_counter() - t0

    def via_coarse():
        return model.animate(V, F, kp, context=ctx, fine=fine)

    runs = {
        "learning, windows": lambda: model.animate(V, F, kp, context=ctx),
        "learning, per-frame": lambda: naive_loop(model, ctx, kp),
        "full, via coarse": via_coarse,
        "full, direct": lambda: model.animate(Vf, Ff, kp, context=ctx_full),
    }
    for name, fn in runs.items():
        seconds = _best_of(fn, args.repeats if name != "full, direct" else 1)
        report["fps"][name] = T / seconds
        print(f"{name:22s} {T / seconds:8.1f} frames/s  ({1000 * seconds / T:.1f} ms/frame)")
    report["stages_ms_per_frame"] = {
        "learning": best_stage_times(model, ctx, kp, args.repeats),
        "full, direct": best_stage_times(model, ctx_full, kp, 1),
    }
    for res, stages in report["stages_ms_per_frame"].items():
        print(f"{res}: " + ", ".join(f"{k} {v:.2f} ms" for k, v in stages.items()) + " per frame")

    from torch.profiler import ProfilerActivity, profile

    with profile(activities=[ProfilerActivity.CPU]) as prof:
        via_coarse()
    table = prof.key_averages().table(sort_by="self_cpu_time_total", row_limit=12)
    report["profile_full_via_coarse"] = table
    print("\ntorch.profiler, full resolution via coarse (top operators by self time):")
    print(table)

    if args.checkpoint:
        n = min(T, seq.n_frames)
        gt_full = full_resolution_ground_truth(dataset, seq, n)
        if gt_full is not None:
            kp_n = torch.as_tensor(seq.keypoints[:n])
            Xc = model.animate(V, F, kp_n, context=ctx).numpy()
            quality = {
                "full, via coarse": metrics.l2_v(model.animate(V, F, kp_n, context=ctx,
                                                               fine=fine), gt_full, scale=100),
                "full, direct": metrics.l2_v(model.animate(Vf, Ff, kp_n, context=ctx_full),
                                             gt_full, scale=100),
                "learning, lifted to full": metrics.l2_v(mesh.lift_vertices(Xc), gt_full,
                                                         scale=100),
                "learning (its own ground truth)": metrics.l2_v(Xc, seq.vertices[:n], scale=100),
            }
            report["l2_v_cm"] = quality
            report["quality_sequence"] = {"id": seq.id, "frames": n}
            print("\nL2-V (cm) against the full-resolution ground truth, "
                  f"{seq.motion} on {seq.body}, {n} frames:")
            for k, v in quality.items():
                print(f"  {k:32s} {v:.3f}")
    if args.json:
        from smf_lite.io import atomic_write_text

        atomic_write_text(args.json, json.dumps(report, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
