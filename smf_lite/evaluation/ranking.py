"""Is method A better than method B? Paired differences with bootstrap intervals.

One training run is not a measurement: on the ``small`` preset the seed alone moves the
unseen-motion L2-V by about 1 cm. A claim "A beats B" therefore needs several seeds and an
interval. Here every method is trained with the same seeds and evaluated on the same
sequences, so each (seed, sequence) gives a *paired* difference ``A - B``; the mean
difference gets a 95% percentile interval from a two-level bootstrap that resamples the
seeds and, independently, the sequences (both with replacement). Where the interval
excludes zero the ordering is measured; otherwise the table says "no measurable
difference".

Inputs are the results of :func:`smf_lite.evaluation.evaluate_methods`, one per seed
(``{seed: results}``); a method's per-sequence rows must list the same sequences in the
same order for every seed and method (they do when one command evaluates them).
"""
from __future__ import annotations

import math
from collections.abc import Mapping

import numpy as np

__all__ = ["comparison_table", "paired_difference", "seed_summary"]


def _matrix(results_by_seed: Mapping, method: str, metric: str) -> np.ndarray:
    """(seeds, sequences) values of one metric for one method."""
    rows = []
    for seed, results in results_by_seed.items():
        methods = results["methods"]
        if method not in methods:
            raise ValueError(f"method {method!r} is missing from the results of seed {seed!r}; "
                             f"present: {sorted(methods)}")
        per_sequence = methods[method]["per_sequence"]
        if not per_sequence or metric not in per_sequence[0]:
            raise ValueError(f"metric {metric!r} is missing from {method!r} (seed {seed!r})")
        rows.append([float(r[metric]) if r[metric] is not None else math.nan
                     for r in per_sequence])
    lengths = {len(r) for r in rows}
    if len(lengths) != 1:
        raise ValueError(f"{method!r} has different numbers of sequences per seed: {lengths}")
    return np.asarray(rows, dtype=np.float64)


def paired_difference(results_by_seed: Mapping, a: str, b: str, metric: str,
                      n_boot: int = 4000, level: float = 0.95, seed: int = 0) -> dict:
    """Mean of metric(a) - metric(b) over seeds and sequences, with a bootstrap interval.

    Parameters
    ----------
    results_by_seed : mapping seed -> results of ``evaluate_methods`` (both methods in each)
    a, b : method names
    metric : a per-sequence key, e.g. ``"L2-V"``, ``"Accel"``, ``"Dyn-part"``
    n_boot : bootstrap resamples
    level : interval coverage
    seed : seeds the resampling (the result is reproducible)

    Returns
    -------
    dict with ``mean`` (a - b), ``low``, ``high`` (the interval), ``relative`` (mean / mean
    of b), ``a``, ``b`` (the two means), ``seeds``, ``sequences``, ``verdict``: ``"a
    lower"``, ``"b lower"`` or ``"no measurable difference"`` (lower is better for every
    metric of :mod:`smf_lite.evaluation` except the volume ratios), and what was compared,
    ``a_name``, ``b_name``, ``metric`` (a row of :func:`comparison_table`).
    """
    if len(results_by_seed) < 1:
        raise ValueError("results_by_seed is empty")
    if not 0 < level < 1:
        raise ValueError(f"level must lie in (0, 1), got {level!r}")
    A, B = _matrix(results_by_seed, a, metric), _matrix(results_by_seed, b, metric)
    if A.shape != B.shape:
        raise ValueError(f"{a!r} and {b!r} were evaluated on different sequences: "
                         f"{A.shape} vs {B.shape}")
    D = A - B                                                   # (seeds, sequences)
    keep = np.isfinite(D).all(axis=0)
    if not keep.any():
        raise ValueError(f"{metric!r} is NaN for every sequence of {a!r} or {b!r}")
    A, B, D = A[:, keep], B[:, keep], D[:, keep]
    S, N = D.shape
    rng = np.random.default_rng(seed)
    boot = np.empty(n_boot)
    for i in range(n_boot):
        seeds = rng.integers(0, S, S)
        seqs = rng.integers(0, N, N)
        boot[i] = D[np.ix_(seeds, seqs)].mean()
    tail = (1 - level) / 2
    low, high = np.quantile(boot, [tail, 1 - tail])
    mean = float(D.mean())
    verdict = ("a lower" if high < 0 else "b lower" if low > 0 else "no measurable difference")
    return {"a": float(A.mean()), "b": float(B.mean()), "mean": mean, "low": float(low),
            "high": float(high), "relative": mean / float(B.mean()) if B.mean() else math.nan,
            "seeds": S, "sequences": N, "level": level, "verdict": verdict,
            "a_name": a, "b_name": b, "metric": metric}


def seed_summary(results_by_seed: Mapping, method: str, metric: str) -> dict:
    """Mean over seeds of the per-seed mean over sequences, and the seeds' min and max."""
    per_seed = np.nanmean(_matrix(results_by_seed, method, metric), axis=1)
    return {"mean": float(per_seed.mean()), "min": float(per_seed.min()),
            "max": float(per_seed.max()), "per_seed": per_seed.tolist()}


def comparison_table(comparisons: list[dict], digits: int = 3) -> str:
    """Markdown: one row per comparison (dicts of :func:`paired_difference`), with the
    interval and the verdict in words."""
    lines = ["| comparison | metric | A | B | A - B [95% interval] | relative | verdict |",
             "|---|---|---|---|---|---|---|"]
    for c in comparisons:
        verdict = {"a lower": f"{c['a_name']} lower", "b lower": f"{c['b_name']} lower"}.get(
            c["verdict"], c["verdict"])
        lines.append(
            f"| {c['a_name']} vs {c['b_name']} | {c['metric']} | {c['a']:.{digits}f} | "
            f"{c['b']:.{digits}f} | {c['mean']:+.{digits}f} [{c['low']:+.{digits}f}, "
            f"{c['high']:+.{digits}f}] | {100 * c['relative']:+.0f}% | {verdict} |")
    return "\n".join(lines)
