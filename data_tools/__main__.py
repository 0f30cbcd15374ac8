"""Command line: ``python -m data_tools build --preset tiny [--out DIR] [--dynamics none|soft]``.

Commands
--------
build   build (or finish) a preset's dataset, with progress bars
info    print what a built dataset holds, split by split
"""
from __future__ import annotations

import argparse
import sys


def main(argv=None) -> int:
    from data_tools.presets import PRESETS

    parser = argparse.ArgumentParser(prog="python -m data_tools", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = parser.add_subparsers(dest="command", required=True)
    b = sub.add_parser("build", help="build a preset's dataset")
    b.add_argument("--preset", default="tiny", choices=sorted(PRESETS))
    b.add_argument("--out", default=None,
                   help="dataset folder (default: $SMF_DATA_DIR/<preset>, "
                        "SMF_DATA_DIR defaulting to ~/.cache/smf_lite/data)")
    b.add_argument("--dynamics", default=None, choices=("none", "soft"),
                   help="ground truth: soft = skinning + soft-tissue dynamics, none = "
                        "skinning only (default: the preset's, soft)")
    b.add_argument("--stop-after", type=int, default=None,
                   help="stop after writing this many sequences (resume later)")
    i = sub.add_parser("info", help="summarise a built dataset")
    i.add_argument("dataset", help="folder or preset name")
    args = parser.parse_args(argv)

    if args.command == "build":
        import dataclasses

        from data_tools.build import build, disk_size

        preset = PRESETS[args.preset]
        if args.dynamics is not None:
            preset = dataclasses.replace(preset, dynamics=args.dynamics)
        report = build(preset, out=args.out, stop_after=args.stop_after)
        state = "complete" if report.complete else f"{report.remaining} sequences left"
        print(f"{report.out}: built {len(report.built)}, already there {len(report.skipped)}, "
              f"{state}; {report.seconds:.1f} s, {disk_size(report.out) / 1e6:.1f} MB")
        return 0
    from data_tools.dataset import load_dataset

    ds = load_dataset(args.dataset)
    print(ds)
    for row in ds.summary():
        print(f"{row['split']:14s} {row['sequences']:4d} sequences {row['frames']:7d} frames  "
              f"bodies: {', '.join(row['bodies'])}\n{'':14s} categories: "
              f"{', '.join(row['categories'])}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
