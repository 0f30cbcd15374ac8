"""Per-frame quality of SMF: learning curves, seeds, the error split, robustness, overfit.

    python benchmarks/per_frame_quality.py train --seed 1 --out runs/quality
    python benchmarks/per_frame_quality.py evaluate --checkpoint smf_lite/assets/smf_small.pt \
        runs/quality/seed1.pt runs/quality/seed2.pt [--out benchmarks/results/per_frame_small]
    python benchmarks/per_frame_quality.py overfit

``train`` runs exactly what ``python -m smf_lite train --preset small --seed S`` runs
(``smf_lite.training.recipes.train_smf`` with ``TRAINING_PRESETS["small"]``) and also records
learning curves: every ``--every`` steps of stage 2, L2-V on a fixed subset of training and
of unseen-motion sequences (every ``--every`` steps of stage 1, the autoencoder's
reconstruction error on both). It writes ``<out>/seed<S>.pt`` and ``<out>/curves_seed<S>.json``.

``evaluate`` takes one checkpoint per seed and reports, per split (train subset,
unseen_motion, unseen_shape): the seed mean and spread (min, max) of the paper's four
metrics and of the quality metrics of ``smf_lite.evaluation`` (volume ratio, bone-length
error, foot sliding) and the **error split** (global placement: distance between
predicted and true centroids; local shape: L2-V after moving both to their centroids), the
ratio to
the keypoint rig (``smf_lite.evaluation.baselines``), and **robustness** on the unseen-motion split:
the input turned by 90 and 180 degrees about the vertical, played backwards, with 1 cm of
keypoint noise, and twice slower (every input change applied to the ground truth too).
It writes ``summary.json``, ``summary.md`` and ``curves.png`` to ``--out``.

``overfit`` trains the full model (stage 1 and stage 2) on one body and one sequence and
reports its L2-V on that sequence: if this cannot go under 0.5 cm, something in the
architecture, the loss or the data path is wrong (``tests/test_overfit.py`` runs it).
"""
from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import time
from pathlib import Path

import numpy as np
import torch

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from smf_lite.evaluation import error_split, metrics, quality
from smf_lite.io import atomic_savefig, atomic_write_text
from smf_lite.models import SMF, SMFConfig
from smf_lite.training.recipes import TRAINING_PRESETS, TrainingPreset, train_smf
from smf_lite.training.trainer import Callback

SPLITS = ("train", "unseen_motion", "unseen_shape")
TRAIN_STRIDE = 8  # every 8th training sequence is scored (22 of 176 on small)


def _dataset(data):
    from data_tools.dataset import load_dataset

    return load_dataset(data, build_if_missing=data in ("tiny", "small"), progress=False)


def _l2v(model, seqs) -> float:
    errs = []
    for s in seqs:
        X = model.animate(s.rest_vertices, s.faces, np.asarray(s.keypoints, np.float32),
                          rest_keypoints=s.rest_keypoints)
        errs.append(metrics.l2_v(X, s.vertices, scale=100))
    return float(np.mean(errs))


class CurveRecorder(Callback):
    """Every ``every`` steps: L2-V (stage 2) or reconstruction error (stage 1), cm, on a
    few training and unseen-motion sequences."""

    def __init__(self, model, train, unseen, every):
        self.model, self.train, self.unseen, self.every = model, train, unseen, every
        self.rows = []

    def on_step_end(self, trainer, step, logs):
        if step % self.every and step != trainer.config.max_steps:
            return
        from smf_lite.evaluation.reconstruction import reconstruction_error

        stage = trainer.config.name
        was = self.model.training
        self.model.eval()
        with torch.no_grad():
            if stage.startswith("stage1"):
                row = {s: 100 * float(np.mean([reconstruction_error(
                    self.model.kinetic, torch.as_tensor(np.asarray(q.keypoints)))
                    for q in seqs])) for s, seqs in (("train", self.train),
                                                     ("unseen_motion", self.unseen))}
            else:
                row = {"train": _l2v(self.model, self.train),
                       "unseen_motion": _l2v(self.model, self.unseen)}
        self.model.train(was)
        if stage.startswith("stage1"):
            self.model.kinetic.train(was)
        self.rows.append({"stage": stage, "step": step, **row})
        print(f"{stage} step {step}: {row}", flush=True)


