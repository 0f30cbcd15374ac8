"""Train every method of `smf_lite.evaluation.ablations` with several seeds and rank them.

    python benchmarks/ablation_table.py --preset small --seeds 0 1 2 --out runs/ablations

1. **Train** (per seed, `smf_lite.evaluation.ablations.train_methods`): the methods that read the
   same motion input share stages 1-2, a per-frame "trunk" that is exactly what
   ``python -m smf_lite train --preset small --seed S [--no-kinetic-codes]
   [--keypoint-dim 2]`` trains; each method with a correction then gets stage 3 (the
   correction on the dynamic part, f_D frozen). Checkpoints: ``OUT/seed<S>/<method>.pt``;
   every stage checkpoints under ``OUT/seed<S>/stages`` and an interrupted run resumes
   (a trunk already trained by the ``train`` command can be reused by copying its
   ``--work`` folder to ``OUT/seed<S>/stages/trunk_<codes|raw>_<3|2>d``).
2. **Evaluate** (cached per seed: only the methods a seed's ``unseen_motion.json`` lacks,
   and those named with ``--fresh``, are evaluated and merged in) every method and the
   two references without training (`smf_lite.evaluation.baselines`): the keypoint rig and the
   skinned oracle (the ground truth without its dynamic part: what a perfect per-frame
   model scores) on the unseen-motion split: ``OUT/seed<S>/unseen_motion.json`` (L2-V, L2-dV, L2-J, L2-N
   and the quality metrics, among them the acceleration error and the dynamic-part error).
3. **Rank** (`smf_lite.evaluation.ranking`): per method and metric the mean over seeds and the seeds'
   range (``OUT/methods.md``); for each comparison of the paper the paired difference
   over seeds and sequences with a 95% bootstrap interval and its verdict
   (``OUT/ranking.md``, ``OUT/ranking.json``).
4. **Long sequence:** smf_3d and per_frame_codes of the first seed on a 4,000-frame
   sequence (``OUT/long.json``, ``OUT/drift.png``): L2-V's slope per 1,000 frames.

**One code version** (`smf_lite.evaluation.provenance`): every checkpoint records the code
version it was trained on and its recipe's id (the method's configuration and the
training budgets); a checkpoint whose record differs from the current code and recipe is
set aside (renamed ``<method>.<version>.pt``) and retrained, the stage checkpoints of
each version live in their own folder (``OUT/seed<S>/stages/<version>``), each evaluated
method carries its checkpoint's version into the cached results (a stale one is
evaluated again), and the ranking refuses to mix versions.

``OUT/timings.json`` has the training time of every stage and the evaluation times.
Several cores: ``--jobs 2`` trains two trunks at once, each (with the methods that share
it) in a process of its own, logging to ``OUT/logs/``; a bar says how many trunks are done
and about how long is left, and the table is ranked when all are trained:

    python benchmarks/ablation_table.py --preset small --seeds 0 1 2 --jobs 2 --out runs/ablations
"""
from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import time
from pathlib import Path

import numpy as np
import torch

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from smf_lite.evaluation.ablations import SWITCHES, _trunk_key, ablation_config, train_methods
from smf_lite.evaluation.provenance import check_one_version, code_version, recipe_id
from smf_lite.io import atomic_write_text
from smf_lite.training.recipes import TRAINING_PRESETS

METHODS = ["njf_per_frame", "per_frame_codes", "smf_no_codes", "per_frame_2d", "smf_2d",
           "smf_3d"]
"""The rows of the table (``smf_3d_state_feedback`` and ``njf_2d``, the 2D trunk on raw
displacements, are instructor switches: --methods)."""

RIG = "keypoint_rig"
ORACLE = "skinned_oracle"
"""A reference row: the ground truth without its dynamic part (a perfect per-frame model)."""
REFERENCES = (RIG, ORACLE)

