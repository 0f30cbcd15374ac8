"""Evaluation results: their metric names and units, markdown tables, and the JSON file.

:func:`~smf_lite.evaluation.evaluate_methods` returns a dict of this layout (checked by
:func:`validate_results`); :func:`markdown_table` prints it like the paper's Tables 1-2,
:func:`quality_table` prints what the averages hide, and :func:`save_results` /
:func:`load_results` write and read it as strict JSON (NaN as ``null``), atomically.
"""
from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

from smf_lite.io import atomic_write_text

__all__ = [
    "METRICS",
    "QUALITY_METRICS",
    "QUALITY_UNITS",
    "SCHEMA",
    "UNITS",
    "load_results",
    "markdown_table",
    "quality_table",
    "save_results",
    "validate_results",
]

METRICS = ("L2-V", "L2-dV", "L2-J", "L2-N")
SCHEMA = "smf_lite.evaluation/1"
UNITS = {"L2-V": "cm", "L2-dV": "cm/frame", "L2-J": "Frobenius, dimensionless",
         "L2-N": "degrees"}
QUALITY_METRICS = ("Placement", "Shape", "Vol mean", "Vol worst", "Bone-len", "Foot slide",
                   "Accel", "Dyn-part")
QUALITY_UNITS = {
    "Placement": "cm between predicted and true vertex centroids (global placement)",
    "Shape": "cm, L2-V after moving both meshes to their centroids (local shape)",
    "Vol mean": "predicted / ground-truth enclosed volume, mean over frames (1 is right)",
    "Vol worst": "the same ratio in the worst frame (the lowest)",
    "Bone-len": "% mean relative bone-length error at the keypoints",
    "Foot slide": "cm/frame the predicted toes and heels slide where the ground truth's "
                  "are planted",
    "Accel": "cm/frame^2 (the smf_lite datasets: 30 frames/s)",
    "Dyn-part": "cm, (predicted - its quasi-static part) vs (ground truth - skinned); "
                "needs skinned_vertices",
}

# ----------------------------------------------------------------------------- tables


def markdown_table(results: dict, metrics=METRICS, digits: int = 3, motions=None) -> str:
    """The results as a markdown table like the paper's Tables 1-2.

    One row per method; for each motion (and a final ``mean`` group) one column per
    metric. The best (lowest) value of each column is in bold.

    Parameters
    ----------
    results : dict from :func:`~smf_lite.evaluation.evaluate_methods` / :func:`load_results`
    metrics : sequence of metric names
    digits : int
        Decimals printed.
    motions : list of str, optional
        Column groups to show (default: all motions in the results, sorted).

    Returns
    -------
    str
    """
    validate_results(results)
    methods = results["methods"]
    if motions is None:
        motions = sorted({mo for m in methods.values() for mo in m["per_motion"]})
    groups = [*motions, "mean"]
    units = results.get("units", {})
    header = ["method"] + [f"{g} {k}" for g in groups for k in metrics]
    rows = []
    for name, m in methods.items():
        cells = []
        for g in groups:
            vals = m["mean"] if g == "mean" else m["per_motion"].get(g, {})
            cells += [vals.get(k, float("nan")) for k in metrics]
        rows.append((name, cells))
    best = [np.nanmin([r[1][i] for r in rows]) if any(np.isfinite(r[1][i]) for r in rows)
            else float("nan") for i in range(len(header) - 1)]
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    for name, cells in rows:
        text = []
        for i, v in enumerate(cells):
            s = "n/a" if not np.isfinite(v) else f"{v:.{digits}f}"
            if np.isfinite(v) and len(rows) > 1 and v == best[i]:
                s = f"**{s}**"
            text.append(s)
        lines.append("| " + " | ".join([name, *text]) + " |")
    unit_note = ", ".join(f"{k} in {units[k]}" for k in metrics if units.get(k))
    if unit_note:
        lines.append("")
        lines.append(f"Units: {unit_note}. Lower is better; best per column in bold.")
    return "\n".join(lines)