def run_train(args):
    torch.set_num_threads(args.threads)
    ds = _dataset(args.data)
    train = list(ds.split("train"))
    names = list(ds.keypoint_names)
    preset = TRAINING_PRESETS[args.preset]
    config = SMFConfig(n_keypoints=len(names), keypoint_names=names)
    torch.manual_seed(args.seed)
    model = SMF(config)
    curve = CurveRecorder(model, train[::TRAIN_STRIDE * 4],
                          list(ds.split("unseen_motion"))[::4], args.every)
    out = Path(args.out)
    t0 = time.perf_counter()
    result = train_smf(model, train, preset, out_dir=str(out / f"seed{args.seed}.work"),
                       progress=False, callbacks=[curve], seed=args.seed)
    seconds = time.perf_counter() - t0
    model.save(out / f"seed{args.seed}.pt", extra={
        "method": "per_frame_codes", "seed": args.seed, "preset": args.preset,
        "training_preset": dataclasses.asdict(preset), "wall_seconds": seconds,
        "stage_seconds": {k: v.elapsed for k, v in result.items()
                          if k in ("kinetic", "deformation") and v is not None},
        "command": "python benchmarks/per_frame_quality.py " + " ".join(sys.argv[1:])})
    atomic_write_text(out / f"curves_seed{args.seed}.json",
                      json.dumps({"seed": args.seed, "wall_seconds": seconds,
                                  "rows": curve.rows}, indent=1))
    print(f"seed {args.seed}: {seconds:.0f} s -> {out / f'seed{args.seed}.pt'}")


# ----------------------------------------------------------------------------- evaluate
def _turn(points, degrees):
    a = np.radians(degrees)
    Q = np.array([[np.cos(a), -np.sin(a), 0], [np.sin(a), np.cos(a), 0], [0, 0, 1]])
    return (np.asarray(points, np.float64) @ Q.T).astype(np.float32)


def _slower(x, factor=2):
    """Linear interpolation to ``factor`` times as many frames."""
    x = np.asarray(x, np.float64)
    t = np.linspace(0, len(x) - 1, factor * (len(x) - 1) + 1)
    i = np.minimum(t.astype(int), len(x) - 2)
    w = (t - i).reshape(-1, *([1] * (x.ndim - 1)))
    return ((1 - w) * x[i] + w * x[i + 1]).astype(np.float32)


VARIANTS = {
    "as given": lambda kp, gt, rng: (kp, gt),
    "turned 90 deg": lambda kp, gt, rng: (_turn(kp, 90), _turn(gt, 90)),
    "turned 180 deg": lambda kp, gt, rng: (_turn(kp, 180), _turn(gt, 180)),
    "backwards": lambda kp, gt, rng: (kp[::-1].copy(), gt[::-1].copy()),
    "noise 1 cm": lambda kp, gt, rng: (kp + 0.01 * rng.standard_normal(kp.shape).astype(
        np.float32), gt),
    "2x slower": lambda kp, gt, rng: (_slower(kp), _slower(gt)),
}


def _method_rows(model, seqs) -> dict:
    from smf_lite.evaluation import evaluate_methods

    res = evaluate_methods({"m": model}, seqs, progress=False)["methods"]["m"]
    return {k: v for k, v in res["mean"].items() if isinstance(v, (int, float))}


def _robustness(model, seqs, seed=0) -> dict:
    rng = np.random.default_rng(seed)
    out = {}
    for name, change in VARIANTS.items():
        errs, vols = [], []
        for s in seqs:
            kp, gt = change(np.asarray(s.keypoints, np.float32), np.asarray(s.vertices), rng)
            X = model.animate(s.rest_vertices, s.faces, kp, rest_keypoints=s.rest_keypoints)
            errs.append(metrics.l2_v(X, gt, scale=100))
            vols.append(float(quality.volume_ratios(X, gt, s.faces).min()))
        out[name] = {"L2-V": float(np.mean(errs)), "Vol worst": float(np.min(vols))}
    return out


def _seed_stats(values) -> dict:
    v = np.asarray(values, dtype=float)
    return {"mean": float(v.mean()), "min": float(v.min()), "max": float(v.max()),
            "per_seed": v.tolist()}


