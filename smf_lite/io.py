"""Atomic file writes: nothing half-written is ever left at the destination.

Every writer goes to a temporary file in the destination's folder, flushes it to disk and
renames it into place with ``os.replace`` (atomic on POSIX and Windows). If writing fails,
the temporary file is removed and the destination is untouched.
"""
from __future__ import annotations

import os
import tempfile
from pathlib import Path

__all__ = ["atomic_savefig", "atomic_savez", "atomic_write", "atomic_write_text"]


def atomic_write(path, write, *, binary: bool = True) -> Path:
    """Call ``write(fh)`` on a temporary file next to ``path``, then rename it to ``path``.

    Parameters
    ----------
    path : str or Path
        Destination; its folder is created if missing.
    write : callable
        Receives the open file handle and writes the whole content.
    binary : bool
        Open the temporary file in binary (default) or text mode.

    Returns
    -------
    Path
        ``path``.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "wb" if binary else "w") as fh:
            write(fh)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise
    return path


def atomic_savez(path, **arrays) -> Path:
    """``numpy.savez(path, **arrays)``, atomically (``path`` keeps its name as given)."""
    import numpy as np

    return atomic_write(path, lambda fh: np.savez(fh, **arrays))


def atomic_write_text(path, text: str) -> Path:
    """Write ``text`` to ``path`` atomically."""
    return atomic_write(path, lambda fh: fh.write(text), binary=False)


def atomic_savefig(fig, path, **savefig_kwargs) -> Path:
    """``fig.savefig(path)`` atomically; the format follows ``path``'s suffix."""
    fmt = Path(path).suffix.lstrip(".") or "png"
    return atomic_write(path, lambda fh: fig.savefig(fh, format=fmt, **savefig_kwargs))
