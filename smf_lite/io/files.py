"""Atomic file writes: nothing half-written is ever left at the destination.

Every writer goes to a temporary file in the destination's folder, flushes it to disk and
renames it into place with ``os.replace`` (atomic on POSIX and Windows). If writing fails,
the temporary file is removed and the destination is untouched.
"""
from __future__ import annotations

import contextlib
import os
import tempfile
from pathlib import Path

__all__ = ["atomic_path", "atomic_savefig", "atomic_savez", "atomic_write",
           "atomic_write_text"]


def _umask() -> int:
    """The process umask (read by setting it and putting it back)."""
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


@contextlib.contextmanager
def atomic_path(path):
    """Yield a temporary file name next to ``path``; on success rename it to ``path``.

    For writers that need a file name rather than a handle (ffmpeg through imageio).
    The temporary file is removed if the block raises.

    Parameters
    ----------
    path : str or Path
        Destination; its folder is created if missing. The temporary name keeps the
        suffix, so writers that pick a format from it still work.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.stem}.", suffix=path.suffix)
    os.close(fd)
    try:
        yield Path(tmp)
        os.chmod(tmp, 0o666 & ~_umask())
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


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
        os.chmod(tmp, 0o666 & ~_umask())  # mkstemp made it 0o600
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
