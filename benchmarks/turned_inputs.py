"""Checkpoints on motions turned to face another way: does the animation survive a turn?

    python benchmarks/turned_inputs.py --checkpoint 2d=smf_lite/assets/smf_small_2d.pt \
        --checkpoint 3d=smf_lite/assets/smf_small.pt [--degrees 0 90 180] [--preset small]

Every sequence of the unseen-motion split is turned as a whole about the vertical axis
through its pelvis's first position (`data_tools.views.TurnedSequence`: ground truth and
3D keypoints turned, the rest mesh not, the 2D keypoints what the dataset's camera rule
sees of the turned motion), so the person faces the camera's side, or away from it,
instead of the front. Each checkpoint animates every turned sequence from its own
keypoints (2D or 3D) and is scored against the turned ground truth: L2-V and the
quality metrics of `smf_lite.evaluation` (mean over sequences, frame-weighted).

Writes ``<out>/turned_inputs_<preset>.json`` and prints a table.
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

COLUMNS = ("L2-V", "Placement", "Shape", "Vol mean", "Vol worst", "Bone-len", "Foot slide")


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--checkpoint", action="append", required=True, metavar="NAME=CKPT",
                   help="a checkpoint to score, named (repeatable)")
    p.add_argument("--degrees", type=float, nargs="+", default=[0.0, 90.0, 180.0])
    p.add_argument("--preset", default="small", help="dataset preset")
    p.add_argument("--out", default=str(ROOT / "benchmarks" / "results"))
    p.add_argument("--threads", type=int, default=1)
    args = p.parse_args(argv)
    torch.set_num_threads(args.threads)

    from data_tools.dataset import load_dataset
    from smf_lite.evaluation import evaluate_methods
    from smf_lite.io import atomic_write_text
    from smf_lite.models import SMF

    paths = {}
    for item in args.checkpoint:
        name, sep, path = item.partition("=")
        if not sep or not name or not path:
            p.error(f"--checkpoint: expected NAME=CKPT, got {item!r}")
        paths[name] = path
    models = {name: SMF.load(path) for name, path in paths.items()}
    sequences = list(load_dataset(args.preset).split("unseen_motion"))
    rows, t0 = [], time.perf_counter()
    for degrees in args.degrees:
        test = [s.turned(degrees) if degrees else s for s in sequences]
        res = evaluate_methods(models, test, progress=False)
        for name, m in res["methods"].items():
            rows.append({"checkpoint": name, "path": paths[name], "degrees": degrees,
                         **{k: m["mean"][k] for k in COLUMNS}})
    out = Path(args.out) / f"turned_inputs_{args.preset}.json"
    atomic_write_text(out, json.dumps({
        "command": "python benchmarks/turned_inputs.py " + " ".join(argv or sys.argv[1:]),
        "split": "unseen_motion", "sequences": len(sequences),
        "units": {"L2-V": "cm", "Placement": "cm", "Shape": "cm", "Vol mean": "ratio",
                  "Vol worst": "ratio (worst frame of all)", "Bone-len": "%",
                  "Foot slide": "cm/frame"},
        "seconds": time.perf_counter() - t0, "rows": rows}, indent=1))
    print("| checkpoint | turned | " + " | ".join(COLUMNS) + " |")
    print("|---|---|" + "---|" * len(COLUMNS))
    for r in rows:
        print(f"| {r['checkpoint']} | {r['degrees']:g} deg | "
              + " | ".join(f"{r[k]:.2f}" for k in COLUMNS) + " |")
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
