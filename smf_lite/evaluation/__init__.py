"""Measuring methods on held-out clips.

- ``metrics``: the paper's four error measures (L2-V, L2-dV, L2-J, L2-N);
- ``quality``: what the averages hide (volume, limb lengths, foot sliding, the dynamic
  part, rigid parts, folded faces).
- ``runner``: every method on every sequence (`evaluate_methods`); ``drift``: the error
  over a long sequence (the paper's Fig. 8); both re-exported here.
- ``baselines``: methods without learning (the keypoint rig, the skinned oracle, ...),
  made by name with `baseline_methods` (re-exported here).
- ``reconstruction``: how well the kinetic codes keep a motion (paper Table 3).
- ``ablations``: the named configurations an instructor switches between.
- ``results``: tables of results; ``ranking``: "A beats B" with an interval over seeds.
"""
from .baselines import baseline_methods
from .drift import drift_statistics, long_sequence_errors, plot_drift
from .runner import error_split, evaluate_methods, quality_metrics, sequence_metrics

__all__ = [
    "baseline_methods",
    "drift_statistics",
    "error_split",
    "evaluate_methods",
    "long_sequence_errors",
    "plot_drift",
    "quality_metrics",
    "sequence_metrics",
]
