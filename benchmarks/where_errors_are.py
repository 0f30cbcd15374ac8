"""Where the per-frame error is: by body region and by how far the pose is from rest.

    python benchmarks/where_errors_are.py --checkpoint smf=smf_lite/assets/smf_small.pt \\
        [--checkpoint NAME=CKPT ...] [--preset small] [--out benchmarks/results/where_errors_small]

For the keypoint rig, each checkpoint and two references through the same Poisson solve:

* ``gt_jacobians``: the ground truth's own Jacobians (J = G X_gt) solved and placed like
  SMF places a mesh (the area-weighted centroid on the keypoints' centroid, plus the true
  gap): what is left is the solve's own error, zero up to float round-off, so every
  centimetre of a model's error is its Jacobians or its placement;
* ``rig_jacobians``: the rig's Jacobians (J = G X_rig) through the solve, placed at the
  rig's centroid: the rig as a Jacobian field, what SMF's rig prior starts from.

Every vertex belongs to the region of the bone with the largest skinning weight in the rig
(``head``, ``torso``, ``arms``, ``hands``, ``legs``, ``feet``). Per method and split:
L2-V per region, and L2-V per frame binned by the frame's largest bone swing from the rest
pose (degrees). Written: ``regions.json``, ``regions.md`` and ``regions.png``.
"""
from __future__ import annotations

import argparse
import itertools
import json
import sys
from pathlib import Path

import numpy as np
import torch

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from smf_lite.geometry.keypoint_rig import KeypointRig
from smf_lite.geometry.mesh_context import area_weighted_centroid
from smf_lite.io import atomic_savefig, atomic_write_text
from smf_lite.models import SMF

REGIONS = {
    "head": ("neck", "head"),
    "hands": ("hand.L", "hand.R"),
    "arms": ("shoulder.L", "elbow.L", "wrist.L", "shoulder.R", "elbow.R", "wrist.R"),
    "feet": ("toe.L", "heel.L", "toe.R", "heel.R"),
    "legs": ("knee.L", "ankle.L", "knee.R", "ankle.R"),
    "torso": ("spine", "chest", "hip.L", "hip.R"),
}
"""Region -> the child keypoints of its bones (a bone is named by its child)."""
ANGLE_BINS = (0, 30, 60, 90, 120, 180)
SPLITS = ("unseen_motion", "unseen_shape")


def vertex_regions(rig: KeypointRig, binding) -> np.ndarray:
    """(n,) region index (into REGIONS) of each vertex: its strongest bone's region."""
    child = [c for _, c in rig.bones]
    strongest = binding.bone_index[np.arange(len(binding.weights)), binding.weights.argmax(1)]
    region_of_bone = np.array([next(i for i, names in enumerate(REGIONS.values()) if c in names)
                               for c in child])
    return region_of_bone[strongest]


def largest_swing_degrees(rig: KeypointRig, rest_keypoints, keypoints) -> np.ndarray:
    """(T,) the largest angle any bone direction makes with its rest direction."""
    head, tail = zip(*[(rig.keypoint_names.index(a), rig.keypoint_names.index(b))
                       for a, b in rig.bones])
    d0 = rest_keypoints[list(tail)] - rest_keypoints[list(head)]
    d = keypoints[:, list(tail)] - keypoints[:, list(head)]
    cos = (d * d0).sum(-1) / (np.linalg.norm(d, axis=-1) * np.linalg.norm(d0, axis=-1) + 1e-12)
    return np.degrees(np.arccos(np.clip(cos, -1, 1))).max(axis=1)


def through_solve(model_ctx, X, anchor) -> np.ndarray:
    """Solve G X (float64) and put the area-weighted centroid on ``anchor`` (T, 3)."""
    solver = model_ctx.solver
    J = solver.jacobians(torch.as_tensor(X, dtype=torch.float64))
    Y = solver.solve(J) + model_ctx.rest_offsets.double()
    w = model_ctx.vertex_weights.double()
    Y = Y - area_weighted_centroid(Y, w)[:, None]
    return (Y + torch.as_tensor(anchor, dtype=torch.float64)[:, None]).numpy()


def predictions(seq, models: dict, rig: KeypointRig, ctx) -> dict:
    """Method name -> (T, n, 3) prediction on one sequence."""
    X_gt = np.asarray(seq.vertices, dtype=np.float64)
    w = ctx.vertex_weights.double()
    out = {}
    binding = rig.bind(seq.rest_vertices, seq.rest_keypoints)
    X_rig = rig.pose(binding, seq.keypoints)
    out["keypoint_rig"] = X_rig
    out["gt_jacobians"] = through_solve(ctx, X_gt, area_weighted_centroid(
        torch.as_tensor(X_gt), w).numpy())
    out["rig_jacobians"] = through_solve(ctx, X_rig, area_weighted_centroid(
        torch.as_tensor(X_rig), w).numpy())
    for name, model in models.items():
        out[name] = model.animate(seq.rest_vertices, seq.faces, seq.keypoints,
                                  rest_keypoints=seq.rest_keypoints)
    return out


