"""Command line: ``python -m smf_lite {train, animate, evaluate, demo, upgrade}``.

    python -m smf_lite train --preset tiny|small [--data DIR] [--out CKPT]
    python -m smf_lite animate [--checkpoint CKPT] --mesh REST.obj --keypoints KP.npy \
        --out OUT.npz|.glb|.mp4|.gif [--up y] [--units cm] [--annotation KP.json]
    python -m smf_lite animate --sample --out walk.gif
    python -m smf_lite evaluate --checkpoint CKPT --split unseen-motion|unseen-shape [--json OUT]
    python -m smf_lite demo [--out DIR]
    python -m smf_lite upgrade OLD.pt NEW.pt

Each command is a module of :mod:`smf_lite.cli`; this one only dispatches. The command
line is the one part of ``smf_lite`` that imports ``data_tools`` (to read datasets).
"""
from __future__ import annotations

import json
import sys

from smf_lite.cli import animate, demo, evaluate, train, upgrade
from smf_lite.cli.animate import SAMPLE_ANNOTATION, SAMPLE_KEYPOINTS, SAMPLE_MESH
from smf_lite.cli.common import Parser, dataset_hint, fail

__all__ = ["SAMPLE_ANNOTATION", "SAMPLE_KEYPOINTS", "SAMPLE_MESH", "build_parser", "main"]

COMMANDS = {"train": train.run_train, "animate": animate.run_animate, "demo": demo.run_demo,
            "upgrade": upgrade.run_upgrade}


def build_parser() -> Parser:
    parser = Parser(prog="python -m smf_lite",
                    description="Self-supervised Motion Fields, smf_lite: animate any "
                                "character mesh from keypoints, no rig, no template.")
    sub = parser.add_subparsers(dest="command", required=True)
    for command in (train, animate, evaluate, demo, upgrade):
        command.add_parser(sub)
    return parser


def main(argv=None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    parser = build_parser()
    if argv and argv[0] == "evaluate":  # its arguments are smf_lite.cli.evaluate's
        return evaluate.main(argv[1:])
    args = parser.parse_args(argv)
    prog = f"{parser.prog} {args.command}"
    try:
        result = COMMANDS[args.command](args)
    except (ValueError, FileNotFoundError) as exc:
        fail(prog, exc)
    except OSError as exc:
        fail(prog, dataset_hint(exc, args))
    if isinstance(result, dict):
        print(json.dumps(result, default=str))
    return 0


if __name__ == "__main__":
    sys.exit(main())
