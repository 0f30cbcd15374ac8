"""Paired comparison of methods evaluated in different runs, over the same seeds and sequences.

    python benchmarks/compare_runs.py \
        --run four_views_8000=benchmarks/results/views_2d_small/seed{seed}/unseen_motion.json:per_frame_2d \
        --run one_view=OLD/seed{seed}/unseen_motion.json:per_frame_2d \
        --compare four_views_8000 one_view [--seeds 0 1 2] [--markdown OUT.md]

Each ``--run LABEL=PATTERN:METHOD`` names, per seed (``{seed}`` in the pattern), a results
file written by ``python -m smf_lite evaluate --json`` or ``benchmarks/ablation_table.py``
and the method in it. ``--compare A B`` (repeatable) prints A - B per metric: the mean
paired difference over seeds and sequences with a 95% bootstrap interval and its verdict
(`smf_lite.evaluation.ranking.paired_difference`). For results files from other commits, check them
out first (``git show COMMIT:PATH > FILE``).
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

METRICS = ("L2-V", "Placement", "Shape", "L2-N", "Vol mean", "Vol worst", "Bone-len")


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--run", action="append", required=True, metavar="LABEL=PATTERN:METHOD")
    p.add_argument("--compare", nargs=2, action="append", required=True, metavar=("A", "B"))
    p.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    p.add_argument("--metrics", nargs="+", default=list(METRICS))
    p.add_argument("--markdown", default=None, help="also write the table here")
    args = p.parse_args(argv)

    from smf_lite.evaluation.ranking import comparison_table, paired_difference
    from smf_lite.evaluation.results import load_results
    from smf_lite.io import atomic_write_text

    runs = {}
    for item in args.run:
        label, sep, rest = item.partition("=")
        pattern, sep2, method = rest.rpartition(":")
        if not (sep and sep2 and label and method and "{seed}" in pattern):
            p.error(f"--run: expected LABEL=PATTERN:METHOD with {{seed}} in PATTERN, got {item!r}")
        runs[label] = (pattern, method)
    for a, b in args.compare:
        for label in (a, b):
            if label not in runs:
                p.error(f"--compare: no --run named {label!r} (have {sorted(runs)})")
    by_seed = {}
    for seed in args.seeds:
        methods = {}
        for label, (pattern, method) in runs.items():
            path = Path(pattern.format(seed=seed))
            if not path.is_file():
                p.error(f"--run {label}: no results file {path}")
            found = load_results(path)["methods"]
            if method not in found:
                p.error(f"--run {label}: {path} has no method {method!r} (has {sorted(found)})")
            methods[label] = found[method]
        by_seed[seed] = {"methods": methods}
    rows = [paired_difference(by_seed, a, b, k) for a, b in args.compare for k in args.metrics]
    table = comparison_table(rows)
    print(table)
    if args.markdown:
        atomic_write_text(args.markdown, table + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
