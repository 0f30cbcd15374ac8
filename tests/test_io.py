"""smf_lite.io: atomic writes that keep the user's umask."""
import os
import stat

import numpy as np
import pytest

from smf_lite.io import atomic_path, atomic_savez, atomic_write_text


@pytest.mark.parametrize("mask", [0o022, 0o077, 0o002])
def test_files_get_the_umask_permissions(tmp_path, mask):
    old = os.umask(mask)
    try:
        a = atomic_write_text(tmp_path / "a.txt", "hi")
        b = atomic_savez(tmp_path / "b.npz", x=np.zeros(3))
        with atomic_path(tmp_path / "c.bin") as tmp:
            tmp.write_bytes(b"x")
        c = tmp_path / "c.bin"
    finally:
        os.umask(old)
    for p in (a, b, c):
        assert stat.S_IMODE(p.stat().st_mode) == 0o666 & ~mask, p


def test_atomic_path_leaves_nothing_on_failure(tmp_path):
    with pytest.raises(RuntimeError), atomic_path(tmp_path / "d.mp4") as tmp:
        tmp.write_bytes(b"half")
        raise RuntimeError("encoder died")
    assert list(tmp_path.iterdir()) == []
