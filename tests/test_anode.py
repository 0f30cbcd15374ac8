"""Tests for smf_lite.models.anode: the windows and the time encoding of the correction."""
import itertools

import pytest
import torch

from smf_lite.models.anode import query_attention, self_attention, time_encoding, window_bounds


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


@pytest.mark.parametrize("heads", [1, 4])
def test_the_encoders_attention_is_the_modules(heads):
    """self_attention and the folded query_attention give what nn.MultiheadAttention gives
    on the same weights, values and gradients (random weights, biases included)."""
    torch.manual_seed(0)
    mix = torch.nn.MultiheadAttention(8, heads, batch_first=True)
    pool = torch.nn.MultiheadAttention(8, heads, batch_first=True)
    for p in (*mix.parameters(), *pool.parameters()):
        torch.nn.init.normal_(p, std=0.5)
    x = torch.randn(5, 7, 8, dtype=torch.float64, requires_grad=True)
    query = torch.randn(8, dtype=torch.float64)
    mix, pool = mix.double(), pool.double()
    ours = self_attention(mix, x), query_attention(pool, query, x)
    theirs = mix(x, x, x, need_weights=False)[0], pool(query.expand(5, 1, 8), x, x,
                                                         need_weights=False)[0][:, 0]
    for a, b in zip(ours, theirs):
        torch.testing.assert_close(a, b)
        torch.testing.assert_close(torch.autograd.grad(a.sum(), x, retain_graph=True)[0],
                                   torch.autograd.grad(b.sum(), x, retain_graph=True)[0])
