"""Does the temporal correction pay? Stage 3 with several seeds on one per-frame model.

    python benchmarks/correction_seeds.py [--start-from smf_lite/assets/smf_small.pt]
                                          [--seeds 0 1 2] [--out runs/correction_seeds]
                                          [--skip-train]

Each seed S trains the default correction on the per-frame checkpoint, exactly what
``python -m smf_lite train --preset small --correction --start-from CKPT --seed S`` does
(its springs first, then the rest; f_D frozen: the per-frame model is the same for every
seed, so the comparison isolates the correction, and its spread is the correction's own:
initial weights and the order of clips and crops).
Every model and its per-frame twin are evaluated on the unseen-motion split; the paired
differences over seeds and sequences get 95% bootstrap intervals (``smf_lite.evaluation.ranking``).
A trunk's own seed spread is not in here: ``benchmarks/ablation_table.py`` trains whole
methods per seed.

The shipped run, ``--out runs/correction_seeds`` on small, is in
``benchmarks/results/correction_seeds_small/`` (its JSON and markdown; the checkpoints are
left out, seed 0's is ``smf_lite/assets/smf_small_full.pt``). Writes ``OUT/seed<S>.pt`` (and its stage checkpoints under ``OUT/seed<S>.work``),
``OUT/seed<S>/unseen_motion.json``, ``OUT/ranking.md`` and ``OUT/ranking.json``.
Two cores: train the seeds at once (``--seeds 0`` & ``--seeds 1`` & ``--seeds 2``, one
thread each), then ``--skip-train`` with all seeds.
"""
from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import torch

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from smf_lite.io import atomic_write_text

METRICS = ("L2-V", "L2-dV", "Accel", "Dyn-part", "Shape", "Vol worst")
RANKED = METRICS[:5]
"""Compared with intervals (lower is better; the volume ratio is only summarised)."""
PER_FRAME, FULL = "per_frame", "with_correction"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--start-from", default=str(ROOT / "smf_lite/assets/smf_small.pt"))
    ap.add_argument("--preset", default="small")
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    ap.add_argument("--out", default="runs/correction_seeds")
    ap.add_argument("--skip-train", action="store_true", help="only evaluate and rank")
    ap.add_argument("--threads", type=int, default=1)
    args = ap.parse_args(argv)
    torch.set_num_threads(args.threads)

    from data_tools.dataset import load_dataset
    from smf_lite.evaluation import evaluate_methods
    from smf_lite.evaluation.ranking import comparison_table, paired_difference, seed_summary
    from smf_lite.evaluation.results import load_results, save_results
    from smf_lite.models import SMF
    from smf_lite.training.recipes import TRAINING_PRESETS, train_correction

    out = Path(args.out)
    dataset = load_dataset(args.preset, build_if_missing=True)
    per_frame = SMF.load(args.start_from)
    timings = {}
    if not args.skip_train:
        train = list(dataset.split("train"))
        for seed in args.seeds:
            t0 = time.perf_counter()
            model, _ = train_correction(SMF.load(args.start_from), train,
                                        TRAINING_PRESETS[args.preset],
                                        out_dir=str(out / f"seed{seed}.work"), seed=seed)
            model.save(out / f"seed{seed}.pt", extra={"seed": seed,
                                                      "start_from": Path(args.start_from).name})
            timings[f"seed{seed}/train_seconds"] = time.perf_counter() - t0

    sequences = list(dataset.split("unseen_motion"))
    results = {}
    for seed in args.seeds:
        path = out / f"seed{seed}" / "unseen_motion.json"
        if path.is_file():
            results[seed] = load_results(path)
            continue
        models = {PER_FRAME: per_frame, FULL: SMF.load(out / f"seed{seed}.pt")}
        t0 = time.perf_counter()
        results[seed] = evaluate_methods(models, sequences, progress=False)
        results[seed]["split"] = "unseen_motion"
        timings[f"seed{seed}/evaluate_seconds"] = time.perf_counter() - t0
        save_results(results[seed], path)
    if len(results) < 2:
        print(f"evaluated seed(s) {sorted(results)}; rank with --skip-train and all seeds")
        return 0

    for seed in args.seeds:  # training time, from the stage checkpoints (any process)
        for stage in ("springs", "correction"):
            path = out / f"seed{seed}.work" / f"stage3_{stage}_last.pt"
            if path.is_file():
                timings[f"seed{seed}/{stage}_seconds"] = float(
                    torch.load(path, map_location="cpu", weights_only=False)["elapsed"])
    summary = {m: {k: seed_summary(results, m, k) for k in METRICS} for m in (PER_FRAME, FULL)}
    comparisons = [paired_difference(results, FULL, PER_FRAME, k) for k in RANKED]
    lines = ["| model | " + " | ".join(METRICS) + " |", "|---|" + "---|" * len(METRICS)]
    for m, rows in summary.items():
        lines.append(f"| {m} | " + " | ".join(f"{s['mean']:.4f} [{s['min']:.4f}, {s['max']:.4f}]"
                                               for s in rows.values()) + " |")
    md = ("\n".join(lines) + f"\n\nMean over stage-3 seeds {sorted(results)} of the mean over "
          f"the {len(sequences)} unseen-motion sequences [lowest, highest seed]; the per-frame "
          f"model is {Path(args.start_from).name}, the same for every seed. Units: L2-V, "
          "Shape, Dyn-part cm; L2-dV cm/frame; Accel cm/frame^2 (30 frames/s); Vol worst a "
          "ratio.\n\n" + comparison_table(comparisons, digits=5) +
          "\n\nA - B: mean paired difference over seeds and sequences; the interval: 95% "
          "bootstrap over seeds and sequences; lower is better.\n")
    atomic_write_text(out / "ranking.md", md)
    atomic_write_text(out / "ranking.json", json.dumps(
        {"seeds": sorted(results), "start_from": Path(args.start_from).name,
         "summary": summary, "comparisons": comparisons, "timings": timings}, indent=1,
        default=float))
    print(md)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
