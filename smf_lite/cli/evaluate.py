"""``python -m smf_lite evaluate``: the paper's metrics per motion and method on a dataset
split (`smf_lite.evaluation.evaluate_methods`), the long-sequence drift, the tables; the
dataset and the long sequence are read through ``data_tools``."""
from __future__ import annotations

import time
from pathlib import Path

import torch

from smf_lite.evaluation import drift_statistics, evaluate_methods, long_sequence_errors, plot_drift
from smf_lite.evaluation.baselines import BASELINES, baseline_methods
from smf_lite.evaluation.results import (
    METRICS,
    SCHEMA,
    UNITS,
    markdown_table,
    quality_table,
    save_results,
)
from smf_lite.io import atomic_savefig, atomic_write_text
from smf_lite.models import SMF

from .common import Parser, dataset_hint, fail, load_dataset

__all__ = ["PROG", "add_evaluate_arguments", "add_parser", "main", "run_evaluate"]

PROG = "python -m smf_lite evaluate"


def add_parser(sub):
    """A placeholder on the main parser (for its command list and ``--help``); the
    arguments are parsed by :func:`main`."""
    p = sub.add_parser("evaluate", help="the paper's metrics per motion and method",
                       add_help=False)
    p.add_argument("-h", "--help", action="store_true")
    return p


def main(argv) -> int:
    """Parse ``evaluate``'s arguments (``argv`` after the command name) and run it."""
    from data_tools.build import cached_long_sequence

    parser = Parser(prog=PROG, description="L2-V, L2-dV, L2-J, L2-N per motion and method")
    add_evaluate_arguments(parser)
    args = parser.parse_args(argv)
    try:
        run_evaluate(args, lambda: load_dataset(args.data, args.preset),
                     lambda: cached_long_sequence(args.preset, args.long_frames, args.data))
    except (ValueError, FileNotFoundError) as exc:
        fail(PROG, exc)
    except OSError as exc:  # data_tools' DatasetFileError: a dataset not built
        fail(PROG, dataset_hint(exc, args))  # (other OS errors are re-raised)
    return 0


def add_evaluate_arguments(parser) -> None:
    """Arguments of ``python -m smf_lite evaluate`` (added to an argparse parser)."""
    parser.add_argument("--checkpoint", action="append", default=None, metavar="[NAME=]CKPT",
                        help="a trained model; repeat for several methods. NAME defaults "
                             "to the method stored in the checkpoint, else the file name")
    parser.add_argument("--baseline", action="append", default=None,
                        choices=BASELINES,
                        help="also evaluate a method without learning (smf_lite.evaluation.baselines; "
                             "the rig and standing still need the keypoints located on the "
                             "rest mesh, the rig a humanoid bone tree; skinned_oracle is the "
                             "ground truth without its dynamic part, a reference); repeat "
                             "for several")
    parser.add_argument("--split", default="unseen-motion",
                        choices=["unseen-motion", "unseen-shape", "train", "long"],
                        help="which sequences of the dataset to evaluate on")
    parser.add_argument("--data", default=None, metavar="DIR",
                        help="dataset folder (python -m data_tools build --out DIR); default: "
                             "the cache folder of --preset")
    parser.add_argument("--preset", default="small", help="dataset preset when --data is not given")
    parser.add_argument("--json", default=None, metavar="OUT", help="write the results here")
    parser.add_argument("--markdown", default=None, metavar="OUT.md",
                        help="also write the markdown table here")
    parser.add_argument("--max-sequences", type=int, default=None,
                        help="evaluate only the first N sequences of the split")
    parser.add_argument("--long", action="store_true",
                        help="also run the long-sequence drift test on the dataset's 'long' "
                             "split if it has --long-frames frames, else on a sequence of "
                             "that length made (once, cached) with data_tools")
    parser.add_argument("--long-frames", type=int, default=4000,
                        help="frames of the long sequence made when the dataset has none")
    parser.add_argument("--drift-plot", default=None, metavar="OUT.png",
                        help="write the drift plot here (with --long)")
    parser.add_argument("--threads", type=int, default=1, help="torch threads (shared CPUs)")


