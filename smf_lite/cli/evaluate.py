"""``python -m smf_lite evaluate``: the paper's metrics per motion and method on a dataset
split (the table and its arguments are :mod:`smf_lite.evaluation`'s; this module hands it
the dataset and the long sequence, read through ``data_tools``)."""
from __future__ import annotations

from .common import Parser, dataset_hint, fail, load_dataset

__all__ = ["PROG", "add_parser", "main"]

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
    from smf_lite.evaluation import add_evaluate_arguments, run_evaluate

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
