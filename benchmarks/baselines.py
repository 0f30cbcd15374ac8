"""Baselines without learning beside the shipped checkpoint, with every metric.

    python benchmarks/baselines.py --preset tiny      # or small; --checkpoint CKPT

Methods: ``standing_still`` (the rest mesh moved with the keypoint centroid),
``keypoint_rig`` (smf_lite.evaluation.baselines.KeypointRig: bones between the keypoints, inverse
distance weights, swing + twist, linear blend skinning), ``keypoint_rig_swing`` (the same
rig without twist) and the checkpoint (default: the shipped ``smf_small.pt``). The rig
needs what SMF does not: the keypoints located on the rest mesh and a humanoid bone tree.

Splits: ``unseen_motion`` and ``unseen_shape``. For each: the paper's four metrics per
motion and the quality metrics of ``smf_lite.evaluation`` (volume ratio, bone-length error,
foot sliding, acceleration error, dynamic-part error), written to
``benchmarks/results/baselines_<preset>/<split>.json`` and ``.md``; ``summary.json`` holds
the means, the checkpoint-to-rig ratios and the rig's time per frame; ``side_by_side.png``
shows ground truth / rig / checkpoint on one unseen-motion clip, coloured by the
per-vertex error.
"""
from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

import numpy as np
import torch

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from smf_lite.evaluation import evaluate_methods
from smf_lite.evaluation.baselines import KeypointRig, KeypointRigConfig, StandingStill
from smf_lite.evaluation.results import markdown_table, quality_table, save_results
from smf_lite.io import atomic_savefig, atomic_write_text
from smf_lite.models import SMF

SPLITS = ("unseen_motion", "unseen_shape")


def rig_milliseconds_per_frame(rig: KeypointRig, seq, repeats: int = 5) -> dict:
    """Best-of-``repeats`` time of binding (once per mesh) and posing (per frame)."""
    best_bind = best_pose = float("inf")
    for _ in range(repeats):
        t0 = time.perf_counter()
        binding = rig.bind(seq.rest_vertices, seq.rest_keypoints)
        t1 = time.perf_counter()
        rig.pose(binding, seq.keypoints)
        t2 = time.perf_counter()
        best_bind, best_pose = min(best_bind, t1 - t0), min(best_pose, t2 - t1)
    T = len(seq.keypoints)
    return {"bind_ms": 1e3 * best_bind, "pose_ms_per_frame": 1e3 * best_pose / T,
            "with_bind_ms_per_frame": 1e3 * (best_bind + best_pose) / T, "frames": T,
            "vertices": len(seq.rest_vertices)}


