"""Measuring methods on held-out clips.

- ``metrics``: the paper's error measures (L2-V, L2-dV, L2-J, ...) and the quality checks
  (volume, limb lengths, foot sliding, the dynamic part).
- ``runner``: every method on every sequence (`evaluate_methods`), long-sequence drift,
  the ``evaluate`` command's arguments; re-exported here.
- ``baselines``: methods without learning (the keypoint rig, the skinned oracle, ...).
- ``ablations``: the named configurations an instructor switches between.
- ``results``: tables of results; ``ranking``: "A beats B" with an interval over seeds.
"""
from .runner import (
    add_evaluate_arguments,
    baseline_methods,
    drift_statistics,
    error_split,
    evaluate_methods,
    long_sequence_errors,
    plot_drift,
    quality_metrics,
    run_evaluate,
    sequence_metrics,
)

__all__ = [
    "add_evaluate_arguments",
    "baseline_methods",
    "drift_statistics",
    "error_split",
    "evaluate_methods",
    "long_sequence_errors",
    "plot_drift",
    "quality_metrics",
    "run_evaluate",
    "sequence_metrics",
]
