"""Tests for smf_lite.models.anode: the windows and the time encoding of the correction."""
import itertools

import pytest
import torch

from smf_lite.models.anode import time_encoding, window_bounds


@pytest.mark.parametrize("T", [1, 31, 32, 33, 1000])
def test_windows_cover_every_frame_in_order(T):
    bounds = window_bounds(T, 32)
    assert len(bounds) == -(-T // 32)
    assert all(e - s == 32 for s, e in bounds[:-1])
    assert bounds[-1][1] - bounds[-1][0] == T - 32 * (len(bounds) - 1)
    assert bounds[0][0] == 0 and bounds[-1][1] == T
    assert all(a[1] == b[0] for a, b in itertools.pairwise(bounds))


def test_window_errors():
    with pytest.raises(ValueError, match="window"):
        window_bounds(10, 0)
    with pytest.raises(ValueError, match="n_frames"):
        window_bounds(0, 32)


def test_time_encoding_values():
    t = torch.tensor([0.0, 0.5])
    enc = time_encoding(t, 4)
    expected = torch.tensor([[0.0, 0.0, 1.0, 1.0], [1.0, 0.0, 0.0, -1.0]])
    assert torch.allclose(enc, expected, atol=1e-6)