COMPARISONS = [
    # (a, b, metrics): does a beat b?
    ("smf_3d", "njf_per_frame", ("L2-V", "L2-dV", "L2-J", "L2-N")),
    ("smf_3d", "per_frame_codes", ("L2-V", "L2-dV", "Accel", "Dyn-part")),
    ("smf_3d", "smf_no_codes", ("L2-V", "L2-dV", "Dyn-part")),
    ("smf_no_codes", "njf_per_frame", ("L2-V", "L2-dV", "Accel", "Dyn-part")),
    ("per_frame_codes", "njf_per_frame", ("L2-V", "L2-dV")),
    ("smf_2d", "smf_3d", ("L2-V", "Shape")),
    ("per_frame_2d", "per_frame_codes", ("L2-V", "Shape")),  # 2D vs 3D, per frame
    ("per_frame_2d", "njf_2d", ("L2-V", "Shape")),  # the kinetic codes on 2D keypoints
    ("smf_3d", RIG, ("L2-V", "L2-J", "L2-N")),
]
TABLE_METRICS = ("L2-V", "L2-dV", "L2-J", "L2-N", "Shape", "Accel", "Dyn-part", "Vol worst",
                 "Bone-len")


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--preset", default="small", choices=sorted(TRAINING_PRESETS),
                   help="dataset preset and training budget")
    p.add_argument("--data", default=None, help="dataset folder (default: the preset's cache)")
    p.add_argument("--out", default="runs/ablations", help="output folder")
    p.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    p.add_argument("--methods", nargs="+", default=METHODS, choices=list(SWITCHES))
    p.add_argument("--long-frames", type=int, default=4000)
    p.add_argument("--skip-train", action="store_true", help="evaluate existing checkpoints")
    p.add_argument("--fresh", nargs="+", default=[], choices=list(SWITCHES), metavar="METHOD",
                   help="evaluate these again (retrained) even if a seed's cached results "
                        "have them; the other cached methods are kept")
    p.add_argument("--no-eval", action="store_true", help="train and save checkpoints only")
    p.add_argument("--threads", type=int, default=1)
    p.add_argument("--jobs", type=int, default=1,
                   help="train this many trunks at once, each with its methods in a process of "
                        "its own (one per core; the other seeds' and trunks' wait their turn)")
    args = p.parse_args(argv)
    if args.jobs < 1:
        p.error(f"--jobs: expected a number of processes >= 1, got {args.jobs}")
    torch.set_num_threads(args.threads)

    from data_tools.dataset import load_dataset

    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    preset = TRAINING_PRESETS[args.preset]
    timings_path = out / "timings.json"
    timings = {}  # this run's entries, merged into the file (other processes write it too)
    dataset = load_dataset(args.data or args.preset)
    names = list(dataset.keypoint_names)
    from smf_lite.models import SMFConfig

    base = SMFConfig(n_keypoints=len(names), keypoint_names=names)
    version = code_version()
    recipes = {m: recipe_id({"config": ablation_config(m, base).to_dict(),
                             "training_preset": dataclasses.asdict(preset),
                             "preset": args.preset}) for m in args.methods}
    print(f"code version {version}", flush=True)
    if not args.skip_train and args.jobs > 1:
        if not train_in_parallel(args, out, base, version, recipes):
            return 1
    elif not args.skip_train:
        train = list(dataset.split("train"))
        for seed in args.seeds:
            folder = out / f"seed{seed}"
            todo = [m for m in args.methods
                    if not _current(folder / f"{m}.pt", version, recipes[m])]
            if not todo:
                continue
            t0 = time.perf_counter()
            models = train_methods(todo, train, base=base, preset=preset, seed=seed,
                                   out_dir=folder / "stages" / version, progress=False)
            for name, (model, info) in models.items():
                model.save(folder / f"{name}.pt", extra={
                    "method": name, "seed": seed, "preset": args.preset,
                    "seconds": info["seconds"], "training_preset": dataclasses.asdict(preset),
                    "code_version": version, "recipe": recipes[name],
                    "command": f"python benchmarks/ablation_table.py --preset {args.preset} "
                               f"--seeds {seed} --methods {' '.join(args.methods)}"})
                timings[f"seed{seed}/{name}"] = info["seconds"]
            timings[f"seed{seed}/train_wall_seconds ({', '.join(todo)})"] = \
                time.perf_counter() - t0
            _update_timings(timings_path, timings)
            print(f"seed {seed}: trained {sorted(models)} in "
                  f"{(time.perf_counter() - t0) / 60:.1f} min", flush=True)
    if args.no_eval:
        return 0

    results = evaluate_seeds(out, args.methods, args.seeds, dataset, timings, args.fresh,
                             version)
    try:
        ranking = rank(results, args.methods)
    except ValueError as exc:  # rows of several code versions: say which, rank nothing
        print(f"ablation_table: {exc}", file=sys.stderr)
        return 2
    atomic_write_text(out / "ranking.json", json.dumps(ranking, indent=1))
    atomic_write_text(out / "ranking.md", ranking["markdown"])
    atomic_write_text(out / "methods.md", ranking["methods_markdown"])
    print(ranking["methods_markdown"], "\n\n", ranking["markdown"], flush=True)
    if "smf_3d" in args.methods and args.long_frames > 0:
        t0 = time.perf_counter()
        long_sequence(out, args, [m for m in ("per_frame_codes", "smf_3d") if m in args.methods])
        timings["evaluate_long_seconds"] = time.perf_counter() - t0
    _update_timings(timings_path, timings)
    return 0


