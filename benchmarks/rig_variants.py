"""f_D on the keypoint rig, recipe against recipe: the dataset's held-out splits and
notebook 06's characters, one table.

    python benchmarks/rig_variants.py --checkpoint NAME=CKPT [--checkpoint NAME=CKPT ...] \\
        [--preset small] [--out benchmarks/results/rig_variants_small]

Each ``NAME=CKPT`` is a per-frame model trained on the rig (``python -m smf_lite train
--preset small --rig [--stretch-weight W] [--volume-weight W] [--keep-area] --seed S``; the
table prints each checkpoint's command). The keypoint rig itself (distance and bone-heat
weights) and the shipped per-frame model (``smf_lite/assets/smf_small.pt``, no rig) sit
beside them.

* **Dataset** (``unseen_motion``, ``unseen_shape``): the means over sequences of L2-V,
  L2-J, L2-N, the bone-length error, the foot slide and the most faces folded in a frame,
  and the lowest volume ratio of any frame of any sequence (where a body shrinks). The
  ground truth is a row of its own: its feet slide too (soft tissue, a rolling foot) and
  its linear-blend skinning folds faces at bent joints, so those two columns read
  against it, not against zero.
* **Characters** (notebook 06, section 7: the sample body, Hole Man and Chibi doing the
  sample kick fitted to their keypoints, 90 frames): keypoint following, the lowest and
  highest volume ratio, how far the head is from moving rigidly, and the most faces
  folded in a frame, all without ground truth.

One checkpoint per recipe is one training run: a hint, not a ranking (one run moves L2-V
by about 1 cm on `small`). Written: ``summary.json`` and ``summary.md``; ``--redraw``
writes ``summary.md`` again from ``summary.json``.
"""
from __future__ import annotations

import argparse
import json
import re
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import torch

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

DATASET_COLUMNS = ("L2-V", "L2-J", "L2-N", "Vol lowest", "Bone-len", "Foot slide", "Folded")
GROUND_TRUTH = "ground truth"
CHARACTER_COLUMNS = ("follow", "vol low", "vol high", "head", "folded")
SPLITS = ("unseen_motion", "unseen_shape")


class _GroundTruth:
    """The sequence's own vertices as a method: the reference row of the dataset tables."""

    class config:
        keypoint_dim = 3

    @staticmethod
    def animate_sequence(sequence, keypoints):
        return np.asarray(sequence.vertices)


def _most_folded(method, sequences) -> float:
    """The most faces folded in a frame (`folded_faces`), mean over sequences."""
    from smf_lite.evaluation.quality import folded_faces
    from smf_lite.evaluation.runner import predict

    return float(np.mean([folded_faces(np.asarray(predict(method, s)), s.faces).max()
                          for s in sequences]))


def _characters(names):
    """(name, mesh, rest keypoints, face sets of the keypoints, body faces, head mask) of
    notebook 06's three characters."""
    import trimesh

    from data_tools.characters import CHIBI, HOLE_MAN, build_figure
    from smf_lite.io.checkpoint import ASSETS
    from smf_lite.io.keypoints import load_annotation, save_annotation
    from smf_lite.io.meshes import load_mesh

    out = []
    sample = load_mesh(ASSETS / "sample_body.obj")
    path = ASSETS / "sample_body_keypoints.json"
    out.append(("sample body", sample, path, len(sample.faces),
                sample.vertices[:, 2] > sample.vertices[:, 2].max() - 0.18))
    work = Path(tempfile.mkdtemp(prefix="rig_variants_"))
    for fig in (HOLE_MAN, CHIBI):
        ch = build_figure(fig)
        obj = work / f"{fig.name}.obj"
        trimesh.Trimesh(ch.vertices, ch.faces, process=False).export(obj)
        mesh = load_mesh(obj)
        ann = work / f"{fig.name}_keypoints.json"
        save_annotation(ann, ch.annotation, n_faces=len(mesh.file_faces))
        out.append((fig.name, mesh, ann, ch.body_faces,
                    mesh.vertices[:, 2] > fig.joints["neck"][2] + 0.06))
    rows = []
    for name, mesh, ann, body_faces, head in out:
        doc = json.loads(Path(ann).read_text())
        sets = [np.asarray(doc["keypoints"][n]["faces"]) for n in names]
        rows.append((name, mesh, load_annotation(ann, mesh, names), sets, body_faces, head))
    return rows