def run_evaluate(args):
    from smf_lite.evaluation import baseline_methods

    torch.set_num_threads(args.threads)
    ds = _dataset(args.data)
    seqs = {"train": list(ds.split("train"))[::TRAIN_STRIDE],
            "unseen_motion": list(ds.split("unseen_motion")),
            "unseen_shape": list(ds.split("unseen_shape"))}
    rig = baseline_methods(["keypoint_rig"], list(ds.keypoint_names))["keypoint_rig"]
    models = [SMF.load(c) for c in args.checkpoint]
    summary = {"checkpoints": [str(c) for c in args.checkpoint], "dataset": str(ds.root),
               "splits": {}}
    for split, ss in seqs.items():
        t0 = time.perf_counter()
        per_seed = [_method_rows(m, ss) for m in models]
        rig_row = _method_rows(rig, ss)
        keys = [k for k in per_seed[0] if k not in ("frames", "Foot contacts", "fps")]
        stats = {k: _seed_stats([r[k] for r in per_seed]) for k in keys}
        summary["splits"][split] = {
            "sequences": len(ss), "smf": stats,
            "keypoint_rig": {k: rig_row.get(k) for k in keys},
            "ratio_to_rig_L2-V": stats["L2-V"]["mean"] / rig_row["L2-V"],
            "seconds": time.perf_counter() - t0}
        print(split, {k: round(v["mean"], 3) for k, v in stats.items()}, flush=True)
    t0 = time.perf_counter()
    robust = [_robustness(m, seqs["unseen_motion"][::2]) for m in models]
    summary["robustness_unseen_motion"] = {
        name: {k: _seed_stats([r[name][k] for r in robust]) for k in robust[0][name]}
        for name in VARIANTS}
    summary["robustness_seconds"] = time.perf_counter() - t0
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    atomic_write_text(out / "summary.json", json.dumps(summary, indent=1))
    atomic_write_text(out / "summary.md", _markdown(summary))
    curves = sorted(Path(p).parent / f"curves_{Path(p).stem}.json" for p in args.checkpoint)
    curves = [c for c in curves if c.is_file()]
    if curves:
        _plot_curves(curves, out / "curves.png")
    print(_markdown(summary))


def _fmt(s) -> str:
    if s is None:
        return "-"
    if isinstance(s, dict):
        return f"{s['mean']:.2f} [{s['min']:.2f}, {s['max']:.2f}]"
    return f"{s:.2f}"


def _markdown(summary) -> str:
    n = len(summary["checkpoints"])
    keys = ["L2-V", "L2-dV", "L2-J", "L2-N", "Placement", "Shape", "Vol mean",
            "Vol worst", "Bone-len", "Foot slide"]
    lines = [f"Seed mean [min, max] over {n} checkpoint(s); keypoint rig beside it.", "",
             "| split | method | " + " | ".join(keys) + " |",
             "|---" * (len(keys) + 2) + "|"]
    for split, s in summary["splits"].items():
        lines.append(f"| {split} | SMF | " + " | ".join(_fmt(s["smf"].get(k)) for k in keys)
                     + " |")
        lines.append(f"| {split} | keypoint rig | "
                     + " | ".join(_fmt(s["keypoint_rig"].get(k)) for k in keys) + " |")
    lines += ["", ("Robustness on unseen motions (every change applied to the ground truth "
                   "too): L2-V cm, worst-frame volume ratio"), "",
              "| input | L2-V | Vol worst |", "|---|---|---|"]
    for name, r in summary["robustness_unseen_motion"].items():
        lines.append(f"| {name} | {_fmt(r['L2-V'])} | {_fmt(r['Vol worst'])} |")
    return "\n".join(lines) + "\n"


def _plot_curves(paths, png):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(10, 3.5))
    for p in paths:
        rows = json.loads(Path(p).read_text())["rows"]
        seed = json.loads(Path(p).read_text())["seed"]
        for ax, stage in zip(axes, ("stage1", "stage2")):
            r = [x for x in rows if x["stage"].startswith(stage)]
            for split, ls in (("train", "-"), ("unseen_motion", "--")):
                ax.plot([x["step"] for x in r], [x[split] for x in r], ls,
                        label=f"seed {seed} {split}")
    axes[0].set_title("stage 1: keypoint reconstruction (cm)")
    axes[1].set_title("stage 2: L2-V (cm)")
    for ax in axes:
        ax.set_xlabel("step")
        ax.set_yscale("log")
    axes[1].legend(fontsize=7)
    fig.tight_layout()
    atomic_savefig(fig, png, dpi=110)


# ----------------------------------------------------------------------------- overfit
OVERFIT = TrainingPreset("overfit", kinetic_steps=300, deformation_steps=2500,
                         deformation_crop_frames=1,
                         crops_per_batch=8, deformation_lr=3e-3)
"""One body, one sequence: long enough to show the model can fit it."""