def quality_table(results: dict, digits: int = 2, metrics=QUALITY_METRICS) -> str:
    """The :data:`QUALITY_METRICS` as a markdown table: one row per method, the mean
    over all sequences (the worst frame for ``Vol worst``).

    Best per column in bold: the volume ratios closest to 1, the lowest otherwise. A
    results file written before these metrics existed gives ``n/a`` cells.

    Parameters
    ----------
    results : dict from :func:`~smf_lite.evaluation.evaluate_methods` / :func:`load_results`
    digits : int
    metrics : sequence of names among :data:`QUALITY_METRICS`

    Returns
    -------
    str
    """
    validate_results(results)
    unknown = [k for k in metrics if k not in QUALITY_METRICS]
    if unknown:
        raise ValueError(f"metrics must be among {list(QUALITY_METRICS)}, got {unknown}")
    rows = [(name, [float(m["mean"].get(k, float("nan"))) for k in metrics])
            for name, m in results["methods"].items()]

    def badness(k, v):  # lower is better
        return abs(math.log(v)) if k.startswith("Vol") and v > 0 else v

    best = []
    for i, k in enumerate(metrics):
        vals = [badness(k, r[1][i]) for r in rows if np.isfinite(r[1][i])]
        best.append(min(vals) if vals else float("nan"))
    lines = ["| method | " + " | ".join(metrics) + " |", "|" + "---|" * (len(metrics) + 1)]
    for name, cells in rows:
        text = []
        for i, (k, v) in enumerate(zip(metrics, cells)):
            s = "n/a" if not np.isfinite(v) else f"{v:.{digits}f}"
            if np.isfinite(v) and len(rows) > 1 and badness(k, v) == best[i]:
                s = f"**{s}**"
            text.append(s)
        lines.append("| " + " | ".join([name, *text]) + " |")
    units = {**QUALITY_UNITS, **results.get("quality_units", {})}
    lines.append("")
    lines.append("Units: " + "; ".join(f"{k}: {units[k]}" for k in metrics) + ". Best per "
                 "column in bold (volume ratios: closest to 1; else lowest). n/a: the "
                 "sequences lack the input (keypoint annotation, skinned_vertices).")
    return "\n".join(lines)


# ----------------------------------------------------------------------------- JSON


def _clean(obj):
    """NaN/inf -> None so that the file is strict JSON."""
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if isinstance(obj, dict):
        return {k: _clean(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_clean(v) for v in obj]
    if isinstance(obj, np.generic):
        return _clean(obj.item())
    return obj


def save_results(results: dict, path) -> Path:
    """Write results as strict JSON (NaN as null), atomically. Returns the path."""
    validate_results(results)
    return atomic_write_text(path, json.dumps(_clean(results), indent=1, allow_nan=False))


def load_results(path) -> dict:
    """Read a file written by :func:`save_results` and check its layout."""
    with open(path) as fh:
        obj = json.load(fh)
    validate_results(obj, allow_null=True)
    return _unclean_results(obj)


def _unclean_results(obj):
    out = dict(obj)
    out["methods"] = {
        name: {
            **m,
            "per_motion": {mo: {k: (float("nan") if v is None else v) for k, v in d.items()}
                           for mo, d in m["per_motion"].items()},
            "mean": {k: (float("nan") if v is None else v) for k, v in m["mean"].items()},
        }
        for name, m in obj["methods"].items()
    }
    return out


def validate_results(results, allow_null: bool = False) -> None:
    """Check the results layout; raise ValueError naming the first thing that is wrong.

    Layout::

        {"schema": "smf_lite.evaluation/1", "metrics": ["L2-V", ...], "units": {...},
         "split": str (optional), "long_sequence": {...} (optional),
         "methods": {name: {"per_motion": {motion: {metric: float}},
                            "mean": {metric: float},
                            "per_sequence": [{"motion", "body", "frames", metric...}],
                            "frames_per_second": float}}}
    """
    def number(v, where):
        if v is None and allow_null:
            return
        if not isinstance(v, (int, float)) or isinstance(v, bool):
            raise TypeError(f"{where} must be a number, got {v!r}")

    if not isinstance(results, dict):
        raise TypeError(f"results must be a dict, got {type(results).__name__}")
    if results.get("schema") != SCHEMA:
        raise ValueError(f"results['schema'] must be {SCHEMA!r}, got {results.get('schema')!r}")
    if list(results.get("metrics", [])) != list(METRICS):
        raise ValueError(f"results['metrics'] must be {list(METRICS)}, got {results.get('metrics')!r}")
    methods = results.get("methods")
    if not isinstance(methods, dict) or (not methods and "long_sequence" not in results):
        raise ValueError("results['methods'] must be a non-empty dict")
    for name, m in methods.items():
        for key in ("per_motion", "mean", "per_sequence"):
            if key not in m:
                raise ValueError(f"results['methods'][{name!r}] lacks {key!r}")
        for motion, vals in m["per_motion"].items():
            for k in METRICS:
                if k not in vals:
                    raise ValueError(f"results['methods'][{name!r}]['per_motion'][{motion!r}] lacks {k!r}")
                number(vals[k], f"results['methods'][{name!r}]['per_motion'][{motion!r}][{k!r}]")
        for k in METRICS:
            if k not in m["mean"]:
                raise ValueError(f"results['methods'][{name!r}]['mean'] lacks {k!r}")
            number(m["mean"][k], f"results['methods'][{name!r}]['mean'][{k!r}]")
        for k in results.get("quality_metrics", []):  # optional: absent in older files
            if k not in QUALITY_METRICS:
                raise ValueError(f"results['quality_metrics'] has unknown {k!r}; known: "
                                 f"{list(QUALITY_METRICS)}")
            if k in m["mean"]:
                number(m["mean"][k], f"results['methods'][{name!r}]['mean'][{k!r}]")
        for i, row in enumerate(m["per_sequence"]):
            for k in ("motion", "body", "frames", *METRICS):
                if k not in row:
                    raise ValueError(f"results['methods'][{name!r}]['per_sequence'][{i}] lacks {k!r}")
