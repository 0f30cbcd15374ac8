"""Soft-tissue dynamics on the `tiny` preset: how large the offsets are, what they cost to
build, and whether a per-frame function of the pose could explain them.

    python benchmarks/dynamics.py [--data DIR] [--overhead [--repeats N] [--build-dir DIR]]
                                  [--out benchmarks/results]

1. Offsets per motion: for every sequence of a soft `tiny` dataset (``--data``, default the
   cached ``tiny``, built if missing) and for two jumps (``mocap_jump``,
   ``proc_one_leg_jump``) computed the same way on tiny's bodies, the 95th percentile over
   the soft-region vertices of each vertex's peak offset |x - s| (and of all per-frame
   offsets). Figure: ``docs/dynamics_offsets.png``.
2. Frame-only oracle: per training body, a ridge regression from the current frame's pose
   (keypoints relative to the pelvis keypoint, the pelvis height) to all offsets, fitted on
   the body's training clips (ridge strength by leave-one-clip-out), scored on held-out
   clips (the body's unseen-motion clips, and each training motion left out in turn): the
   fraction of the offsets' variance left unexplained, 1 - R^2.
3. ``--overhead``: `tiny` built from an empty folder (under ``--build-dir``) with
   ``dynamics="none"`` and ``"soft"``, ``--repeats`` times each (default 3), interleaved, in
   this process (Anny's model loaded once, before the first build); the soft-tissue caches
   (per-body parameters, the rig's tables) and the rest-mesh cache are emptied before every
   build, so each build pays everything a fresh build pays. Wall and process CPU seconds,
   best of the repeats; the overhead is soft / none - 1 (CPU: the machine may be shared).
   Then the same for the command a user runs, ``python -m data_tools build --preset tiny
   --dynamics none|soft`` in a new process each time (imports and loading Anny included).
4. Learning mesh vs full resolution: one jump, offsets run on the learning mesh vs run at
   full resolution and carried over (relative difference on the soft vertices).

Writes ``<out>/dynamics_tiny.json``.
"""
from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import tempfile
import time
import zlib
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

EXTRA = ("mocap_jump", "proc_one_leg_jump")  # jumps and landings tiny does not hold


def _peak_p95(offsets, soft):
    mag = np.linalg.norm(offsets[:, soft], axis=-1)  # (T, n_soft)
    return float(np.percentile(mag.max(0), 95)), float(np.percentile(mag, 95))


def offsets_per_motion(ds, model):
    from data_tools.bodies import get_body
    from data_tools.build import body_soft_tissue, make_motion, pose_learning
    from data_tools.presets import sample_spec

    rows = []
    bodies = {}
    for s in ds:
        body = dataclasses.replace(get_body(s.body), topology=s.topology)
        bodies[s.body] = body
        tissue = body_soft_tissue(body, model)
        peak, frame = _peak_p95(s.vertices.astype(np.float64) - s.skinned_vertices, tissue.soft)
        rows.append({"motion": s.motion, "body": s.body, "split": s.split, "peak_p95_cm": 100 * peak,
                     "frame_p95_cm": 100 * frame, "source": "dataset"})
        s.release()
    for name in EXTRA:
        for body in bodies.values():
            spec = sample_spec(body, name, name.split("_", 1)[1], "", "extra", ds[0].n_frames, ds[0].fps,
                         1, (name,))
            motion = make_motion(spec, model)
            skinned = pose_learning(body, motion, model).astype(np.float64)
            tissue = body_soft_tissue(body, model)
            off = tissue.offsets(skinned, motion.rotations, motion.fps)
            peak, frame = _peak_p95(off, tissue.soft)
            rows.append({"motion": name, "body": body.name, "split": "extra", "peak_p95_cm": 100 * peak,
                         "frame_p95_cm": 100 * frame, "source": "computed"})
    return rows