def _load_methods(specs) -> dict:
    methods = {}
    for spec in specs:
        name, _, path = spec.rpartition("=") if "=" in spec else ("", "", spec)
        if not Path(path).is_file():
            raise ValueError(f"--checkpoint {path!r}: no such file")
        model, extra = SMF.load(path, return_extra=True)
        name = name or (extra or {}).get("method") or Path(path).stem
        if name in methods:
            raise ValueError(f"--checkpoint: method name {name!r} given twice; use NAME=CKPT")
        methods[name] = model
    return methods


def _split(dataset, split: str) -> list:
    """The sequences of a split named with a dash or an underscore (``unseen-motion``)."""
    for name in (split, split.replace("-", "_")):
        try:
            seqs = list(dataset.split(name))
        except (KeyError, ValueError):
            continue
        if seqs:
            return seqs
    return []


def run_evaluate(args, load_dataset, make_long_sequence=None) -> dict:
    """``python -m smf_lite evaluate``: print (and write) the table; returns the results.

    ``load_dataset``: a callable returning the dataset ``args`` name (with
    ``keypoint_names`` and ``split(name)``), called once, when needed;
    ``make_long_sequence``: a callable returning a sequence of ``args.long_frames``
    frames, used by ``--long`` when the dataset has none. The command line
    (``smf_lite.__main__``) gives both, from ``data_tools``."""
    torch.set_num_threads(max(1, int(args.threads)))
    if not args.checkpoint and not args.baseline:
        raise ValueError("give at least one --checkpoint CKPT or --baseline NAME")
    methods = _load_methods(args.checkpoint or [])
    loaded = []

    def dataset():
        if not loaded:
            loaded.append(load_dataset())
        return loaded[0]

    if args.baseline:
        for name, method in baseline_methods(args.baseline, list(dataset().keypoint_names)).items():
            if name in methods:
                raise ValueError(f"--baseline {name}: a checkpoint already has that method name")
            methods[name] = method
    t0 = time.perf_counter()
    results = {"schema": SCHEMA, "metrics": list(METRICS), "units": dict(UNITS), "methods": {}}
    if args.split != "long":
        sequences = _split(dataset(), args.split)
        if args.max_sequences is not None:
            sequences = sequences[: args.max_sequences]
        if not sequences:
            raise ValueError(f"--split {args.split}: the dataset has no such sequences")
        results = evaluate_methods(methods, sequences)
        results["split"] = args.split
        print(f"\n{args.split}: {len(sequences)} sequences, "
              f"{sum(len(s.vertices) for s in sequences)} frames\n")
        print(markdown_table(results))
        print()
        print(quality_table(results))
    if args.long or args.split == "long":
        long_seqs = [s for s in _split(dataset(), "long") if len(s.vertices) >= args.long_frames]
        if not long_seqs and make_long_sequence is None:
            raise ValueError(f"--long: the dataset has no sequence of {args.long_frames} "
                             f"frames or more")
        seq = long_seqs[0] if long_seqs else make_long_sequence()
        drift, errors = {}, {}
        for name, model in methods.items():
            e = long_sequence_errors(model, seq)
            errors[name] = e
            drift[name] = {**drift_statistics(e), "per_frame_l2_v": [float(v) for v in e]}
            print(f"long sequence ({len(e)} frames) {name}: mean L2-V {drift[name]['mean']:.3f} cm, "
                  f"slope {drift[name]['slope']:+.3f} cm / 1000 frames "
                  f"({100 * drift[name]['relative_slope']:+.1f}% of the mean)")
        results["long_sequence"] = {"motion": str(getattr(seq, "motion", "long")),
                                    "body": str(getattr(seq, "body", "")), "methods": drift}
        if args.drift_plot:
            import matplotlib

            matplotlib.use("Agg")
            import matplotlib.pyplot as plt

            fig, ax = plt.subplots(figsize=(9, 3.5))
            plot_drift(errors, ax=ax, smooth=15)
            ax.set_title(f"per-frame L2-V over a {len(seq.vertices)}-frame sequence")
            fig.tight_layout()
            atomic_savefig(fig, args.drift_plot, dpi=110)
            plt.close(fig)
            print(f"wrote {args.drift_plot}")
    results["seconds"] = time.perf_counter() - t0
    if args.json:
        save_results(results, args.json)
        print(f"wrote {args.json}")
    if args.markdown and results["methods"]:
        text = markdown_table(results) + "\n"
        if "quality_metrics" in results:
            text += "\n" + quality_table(results) + "\n"
        atomic_write_text(args.markdown, text)
        print(f"wrote {args.markdown}")
    return results
