"""What several commands share: reading a dataset (the command line is the one part of
``smf_lite`` that imports ``data_tools``), loading a checkpoint named by a flag, printing
warnings, checking that an output path can be written before any long work."""
from __future__ import annotations

import argparse
import os
import sys
import tempfile
from pathlib import Path

from smf_lite.io.meshes import InputError, one_line

__all__ = ["Parser", "check_output_path", "dataset_hint", "fail", "load_dataset", "load_model",
           "warn"]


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
        raise InputError(f"{flag} {path}: not a readable smf_lite checkpoint (a file "
                         f"written by `python -m smf_lite train` is expected; "
                         f"{one_line(exc, 120)})") from exc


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


def load_dataset(data, preset, build_if_missing=False):
    """The dataset in folder ``data``, or the ``preset``'s cache (built first if
    ``build_if_missing``, with a line saying so)."""
    from data_tools.dataset import load_dataset as open_dataset
    from data_tools.dataset import resolve_dir

    if data is not None:
        return open_dataset(data)
    root = resolve_dir(preset)
    if build_if_missing and not (root / "manifest.json").is_file():
        print(f"building the {preset!r} dataset into {root} (once; offline; the tiny preset "
              "takes about 3 minutes the first time, Anny's body model build included, "
              "then about 15 s; progress below)", file=sys.stderr, flush=True)
    return open_dataset(preset, build_if_missing=build_if_missing)


class Parser(argparse.ArgumentParser):
    """argparse with one-line errors: ``prog: error: what (see prog --help)``."""

    def error(self, message):
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def fail(prog: str, exc: BaseException) -> None:
    """Print one line for a bad input and exit with status 2."""
    print(f"{prog}: error: {' '.join(str(exc).split())}", file=sys.stderr)
    raise SystemExit(2)


def dataset_hint(exc: BaseException, args) -> str:
    """One line naming the dataset a command needs and how to get it; other OS errors
    (a full disk, a permission) are raised as they are."""
    from data_tools.dataset import DatasetFileError

    if not isinstance(exc, DatasetFileError):
        raise exc
    preset = getattr(args, "preset", None)
    if getattr(args, "data", None) is None and preset:
        return (f"the {preset!r} dataset is not built ({' '.join(str(exc).split())}); build "
                f"it with `python -m data_tools build --preset {preset}` or pass --preset "
                "tiny (the dataset `demo` builds) or --data DIR")
    return " ".join(str(exc).split())
