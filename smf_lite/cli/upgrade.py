"""``python -m smf_lite upgrade OLD.pt NEW.pt``: a format-1 checkpoint (an older
smf_lite) rewritten as format 2 with the same weights (`smf_lite.io.upgrade`)."""
from __future__ import annotations

from smf_lite.io.upgrade import upgrade_checkpoint

__all__ = ["add_parser", "run_upgrade"]


def add_parser(sub):
    p = sub.add_parser("upgrade", help="rewrite a format-1 checkpoint as format 2")
    p.add_argument("old", metavar="OLD.pt", help="the format-1 checkpoint")
    p.add_argument("new", metavar="NEW.pt", help="where the format-2 checkpoint goes")
    return p


def run_upgrade(args) -> dict:
    return {"wrote": str(upgrade_checkpoint(args.old, args.new))}
