"""How much of the soft-tissue dynamic part could a correction predict from what it sees?

    python benchmarks/dynamic_ceiling.py [--preset small] [--bodies f_average m_muscular f_curvy]
                                         [--checkpoint smf_lite/assets/smf_small.pt]
                                         [--out benchmarks/results/dynamic_ceiling_small]

The ground truth's dynamic part (``vertices - skinned_vertices``, see ``data_tools.dynamics``)
is a damped spring per vertex, driven by the change of the skin's velocity seen in the
vertex's own turning frame. SMF's correction cannot see the skin: it sees the keypoints
and f_D's own per-frame surface. This script measures the ceiling that puts on any
correction built from linear springs, by fitting the best one by least squares.

For each drive source and frame convention (table rows):

- **source**: ``skinned`` (the ground-truth skinned mesh: an oracle, what the generator
  itself reads), ``f_D`` (the per-frame model's predicted surface, what SMF can read at
  test time), ``keypoints`` (each face follows the keypoints it attends to in f_D, the
  drive of ``CorrectionConfig.drive``);
- **frame**: ``world`` (acceleration in world axes, the spring's offset in world axes) or
  ``local`` (the velocity seen in each face's own frame, the offset turned with the face,
  as the generator does with the vertex's skinning rotation; the face's orientation on the
  skinned mesh for ``skinned``, on f_D's surface otherwise);

each face's drive goes through the correction's bank of three springs
(``smf_lite.models.springs.SPRING_BANK``: 2.55, 4 and 5.56 Hz at 30 frames/s, damping
ratio 0.2, each stepped exactly), the responses
are averaged onto the vertices, and every vertex gets its own least-squares 3 x 9 gain
(ridge 1e-3), fitted on the body's **training** motions. Reported on the body's
**unseen-motion** sequences (and in-sample on the training ones): the dynamic-part error
(mean over frames and vertices of the vector error, the ``Dyn-part`` metric) relative to
predicting no dynamic part, and the fraction of the dynamic part's variance explained.
SMF's placement puts the mesh's centroid where f_D says, so a correction's net
displacement is taken off again: reported both for a uniform shift (every vertex moved
back alike, the rigid head and feet too) and balanced (in proportion to each vertex's
softness, here how much it moves in training: ``CorrectionConfig.balance``).
A per-vertex gain is more than a correction can learn from rest features, so these are
upper bounds for this family of models.

Writes ``OUT/ceiling.json`` and ``OUT/ceiling.md``.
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

from smf_lite.geometry import moving_face_frames
from smf_lite.io import atomic_write_text
from smf_lite.models.springs import DRIVE_SCALE, SPRING_BANK, bank_response, local_drive

SOURCES = (("skinned", "world"), ("skinned", "local"), ("f_D", "world"), ("f_D", "local"),
           ("keypoints", "world"), ("keypoints", "local"))
RIDGE = 1e-3


def spring_features(paths, frames, faces_to_vertices):
    """(T, m, 3) face paths (metres), (T, m, 3, 3) frames or None -> (T, n, 9) responses
    of the bank's springs, in cm, averaged onto the vertices."""
    if frames is None:  # world axes: the change of velocity at each frame
        a = paths[2:] - 2 * paths[1:-1] + paths[:-2]
        zero = torch.zeros_like(a[:1])
        drive = torch.cat([zero, a, zero]) * DRIVE_SCALE
    else:  # seen in the face's frame, the response turned back with it (the correction's)
        drive = local_drive(paths, frames)
    z, _ = bank_response(drive)                                        # (T, m, 3S)
    if frames is not None:
        T, m, k = z.shape
        z = torch.einsum("tmij,tmsj->tmsi", frames, z.reshape(T, m, k // 3, 3)).reshape(T, m, k)
    return torch.einsum("vm,tmd->tvd", faces_to_vertices, z)


_SURFACES: dict = {}


def _surface(seq, model, ctx):
    """f_D's predicted (T, n, 3) surface of a sequence, computed once."""
    key = (id(model), str(seq.path))
    if key not in _SURFACES:
        with torch.no_grad():
            _SURFACES[key] = torch.as_tensor(np.asarray(model.animate(
                seq.rest_vertices, seq.faces, np.asarray(seq.keypoints, dtype=np.float32),
                context=ctx)), dtype=torch.float32)
    return _SURFACES[key]


def sequence_inputs(seq, model, ctx, attention, kind, frame):
    faces = torch.as_tensor(np.asarray(seq.faces)).long()
    skinned = torch.as_tensor(np.asarray(seq.skinned_vertices), dtype=torch.float32)
    surface = None
    if kind != "skinned":
        surface = _surface(seq, model, ctx)
    if kind == "skinned":
        paths, frame_source = skinned[:, faces].mean(2), skinned
    elif kind == "f_D":
        paths, frame_source = surface[:, faces].mean(2), surface
    else:  # the keypoints each face attends to; frames from f_D's surface
        kp = torch.as_tensor(np.asarray(seq.keypoints), dtype=torch.float32)
        paths, frame_source = torch.einsum("mk,tkd->tmd", attention, kp), surface
    frames = moving_face_frames(frame_source, faces) if frame == "local" else None
    return paths, frames


def target(seq):
    return 100 * torch.as_tensor(np.asarray(seq.vertices) - np.asarray(seq.skinned_vertices),
                                 dtype=torch.float32)


def scores(features, targets, gains, weights, softness):
    """Dyn-part error etc. of the fitted springs; the prediction's area-weighted mean is
    removed (SMF's placement does not let a correction move the centroid) in proportion
    to ``softness`` (``CorrectionConfig.balance``), or uniformly if it is None."""
    err = zero = sq = sq0 = 0.0
    frames = 0
    share = torch.ones_like(weights) if softness is None else softness
    for A, y in zip(features, targets):
        p = torch.einsum("tvp,vpd->tvd", A, gains)
        net = (weights[None, :, None] * p).sum(1, keepdim=True)
        p = p - share[None, :, None] * net / (weights * share).sum()
        err += (p - y).norm(dim=-1).mean().item() * len(y)
        zero += y.norm(dim=-1).mean().item() * len(y)
        sq += ((p - y) ** 2).sum().item()
        sq0 += (y ** 2).sum().item()
        frames += len(y)
    return {"dyn_part_cm": err / frames, "zero_cm": zero / frames,
            "relative_change": err / zero - 1, "variance_explained": 1 - sq / sq0}


def body_ceiling(dataset, model, body):
    train = [s for s in dataset.split("train") if s.body == body]
    test = [s for s in dataset.split("unseen_motion") if s.body == body]
    if not train or not test:
        raise SystemExit(f"--bodies: {body!r} has {len(train)} training and {len(test)} "
                         f"unseen-motion sequences in this dataset; need both")
    ctx = model.prepare(train[0].rest_vertices, train[0].faces)
    with torch.no_grad():
        attention = model.deformation.face_term(ctx)[2].mean(1)           # (m, K)
    faces = torch.as_tensor(np.asarray(train[0].faces)).long()
    n, m = ctx.vertices.shape[0], faces.shape[0]
    f2v = torch.zeros(n, m)
    for j in range(3):
        f2v[faces[:, j], torch.arange(m)] = 1.0
    f2v = f2v / f2v.sum(1, keepdim=True)
    weights = torch.as_tensor(ctx.vertex_weights, dtype=torch.float32)
    weights = weights / weights.sum()
    rows = []
    for kind, frame in SOURCES:
        feats = {}
        for name, seqs in (("train", train), ("unseen_motion", test)):
            feats[name] = [spring_features(*sequence_inputs(s, model, ctx, attention, kind,
                                                            frame), f2v) for s in seqs]
        A = torch.cat(feats["train"])
        Y = torch.cat([target(s) for s in train])
        AtA = torch.einsum("tvp,tvq->vpq", A, A) + RIDGE * torch.eye(A.shape[-1])
        gains = torch.linalg.solve(AtA, torch.einsum("tvp,tvd->vpd", A, Y))
        softness = Y.norm(dim=-1).mean(0)  # how much each vertex moves in training
        softness = softness / softness.max()
        row = {"body": body, "source": kind, "frame": frame}
        for name, seqs in (("train", train), ("unseen_motion", test)):
            for shift, soft in (("uniform", None), ("balanced", softness)):
                row[f"{name}/{shift}"] = scores(feats[name], [target(s) for s in seqs],
                                                gains, weights, soft)
        rows.append(row)
        print(f"{body:14s} {kind:9s} {frame:5s} unseen-motion Dyn-part uniform shift "
              f"{100 * row['unseen_motion/uniform']['relative_change']:+5.1f}%, balanced "
              f"{100 * row['unseen_motion/balanced']['relative_change']:+5.1f}%; variance "
              f"explained {100 * row['unseen_motion/balanced']['variance_explained']:4.1f}%",
              flush=True)
    return rows


def markdown(rows, bodies) -> str:
    lines = [("| drive source | frame | Dyn-part, uniform shift | Dyn-part, balanced | "
              "variance explained | Dyn-part, balanced, in-sample |"), "|---|---|---|---|---|---|"]
    for kind, frame in SOURCES:
        sel = [r for r in rows if r["source"] == kind and r["frame"] == frame]

        def span(split, key, sel=sel):
            v = [100 * r[split][key] for r in sel]
            return f"{np.mean(v):+.1f}% [{min(v):+.1f}, {max(v):+.1f}]"
        lines.append(f"| {kind} | {frame} | {span('unseen_motion/uniform', 'relative_change')} | "
                     f"{span('unseen_motion/balanced', 'relative_change')} | "
                     f"{span('unseen_motion/balanced', 'variance_explained')} | "
                     f"{span('train/balanced', 'relative_change')} |")
    lines += ["", (f"Unseen motions of the bodies {', '.join(bodies)}: mean [lowest, highest]. "
              "Per vertex a least-squares gain on three springs' responses to the source's "
              "drive, fitted on the body's training motions (`benchmarks/dynamic_ceiling.py`). "
              "Dyn-part: mean vector error of the predicted dynamic part relative to "
              "predicting none (what every per-frame method does); negative is better. The "
              "prediction's area-weighted mean is removed (a correction cannot move the "
              "centroid): uniformly (every vertex shifted alike, rigid ones too) or balanced "
              "(in proportion to how much the vertex moves in training, "
              "`CorrectionConfig.balance`). The last column is on the training motions.")]
    return "\n".join(lines) + "\n"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--preset", default="small")
    ap.add_argument("--bodies", nargs="+", default=["f_average", "m_muscular", "f_curvy"])
    ap.add_argument("--checkpoint", default=str(ROOT / "smf_lite/assets/smf_small.pt"))
    ap.add_argument("--out", default=str(ROOT / "benchmarks/results/dynamic_ceiling_small"))
    ap.add_argument("--threads", type=int, default=2)
    args = ap.parse_args(argv)
    torch.set_num_threads(args.threads)

    from data_tools.dataset import load_dataset
    from smf_lite.models import SMF

    t0 = time.perf_counter()
    dataset = load_dataset(args.preset, build_if_missing=True)
    model = SMF.load(args.checkpoint)
    model.eval()
    rows = []
    for body in args.bodies:
        rows += body_ceiling(dataset, model, body)
    out = Path(args.out)
    result = {"preset": args.preset, "checkpoint": Path(args.checkpoint).name,
              "bodies": args.bodies, "bank": [list(b) for b in SPRING_BANK], "ridge": RIDGE,
              "rows": rows, "seconds": time.perf_counter() - t0}
    atomic_write_text(out / "ceiling.json", json.dumps(result, indent=1))
    atomic_write_text(out / "ceiling.md", markdown(rows, args.bodies))
    print(markdown(rows, args.bodies))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
