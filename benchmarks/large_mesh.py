"""A user's character at an artist's size: speed, memory and quality of the coarse-to-fine path.

    python benchmarks/large_mesh.py [--checkpoint smf_lite/assets/smf_small_full.pt]
        [--levels 1,2,3 (empty: none)] [--smooth] [--threads 1,2] [--frames 90] [--repeats 3]
        [--every-face-max 20000] [--every-face-frames 32] [--preset tiny]
        [--quality-frames 90] [--skip-quality] [--json OUT]

Size table: the sample body (``smf_lite/assets/sample_body.obj``, 1,229 vertices) subdivided
``level`` times with trimesh (midpoint ``subdivide``; ``--smooth``: ``subdivide_loop``), so
4,910 / 19,634 / 78,530 vertices, animated with the sample walk (``sample_walk.npy``).
Every (size, mode, threads) runs in a fresh subprocess, which reports

* ``prep_s``: :func:`smf_lite.large_mesh.prepare_large` (decimation, the model's mesh
  context, the fine factorisation), once;
* ``fps``: frames per second of ``model.animate(V, F, keypoints, context=, fine=)``,
  best of ``--repeats`` runs, after the preparation;
* ``peak_mb``: the subprocess's peak resident memory (``RUSAGE_SELF.ru_maxrss``, with the
  Python, torch and model load, about 0.3 GB, included).

Modes: ``coarse`` (f_D on the learning-resolution mesh, Poisson on the user's mesh) and
``every`` (f_D on every face, ``prepare_large(..., every_face=True)``; only up to
``--every-face-max`` vertices, since 78k vertices take about 10 GB, and on
``--every-face-frames`` frames, one repeat: it runs at under 1 frame/s).

Quality row: L2-V (cm) against the full-resolution ground truth posed by data_tools
(``benchmarks/inference.py``'s ``full_resolution_ground_truth``) on the dataset's
unseen-shape sequences, the full-resolution Anny body (13,718 vertices) animated (a) via
our decimation (``prepare_large``), (b) with f_D on every face, (c) via the dataset's own
learning mesh and face_parent (``animate(fine=FineMesh.prepare(...))``).

Writes ``--json`` (default ``benchmarks/results/large_mesh.json``) and, next to it, the
same tables as markdown (``large_mesh.md``).
"""
from __future__ import annotations

import argparse
import json
import resource
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import torch

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

ASSETS = ROOT / "smf_lite" / "assets"
DEFAULT_CHECKPOINT = ASSETS / "smf_small_full.pt"


def test_mesh(level: int, smooth: bool = False):
    """The sample body subdivided ``level`` times: (V (n, 3) float64, F (m, 3) int64)."""
    import trimesh

    m = trimesh.load(ASSETS / "sample_body.obj", process=False)
    V, F = np.asarray(m.vertices, dtype=np.float64), np.asarray(m.faces, dtype=np.int64)
    for _ in range(level):
        if smooth:
            V, F = trimesh.remesh.subdivide_loop(V, F, iterations=1)
        else:
            V, F = trimesh.remesh.subdivide(V, F)
    return np.asarray(V, dtype=np.float64), np.asarray(F, dtype=np.int64)