def render_side_by_side(seq, predictions: dict, path: Path, n_frames: int = 5,
                        saturate: float = 15.0) -> Path:
    """Rows: ground truth, then each prediction coloured by its per-vertex error (cm, the
    colour saturates at ``saturate``); columns: evenly spaced frames plus the frame where
    the first prediction errs most."""
    os.environ.setdefault("VTK_DEFAULT_OPENGL_WINDOW", "vtkEGLRenderWindow")  # headless
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from smf_lite.viz import default_camera, render_mesh

    X_gt = np.asarray(seq.vertices)
    F = np.asarray(seq.faces)
    errors = {k: 100 * np.linalg.norm(np.asarray(X) - X_gt, axis=-1) for k, X in predictions.items()}
    first = next(iter(errors.values()))
    frames = list(np.linspace(0, len(X_gt) - 1, n_frames).round().astype(int))
    worst = int(first.mean(1).argmax())
    frames = sorted(set(frames) | {worst})
    clim = (0.0, float(saturate))
    rows = [("ground truth", X_gt, None)] + [(k, np.asarray(X), errors[k])
                                             for k, X in predictions.items()]
    fig, axes = plt.subplots(len(rows), len(frames), figsize=(2.1 * len(frames), 2.6 * len(rows)),
                             squeeze=False)
    for col, k in enumerate(frames):
        camera = default_camera(np.concatenate([r[1][k] for r in rows]),
                                direction=(0.3, -1.0, 0.15), margin=0.8)
        for row, (name, X, err) in enumerate(rows):
            bar = err is not None and col == len(frames) - 1
            img = render_mesh(X[k], F, scalars=None if err is None else err[k], cmap="YlOrRd",
                              clim=clim, camera=camera, window_size=(300, 380),
                              scalar_bar=bar, title="cm" if bar else None)
            ax = axes[row, col]
            ax.imshow(img)
            ax.set_axis_off()
            label = f"{name}, frame {k}" + (" (rig's worst)" if k == worst and row == 1 else "")
            if err is not None:
                label += f"\nmean {err[k].mean():.1f} cm, max {err[k].max():.1f}"
            ax.set_title(label, fontsize=7)
    fig.suptitle(f"{seq.id} ({seq.split}): per-vertex error, colour 0-{clim[1]:.0f} cm "
                 "(saturates)", fontsize=9)
    fig.tight_layout()
    try:
        atomic_savefig(fig, path, dpi=90)
    finally:
        plt.close(fig)
    return path


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--preset", default="tiny", help="dataset preset (tiny, small)")
    p.add_argument("--data", default=None, metavar="DIR", help="dataset folder (default: the preset's cache)")
    p.add_argument("--checkpoint", default=str(ROOT / "smf_lite" / "assets" / "smf_small.pt"))
    p.add_argument("--name", default="smf_small", help="the checkpoint's row name")
    p.add_argument("--out", default=None, help="default benchmarks/results/baselines_<preset>")
    p.add_argument("--max-sequences", type=int, default=None, help="first N of each split")
    p.add_argument("--render", default="auto", metavar="SEQ_ID",
                   help="clip of the side-by-side (default: the first unseen-motion mocap "
                        "clip); 'none' to skip")
    p.add_argument("--threads", type=int, default=1)
    args = p.parse_args(argv)
    torch.set_num_threads(max(1, args.threads))

    from data_tools.dataset import load_dataset  # the benchmark reads a dataset

    dataset = load_dataset(args.data if args.data is not None else args.preset)
    out = Path(args.out or ROOT / "benchmarks" / "results" / f"baselines_{args.preset}")
    names = list(dataset.keypoint_names)
    model = SMF.load(args.checkpoint)
    rig = KeypointRig(names)
    methods = {"standing_still": StandingStill(), "keypoint_rig": rig,
               "keypoint_rig_swing": KeypointRig(names, config=KeypointRigConfig(twist=False)),
               args.name: model}
    summary = {"preset": args.preset, "dataset": str(dataset.root), "checkpoint": args.checkpoint,
               "command": "python benchmarks/baselines.py " + " ".join(argv or sys.argv[1:]),
               "torch_threads": torch.get_num_threads(), "splits": {}}
    for split in SPLITS:
        seqs = list(dataset.split(split))[: args.max_sequences]
        if not seqs:
            print(f"{split}: no sequences, skipped")
            continue
        t0 = time.perf_counter()
        res = evaluate_methods(methods, seqs, progress=False)
        res["split"] = split
        save_results(res, out / f"{split}.json")
        fps = sorted({float(s.fps) for s in seqs})
        text = (f"{split} of `{args.preset}`: {len(seqs)} sequences, "
                f"{sum(len(s.vertices) for s in seqs)} frames at {fps} frames/s\n\n"
                + markdown_table(res, digits=2) + "\n\n" + quality_table(res) + "\n")
        atomic_write_text(out / f"{split}.md", text)
        means = {k: m["mean"] for k, m in res["methods"].items()}
        ratio = {k: means[args.name][k] / means["keypoint_rig"][k]
                 for k in ("L2-V", "L2-dV", "L2-J", "L2-N") if means["keypoint_rig"][k] > 0}
        summary["splits"][split] = {
            "sequences": len(seqs), "frames": sum(len(s.vertices) for s in seqs), "fps": fps,
            "mean": means, f"{args.name}_over_rig": ratio,
            "frames_per_second": {k: m["frames_per_second"] for k, m in res["methods"].items()},
            "seconds": time.perf_counter() - t0}
        print(text)
        print(f"{args.name} / keypoint_rig: " + ", ".join(f"{k} {v:.1f}x" for k, v in ratio.items()))
    first = next(iter(dataset.split(SPLITS[0])))
    summary["rig_timing"] = rig_milliseconds_per_frame(rig, first)
    print("keypoint rig: {bind_ms:.1f} ms to bind a {vertices}-vertex mesh, "
          "{pose_ms_per_frame:.3f} ms per frame to pose".format(**summary["rig_timing"]))
    if args.render != "none":
        if args.render == "auto":
            cands = list(dataset.split("unseen_motion"))
            seq = next((s for s in cands if s.source == "mocap"), cands[0])
        else:
            seq = dataset[args.render]
        preds = {"keypoint_rig": rig.animate_sequence(seq),
                 args.name: model.animate(seq.rest_vertices, seq.faces, seq.keypoints)}
        png = render_side_by_side(seq, preds, out / "side_by_side.png")
        summary["side_by_side"] = {"sequence": seq.id, "png": png.name}
        print(f"wrote {png}")
    atomic_write_text(out / "summary.json", json.dumps(summary, indent=1, default=float))
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
