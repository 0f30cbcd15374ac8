"""Tests for smf_lite.evaluation.ranking: paired differences and their bootstrap intervals."""
import numpy as np
import pytest

from smf_lite.evaluation.ranking import comparison_table, paired_difference, seed_summary


def _results(values_by_method, seed):
    return {"methods": {name: {"per_sequence": [{"L2-V": float(v)} for v in values]}
                        for name, values in values_by_method.items()}}


def _by_seed(shift, noise, seeds=3, n=20, rng=0):
    g = np.random.default_rng(rng)
    out = {}
    for s in range(seeds):
        base = 3 + g.normal(0, 1, n)  # sequences differ a lot; the pairing removes that
        out[s] = _results({"a": base + shift + g.normal(0, noise, n),
                           "b": base + g.normal(0, noise, n)}, s)
    return out


def test_a_consistent_gain_is_measured():
    d = paired_difference(_by_seed(-0.3, 0.05), "a", "b", "L2-V")
    assert d["verdict"] == "a lower"
    assert d["high"] < 0 and d["low"] < d["mean"] < d["high"]
    assert d["mean"] == pytest.approx(-0.3, abs=0.05)
    assert d["seeds"] == 3 and d["sequences"] == 20
    assert paired_difference(_by_seed(0.3, 0.05), "a", "b", "L2-V")["verdict"] == "b lower"


def test_noise_alone_is_no_measurable_difference():
    d = paired_difference(_by_seed(0.0, 0.5), "a", "b", "L2-V")
    assert d["verdict"] == "no measurable difference"
    assert d["low"] < 0 < d["high"]


def test_interval_is_reproducible_and_nan_sequences_are_dropped():
    r = _by_seed(-0.2, 0.1)
    assert paired_difference(r, "a", "b", "L2-V") == paired_difference(r, "a", "b", "L2-V")
    r[0]["methods"]["a"]["per_sequence"][0]["L2-V"] = None
    assert paired_difference(r, "a", "b", "L2-V")["sequences"] == 19


def test_bad_inputs_are_named():
    r = _by_seed(0.0, 0.1)
    with pytest.raises(ValueError, match="method 'c' is missing"):
        paired_difference(r, "a", "c", "L2-V")
    with pytest.raises(ValueError, match="metric 'L2-X' is missing"):
        paired_difference(r, "a", "b", "L2-X")
    r[1]["methods"]["a"]["per_sequence"].pop()
    with pytest.raises(ValueError, match="different numbers of sequences"):
        paired_difference(r, "a", "b", "L2-V")
    with pytest.raises(ValueError, match="empty"):
        paired_difference({}, "a", "b", "L2-V")


def test_seed_summary_and_table():
    r = _by_seed(-0.3, 0.05)
    s = seed_summary(r, "a", "L2-V")
    assert s["min"] <= s["mean"] <= s["max"] and len(s["per_seed"]) == 3
    d = paired_difference(r, "a", "b", "L2-V")
    table = comparison_table([{**d, "a_name": "smf_3d", "b_name": "njf", "metric": "L2-V"}])
    assert "smf_3d lower" in table and table.count("\n") == 2
