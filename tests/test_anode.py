"""Tests for smf_lite.models.anode: the windows and the time encoding of the correction."""
import itertools

import pytest
import torch

from smf_lite.models.anode import split_windows, stitch_windows, time_encoding, window_bounds


@pytest.mark.parametrize("T", [1, 31, 32, 33, 1000])
def test_split_stitch_preserves_order_and_count(T):
    x = torch.arange(T * 2).reshape(T, 2)
    windows = split_windows(x, 32)
    assert len(windows) == -(-T // 32)
    assert all(w.shape[0] == 32 for w in windows[:-1])
    assert windows[-1].shape[0] == T - 32 * (len(windows) - 1)
    assert torch.equal(stitch_windows(windows), x)
    bounds = window_bounds(T, 32)
    assert bounds[0][0] == 0 and bounds[-1][1] == T
    assert all(a[1] == b[0] for a, b in itertools.pairwise(bounds))


def test_window_errors():
    with pytest.raises(ValueError, match="window"):
        window_bounds(10, 0)
    with pytest.raises(ValueError, match="n_frames"):
        window_bounds(0, 32)
    with pytest.raises(ValueError, match="trailing shape"):
        stitch_windows([torch.zeros(2, 3), torch.zeros(2, 4)])


def test_time_encoding_values():
    t = torch.tensor([0.0, 0.5])
    enc = time_encoding(t, 4)
    expected = torch.tensor([[0.0, 0.0, 1.0, 1.0], [1.0, 0.0, 0.0, -1.0]])
    assert torch.allclose(enc, expected, atol=1e-6)
