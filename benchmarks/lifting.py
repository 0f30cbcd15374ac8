"""2D keypoints lifted by geometry and animated by the 3D model, beside the 2D model.

    python benchmarks/lifting.py bank                    # writes smf_lite/assets/pose_bank_small.npz
    python benchmarks/lifting.py evaluate                # writes benchmarks/results/lifting_small/

``bank``: the pose bank of `smf_lite.models.lifting` from the training split of a dataset
(one frame in two of every training clip), written atomically.

``evaluate``: on the unseen-motion and unseen-body splits, and on the unseen motions
turned 90 and 180 degrees (`data_tools.views.TurnedSequence`: the dataset's camera rule
sees the turned motion) and played backwards, four methods are scored against the ground
truth with every metric of `smf_lite.evaluation`: the 3D model on the true 3D keypoints
(the ceiling), the 2D checkpoint on the 2D keypoints, and ``lifted``: the same 2D
keypoints lifted (`lift_keypoints`, with the dataset's camera and the body's rest
keypoints) and animated by the 3D model. Also the lifted keypoints' own error (cm,
centred per frame, and placed). Writes ``summary.json``, ``summary.md`` and
``side_on_kick.png`` (ground truth / 3D / 2D / lifted on a kick turned 90 degrees, seen
from the camera's side, so that depth is what one sees).

The lifting is deterministic and the 3D model one checkpoint: the figures carry no seed
spread of their own; the 3D model's spread over training seeds is in ``per_frame_small``.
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

from smf_lite.io import atomic_savefig, atomic_write_text
from smf_lite.io.checkpoint import ASSETS
from smf_lite.models.lifting import CameraPlacedSMF, LiftedSMF, PoseBank, lift_keypoints

BANK = ASSETS / "pose_bank_small.npz"
COLUMNS = ("L2-V", "Placement", "Shape", "L2-J", "L2-N", "Vol worst", "Bone-len", "Foot slide",
           "Accel")


class Backwards:
    """A sequence played backwards (every per-frame array reversed in time)."""

    _TIMED = ("vertices", "skinned_vertices", "keypoints", "keypoints_2d", "root_translation")

    def __init__(self, sequence):
        self._s = sequence

    def __getattr__(self, name):
        value = getattr(self._s, name)
        if name in self._TIMED and value is not None:
            return np.ascontiguousarray(np.asarray(value)[::-1])
        return value


def run_bank(args) -> int:
    from data_tools.dataset import load_dataset

    ds = load_dataset(args.data, progress=False)
    train = list(ds.split("train"))
    bank = PoseBank.from_keypoints([s.keypoints for s in train], ds.keypoint_names)
    path = bank.save(args.out)
    print(f"wrote {path}: {len(bank)} poses of {len(train)} training clips of {ds.root}")
    return 0


def _keypoint_errors(bank, seqs) -> dict:
    shape, placed = [], []
    for s in seqs:
        Y = lift_keypoints(s.keypoints_2d, s.camera, s.rest_keypoints, bank)
        X = np.asarray(s.keypoints)
        placed.append(100 * np.linalg.norm(Y - X, axis=-1).mean())
        centred = (Y - Y.mean(1, keepdims=True)) - (X - X.mean(1, keepdims=True))
        shape.append(100 * np.linalg.norm(centred, axis=-1).mean())
    return {"keypoints, centred (cm)": float(np.mean(shape)),
            "keypoints, placed (cm)": float(np.mean(placed))}


def _render(seq, methods, path: Path, frames=4):
    """Ground truth and each method on a few frames, seen from the camera's right side."""
    import matplotlib.pyplot as plt

    from smf_lite.viz.render import default_camera, render_mesh

    T = len(seq.keypoints)
    ts = np.linspace(0, T - 1, frames).round().astype(int)
    rows = {"ground truth": np.asarray(seq.vertices)}
    for name, m in methods.items():
        rows[name] = np.asarray(m(seq))
    cam = np.asarray(seq.camera.position) - np.asarray(seq.camera.target)
    side = np.cross([0.0, 0.0, 1.0], cam)            # 90 degrees round from the camera
    view = default_camera(np.concatenate([X[ts] for X in rows.values()]).reshape(-1, 3),
                          direction=tuple(side / np.linalg.norm(side)))
    fig, axes = plt.subplots(len(rows), frames, figsize=(2.2 * frames, 2.6 * len(rows)))
    for r, (name, X) in enumerate(rows.items()):
        for c, t in enumerate(ts):
            img = render_mesh(X[t], seq.faces, camera=view, window_size=(240, 300))
            axes[r, c].imshow(img)
            axes[r, c].set_xticks([])
            axes[r, c].set_yticks([])
            if c == 0:
                axes[r, c].set_ylabel(name)
            if r == 0:
                axes[r, c].set_title(f"frame {t}")
    turned = getattr(seq, "degrees", None)  # a data_tools.views.TurnedSequence says how far
    how = f", turned {turned:g} degrees" if turned else ""
    fig.suptitle(f"{seq.motion}{how}: seen from the camera's side")
    fig.tight_layout()
    atomic_savefig(fig, path, dpi=80)
    plt.close(fig)