def _update_timings(path: Path, entries: dict) -> None:
    """Merge ``entries`` into the timings file under a lock: several processes of one
    table (``--jobs``) each add their own."""
    import fcntl

    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path.with_name(path.name + ".lock"), "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        old = json.loads(path.read_text()) if path.is_file() else {}
        atomic_write_text(path, json.dumps({**old, **entries}, indent=1))


def trunk_tasks(methods, seeds, out: Path, base, version: str, recipes: dict) -> list:
    """(seed, [methods]) per trunk still to train: the methods of a seed that read the same
    motion input share stages 1-2 (`train_methods`), so they train in one process; the
    methods whose checkpoint is current are left out."""
    tasks = []
    for seed in seeds:
        folder = out / f"seed{seed}"
        groups: dict = {}
        for m in methods:
            if not _current(folder / f"{m}.pt", version, recipes[m]):
                groups.setdefault(_trunk_key(ablation_config(m, base)), []).append(m)
        tasks += [(seed, group) for group in groups.values()]
    return tasks


def train_in_parallel(args, out: Path, base, version: str, recipes: dict) -> bool:
    """``--jobs N``: every trunk of every seed (`trunk_tasks`) trained by this script in a
    process of its own (``--seeds S --methods ... --no-eval``), N at a time, each logging
    to ``OUT/logs/``; a line says what starts and ends, a bar how many are done and about
    how long is left (from the trunks finished so far). Returns whether all succeeded."""
    import subprocess

    from tqdm.auto import tqdm

    tasks = trunk_tasks(args.methods, args.seeds, out, base, version, recipes)
    if not tasks:
        return True
    logs = out / "logs"
    logs.mkdir(parents=True, exist_ok=True)
    waiting, running, durations, failed = list(tasks), {}, [], []
    t_start = time.perf_counter()
    bar = tqdm(total=len(tasks), unit="trunk", desc=f"training ({args.jobs} at once)")
    while waiting or running:
        while waiting and len(running) < args.jobs:
            seed, group = waiting.pop(0)
            log = logs / f"seed{seed}_{'+'.join(group)}.log"
            cmd = [sys.executable, str(Path(__file__).resolve()), "--preset", args.preset,
                   "--out", str(out), "--seeds", str(seed), "--methods", *group,
                   "--no-eval", "--threads", str(args.threads),
                   *(["--data", args.data] if args.data else [])]
            with open(log, "w") as fh:
                proc = subprocess.Popen(cmd, stdout=fh, stderr=subprocess.STDOUT)
            running[proc] = (seed, group, log, time.perf_counter())
            bar.write(f"started seed {seed}: {', '.join(group)} (log {log})")
        time.sleep(5.0)
        for proc in [p for p in running if p.poll() is not None]:
            seed, group, log, t0 = running.pop(proc)
            durations.append(time.perf_counter() - t0)
            if proc.returncode != 0:
                failed.append(log)
            bar.update(1)
            left = len(waiting) + len(running)
            eta = np.mean(durations) * left / args.jobs / 60
            bar.set_postfix_str(f"about {eta:.0f} min left")
            bar.write(f"{'FAILED' if proc.returncode else 'finished'} seed {seed}: "
                      f"{', '.join(group)} in {durations[-1] / 60:.1f} min")
    bar.close()
    _update_timings(out / "timings.json", {
        f"train_wall_seconds (--jobs {args.jobs}, seeds {args.seeds})":
            time.perf_counter() - t_start})
    for log in failed:
        print(f"ablation_table: a training process failed; its log: {log}", file=sys.stderr)
    return not failed


