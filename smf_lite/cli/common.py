"""What several commands share: loading a checkpoint named by a flag, printing warnings,
checking that an output path can be written before any long work."""
from __future__ import annotations

import os
import sys
import tempfile
from pathlib import Path

from smf_lite.meshio import InputError

__all__ = ["check_output_path", "load_model", "warn"]


def load_model(path, flag: str = "--checkpoint"):
    """The SMF model of a checkpoint file, or an InputError naming ``flag``."""
    from smf_lite.models import SMF

    path = Path(path)
    if not path.is_file():
        raise InputError(f"{flag} {path}: no such file (a checkpoint written by "
                         "`python -m smf_lite train` is expected)")
    try:
        return SMF.load(path)
    except Exception as exc:  # torch and our loader raise several types for foreign files
        text = " ".join(str(exc).split())
        text = text[:120] + "..." if len(text) > 120 else text
        raise InputError(f"{flag} {path}: not a readable smf_lite checkpoint (a file "
                         f"written by `python -m smf_lite train` is expected; {text})") from exc


def warn(lines) -> None:
    """Each line on stderr as ``warning: ...``."""
    for line in lines:
        print(f"warning: {line}", file=sys.stderr)


def check_output_path(path, flag: str) -> Path:
    """Refuse, before any work, an output ``path`` that cannot be written: a folder, a
    parent that is a file, a place where no file can be created. Nothing is left behind
    (missing folders are not created here; the writers create them)."""
    path = Path(path)
    if path.is_dir():
        raise InputError(f"{flag} {path}: is a folder; a file name is expected")
    folder = path.parent
    while not folder.exists() and folder != folder.parent:
        folder = folder.parent
    if not folder.is_dir():
        raise InputError(f"{flag} {path}: {folder} is a file, not a folder")
    try:
        fd, probe = tempfile.mkstemp(dir=folder, prefix=".smf_lite_probe.")
    except OSError as exc:
        raise InputError(f"{flag} {path}: cannot write in {folder} "
                         f"({exc.strerror or type(exc).__name__})") from None
    os.close(fd)
    os.unlink(probe)
    return path