def _features(seq):
    kp = seq.keypoints.astype(np.float64)  # (T, K, 3), from the skinned mesh
    rel = kp - kp[:, :1]
    return np.concatenate([rel.reshape(len(kp), -1), kp[:, 0, 2:3], np.ones((len(kp), 1))], 1)


def _ridge(X, Y, alpha):
    d = X.shape[1]
    return np.linalg.solve(X.T @ X + alpha * np.eye(d), X.T @ Y)


def _unexplained(X, Y, Xt, Yt, alpha):
    W = _ridge(X, Y, alpha)
    mean = Y.mean(0)
    return float(((Yt - Xt @ W) ** 2).sum() / ((Yt - mean) ** 2).sum())


def frame_only_oracle(ds, alphas=(1e-4, 1e-3, 1e-2, 1e-1, 1.0, 10.0, 1e2, 1e3, 1e4)):
    """Per training body: 1 - R^2 of a ridge fit of the offsets from the current pose."""
    out = []
    for body in sorted({s.body for s in ds.split("train")}):
        train = [s for s in ds.split("train") if s.body == body]
        test = [s for s in ds.split("unseen_motion") if s.body == body]
        data = {s.id: (_features(s), (s.vertices - s.skinned_vertices).reshape(s.n_frames, -1)
                       .astype(np.float64)) for s in train + test}

        def stack(seqs, data=data):
            return (np.concatenate([data[s.id][0] for s in seqs]),
                    np.concatenate([data[s.id][1] for s in seqs]))

        # ridge strength: leave one training clip out
        cv = {}
        for a in alphas:
            errs = []
            for k in range(len(train)):
                X, Y = stack(train[:k] + train[k + 1:])
                Xt, Yt = stack([train[k]])
                errs.append(_unexplained(X, Y, Xt, Yt, a))
            cv[a] = float(np.mean(errs))
        alpha = min(cv, key=cv.get)
        X, Y = stack(train)
        Xt, Yt = stack(test)
        out.append({"body": body, "alpha": alpha,
                    "unexplained_train_fit": _unexplained(X, Y, X, Y, alpha),
                    "unexplained_left_out_training_clip": cv[alpha],
                    "unexplained_unseen_motion": _unexplained(X, Y, Xt, Yt, alpha),
                    "clips": {"train": len(train), "unseen_motion": len(test)}})
    return out


def build_overhead(repeats: int = 3, build_dir=None):
    from data_tools import bodies, dynamics
    from data_tools import build as build_module
    from data_tools.bodies import anny_model
    from data_tools.build import build, disk_size
    from data_tools.presets import get_preset

    anny_model()  # loaded once for all builds, as any build loads it once
    res = {"none": [], "soft": []}
    sizes = {}
    for _ in range(repeats):
        for dyn in ("none", "soft"):
            build_module._soft_tissue.cache_clear()  # per-body parameters
            dynamics._rig_tables.cache_clear()  # the rig's phenotype-independent tables
            bodies._rest_outputs.cache_clear()  # rest meshes: a fresh build evaluates each once
            preset = dataclasses.replace(get_preset("tiny"), dynamics=dyn)
            with tempfile.TemporaryDirectory(dir=build_dir or ROOT.parent) as tmp:
                w0, c0 = time.perf_counter(), time.process_time()
                build(preset, out=tmp, progress=False)
                res[dyn].append((time.perf_counter() - w0, time.process_time() - c0))
                sizes[dyn] = disk_size(tmp)
    return {"repeats": repeats, **_best(res),
            "size_mb": {k: v / 1e6 for k, v in sizes.items()},
            "command": command_overhead(repeats, build_dir)}


def _best(res):
    """Best wall and CPU seconds of each kind's (wall, cpu) runs, and soft / none - 1."""
    best = {k: (min(w for w, _ in v), min(c for _, c in v)) for k, v in res.items()}
    return {"wall_s": {k: v[0] for k, v in best.items()}, "cpu_s": {k: v[1] for k, v in best.items()},
            "overhead_wall": best["soft"][0] / best["none"][0] - 1,
            "overhead_cpu": best["soft"][1] / best["none"][1] - 1, "runs": res}


