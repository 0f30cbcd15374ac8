"""The error a user's bad file or argument raises, and a library's error in one line."""
from __future__ import annotations

__all__ = ["InputError", "one_line"]


class InputError(ValueError):
    """A user-supplied file or argument is not what SMF expects (one-line message that
    names the argument or file, what was expected and what came)."""


def one_line(exc: BaseException, limit: int = 160) -> str:
    """A library's error as one short line for a message of ours: its first sentence,
    whitespace folded, ended at a word (with "...") if still longer than ``limit``."""
    text = " ".join(str(exc).split()) or type(exc).__name__
    first = text.split(". ")[0].rstrip(".")
    if len(first) <= limit:
        return first
    return first[:limit].rsplit(" ", 1)[0] + " ..."