def _character_row(method, mesh, rest_kp, sets, body_faces, head, kick) -> dict:
    from smf_lite.evaluation.quality import (
        enclosed_volume,
        face_set_centroids,
        folded_faces,
        rigid_fit_residual,
    )
    from smf_lite.geometry.accessories import animate_with_accessories
    from smf_lite.io.keypoints import fit_motion_to_rest

    motion, _ = fit_motion_to_rest(kick, rest_kp)
    if hasattr(method, "needs_rest_keypoints"):  # an SMF
        kw = {"rest_keypoints": rest_kp} if method.needs_rest_keypoints else {}
        Y = animate_with_accessories(method, mesh.vertices, mesh.faces, motion, **kw)
    else:
        Y = method.animate(mesh.vertices, mesh.faces, motion, rest_keypoints=rest_kp)
    Y = np.asarray(Y)
    body = mesh.faces[:body_faces]
    follow = 100 * np.linalg.norm(face_set_centroids(Y, mesh.faces, sets) - motion, axis=-1)
    vol = enclosed_volume(Y, body) / enclosed_volume(mesh.vertices, body)[0]
    return {"follow": float(follow.mean()), "vol low": float(vol.min()),
            "vol high": float(vol.max()),
            "head": float(100 * rigid_fit_residual(Y, mesh.vertices, head).max()),
            "folded": int(folded_faces(Y, body).max())}


def _recipe(command: str) -> str:
    """A training command without where it wrote and whether it printed (``--out``,
    ``--work``, ``--quiet``): the recipe."""
    return re.sub(r"\s--(out|work)\s+\S+|\s--quiet\b", "", command)