def command_overhead(repeats: int = 3, build_dir=None):
    """What a user waits for: ``python -m data_tools build --preset tiny --dynamics X --out
    DIR`` into an empty folder, a new process each time (imports and loading Anny's cached
    model included, not its first build), interleaved; best wall and CPU seconds (the
    child's user + system time) of the repeats."""
    import resource
    import subprocess

    res = {"none": [], "soft": []}
    for _ in range(repeats):
        for dyn in ("none", "soft"):
            with tempfile.TemporaryDirectory(dir=build_dir or ROOT.parent) as tmp:
                before = resource.getrusage(resource.RUSAGE_CHILDREN)
                w0 = time.perf_counter()
                subprocess.run([sys.executable, "-m", "data_tools", "build", "--preset", "tiny",
                                "--dynamics", dyn, "--out", tmp], cwd=ROOT, check=True,
                               stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
                wall = time.perf_counter() - w0
                after = resource.getrusage(resource.RUSAGE_CHILDREN)
                cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
                res[dyn].append((wall, cpu))
    return _best(res)


def learning_vs_full(model):
    from data_tools.bodies import get_body, learning_mesh, rest_full
    from data_tools.dynamics import soft_tissue
    from data_tools.motions import get_motion
    from data_tools.posing import pose_body

    out = {}
    for name in ("f_average", "heavy_coarse"):
        b = get_body(name)
        mesh = learning_mesh(b.topology)
        full = soft_tissue(model, b.full_phenotype())
        tissue = full.on_learning_mesh(mesh, mesh.from_full(rest_full(b.full_phenotype(), model)))
        clip = get_motion("mocap_jump", n_frames=90)
        clip = dataclasses.replace(clip, rotations=np.array(clip.rotations),
                                   root_translation=np.array(clip.root_translation))
        s = pose_body(model, b.full_phenotype(), clip).astype(np.float64)
        carried = mesh.from_full(full.offsets(s, clip.rotations, clip.fps))[:, tissue.soft]
        coarse = tissue.offsets(mesh.from_full(s), clip.rotations, clip.fps)[:, tissue.soft]
        out[name] = float(np.linalg.norm(coarse - carried) / np.linalg.norm(carried))
    return out


def figure(rows, path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from smf_lite.io import atomic_write

    motions = sorted({r["motion"] for r in rows}, key=lambda m: -np.median(
        [r["peak_p95_cm"] for r in rows if r["motion"] == m]))
    fig, ax = plt.subplots(figsize=(8, 3.6))
    for i, m in enumerate(motions):
        pts = [r for r in rows if r["motion"] == m]
        for r in pts:
            jitter = np.random.default_rng(zlib.crc32(r["body"].encode()))  # same every run
            ax.scatter(i + jitter.uniform(-0.15, 0.15),
                       r["peak_p95_cm"], s=18, c="tab:red" if r["split"] == "unseen_shape" else
                       ("tab:green" if r["split"] == "extra" else "tab:blue"), zorder=3)
        ax.boxplot([[r["peak_p95_cm"] for r in pts]], positions=[i], widths=0.5,
                   showfliers=False)
    ax.axhspan(1, 4, color="0.92", zorder=0, label="jumps: 1-4 cm")
    ax.axhline(1.5, color="0.6", ls="--", lw=0.8, label="walks: < 1.5 cm")
    ax.set_xticks(range(len(motions)))
    ax.set_xticklabels([m.replace("mocap_", "mocap\n").replace("proc_", "proc\n") for m in motions],
                       fontsize=7)
    ax.set_ylabel("95th pct of per-vertex peak\noffset, soft regions (cm)")
    ax.set_title("Soft-tissue offsets on tiny (blue: train bodies, red: unseen bodies, "
                 "green: extra jumps)", fontsize=9)
    ax.legend(fontsize=7, loc="upper right")
    fig.tight_layout()
    atomic_write(path, lambda fh: fig.savefig(fh, format="png", dpi=130))
    plt.close(fig)


def main(argv=None):
    import torch

    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--data", default=None, help="soft tiny dataset folder (default: cache)")
    parser.add_argument("--out", default=str(ROOT / "benchmarks" / "results"))
    parser.add_argument("--figure", default=str(ROOT / "docs" / "dynamics_offsets.png"))
    parser.add_argument("--overhead", action="store_true", help="also time tiny's build")
    parser.add_argument("--repeats", type=int, default=3, help="builds of each kind for --overhead")
    parser.add_argument("--build-dir", default=None,
                        help="folder for --overhead's temporary builds (default: the repo's parent)")
    args = parser.parse_args(argv)
    torch.set_num_threads(1)

    from data_tools.bodies import anny_model
    from data_tools.dataset import load_dataset
    from smf_lite.io import atomic_write

    model = anny_model()
    ds = load_dataset(args.data) if args.data else load_dataset("tiny", build_if_missing=True)
    if ds.manifest["dynamics"]["model"] != "soft":
        raise SystemExit(f"--data must be a dataset built with dynamics 'soft', got {args.data}")
    result = {"dataset": str(ds.root)}
    rows = offsets_per_motion(ds, model)
    result["offsets"] = rows
    per_motion = {}
    for m in sorted({r["motion"] for r in rows}):
        v = [r["peak_p95_cm"] for r in rows if r["motion"] == m]
        per_motion[m] = {"min": min(v), "median": float(np.median(v)), "max": max(v), "n": len(v)}
        print(f"{m:22s} peak p95 {min(v):5.2f} - {max(v):5.2f} cm (median {np.median(v):.2f}, "
              f"{len(v)} sequences)")
    result["per_motion"] = per_motion
    figure(rows, args.figure)
    result["oracle"] = frame_only_oracle(ds)
    for r in result["oracle"]:
        print(f"oracle {r['body']:12s} unexplained: train fit {r['unexplained_train_fit']:.2f}, "
              f"left-out training clip {r['unexplained_left_out_training_clip']:.2f}, unseen "
              f"motion {r['unexplained_unseen_motion']:.2f} (alpha {r['alpha']:g})")
    result["learning_vs_full_relative_difference"] = learning_vs_full(model)
    print("learning mesh vs full resolution carried:", result["learning_vs_full_relative_difference"])
    if args.overhead:
        if args.repeats < 1:
            raise SystemExit(f"--repeats must be >= 1, got {args.repeats}")
        result["build"] = build_overhead(args.repeats, args.build_dir)
        b = result["build"]
        print(f"tiny build: none {b['wall_s']['none']:.1f} s wall / {b['cpu_s']['none']:.1f} s cpu, "
              f"soft {b['wall_s']['soft']:.1f} s / {b['cpu_s']['soft']:.1f} s: overhead "
              f"{100 * b['overhead_wall']:.1f}% wall, {100 * b['overhead_cpu']:.1f}% cpu; "
              f"size none {b['size_mb']['none']:.1f} MB, soft {b['size_mb']['soft']:.1f} MB")
        c = b["command"]
        print(f"tiny build command: none {c['wall_s']['none']:.1f} s wall / {c['cpu_s']['none']:.1f} s "
              f"cpu, soft {c['wall_s']['soft']:.1f} s / {c['cpu_s']['soft']:.1f} s: overhead "
              f"{100 * c['overhead_wall']:.1f}% wall, {100 * c['overhead_cpu']:.1f}% cpu")
    out = Path(args.out) / "dynamics_tiny.json"
    atomic_write(out, lambda fh: fh.write(json.dumps(result, indent=1).encode()))
    print(f"wrote {out} and {args.figure}")


if __name__ == "__main__":
    main()