def overfit(data="tiny", sequence="mocap_walk", preset: TrainingPreset = OVERFIT,
            seed: int = 0) -> dict:
    """Train the full model on one sequence and return its L2-V (cm) on that sequence."""
    ds = _dataset(data)
    seq = next(s for s in ds.split("train") if sequence in str(s.id))
    names = list(ds.keypoint_names)
    torch.manual_seed(seed)
    model = SMF(SMFConfig(n_keypoints=len(names), keypoint_names=names))
    t0 = time.perf_counter()
    train_smf(model, [seq], preset, progress=False, seed=seed)
    X = model.animate(seq.rest_vertices, seq.faces, np.asarray(seq.keypoints, np.float32),
                      rest_keypoints=seq.rest_keypoints)
    return {"sequence": str(seq.id), "frames": int(seq.n_frames),
            "L2-V": metrics.l2_v(X, seq.vertices, scale=100),
            **error_split(X, seq.vertices),
            "seconds": time.perf_counter() - t0}


RANKED = ("L2-V", "L2-J", "L2-N", "Shape", "Bone-len", "Foot slide", "Vol worst")


def run_rank(args):
    """SMF (one checkpoint per seed) against the keypoint rig on the held-out splits:
    paired differences over seeds and sequences with bootstrap intervals."""
    from data_tools.dataset import load_dataset
    from smf_lite.evaluation import evaluate_methods
    from smf_lite.evaluation.ranking import comparison_table, paired_difference
    from smf_lite.geometry.keypoint_rig import KeypointRig

    torch.set_num_threads(args.threads)
    dataset = load_dataset(args.data)
    rig = KeypointRig(list(dataset.keypoint_names))
    out = {"checkpoints": args.checkpoint, "splits": {}}
    tables = []
    for split in ("unseen_motion", "unseen_shape"):
        seqs = list(dataset.split(split))
        by_seed = {i: evaluate_methods({"smf": SMF.load(c), "keypoint_rig": rig}, seqs,
                                       progress=False)
                   for i, c in enumerate(args.checkpoint)}
        found = [paired_difference(by_seed, "smf", "keypoint_rig", k) for k in RANKED]
        out["splits"][split] = found
        tables.append(f"**{split}** ({len(seqs)} sequences, {len(args.checkpoint)} seeds)\n\n"
                      + comparison_table(found))
    Path(args.out).mkdir(parents=True, exist_ok=True)
    atomic_write_text(Path(args.out) / "ranking.json", json.dumps(out, indent=1))
    text = "\n\n".join(tables) + ("\n\nA - B: mean paired difference (same seed, same "
                                    "sequence); 95% bootstrap over seeds and sequences. Volume "
                                    "ratios: higher is better.\n")
    atomic_write_text(Path(args.out) / "ranking.md", text)
    print(text)


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    sub = p.add_subparsers(dest="cmd", required=True)
    t = sub.add_parser("train")
    t.add_argument("--seed", type=int, required=True)
    t.add_argument("--out", default="runs/quality")
    t.add_argument("--preset", default="small", choices=sorted(TRAINING_PRESETS))
    t.add_argument("--data", default="small")
    t.add_argument("--every", type=int, default=1000)
    t.add_argument("--threads", type=int, default=1)
    e = sub.add_parser("evaluate")
    e.add_argument("--checkpoint", nargs="+", required=True)
    e.add_argument("--data", default="small")
    e.add_argument("--out", default="benchmarks/results/per_frame_small")
    e.add_argument("--threads", type=int, default=1)
    r = sub.add_parser("rank", help="paired differences against the keypoint rig")
    r.add_argument("--checkpoint", nargs="+", required=True)
    r.add_argument("--data", default="small")
    r.add_argument("--out", default="benchmarks/results/per_frame_small")
    r.add_argument("--threads", type=int, default=1)
    o = sub.add_parser("overfit")
    o.add_argument("--data", default="tiny")
    o.add_argument("--out", default=None, help="also write <out>/overfit.json")
    o.add_argument("--threads", type=int, default=1)
    args = p.parse_args(argv)
    if args.cmd == "train":
        run_train(args)
    elif args.cmd == "evaluate":
        run_evaluate(args)
    elif args.cmd == "rank":
        run_rank(args)
    else:
        torch.set_num_threads(args.threads)
        result = overfit(args.data)
        print(json.dumps(result, indent=1))
        if args.out:
            atomic_write_text(Path(args.out) / "overfit.json", json.dumps(result, indent=1))


if __name__ == "__main__":
    main()