def _current(path: Path, version: str, recipe: str) -> bool:
    """Whether the checkpoint at ``path`` exists and was trained on ``version`` with
    ``recipe``; a stale one is renamed aside (``<method>.<its version>.pt``), not deleted."""
    if not path.is_file():
        return False
    extra = _record(path)
    if (extra.get("code_version"), extra.get("recipe")) == (version, recipe):
        return True
    aside = path.with_name(f"{path.stem}.{extra.get('code_version') or 'unrecorded'}.pt")
    path.replace(aside)
    print(f"{path}: trained on code {extra.get('code_version') or '(unrecorded)'}, recipe "
          f"{extra.get('recipe') or '(unrecorded)'}; now {version} / {recipe}: retrained "
          f"(the old one is {aside.name})", flush=True)
    return False


def _record(path: Path) -> dict:
    """A checkpoint's ``extra`` (read without building the model)."""
    return dict(torch.load(path, map_location="cpu", weights_only=False).get("extra") or {})


def evaluate_seeds(out: Path, methods, seeds, dataset, timings, fresh=(),
                   version: str | None = None) -> dict:
    """seed -> evaluate_methods results on the unseen-motion split, cached as JSON: only
    the methods the cache lacks, or holds from another checkpoint version (and those named
    in ``fresh``, retrained since) are evaluated, and merged into it. Each method's entry
    records its checkpoint's code version (the references: ``version``, the current
    code's: they are not trained)."""
    version = version or code_version()
    from smf_lite.evaluation import baseline_methods, evaluate_methods
    from smf_lite.evaluation.results import load_results, save_results
    from smf_lite.models import SMF

    sequences = list(dataset.split("unseen_motion"))
    results = {}
    for seed in seeds:
        path = out / f"seed{seed}" / "unseen_motion.json"
        cached = load_results(path) if path.is_file() else None
        versions = {m: _record(out / f"seed{seed}" / f"{m}.pt").get("code_version")
                    for m in methods}
        versions.update({m: version for m in REFERENCES})
        have = {m for m, r in (cached["methods"] if cached else {}).items()
                if r.get("code_version") == versions.get(m)} - set(fresh)
        todo = [m for m in [*methods, *REFERENCES] if m not in have]
        if not todo:
            results[seed] = cached
            continue
        models = {m: SMF.load(out / f"seed{seed}" / f"{m}.pt") for m in todo
                  if m not in REFERENCES}
        models.update(baseline_methods([m for m in todo if m in REFERENCES],
                                       list(dataset.keypoint_names)))
        t0 = time.perf_counter()
        res = evaluate_methods(models, sequences, progress=False)
        res["split"] = "unseen_motion"
        for m in res["methods"]:
            res["methods"][m]["code_version"] = versions[m]
        timings[f"seed{seed}/evaluate_seconds"] = time.perf_counter() - t0
        if cached is not None:
            if [(s["motion"], s["body"]) for s in next(iter(cached["methods"].values()))[
                    "per_sequence"]] != [(s.motion, s.body) for s in sequences]:
                raise ValueError(f"{path} was evaluated on other sequences than today's "
                                 "unseen-motion split: delete it to evaluate every method")
            res = {**cached, "methods": {**cached["methods"], **res["methods"]}}
        save_results(res, path)
        results[seed] = res
    return results


