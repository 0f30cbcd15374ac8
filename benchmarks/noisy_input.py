"""Noisy keypoints: how much a centimetre of jitter in the input shakes the mesh, and what
the input smoother (`smf_lite.models.smoothing.smooth_keypoints`) gives back.

    python benchmarks/noisy_input.py [--checkpoint per_frame=smf_lite/assets/smf_small.pt \
        --checkpoint full=smf_lite/assets/smf_small_full.pt \
        --checkpoint default=smf_lite/assets/smf_small_rig.pt] [--noise 0.5 1 2] \
        [--draws 1] [--out benchmarks/results/noisy_input_small]

Every unseen-motion sequence of ``small`` is animated by each checkpoint from its clean 3D
keypoints and from the same keypoints with white Gaussian noise of 0.5, 1 and 2 cm per
coordinate added (``--draws`` independent draws per level, the same draw for every
checkpoint), each as it came ("raw") and through the smoother with its noise estimated
from the clip ("smoothed"). Scored against the clean ground truth: the acceleration error
(jitter, cm/frame^2 at 30 frames/s), L2-V (cm) and the lag (frames the mesh trails the
ground truth, `smf_lite.evaluation.quality.lag_frames`).

Intervals: 95% bootstrap over the noise draws and the sequences, paired (the same
sequences and draws on both sides, `smf_lite.evaluation.ranking.paired_difference`); the
checkpoints are the shipped ones, one training run each, so the training seed's spread is
not in them.

Writes ``summary.json``, ``summary.md`` and ``jitter.png`` (the kicking foot of a kick over
time, its height and its acceleration: ground truth, the last checkpoint named from the
noisiest keypoints, raw and smoothed) to ``--out``; ``--redraw`` rewrites ``summary.md``
from ``summary.json`` and redraws the figure, scoring nothing.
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

DEFAULT_CHECKPOINTS = ("per_frame=smf_lite/assets/smf_small.pt",
                       "full=smf_lite/assets/smf_small_full.pt",
                       "default=smf_lite/assets/smf_small_rig.pt")
"""The paper's per-frame and full models, and the default model (f_D on the keypoint rig,
per frame, reading the rest keypoints)."""
FILTERS = ("raw", "smoothed")
METRICS = ("Accel", "L2-V", "Lag")
UNITS = {"Accel": "cm/frame^2", "L2-V": "cm", "Lag": "frames"}


def _score(X, seq) -> dict:
    from smf_lite.evaluation import metrics, quality

    return {"Accel": quality.acceleration_error(X, seq.vertices, scale=100),
            "L2-V": metrics.l2_v(X, seq.vertices, scale=100),
            "Lag": quality.lag_frames(X, seq.vertices)}


def _key(model: str, filt: str, noise_cm: float) -> str:
    return f"{model} | {filt} | {noise_cm:g} cm"


def _sequences(preset: str, stride: int):
    from data_tools.dataset import load_dataset

    return list(load_dataset(preset, build_if_missing=preset in ("tiny", "small"),
                             progress=False).split("unseen_motion"))[::stride]


def _noise(kp, draw: int, index: int):
    """Unit Gaussian noise of draw ``draw`` for sequence ``index`` (the same everywhere)."""
    return np.random.default_rng([draw, index]).standard_normal(kp.shape)


def run(checkpoints: dict, noise_cm, draws: int, preset: str, stride: int = 1):
    """Per-sequence scores, as ``{draw: {"methods": {key: {"per_sequence": [...]}}}}`` (the
    layout `smf_lite.evaluation.ranking` reads)."""
    from smf_lite.models import SMF
    from smf_lite.models.smoothing import estimate_noise, smooth_keypoints

    models = {name: SMF.load(path) for name, path in checkpoints.items()}
    seqs = _sequences(preset, stride)
    levels = [0.0] + [float(n) for n in noise_cm]
    results = {d: {"methods": {}} for d in range(draws)}
    estimates = {n: [] for n in levels}
    for i, seq in enumerate(seqs):
        kp = np.asarray(seq.keypoints, np.float64)
        for d in range(draws):
            unit = _noise(kp, d, i)
            for n in levels:
                if n == 0 and d:  # clean input is the same for every draw
                    for name in models:
                        for f in FILTERS:
                            k = _key(name, f, 0)
                            results[d]["methods"].setdefault(k, {"per_sequence": []})[
                                "per_sequence"].append(results[0]["methods"][k][
                                    "per_sequence"][i])
                    continue
                noisy = kp + 0.01 * n * unit
                sigma = estimate_noise(noisy)[0]  # what smooth_keypoints(noisy) would estimate
                inputs = {"raw": noisy.astype(np.float32),
                          "smoothed": smooth_keypoints(noisy, noise=sigma)}
                if d == 0:
                    estimates[n].append(100 * sigma)
                for name, model in models.items():
                    for f, x in inputs.items():
                        X = model.animate(seq.rest_vertices, seq.faces, x,
                                          rest_keypoints=seq.rest_keypoints)
                        row = {"sequence": seq.id, **_score(X, seq)}
                        results[d]["methods"].setdefault(_key(name, f, n), {
                            "per_sequence": []})["per_sequence"].append(row)
        print(f"{i + 1}/{len(seqs)} {seq.id}", flush=True)
    return seqs, results, estimates


def _summary(results, models, levels, estimates) -> dict:
    from smf_lite.evaluation.ranking import paired_difference

    cells, vs_clean, smoothing, full_vs_pf = [], [], [], []
    for name in models:
        for n in levels:
            for f in FILTERS:
                k = _key(name, f, n)
                rows = [r for d in results.values() for r in d["methods"][k]["per_sequence"]]
                cells.append({"model": name, "filter": f, "noise_cm": n,
                              **{m: float(np.mean([r[m] for r in rows])) for m in METRICS}})
                if n or f != "raw":
                    c = paired_difference(results, k, _key(name, "raw", 0), "Accel")
                    vs_clean.append({"model": name, "filter": f, "noise_cm": n,
                                     "ratio": c["a"] / c["b"], "low": 1 + c["low"] / c["b"],
                                     "high": 1 + c["high"] / c["b"]})
            for m in ("Accel", "L2-V"):
                c = paired_difference(results, _key(name, "smoothed", n), _key(name, "raw", n), m)
                smoothing.append({"model": name, "noise_cm": n, "metric": m, **_slim(c)})
    if len(models) == 2:
        a, b = list(models)[::-1]  # the last named (full) against the first (per-frame)
        for n in levels:
            for f in FILTERS:
                for m in ("Accel", "L2-V"):
                    c = paired_difference(results, _key(a, f, n), _key(b, f, n), m)
                    full_vs_pf.append({"filter": f, "noise_cm": n, "metric": m, **_slim(c)})
    return {"cells": cells, "accel_vs_clean": vs_clean, "smoothed_minus_raw": smoothing,
            "last_minus_first": full_vs_pf,
            "noise_estimate_cm": {f"{n:g}": float(np.mean(v)) for n, v in estimates.items()}}


def _slim(c) -> dict:
    return {k: c[k] for k in ("a", "b", "mean", "low", "high", "verdict")}


def _markdown(s, models, levels, n_seq, draws) -> str:
    lines = [(f"{n_seq} unseen-motion sequences, {draws} noise draws per level; "
             "95% bootstrap intervals over draws and sequences, paired. Accel: acceleration "
             "error, cm/frame^2 (30 frames/s); L2-V cm; Lag: frames the mesh trails the "
             "ground truth. Each checkpoint is one training run: a difference between two "
             "checkpoints carries no training-seed spread."), "",
             "| model | input | noise cm | Accel | Accel / clean raw | L2-V | Lag |",
             "|---|---|---|---|---|---|---|"]
    ratio = {(r["model"], r["filter"], r["noise_cm"]): r for r in s["accel_vs_clean"]}
    for c in s["cells"]:
        r = ratio.get((c["model"], c["filter"], c["noise_cm"]))
        rtxt = f"{r['ratio']:.2f} [{r['low']:.2f}, {r['high']:.2f}]" if r else "1"
        lines.append(f"| {c['model']} | {c['filter']} | {c['noise_cm']:g} | {c['Accel']:.3f} | "
                     f"{rtxt} | {c['L2-V']:.3f} | {c['Lag']:+.2f} |")
    lines += ["", "Smoothed minus raw, same model and noise (negative: the smoother helps):", "",
              "| model | noise cm | metric | raw | smoothed | difference [95%] | verdict |",
              "|---|---|---|---|---|---|---|"]
    for c in s["smoothed_minus_raw"]:
        lines.append(f"| {c['model']} | {c['noise_cm']:g} | {c['metric']} | {c['b']:.3f} | "
                     f"{c['a']:.3f} | {c['mean']:+.3f} [{c['low']:+.3f}, {c['high']:+.3f}] | "
                     f"{_verdict(c, 'smoothed', 'raw')} |")
    if s["last_minus_first"]:
        a, b = list(models)[::-1]
        lines += ["", f"{a} minus {b}, same input (one training run each):", "",
                  f"| input | noise cm | metric | {b} | {a} | difference [95%] | verdict |",
                  "|---|---|---|---|---|---|---|"]
        for c in s["last_minus_first"]:
            lines.append(f"| {c['filter']} | {c['noise_cm']:g} | {c['metric']} | {c['b']:.3f} | "
                         f"{c['a']:.3f} | {c['mean']:+.3f} [{c['low']:+.3f}, {c['high']:+.3f}] "
                         f"| {_verdict(c, a, b)} |")
    est = ", ".join(f"{k} cm -> {v:.2f}" for k, v in s["noise_estimate_cm"].items())
    lines += ["", f"The smoother's noise estimate (mean over sequences, draw 0): {est}."]
    return "\n".join(lines) + "\n"


def _verdict(c, a, b) -> str:
    return {"a lower": f"{a} lower", "b lower": f"{b} lower"}.get(c["verdict"], c["verdict"])


def _plot(checkpoint: str, preset: str, stride: int, noise_cm: float, png):
    """The first kick of the split, animated by ``checkpoint`` from its keypoints with draw
    0 of ``noise_cm`` noise, raw and smoothed (the inputs the run scored): the height of
    the vertex that travels furthest (the kicking foot) and its acceleration over time."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from smf_lite.io import atomic_savefig
    from smf_lite.models import SMF
    from smf_lite.models.smoothing import smooth_keypoints

    model = SMF.load(checkpoint)
    seqs = _sequences(preset, stride)
    i = next((k for k, s in enumerate(seqs) if s.motion == "mocap_kick"), 0)
    seq = seqs[i]
    kp = np.asarray(seq.keypoints, np.float64)
    noisy = kp + 0.01 * noise_cm * _noise(kp, 0, i)
    outs = {f: model.animate(seq.rest_vertices, seq.faces, x, rest_keypoints=seq.rest_keypoints)
            for f, x in (("raw", noisy.astype(np.float32)), ("smoothed", smooth_keypoints(noisy)))}
    gt = np.asarray(seq.vertices)
    v = int(np.argmax(np.linalg.norm(gt.max(0) - gt.min(0), axis=-1)))
    t = np.arange(len(gt))

    def accel(x):
        return 100 * np.linalg.norm(x[2:, v] - 2 * x[1:-1, v] + x[:-2, v], axis=-1)

    fig, axes = plt.subplots(2, 1, figsize=(9, 5.5), sharex=True)
    styles = {"ground truth": ("k", 2.0), f"{Path(checkpoint).stem}, {noise_cm:g} cm noisy "
              "keypoints": ("tab:red", 1.0), "the same keypoints smoothed": ("tab:blue", 1.5)}
    for (label, (color, lw)), x in zip(styles.items(), (gt, outs["raw"], outs["smoothed"])):
        axes[0].plot(t, 100 * x[:, v, 2], color=color, lw=lw, label=label)
        axes[1].plot(t[1:-1], accel(x), color=color, lw=lw, label=label)
    axes[0].set_ylabel("height (cm)")
    axes[1].set_ylabel("acceleration (cm/frame$^2$)")
    axes[0].set_title(f"the kicking foot (vertex {v}) of {seq.id}")
    axes[0].legend(fontsize=8)
    axes[1].set_xlabel("frame (30 frames/s)")
    fig.tight_layout()
    atomic_savefig(fig, png, dpi=110)
    plt.close(fig)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--checkpoint", action="append", default=None, metavar="NAME=CKPT",
                   help="a checkpoint to score, named (repeatable; default: the shipped "
                        "paper's per-frame and full models and the default model)")
    p.add_argument("--noise", type=float, nargs="+", default=[0.5, 1.0, 2.0], metavar="CM")
    p.add_argument("--draws", type=int, default=1, help="noise draws per level")
    p.add_argument("--preset", default="small")
    p.add_argument("--stride", type=int, default=1, help="every n-th unseen-motion sequence")
    p.add_argument("--out", default=str(ROOT / "benchmarks" / "results" / "noisy_input_small"))
    p.add_argument("--threads", type=int, default=1)
    p.add_argument("--redraw", action="store_true",
                   help="only rewrite summary.md from summary.json and redraw jitter.png "
                        "(one sequence, two animations)")
    args = p.parse_args(argv)
    torch.set_num_threads(args.threads)
    paths = {}
    for item in args.checkpoint or DEFAULT_CHECKPOINTS:
        name, sep, path = item.partition("=")
        if not sep or not name or not path:
            p.error(f"--checkpoint: expected NAME=CKPT, got {item!r}")
        paths[name] = str(ROOT / path) if not Path(path).is_absolute() else path
    if any(n <= 0 for n in args.noise):
        p.error(f"--noise: expected levels > 0 cm, got {args.noise}")
    from smf_lite.io import atomic_write_text

    out = Path(args.out)
    figure = (list(paths.values())[-1], args.preset, args.stride, max(args.noise),
              out / "jitter.png")
    if args.redraw:
        summary = json.loads((out / "summary.json").read_text())
        levels = sorted({c["noise_cm"] for c in summary["cells"]})
        atomic_write_text(out / "summary.md", _markdown(
            summary, summary["checkpoints"], levels, summary["sequences"], summary["draws"]))
        _plot(*figure)
        print(f"wrote {out / 'summary.md'} and {figure[-1]}")
        return 0
    t0 = time.perf_counter()
    seqs, results, estimates = run(paths, args.noise, args.draws, args.preset, args.stride)
    levels = [0.0] + list(args.noise)
    summary = _summary(results, paths, levels, estimates)
    summary.update({"command": "python benchmarks/noisy_input.py " + " ".join(
        argv if argv is not None else sys.argv[1:]), "checkpoints": {
            k: str(Path(v).relative_to(ROOT)) if Path(v).is_relative_to(ROOT) else v
            for k, v in paths.items()},
        "sequences": len(seqs), "draws": args.draws, "units": UNITS,
        "seconds": time.perf_counter() - t0, "per_sequence": results})
    atomic_write_text(out / "summary.json", json.dumps(summary, indent=1))
    md = _markdown(summary, paths, levels, len(seqs), args.draws)
    atomic_write_text(out / "summary.md", md)
    _plot(*figure)
    print(md)
    print(f"wrote {out} in {time.perf_counter() - t0:.0f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