def _shown(path) -> str:
    """A path as the results show it: relative to the repository when inside it, else its
    file name (no machine's folders in a results file)."""
    p = Path(path).resolve()
    return str(p.relative_to(ROOT)) if p.is_relative_to(ROOT) else p.name


def run_evaluate(args) -> int:
    from data_tools.dataset import load_dataset
    from smf_lite.evaluation import evaluate_methods
    from smf_lite.models import SMF

    torch.set_num_threads(max(1, args.threads))
    ds = load_dataset(args.data, progress=False)
    bank = PoseBank.load(args.bank)
    m3 = SMF.load(args.checkpoint_3d).eval()
    m2 = SMF.load(args.checkpoint_2d).eval()
    methods = {"3D model, 3D keypoints": m3, "2D model": m2,
               "2D model, placed by the camera": CameraPlacedSMF(m2),
               "lifted, 3D model": LiftedSMF(m3, bank)}
    unseen = list(ds.split("unseen_motion"))
    cases = {"unseen_motion": unseen, "unseen_shape": list(ds.split("unseen_shape")),
             "unseen_motion turned 90": [s.turned(90) for s in unseen],
             "unseen_motion turned 180": [s.turned(180) for s in unseen],
             "unseen_motion backwards": [Backwards(s) for s in unseen]}
    out = Path(args.out)
    summary = {"data": Path(str(ds.root)).name, "bank": _shown(args.bank), "bank_poses": len(bank),
               "checkpoint_3d": _shown(args.checkpoint_3d),
               "checkpoint_2d": _shown(args.checkpoint_2d), "cases": {}}
    for name, seqs in cases.items():
        t0 = time.perf_counter()
        res = evaluate_methods(methods, seqs, progress=False)["methods"]
        row = {m: {k: res[m]["mean"].get(k) for k in COLUMNS} for m in methods}
        row["lifted keypoints"] = _keypoint_errors(bank, seqs)
        row["sequences"] = len(seqs)
        summary["cases"][name] = row
        print(f"{name}: {len(seqs)} sequences, {time.perf_counter() - t0:.0f} s", flush=True)
    kick = next(s for s in unseen if "kick" in s.motion).turned(90)

    def rest(s):  # a 3D model on the keypoint rig also reads the rest keypoints
        return {"rest_keypoints": s.rest_keypoints} if m3.needs_rest_keypoints else {}

    _render(kick, {"3D model": lambda s: m3.animate(s.rest_vertices, s.faces, s.keypoints, **rest(s)),
                   "2D model": lambda s: m2.animate(s.rest_vertices, s.faces, s.keypoints_2d),
                   "lifted": LiftedSMF(m3, bank).animate_sequence}, out / "side_on_kick.png")
    atomic_write_text(out / "summary.json", json.dumps(summary, indent=1))
    atomic_write_text(out / "summary.md", _markdown(summary))
    print(_markdown(summary))
    return 0


def _markdown(summary) -> str:
    lines = [("2D keypoints: the 2D model, and the same keypoints lifted by geometry "
             "(`smf_lite.models.lifting`) and animated by the 3D model; the 3D model on the "
             "true 3D keypoints beside them. From `python benchmarks/lifting.py evaluate`."), ""]
    for case, row in summary["cases"].items():
        lines += [f"**{case}** ({row['sequences']} sequences)", "",
                  "| method | " + " | ".join(COLUMNS) + " |",
                  "|---|" + "---|" * len(COLUMNS)]
        for m, vals in row.items():
            if isinstance(vals, dict) and "L2-V" in vals:
                lines.append(f"| {m} | " + " | ".join(
                    "" if vals[k] is None else f"{vals[k]:.2f}" for k in COLUMNS) + " |")
        base, lifted = row["3D model, 3D keypoints"], row["lifted, 3D model"]
        kp = row["lifted keypoints"]
        lines += ["", (f"Lifted / 3D: Shape {lifted['Shape'] / base['Shape']:.2f}x, L2-V "
                  f"{lifted['L2-V'] / base['L2-V']:.2f}x; 2D model / 3D: Shape "
                  f"{row['2D model']['Shape'] / base['Shape']:.2f}x. Lifted keypoints: "
                  f"{kp['keypoints, centred (cm)']:.2f} cm centred per frame, "
                  f"{kp['keypoints, placed (cm)']:.2f} cm placed."), ""]
    return "\n".join(lines)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = p.add_subparsers(dest="command", required=True)
    b = sub.add_parser("bank", help="write the pose bank from a dataset's training split")
    b.add_argument("--data", default="small")
    b.add_argument("--out", default=str(BANK))
    e = sub.add_parser("evaluate", help="the 2D model against lifting + the 3D model")
    e.add_argument("--data", default="small")
    e.add_argument("--bank", default=str(BANK))
    e.add_argument("--checkpoint-3d", default=str(ASSETS / "smf_small.pt"))
    e.add_argument("--checkpoint-2d", default=str(ASSETS / "smf_small_2d.pt"))
    e.add_argument("--out", default=str(ROOT / "benchmarks" / "results" / "lifting_small"))
    e.add_argument("--threads", type=int, default=1)
    args = p.parse_args(argv)
    return run_bank(args) if args.command == "bank" else run_evaluate(args)


if __name__ == "__main__":
    raise SystemExit(main())