def rank(results: dict, methods) -> dict:
    """Seed summaries per method and metric, and the paired comparisons."""
    from smf_lite.evaluation.ranking import comparison_table, paired_difference, seed_summary

    names = [m for m in methods] + list(REFERENCES)
    version = check_one_version({f"{m} (seed {seed})": r["methods"][m].get("code_version")
                                 for seed, r in results.items() for m in names},
                                "table's rows")
    summary = {m: {k: seed_summary(results, m, k) for k in TABLE_METRICS} for m in names}
    lines = ["| method | " + " | ".join(TABLE_METRICS) + " |",
             "|---|" + "---|" * len(TABLE_METRICS)]
    for m in names:
        cells = [f"{s['mean']:.3f} [{s['min']:.3f}, {s['max']:.3f}]"
                 for s in summary[m].values()]
        lines.append(f"| {m} | " + " | ".join(cells) + " |")
    seeds = sorted(results)
    table = "\n".join(lines) + (
        f"\n\nMean over seeds {seeds} of the mean over the {len(next(iter(results.values()))['methods'][names[0]]['per_sequence'])} "
        "unseen-motion sequences, [lowest, highest seed]. Units: L2-V, Shape, Dyn-part cm; "
        "L2-dV cm/frame; Accel cm/frame^2 (30 frames/s); L2-J Frobenius; L2-N degrees; Vol "
        f"worst a ratio (1 is right); Bone-len %. {RIG}: no training, the same every seed. "
        f"{ORACLE}: the ground truth's skinned mesh, the motion without its dynamic part "
        "(it reads the answer: a reference, the score of a perfect per-frame model); a "
        "correction adding exactly the true dynamic part to a per-frame prediction changes "
        f"L2-dV by at most its L2-dV ({summary[ORACLE]['L2-dV']['mean']:.3f}) and Accel by at "
        f"most its Accel ({summary[ORACLE]['Accel']['mean']:.3f}).")
    comparisons = []
    for a, b, metrics in COMPARISONS:
        if a not in names or b not in names:
            continue
        comparisons += [paired_difference(results, a, b, k) for k in metrics]
    md = comparison_table(comparisons) + (
        "\n\nA - B: mean paired difference over seeds and sequences; the interval: 95% "
        "bootstrap over seeds and sequences (4,000 resamples); lower is better.")
    table += f" Every row: code version {version}."
    return {"seeds": seeds, "code_version": version, "summary": summary,
            "comparisons": comparisons, "methods_markdown": table, "markdown": md}


def long_sequence(out: Path, args, methods) -> None:
    from smf_lite.__main__ import main as smf_main

    seed = args.seeds[0]
    specs = [a for m in methods for a in ("--checkpoint", f"{m}={out / f'seed{seed}' / f'{m}.pt'}")]
    cmd = ["evaluate", *specs, "--preset", args.preset, "--threads", str(args.threads),
           "--split", "long", "--long-frames", str(args.long_frames),
           "--json", str(out / "long.json"), "--drift-plot", str(out / "drift.png")]
    if args.data:
        cmd += ["--data", args.data]
    smf_main(cmd)


if __name__ == "__main__":
    raise SystemExit(main())