def measure(dataset, models: dict, split: str, max_sequences: int | None) -> dict:
    rig = KeypointRig(list(dataset.keypoint_names))
    probe = next(iter(models.values()))
    sums: dict = {}
    bins: dict = {}
    seqs = list(dataset.split(split))[:max_sequences]
    for seq in seqs:
        ctx = probe.prepare(seq.rest_vertices, seq.faces, seq.rest_keypoints)
        region = vertex_regions(rig, rig.bind(seq.rest_vertices, seq.rest_keypoints))
        swing = largest_swing_degrees(rig, np.asarray(seq.rest_keypoints, np.float64),
                                      np.asarray(seq.keypoints, np.float64))
        which_bin = np.clip(np.digitize(swing, ANGLE_BINS) - 1, 0, len(ANGLE_BINS) - 2)
        X_gt = np.asarray(seq.vertices, dtype=np.float64)
        for name, X in predictions(seq, models, rig, ctx).items():
            err = 100 * np.linalg.norm(np.asarray(X, np.float64) - X_gt, axis=-1)   # (T, n) cm
            s = sums.setdefault(name, {r: [0.0, 0] for r in REGIONS})
            for i, r in enumerate(REGIONS):
                e = err[:, region == i]
                s[r][0] += float(e.sum())
                s[r][1] += e.size
            b = bins.setdefault(name, [[0.0, 0] for _ in ANGLE_BINS[:-1]])
            per_frame = err.mean(axis=1)
            for k in range(len(ANGLE_BINS) - 1):
                b[k][0] += float(per_frame[which_bin == k].sum())
                b[k][1] += int((which_bin == k).sum())
    return {"sequences": len(seqs),
            "regions": {n: {r: (v[0] / v[1] if v[1] else None) for r, v in s.items()}
                        for n, s in sums.items()},
            "by_swing": {n: [(v[0] / v[1] if v[1] else None) for v in b] for n, b in bins.items()},
            "frames_per_bin": [v[1] for v in next(iter(bins.values()))]}


def markdown(results: dict) -> str:
    lines = []
    for split, res in results["splits"].items():
        lines += [f"**{split}** ({res['sequences']} sequences): L2-V (cm) per region", "",
                  "| method | " + " | ".join(REGIONS) + " |", "|---|" + "---|" * len(REGIONS)]
        for name, reg in res["regions"].items():
            lines.append(f"| {name} | " + " | ".join(
                "" if reg[r] is None else f"{reg[r]:.2f}" for r in REGIONS) + " |")
        labels = [f"{a}-{b}" for a, b in itertools.pairwise(ANGLE_BINS)]
        lines += ["", f"**{split}**: L2-V (cm) per frame, binned by the frame's largest bone "
                      "swing from rest (degrees; frames per bin: "
                      + ", ".join(str(n) for n in res["frames_per_bin"]) + ")", "",
                  "| method | " + " | ".join(labels) + " |", "|---|" + "---|" * len(labels)]
        for name, b in res["by_swing"].items():
            lines.append(f"| {name} | " + " | ".join("" if v is None else f"{v:.2f}" for v in b)
                         + " |")
        lines.append("")
    return "\n".join(lines).rstrip() + "\n"


def figure(results: dict, path: Path) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    splits = list(results["splits"])
    fig, axes = plt.subplots(1, len(splits), figsize=(6 * len(splits), 3.6), squeeze=False)
    for ax, split in zip(axes[0], splits):
        reg = results["splits"][split]["regions"]
        names = [n for n in reg if n != "gt_jacobians"]
        width = 0.8 / len(names)
        x = np.arange(len(REGIONS))
        for i, n in enumerate(names):
            ax.bar(x + i * width, [reg[n][r] or 0 for r in REGIONS], width, label=n)
        ax.set_xticks(x + 0.4 - width / 2, list(REGIONS))
        ax.set_ylabel("L2-V (cm)")
        ax.set_title(split)
        ax.legend(fontsize=7)
    fig.tight_layout()
    atomic_savefig(fig, path, dpi=110)
    plt.close(fig)


def main(argv=None) -> int:
    import data_tools

    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--checkpoint", action="append", required=True, metavar="NAME=CKPT")
    p.add_argument("--preset", default="small")
    p.add_argument("--max-sequences", type=int, default=None)
    p.add_argument("--out", default="benchmarks/results/where_errors_small")
    p.add_argument("--threads", type=int, default=1)
    args = p.parse_args(argv)
    torch.set_num_threads(args.threads)
    models = {}
    for item in args.checkpoint:
        name, _, path = item.rpartition("=")
        models[name or Path(path).stem] = SMF.load(path)
    dataset = data_tools.load_dataset(args.preset)
    results = {"command": "python benchmarks/where_errors_are.py " + " ".join(argv or sys.argv[1:]),
               "units": "cm", "regions": {r: list(v) for r, v in REGIONS.items()},
               "swing_bins_degrees": list(ANGLE_BINS),
               "splits": {s: measure(dataset, models, s, args.max_sequences) for s in SPLITS}}
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    atomic_write_text(out / "regions.json", json.dumps(results, indent=1))
    atomic_write_text(out / "regions.md", markdown(results))
    figure(results, out / "regions.png")
    print(markdown(results))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