def _markdown(summary) -> str:
    lines = [(f"Per-frame f_D on the keypoint rig: one checkpoint per recipe (one training run "
             f"each: a hint, not a ranking), the keypoint rig and the shipped per-frame model "
             f"beside them. From `python benchmarks/rig_variants.py` "
             f"({summary['seconds']:.0f} s)."), ""]
    for name, m in summary["methods"].items():
        lines.append(f"- **{name}**: {m['made_by']}")
    for split in SPLITS:
        lines += ["", (f"**{split}** ({summary['sequences'][split]} sequences): means over "
                  "sequences; Vol lowest: the lowest predicted / true volume ratio of any frame "
                  "of any sequence; Folded: the most faces folded in a frame"), "",
                  "| method | " + " | ".join(DATASET_COLUMNS) + " |",
                  "|---|" + "---|" * len(DATASET_COLUMNS)]
        for name, m in summary["methods"].items():
            r = m[split]
            lines.append(f"| {name} | " + " | ".join(
                "" if k not in r else f"{r[k]:.1f}" if k == "Folded" else f"{r[k]:.3f}"
                for k in DATASET_COLUMNS) + " |")
    lines += ["", ("**Characters** (notebook 06 section 7, the sample kick, 90 frames): "
              "keypoint following cm, volume ratio lowest / highest, head off rigid in the "
              "worst frame cm, most folded faces in a frame"), "",
              "| method | " + " | ".join(f"{c} {k}" for c in summary["characters"]
                                         for k in ("follow", "vol", "head", "folded")) + " |",
              "|---|" + "---|" * (4 * len(summary["characters"]))]
    for name, m in summary["methods"].items():
        if "characters" not in m:  # the ground truth: none for the characters
            continue
        cells = []
        for c in summary["characters"]:
            r = m["characters"][c]
            cells += [f"{r['follow']:.2f}", f"{r['vol low']:.2f}-{r['vol high']:.2f}",
                      f"{r['head']:.2f}", str(r["folded"])]
        lines.append(f"| {name} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--checkpoint", action="append", default=[], metavar="NAME=CKPT",
                   help="a per-frame checkpoint trained on the rig (repeatable)")
    p.add_argument("--preset", default="small")
    p.add_argument("--out", default=str(ROOT / "benchmarks" / "results" / "rig_variants_small"))
    p.add_argument("--threads", type=int, default=1)
    p.add_argument("--redraw", action="store_true",
                   help="write summary.md again from --out's summary.json (no evaluation)")
    args = p.parse_args(argv)
    torch.set_num_threads(args.threads)
    if args.redraw:
        from smf_lite.io import atomic_write_text

        summary = json.loads((Path(args.out) / "summary.json").read_text())
        atomic_write_text(Path(args.out) / "summary.md", _markdown(summary))
        return 0

    from data_tools.dataset import load_dataset
    from smf_lite.evaluation import evaluate_methods
    from smf_lite.geometry.keypoint_rig import KeypointRig, KeypointRigConfig
    from smf_lite.io import atomic_write_text
    from smf_lite.io.checkpoint import ASSETS
    from smf_lite.io.keypoints import load_keypoints
    from smf_lite.models import SMF

    t0 = time.perf_counter()
    given = {}
    for item in args.checkpoint:
        name, sep, path = item.partition("=")
        if not sep or not name or not Path(path).is_file():
            raise SystemExit(f"--checkpoint {item!r}: expected NAME=CKPT with CKPT a file")
        given[name] = SMF.load(path, return_extra=True)
    dataset = load_dataset(args.preset, build_if_missing=args.preset in ("tiny", "small"),
                           progress=False)
    names = list(dataset.keypoint_names)
    methods = {GROUND_TRUTH: (_GroundTruth(), "the sequence's own vertices"),
               "keypoint rig": (KeypointRig(names), "no training, distance weights"),
               "keypoint rig, heat": (KeypointRig(names, config=KeypointRigConfig(
                   weights="heat")), "no training, bone-heat weights"),
               "shipped per-frame": (SMF.load(ASSETS / "smf_small.pt"),
                                     "smf_lite/assets/smf_small.pt, no rig")}
    for name, (model, extra) in given.items():
        methods[name] = (model, f"`{_recipe(extra.get('command', '?'))}`")
    summary = {"preset": args.preset, "sequences": {}, "characters": [], "methods": {
        n: {"made_by": made} for n, (_, made) in methods.items()}}
    for split in SPLITS:
        seqs = list(dataset.split(split))
        summary["sequences"][split] = len(seqs)
        res = evaluate_methods({n: m for n, (m, _) in methods.items()}, seqs,
                               progress=False)["methods"]
        for n, (m, _) in methods.items():
            row = {k: float(res[n]["mean"][k]) for k in DATASET_COLUMNS
                   if k not in ("Vol lowest", "Folded")}
            row["Vol lowest"] = float(res[n]["mean"]["Vol worst"])  # the minimum over sequences
            row["Folded"] = _most_folded(m, seqs)
            summary["methods"][n][split] = row
        print(split, {n: round(summary["methods"][n][split]["L2-V"], 3) for n in methods},
              flush=True)
    kick, _ = load_keypoints(ASSETS / "sample_kick.npy", names=names)
    for cname, mesh, rest_kp, sets, body_faces, head in _characters(names):
        summary["characters"].append(cname)
        for n, (m, _) in methods.items():
            if n == GROUND_TRUTH:
                continue
            summary["methods"][n].setdefault("characters", {})[cname] = _character_row(
                m, mesh, rest_kp, sets, body_faces, head, kick)
    summary["seconds"] = time.perf_counter() - t0
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    atomic_write_text(out / "summary.json", json.dumps(summary, indent=1))
    atomic_write_text(out / "summary.md", _markdown(summary))
    print(_markdown(summary))
    return 0


if __name__ == "__main__":
    sys.exit(main())
