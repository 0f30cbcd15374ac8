"""Figures of the kinetic-code / per-frame deformation lesson, measured in one run.

    python benchmarks/kinetic_and_deformation.py --checkpoint runs/smf_small.pt \
        --baseline runs/smf_small_nocodes.pt [--preset small] [--json OUT.json]

1. Kinetic-code reconstruction error per motion category, seen (train split) vs unseen
   (unseen-motion split), like the paper's Table 3 (mean per-keypoint error, cm).
2. L2-V / L2-dV / L2-J / L2-N of f_D with kinetic codes (``--checkpoint``) and with raw
   keypoint displacements (``--baseline``, trained with ``--no-kinetic-codes``) on the
   unseen-motion split (``smf_lite.evaluation``).
3. The checkpoint's training time (stored in it by ``python -m smf_lite train``).
4. Frames per second of ``SMF.animate``: at learning resolution, and at Anny's full
   resolution with the coarse-to-fine trick (predict on the learning mesh, give each full
   face its parent face's Jacobian, solve Poisson on the full mesh) beside the naive full
   run (f_D on every full face), with the quality of each against the lifted ground truth.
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

from smf_lite.evaluation import evaluate_methods, metrics
from smf_lite.evaluation.reconstruction import reconstruction_table
from smf_lite.evaluation.results import markdown_table
from smf_lite.geometry import FineMesh
from smf_lite.models import SMF


def _timed(fn, repeat=3):
    best = float("inf")
    out = None
    for _ in range(repeat):
        t0 = time.perf_counter()
        out = fn()
        best = min(best, time.perf_counter() - t0)
    return best, out


def speed(model: SMF, seq, frames: int) -> dict:
    """Frames per second at learning and full resolution (one-time preparation apart)."""
    kp = torch.as_tensor(np.asarray(seq.keypoints[:frames]), dtype=torch.float32)
    T = kp.shape[0]
    res = {"frames": T}
    t0 = time.perf_counter()
    ctx = model.prepare(seq.rest_vertices, seq.faces)
    res["learning_prepare_s"] = time.perf_counter() - t0
    sec, _ = _timed(lambda: model.animate(None, None, kp, context=ctx))
    res["learning_faces"] = int(ctx.n_faces)
    res["learning_fps"] = T / sec

    mesh = seq.mesh
    Vf = np.asarray(seq.full_rest_vertices, dtype=np.float64)
    Ff = mesh.full_faces
    t0 = time.perf_counter()
    fine = FineMesh.prepare(Vf, Ff, mesh.face_parent, ctx.vertices.numpy(), ctx.faces.numpy())
    res["full_trick_prepare_s"] = time.perf_counter() - t0
    res["full_faces"] = len(Ff)

    def trick():
        return model.animate(None, None, kp, context=ctx, fine=fine)

    model.eval()
    sec, X_trick = _timed(trick)
    res["full_trick_fps"] = T / sec

    t0 = time.perf_counter()
    ctx_full = model.prepare(Vf, Ff)
    res["full_naive_prepare_s"] = time.perf_counter() - t0
    sec, X_naive = _timed(lambda: model.animate(None, None, kp, context=ctx_full), repeat=1)
    res["full_naive_fps"] = T / sec

    # quality against the ground truth lifted to full resolution (the dataset stores the
    # learning resolution; lifting = barycentric interpolation on the coarse surface)
    gt_full = mesh.lift_vertices(np.asarray(seq.vertices[:frames]))
    X_coarse = model.animate(None, None, kp, context=ctx).numpy()
    res["L2-V_cm_learning_lifted"] = metrics.l2_v(mesh.lift_vertices(X_coarse), gt_full, 100)
    res["L2-V_cm_full_trick"] = metrics.l2_v(X_trick.numpy(), gt_full, 100)
    res["L2-V_cm_full_naive"] = metrics.l2_v(X_naive.numpy(), gt_full, 100)
    return res


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--checkpoint", default="smf_lite/assets/smf_small.pt")
    p.add_argument("--baseline", default=None, help="checkpoint trained --no-kinetic-codes")
    p.add_argument("--preset", default="small")
    p.add_argument("--data", default=None)
    p.add_argument("--frames", type=int, default=120, help="frames for the speed runs")
    p.add_argument("--max-sequences", type=int, default=None)
    p.add_argument("--json", default=None)
    p.add_argument("--threads", type=int, default=1)
    args = p.parse_args(argv)
    torch.set_num_threads(args.threads)
    from data_tools.dataset import load_dataset

    ds = load_dataset(args.data or args.preset)
    model, extra = SMF.load(args.checkpoint, return_extra=True)
    out = {"checkpoint": args.checkpoint, "torch_threads": torch.get_num_threads()}

    print("## 1. kinetic-code reconstruction error (mean per keypoint, cm)\n")
    seen = reconstruction_table(model.kinetic, ds.split("train"))
    unseen = reconstruction_table(model.kinetic, ds.split("unseen_motion"))
    print("| split | " + " | ".join(list(seen) + list(unseen)) + " |")
    print("|---" * (1 + len(seen) + len(unseen)) + "|")
    print("| seen / unseen | " + " | ".join(f"{v:.3f}" for v in
                                           list(seen.values()) + list(unseen.values())) + " |")
    print(f"\nmean seen {np.mean(list(seen.values())):.3f} cm, "
          f"mean unseen {np.mean(list(unseen.values())):.3f} cm\n")
    out["reconstruction_cm"] = {"seen": seen, "unseen": unseen}

    print("## 2. f_D with and without kinetic codes, unseen-motion split\n")
    methods = {"f_D + kinetic codes": model}
    if args.baseline:
        methods["f_D + raw displacements (NJF-style)"] = SMF.load(args.baseline)
    seqs = list(ds.split("unseen_motion"))[: args.max_sequences]
    results = evaluate_methods(methods, seqs, progress=False)
    print(markdown_table(results))
    out["unseen_motion"] = results

    print("\n## 3. training time of the checkpoint\n")
    out["training"] = {k: extra.get(k) for k in ("command", "wall_seconds", "stage_seconds",
                                                 "torch_threads", "train_sequences")}
    print(json.dumps(out["training"], indent=1))
    if args.baseline:
        _, bextra = SMF.load(args.baseline, return_extra=True)
        out["training_baseline"] = {k: bextra.get(k) for k in ("command", "wall_seconds")}
        print(json.dumps(out["training_baseline"], indent=1))

    print("\n## 4. animate speed (1 thread)\n")
    seq = next(s for s in ds.split("unseen_motion"))
    sp = speed(model, seq, args.frames)
    out["speed"] = sp
    for k, v in sp.items():
        print(f"{k:28s} {v:.3f}" if isinstance(v, float) else f"{k:28s} {v}")
    if args.json:
        from smf_lite.io import atomic_write_text

        atomic_write_text(args.json, json.dumps(out, indent=1, default=float))
        print(f"wrote {args.json}")
    return out


if __name__ == "__main__":
    main()