def child(level: int, mode: str, threads: int, frames: int, repeats: int, smooth: bool,
          checkpoint: str) -> dict:
    """One size, one mode, one thread count (in its own process: the peak memory is its)."""
    from smf_lite.large_mesh import prepare_large
    from smf_lite.models import SMF

    torch.set_num_threads(threads)
    V, F = test_mesh(level, smooth)
    model = SMF.load(checkpoint)
    walk = np.load(ASSETS / "sample_walk.npy").astype(np.float32)
    kp = np.concatenate([walk] * -(-frames // len(walk)))[:frames]
    context, fine, info = prepare_large(model, V, F, every_face=mode == "every")
    best = float("inf")
    for _ in range(repeats):
        t0 = time.perf_counter()
        X = model.animate(V, F, kp, context=context, fine=fine)
        best = min(best, time.perf_counter() - t0)
    assert X.shape == (frames, len(V), 3)
    return {"level": level, "mode": mode, "threads": threads, "vertices": len(V),
            "faces": len(F), "f_D_faces": info["coarse_faces"],
            "prep_s": info["seconds"],
            "prep_parts_s": {k: info[k] for k in ("seconds_coarse", "seconds_context",
                                                  "seconds_fine")},
            "frames": frames, "repeats": repeats, "fps": frames / best,
            "peak_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024}


def run_child(args, level: int, mode: str, threads: int) -> dict:
    every = mode == "every"
    cmd = [sys.executable, __file__, "--child", f"{level}:{mode}:{threads}",
           "--frames", str(args.every_face_frames if every else args.frames),
           "--repeats", str(1 if every else args.repeats), "--checkpoint", args.checkpoint]
    if args.smooth:
        cmd.append("--smooth")
    out = subprocess.run(cmd, capture_output=True, text=True, check=False)
    if out.returncode != 0:
        raise RuntimeError(f"{' '.join(cmd)} failed:\n{out.stderr[-2000:]}")
    return json.loads(out.stdout.strip().splitlines()[-1])


@torch.no_grad()
def quality(args) -> dict:
    """L2-V (cm) at full resolution on the unseen-shape sequences (module docstring)."""
    from benchmarks.inference import full_resolution_ground_truth
    from data_tools.dataset import load_dataset
    from smf_lite.evaluation import metrics
    from smf_lite.geometry import FineMesh
    from smf_lite.large_mesh import prepare_large
    from smf_lite.models import SMF

    torch.set_num_threads(max(args.threads))
    dataset = load_dataset(args.preset)
    model = SMF.load(args.checkpoint)
    rows = {"via our decimation": [], "f_D on every face": [],
            "via the dataset's face_parent": []}
    seqs = []
    for seq in dataset.split("unseen_shape"):
        n = min(args.quality_frames, seq.n_frames)
        gt = full_resolution_ground_truth(dataset, seq, n)
        if gt is None:
            continue
        kp = seq.keypoints[:n].astype(np.float32)
        Vf, Ff = seq.full_rest_vertices, seq.mesh.full_faces
        ctx, fine, info = prepare_large(model, Vf, Ff)
        rows["via our decimation"].append(
            metrics.l2_v(model.animate(Vf, Ff, kp, context=ctx, fine=fine), gt, scale=100))
        ctx_all, _, _ = prepare_large(model, Vf, Ff, every_face=True)
        rows["f_D on every face"].append(
            metrics.l2_v(model.animate(Vf, Ff, kp, context=ctx_all), gt, scale=100))
        del ctx_all
        V, F = seq.rest_vertices, seq.faces
        rows["via the dataset's face_parent"].append(metrics.l2_v(
            model.animate(V, F, kp, fine=FineMesh.prepare(Vf, Ff, seq.mesh.face_parent, V, F)),
            gt, scale=100))
        seqs.append({"id": seq.id, "body": seq.body, "motion": seq.motion, "frames": n,
                     "learning_faces": len(F), "our_coarse_faces": info["coarse_faces"]})
        print(f"  {seq.id}: " + ", ".join(f"{k} {v[-1]:.2f}" for k, v in rows.items()),
              flush=True)
    return {"preset": args.preset, "full_vertices": len(Vf) if seqs else None,
            "full_faces": len(Ff) if seqs else None, "sequences": seqs,
            "l2_v_cm": {k: {"mean": float(np.mean(v)), "per_sequence": v}
                        for k, v in rows.items() if v}}


def markdown(report: dict) -> str:
    lines = ["# A character at an artist's size (`benchmarks/large_mesh.py`)", "",
             (f"Sample body subdivided ({'loop' if report['smooth'] else 'midpoint'}), "
             f"sample walk, checkpoint `{report['checkpoint']}`. fps: best of "
             f"{report['repeats']} runs of {report['frames']} frames after the preparation "
             f"(every face: {report['every_face_frames']} frames, one run). Peak MB: the "
             "whole process (Python + torch + model included)."), "",
             "| vertices | faces | f_D on | threads | prep s | frames/s | peak MB |",
             "|---:|---:|---|---:|---:|---:|---:|"]
    for r in report["sizes"]:
        on = f"{r['f_D_faces']:,} coarse faces" if r["mode"] == "coarse" else "every face"
        lines.append(f"| {r['vertices']:,} | {r['faces']:,} | {on} | {r['threads']} | "
                     f"{r['prep_s']:.1f} | {r['fps']:.1f} | {r['peak_mb']:.0f} |")
    q = report.get("quality")
    if q and q.get("l2_v_cm"):
        lines += ["", (f"L2-V (cm) against the full-resolution ground truth, dataset "
                  f"`{q['preset']}`, unseen-shape sequences, full Anny body "
                  f"({q['full_vertices']:,} vertices, {q['full_faces']:,} faces):"), "",
                  "| method | mean | " + " | ".join(s["id"].split("__")[0] + " "
                                                    + s["id"].split("__")[1]
                                                    for s in q["sequences"]) + " |",
                  "|---|---:|" + "---:|" * len(q["sequences"])]
        for k, v in q["l2_v_cm"].items():
            lines.append(f"| {k} | {v['mean']:.2f} | "
                         + " | ".join(f"{x:.2f}" for x in v["per_sequence"]) + " |")
    return "\n".join(lines) + "\n"


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--checkpoint", default=str(DEFAULT_CHECKPOINT.relative_to(ROOT)))
    p.add_argument("--levels", default="1,2,3", help="subdivision levels of the sample body")
    p.add_argument("--smooth", action="store_true", help="loop subdivision, not midpoint")
    p.add_argument("--threads", default="1,2", help="torch thread counts, comma separated")
    p.add_argument("--frames", type=int, default=90)
    p.add_argument("--repeats", type=int, default=3)
    p.add_argument("--every-face-max", type=int, default=20000,
                   help="run f_D on every face only up to this many vertices")
    p.add_argument("--every-face-frames", type=int, default=32)
    p.add_argument("--preset", default="tiny", help="dataset for the quality row")
    p.add_argument("--quality-frames", type=int, default=90)
    p.add_argument("--skip-quality", action="store_true")
    p.add_argument("--json", default=str(ROOT / "benchmarks" / "results" / "large_mesh.json"))
    p.add_argument("--child", default=None, help=argparse.SUPPRESS)
    args = p.parse_args(argv)
    if args.child:
        level, mode, threads = args.child.split(":")
        print(json.dumps(child(int(level), mode, int(threads), args.frames, args.repeats,
                               args.smooth, args.checkpoint)))
        return 0
    args.threads = [int(t) for t in args.threads.split(",")]
    report = {"checkpoint": args.checkpoint, "smooth": args.smooth, "frames": args.frames,
              "repeats": args.repeats, "every_face_frames": args.every_face_frames,
              "sizes": []}
    for level in (int(x) for x in args.levels.split(",") if x):
        n_vertices = len(test_mesh(level, args.smooth)[0])
        modes = ["coarse"] + (["every"] if n_vertices <= args.every_face_max else [])
        for mode in modes:
            for threads in args.threads:
                r = run_child(args, level, mode, threads)
                report["sizes"].append(r)
                print(f"{r['vertices']:7d} vertices  {mode:6s} {threads} threads  prep "
                      f"{r['prep_s']:5.1f} s  {r['fps']:6.1f} frames/s  {r['peak_mb']:6.0f} MB",
                      flush=True)
    if not args.skip_quality:
        report["quality"] = quality(args)
    from smf_lite.io import atomic_write_text

    out = Path(args.json)
    out.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_text(out, json.dumps(report, indent=1))
    atomic_write_text(out.with_suffix(".md"), markdown(report))
    print(markdown(report))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
