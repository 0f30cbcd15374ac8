"""Long-sequence drift (the paper's Fig. 8): per-frame L2-V over a long sequence, a
least-squares line through it, and the plot of both."""
from __future__ import annotations

from collections.abc import Mapping

import numpy as np

from smf_lite.evaluation import metrics
from smf_lite.evaluation.runner import SCALE, predict

__all__ = ["drift_statistics", "long_sequence_errors", "plot_drift"]


def long_sequence_errors(model, sequence, keypoint_dim: int | None = None) -> np.ndarray:
    """(T,) per-frame L2-V (cm) of one method on one (long) sequence (duck-typed, as
    :mod:`smf_lite.evaluation.runner` reads it), from the keypoints it reads
    (``keypoint_dim``, default the model's ``config.keypoint_dim``)."""
    X = metrics.as_float64(predict(model, sequence, keypoint_dim), "predicted")
    X_gt = metrics.as_float64(sequence.vertices, "sequence.vertices")
    if X.shape != X_gt.shape:
        raise ValueError(f"model returned shape {tuple(X.shape)}, ground truth is {tuple(X_gt.shape)}")
    return np.array([metrics.l2_v(X[k], X_gt[k], scale=SCALE) for k in range(X.shape[0])])


def drift_statistics(errors, per_frames: int = 1000) -> dict:
    """Least-squares line through per-frame errors: is there an upward trend?

    Parameters
    ----------
    errors : (T,) array
        Per-frame error (e.g. L2-V), T >= 2.
    per_frames : int
        The slope is reported per this many frames.

    Returns
    -------
    dict with ``frames`` T, ``mean`` error, ``slope`` (error change per ``per_frames``
    frames), ``intercept`` (the fitted error at frame 0), ``relative_slope`` (slope / mean;
    the acceptance test of the long run asks for < 0.10), ``per_frames``.
    """
    e = np.asarray(errors, dtype=np.float64)
    if e.ndim != 1 or e.shape[0] < 2:
        raise ValueError(f"errors must be a (T,) array with T >= 2, got shape {e.shape}")
    if not np.isfinite(e).all():
        raise ValueError("errors contains NaN or inf")
    k = np.arange(e.shape[0], dtype=np.float64)
    slope, intercept = np.polyfit(k, e, 1)
    mean = float(e.mean())
    return {"frames": int(e.shape[0]), "mean": mean, "slope": float(slope * per_frames),
            "intercept": float(intercept),
            "relative_slope": float(slope * per_frames / mean) if mean > 0 else float("nan"),
            "per_frames": int(per_frames)}


def plot_drift(errors: Mapping, ax=None, fps: float | None = None, smooth: int = 1):
    """Per-frame error curves with their least-squares lines (the paper's Fig. 8).

    Parameters
    ----------
    errors : mapping name -> (T,) array of per-frame L2-V (cm)
    ax : matplotlib axes, optional
    fps : float, optional
        Label the x axis in seconds instead of frames.
    smooth : int
        Moving-average width for the drawn curve (the fit uses the raw errors).

    Returns
    -------
    matplotlib axes
    """
    import matplotlib.pyplot as plt

    if ax is None:
        _, ax = plt.subplots(figsize=(8, 3.5))
    for name, e in errors.items():
        e = np.asarray(e, dtype=float)
        stats = drift_statistics(e)
        x = np.arange(len(e), dtype=float)
        xs = x / fps if fps else x
        curve = np.convolve(e, np.ones(smooth) / smooth, mode="same") if smooth > 1 else e
        (line,) = ax.plot(xs, curve, lw=0.8,
                          label=f"{name} (mean {stats['mean']:.2f} cm, slope "
                                f"{100 * stats['relative_slope']:+.1f}% of mean / 1000 frames)")
        fit = stats["intercept"] + stats["slope"] / stats["per_frames"] * x
        ax.plot(xs, fit, color=line.get_color(), ls="--", lw=1.5)
    ax.set_xlabel("time (s)" if fps else "frame")
    ax.set_ylabel("L2-V (cm)")
    ax.set_ylim(bottom=0)
    ax.legend(fontsize=8)
    return ax
