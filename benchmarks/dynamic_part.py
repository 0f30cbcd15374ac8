"""Where the temporal correction acts: its dynamic-part error on the soft vertices during
fast frames, beside the mean over every vertex and frame.

    python benchmarks/dynamic_part.py [--per-frame smf_lite/assets/smf_small.pt] \
        [--full smf_lite/assets/smf_small_full.pt] [--out benchmarks/results/dynamic_part_small]

The data's soft tissue (`data_tools.dynamics`) moves about 0.1 cm averaged over a body and
a clip, and centimetres on a belly or a thigh right after a kick or a landing: the mean
over all vertices hides what the correction does. For every unseen-motion sequence of
``small``, `smf_lite.evaluation.quality.dynamic_regions` picks, from the ground truth alone,
the soft vertices (the 10% whose dynamic part moves most) and the fast frames (the 20%
where the skinned body accelerates most). The dynamic-part error
(`smf_lite.evaluation.quality.dynamic_part_error`: the predicted dynamic part, the full
model minus its own output without the correction, against the ground truth minus the
skinned mesh) is reported on all vertices and frames, on the soft vertices, and on the
soft vertices during fast frames. The per-frame model predicts no dynamic part: its
error is the size of the ground truth's.

Intervals: 95% bootstrap over the sequences, paired. One full-model checkpoint (the
shipped one, stage 3 trained once), so the correction's training-seed spread is not in
them (`benchmarks/correction_seeds.py` measures it on all vertices: 3 seeds).

Writes ``summary.json``, ``summary.md`` and ``soft_vertex.png`` (the dynamic part of the
softest vertex of a jump over time: ground truth, full model) to ``--out``.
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

REGIONS = ("all", "soft", "soft, fast frames")


def _rows(per_frame, full, seqs):
    """Per sequence, per region: the dynamic-part error (cm) of both models."""
    from smf_lite.evaluation.quality import dynamic_part_error, dynamic_regions

    rows = {"per_frame": [], "full": []}
    for i, seq in enumerate(seqs):
        gt, sk = np.asarray(seq.vertices), np.asarray(seq.skinned_vertices)
        soft, fast = dynamic_regions(gt, sk)
        masks = {"all": None, "soft": np.broadcast_to(soft[None], gt.shape[:2]),
                 "soft, fast frames": soft[None] & fast[:, None]}
        X_pf = per_frame.animate(seq.rest_vertices, seq.faces, seq.keypoints)
        X, X_static = full.animate(seq.rest_vertices, seq.faces, seq.keypoints,
                                   return_static=True)
        for name, (pred, static) in (("per_frame", (X_pf, X_pf)), ("full", (X, X_static))):
            rows[name].append({"sequence": seq.id, **{
                r: dynamic_part_error(pred, gt, sk, pred_static=static, scale=100, where=m)
                for r, m in masks.items()}})
        print(f"{i + 1}/{len(seqs)} {seq.id}", flush=True)
    return rows


def _plot(full, seqs, png):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from smf_lite.evaluation.quality import dynamic_regions
    from smf_lite.io import atomic_savefig

    seq = next((s for s in seqs if "jump" in s.motion), seqs[0])
    gt, sk = np.asarray(seq.vertices), np.asarray(seq.skinned_vertices)
    _soft, fast = dynamic_regions(gt, sk)
    v = int(np.argmax(np.sqrt(((gt - sk) ** 2).sum(-1).mean(0))))  # the softest vertex
    X, X_static = full.animate(seq.rest_vertices, seq.faces, seq.keypoints, return_static=True)
    t = np.arange(len(gt))
    fig, axes = plt.subplots(3, 1, figsize=(9, 6.5), sharex=True)
    for ax, axis, name in zip(axes, range(3), "xyz"):
        ax.plot(t, 100 * (gt - sk)[:, v, axis], "k", lw=2, label="ground truth")
        ax.plot(t, 100 * (X - X_static)[:, v, axis], color="tab:blue", lw=1.5,
                label="full model (its correction)")
        ax.axhline(0, color="tab:orange", lw=1, label="per-frame model (none)")
        for k in np.flatnonzero(fast):
            ax.axvspan(k - 0.5, k + 0.5, color="0.9", lw=0)
        ax.set_ylabel(f"{name} offset (cm)")
    axes[0].set_title(f"the softest vertex ({v}) of {seq.motion}: its dynamic part; grey: fast "
                      "frames", fontsize=10)
    axes[0].legend(fontsize=8, loc="upper right")
    axes[-1].set_xlabel("frame (30 frames/s)")
    fig.tight_layout()
    atomic_savefig(fig, png, dpi=110)
    plt.close(fig)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--per-frame", default="smf_lite/assets/smf_small.pt")
    p.add_argument("--full", default="smf_lite/assets/smf_small_full.pt")
    p.add_argument("--preset", default="small")
    p.add_argument("--out", default=str(ROOT / "benchmarks" / "results" / "dynamic_part_small"))
    p.add_argument("--threads", type=int, default=1)
    args = p.parse_args(argv)
    torch.set_num_threads(args.threads)

    from data_tools.dataset import load_dataset
    from smf_lite.evaluation.ranking import paired_difference
    from smf_lite.io import atomic_write_text
    from smf_lite.models import SMF

    t0 = time.perf_counter()
    paths = {"per_frame": args.per_frame, "full": args.full}
    models = {k: SMF.load(v if Path(v).is_absolute() else ROOT / v) for k, v in paths.items()}
    seqs = list(load_dataset(args.preset, build_if_missing=args.preset in ("tiny", "small"),
                             progress=False).split("unseen_motion"))
    rows = _rows(models["per_frame"], models["full"], seqs)
    results = {0: {"methods": {k: {"per_sequence": v} for k, v in rows.items()}}}
    comparisons = [paired_difference(results, "full", "per_frame", r) for r in REGIONS]
    lines = [(f"{len(seqs)} unseen-motion sequences of `{args.preset}`; dynamic-part error in cm "
             "(soft: the 10% of vertices whose ground-truth dynamic part moves most; fast "
             "frames: the 20% where the skinned body accelerates most); 95% bootstrap "
             "interval over the sequences, paired; one full-model checkpoint."), "",
             ("| vertices, frames | per-frame model | full model | full - per-frame [95%] | "
             "relative | verdict |"), "|---|---|---|---|---|---|"]
    for r, c in zip(REGIONS, comparisons):
        verdict = {"a lower": "full lower", "b lower": "per-frame lower"}.get(c["verdict"],
                                                                             c["verdict"])
        lines.append(f"| {r} | {c['b']:.4f} | {c['a']:.4f} | {c['mean']:+.4f} "
                     f"[{c['low']:+.4f}, {c['high']:+.4f}] | {100 * c['relative']:+.1f}% | "
                     f"{verdict} |")
    md = "\n".join(lines) + "\n"
    out = Path(args.out)
    atomic_write_text(out / "summary.md", md)
    atomic_write_text(out / "summary.json", json.dumps({
        "command": "python benchmarks/dynamic_part.py " + " ".join(
            argv if argv is not None else sys.argv[1:]),
        "checkpoints": paths, "sequences": len(seqs), "units": "cm",
        "comparisons": comparisons, "per_sequence": rows,
        "seconds": time.perf_counter() - t0}, indent=1))
    _plot(models["full"], seqs, out / "soft_vertex.png")
    print(md)
    print(f"wrote {out} in {time.perf_counter() - t0:.0f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
