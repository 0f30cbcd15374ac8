"""Evaluation: the paper's metrics per motion and method, tables, and long-sequence drift.

The paper (Sec. 4.2, Tables 1-2) reports, per unseen motion and per method,

- L2-V   vertex error,
- L2-dV  vertex-velocity error (temporal coherence),
- L2-J   Jacobian error (local deformation),
- L2-N   angle between predicted and ground-truth face normals, in degrees,

all computed here by :mod:`smf_lite.metrics` (see there for the exact definitions and
units). :func:`evaluate_methods` runs any number of trained models ("methods") over a list
of sequences and averages per motion category (over bodies and clips);
:func:`markdown_table` prints it like the paper's tables; :func:`save_results` writes a
JSON file whose layout :func:`validate_results` checks. :func:`drift_statistics` fits a
least-squares line to per-frame L2-V over a long sequence (the paper's Fig. 8) and
:func:`plot_drift` draws it.

Sequences are duck-typed (``vertices`` (T, n, 3), ``faces`` (m, 3), ``rest_vertices``
(n, 3), ``keypoints`` (T, K, 3), ``keypoints_2d`` (T, K, 2), ``motion``, ``body``); this
module never imports ``data_tools``. Only :func:`run_evaluate` (the command line) loads a
dataset, through ``data_tools``, at call time.

Beyond the paper's four, every method also gets the :data:`QUALITY_METRICS` (see
:func:`quality_metrics`): volume ratio (mean and worst frame), bone-length error at the
keypoints, foot sliding, acceleration error and the dynamic-part error. They read more of
the sequence when it has it: ``annotation`` (``names`` and per-keypoint ``faces``, for
keypoints measured on the predicted mesh), ``skinned_vertices`` (T, n, 3) (the ground
truth without soft-tissue dynamics) and ``fps``; what a sequence lacks is reported as NaN
(``null`` in JSON, ``n/a`` in tables). A method is anything with
``animate(rest_vertices, faces, keypoints)``, or with ``animate_sequence(sequence,
keypoints)`` when it needs more of the sequence (the baselines of
:mod:`smf_lite.baselines` read ``rest_keypoints``).
"""
from __future__ import annotations

import json
import math
import time
from collections.abc import Mapping
from pathlib import Path

import numpy as np
import torch

from smf_lite import metrics
from smf_lite.geometry import PoissonSolver
from smf_lite.io import atomic_savefig, atomic_write_text

__all__ = [
    "METRICS",
    "QUALITY_METRICS",
    "SCHEMA",
    "add_evaluate_arguments",
    "drift_statistics",
    "error_split",
    "evaluate_methods",
    "load_results",
    "long_sequence_errors",
    "markdown_table",
    "plot_drift",
    "quality_metrics",
    "quality_table",
    "run_evaluate",
    "save_results",
    "sequence_metrics",
    "validate_results",
]

METRICS = ("L2-V", "L2-dV", "L2-J", "L2-N")
SCHEMA = "smf_lite.evaluation/1"
SCALE = 100.0  # the data are in metres: L2-V and L2-dV are reported in centimetres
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
FOOT_KEYPOINTS = ("toe.L", "heel.L", "toe.R", "heel.R")  # the foot points of foot sliding


# ----------------------------------------------------------------------------- metrics


def _as_tensor(x, name, dtype=torch.float64):
    if isinstance(x, torch.Tensor):
        return x.detach().to(dtype=dtype, device="cpu")
    try:
        return torch.as_tensor(np.asarray(x), dtype=dtype)
    except Exception as exc:  # pragma: no cover - message only
        raise TypeError(f"{name} must be an array or tensor, got {type(x).__name__}") from exc


def sequence_metrics(predicted, ground_truth, faces, rest_vertices,
                     per_frame: bool = False) -> dict:
    """The four metrics of one predicted sequence against its ground truth.

    Parameters
    ----------
    predicted, ground_truth : (T, n, 3) arrays or tensors
        Vertex positions per frame.
    faces : (m, 3) int array
    rest_vertices : (n, 3) array
        The rest mesh (its Jacobians define the frames the Jacobian error is measured in).
    per_frame : bool
        Also return ``"L2-V per frame"``, a (T,) list of floats.

    Returns
    -------
    dict with float values for the keys of :data:`METRICS` (units: see
    :mod:`smf_lite.metrics`), and ``"frames"``.
    """
    X = _as_tensor(predicted, "predicted")
    X_gt = _as_tensor(ground_truth, "ground_truth")
    if X.dim() != 3 or X.shape[-1] != 3:
        raise ValueError(f"predicted must have shape (T, n, 3), got {tuple(X.shape)}")
    if X.shape != X_gt.shape:
        raise ValueError(
            f"ground_truth must have the shape of predicted {tuple(X.shape)}, got {tuple(X_gt.shape)}"
        )
    F = np.asarray(faces)
    V0 = np.asarray(rest_vertices, dtype=np.float64)
    solver = _solver_cache(V0, F)  # only its gradient operator is used: J = G X
    J, J_gt = solver.jacobians(X), solver.jacobians(X_gt)
    out = {
        "L2-V": metrics.l2_v(X, X_gt, scale=SCALE),
        "L2-dV": metrics.l2_dv(X, X_gt, scale=SCALE) if X.shape[0] > 1 else float("nan"),
        "L2-J": metrics.l2_j(J, J_gt),
        "L2-N": metrics.l2_n(X, X_gt, F),
        "frames": int(X.shape[0]),
    }
    if per_frame:
        out["L2-V per frame"] = [metrics.l2_v(X[k], X_gt[k], scale=SCALE) for k in range(len(X))]
    return out


def error_split(predicted, ground_truth) -> dict:
    """L2-V split into global placement and local shape, cm.

    predicted, ground_truth : (T, n, 3) arrays or tensors, one topology. Returns
    ``{"Placement": mean distance between the two vertex centroids, "Shape": L2-V after
    moving both meshes to their centroids}``.
    """
    X = _as_tensor(predicted, "predicted")
    X_gt = _as_tensor(ground_truth, "ground_truth")
    cX, cG = X.mean(-2, keepdim=True), X_gt.mean(-2, keepdim=True)           # (T, 1, 3)
    return {"Placement": SCALE * float((cX - cG).norm(dim=-1).mean()),
            "Shape": metrics.l2_v(X - cX, X_gt - cG, scale=SCALE)}


def quality_metrics(predicted, ground_truth, faces, *, keypoint_faces=None,
                    keypoint_names=None, skinned=None, predicted_static=None) -> dict:
    """What the paper's averages hide: volume, limb length, feet, accelerations, dynamics.

    Parameters
    ----------
    predicted, ground_truth : (T, n, 3) arrays or tensors
    faces : (m, 3) int array
    keypoint_faces : sequence of K int arrays, optional
        Faces of each keypoint on this mesh (a keypoint is the centroid of its faces);
        with ``keypoint_names`` it gives the bone-length error and foot sliding.
    keypoint_names : sequence of K str, optional
        Bones are the pairs of :data:`smf_lite.baselines.HUMANOID_BONES` whose names are
        all present; feet are :data:`FOOT_KEYPOINTS`.
    skinned : (T, n, 3) array, optional
        The ground truth without soft-tissue dynamics (for the dynamic-part error).
    predicted_static : (T, n, 3) array, optional
        The method's own quasi-static prediction (default: ``predicted``, a method with no
        dynamic part). See :func:`smf_lite.metrics.dynamic_part_error`.

    Returns
    -------
    dict with a float (NaN where an input is missing) for each of :data:`QUALITY_METRICS`
    (units: :data:`QUALITY_UNITS`), and ``"Foot contacts"``: the number of (foot point,
    step) pairs the ground truth keeps planted (the weight of ``"Foot slide"`` when
    averaging).
    """
    from smf_lite.baselines import HUMANOID_BONES

    X = _as_tensor(predicted, "predicted")
    X_gt = _as_tensor(ground_truth, "ground_truth")
    if X.dim() != 3 or X.shape != X_gt.shape:
        raise ValueError(f"predicted and ground_truth must both have shape (T, n, 3), got "
                         f"{tuple(X.shape)} and {tuple(X_gt.shape)}")
    nan = float("nan")
    ratios = metrics.volume_ratios(X, X_gt, np.asarray(faces))
    out = {**error_split(X, X_gt),
           "Vol mean": float(ratios.mean()), "Vol worst": float(ratios.min()),
           "Bone-len": nan, "Foot slide": nan, "Foot contacts": 0,
           "Accel": metrics.acceleration_error(X, X_gt, scale=SCALE) if len(X) > 2 else nan,
           "Dyn-part": nan}
    if keypoint_faces is not None and keypoint_names is not None:
        names = [str(n) for n in keypoint_names]
        if len(names) != len(keypoint_faces):
            raise ValueError(f"keypoint_names has {len(names)} names, keypoint_faces "
                             f"{len(keypoint_faces)} face sets")
        P = metrics.face_set_centroids(X, faces, keypoint_faces)            # (T, K, 3)
        P_gt = metrics.face_set_centroids(X_gt, faces, keypoint_faces)
        bones = [(names.index(a), names.index(b)) for a, b in HUMANOID_BONES
                 if a in names and b in names]
        if bones:
            out["Bone-len"] = metrics.bone_length_error(P, P_gt, np.array(bones))
        feet = [names.index(n) for n in FOOT_KEYPOINTS if n in names]
        if feet and len(X) > 1:
            out["Foot contacts"] = int(metrics.foot_contacts(P_gt[:, feet]).sum())
            out["Foot slide"] = metrics.foot_sliding(P[:, feet], P_gt[:, feet], scale=SCALE)
    if skinned is not None:
        out["Dyn-part"] = metrics.dynamic_part_error(
            X, X_gt, _as_tensor(skinned, "skinned"),
            pred_static=X if predicted_static is None else _as_tensor(predicted_static,
                                                                      "predicted_static"),
            scale=SCALE)
    return out


def _sequence_quality_inputs(sequence) -> dict:
    """The optional inputs of :func:`quality_metrics` a (duck-typed) sequence offers."""
    out = {}
    annotation = getattr(sequence, "annotation", None)
    if annotation is not None and hasattr(annotation, "faces") and hasattr(annotation, "names"):
        out["keypoint_faces"] = list(annotation.faces)
        out["keypoint_names"] = list(annotation.names)
    try:
        skinned = getattr(sequence, "skinned_vertices", None)
    except KeyError:  # a dataset file written before the field existed
        skinned = None
    if skinned is not None:
        out["skinned"] = skinned
    return out


def _static_prediction(model, sequence, keypoints, predicted, contexts: dict):
    """A method's quasi-static prediction (its output without its temporal part).

    Per-frame methods (``model.per_frame`` true, or an SMF without correction) return
    ``predicted`` itself; an SMF with its correction: the same model's Poisson solve of
    the posed Jacobians before the correction. None for a method of unknown kind."""
    if getattr(model, "per_frame", False):
        return predicted
    if not hasattr(model, "prepare"):
        return None
    if getattr(model, "correction", None) is None:
        return predicted
    return model.animate(sequence.rest_vertices, sequence.faces, keypoints,
                         context=_context(model, sequence, contexts), correction=False)


_SOLVERS: dict = {}


def _mesh_key(V, F) -> tuple:
    V, F = np.ascontiguousarray(V), np.ascontiguousarray(F)
    return (V.shape, F.shape, hash(V.tobytes()), hash(F.tobytes()))


def _solver_cache(V, F) -> PoissonSolver:
    """One PoissonSolver per rest mesh (the last few kept): many sequences share a body."""
    key = _mesh_key(V, F)
    if key not in _SOLVERS:
        if len(_SOLVERS) >= 8:
            _SOLVERS.pop(next(iter(_SOLVERS)))
        _SOLVERS[key] = PoissonSolver(V, F)
    return _SOLVERS[key]


def _animate(model, sequence, keypoints, contexts: dict):
    """model.animate, reusing the model's per-mesh context (features, factorisation) when
    the model offers one (``prepare``) -- it depends on the mesh and the config only.
    A method with ``animate_sequence`` (the baselines) reads the sequence itself."""
    if hasattr(model, "animate_sequence"):
        return model.animate_sequence(sequence, keypoints)
    if not hasattr(model, "prepare"):
        return model.animate(sequence.rest_vertices, sequence.faces, keypoints)
    return model.animate(sequence.rest_vertices, sequence.faces, keypoints,
                         context=_context(model, sequence, contexts))


def _context(model, sequence, contexts: dict):
    """The model's context of the sequence's rest mesh, prepared once per mesh and config."""
    cfg = getattr(model.config, "deformation", None)
    key = (_mesh_key(sequence.rest_vertices, sequence.faces), repr(cfg))
    if key not in contexts:
        contexts[key] = model.prepare(sequence.rest_vertices, sequence.faces)
    return contexts[key]


def _keypoints_for(sequence, keypoint_dim: int):
    if keypoint_dim == 2:
        return np.asarray(sequence.keypoints_2d)
    return np.asarray(sequence.keypoints)


def evaluate_methods(methods: Mapping, sequences, progress: bool = True,
                     quality: bool = True) -> dict:
    """Run every method on every sequence and average the metrics per motion category.

    Parameters
    ----------
    methods : mapping name -> model
        Each model has ``animate(rest_vertices, faces, keypoints) -> (T, n, 3)`` and a
        ``config.keypoint_dim`` (2 or 3) saying which keypoints it reads.
    sequences : list of sequences (duck-typed, see the module docstring)
    progress : bool
        Show a ``tqdm.auto`` bar.
    quality : bool
        Also compute the :data:`QUALITY_METRICS` (see :func:`quality_metrics`): per
        sequence, per motion and in the mean (frame-weighted; ``Vol worst`` is the
        minimum over frames, ``Foot slide`` weighted by the planted steps).

    Returns
    -------
    dict, the results layout checked by :func:`validate_results`, without ``split``.
    ``frames_per_second`` of a method is its throughput over the whole loop (animate
    plus metrics; the per-mesh preparation is cached across sequences), not a benchmark:
    see ``benchmarks/inference.py`` for that.
    """
    from tqdm.auto import tqdm

    if not isinstance(methods, Mapping) or len(methods) == 0:
        raise ValueError("methods must be a non-empty mapping name -> model")
    sequences = list(sequences)
    if not sequences:
        raise ValueError("sequences is empty: nothing to evaluate")
    results = {"schema": SCHEMA, "metrics": list(METRICS), "units": _units(),
               "methods": {}}
    bar = tqdm(total=len(methods) * len(sequences), desc="evaluate", disable=not progress)
    contexts: dict = {}
    for name, model in methods.items():
        per_sequence = []
        t0 = time.perf_counter()
        frames = 0
        for seq in sequences:
            kp = _keypoints_for(seq, _keypoint_dim(model))
            with torch.no_grad():
                pred = _animate(model, seq, kp, contexts)
            m = sequence_metrics(pred, seq.vertices, seq.faces, seq.rest_vertices)
            if quality:
                extra = _sequence_quality_inputs(seq)
                if "skinned" in extra:
                    extra["predicted_static"] = _static_prediction(model, seq, kp, pred,
                                                                   contexts)
                m.update(quality_metrics(pred, seq.vertices, seq.faces, **extra))
                m["fps"] = float(getattr(seq, "fps", float("nan")))
            per_sequence.append({"motion": str(seq.motion), "body": str(seq.body), **m})
            frames += m["frames"]
            bar.update(1)
        seconds = time.perf_counter() - t0
        results["methods"][name] = {
            "per_sequence": per_sequence,
            "per_motion": _average_by(per_sequence, "motion"),
            "mean": _average(per_sequence),
            "frames_per_second": frames / max(seconds, 1e-9),
        }
    bar.close()
    if quality:
        results["quality_metrics"] = list(QUALITY_METRICS)
        results["quality_units"] = dict(QUALITY_UNITS)
    return results


def _keypoint_dim(model) -> int:
    cfg = getattr(model, "config", None)
    return int(getattr(cfg, "keypoint_dim", 3))


def _units() -> dict:
    return dict(UNITS)


def _average(rows) -> dict:
    """Frame-weighted mean of each metric over rows (NaN values are skipped); the quality
    metrics when the rows have them (``Vol worst``: the minimum; ``Foot slide``: weighted
    by ``Foot contacts``)."""
    out = {}
    present = [k for k in QUALITY_METRICS if rows and all(k in r for r in rows)]
    for key in (*METRICS, *present):
        vals = np.array([r[key] for r in rows], dtype=float)
        if key == "Foot slide":
            w = np.array([r.get("Foot contacts", 0) for r in rows], dtype=float)
        else:
            w = np.array([r["frames"] for r in rows], dtype=float)
        ok = np.isfinite(vals) & (w > 0)
        if not ok.any():
            out[key] = float("nan")
        elif key == "Vol worst":
            out[key] = float(vals[ok].min())
        else:
            out[key] = float(np.sum(vals[ok] * w[ok]) / np.sum(w[ok]))
    return out


def _average_by(rows, key) -> dict:
    groups: dict[str, list] = {}
    for r in rows:
        groups.setdefault(r[key], []).append(r)
    return {g: _average(groups[g]) for g in sorted(groups)}


# ----------------------------------------------------------------------------- tables


def markdown_table(results: dict, metrics=METRICS, digits: int = 3, motions=None) -> str:
    """The results as a markdown table like the paper's Tables 1-2.

    One row per method; for each motion (and a final ``mean`` group) one column per
    metric. The best (lowest) value of each column is in bold.

    Parameters
    ----------
    results : dict from :func:`evaluate_methods` / :func:`load_results`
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
    results : dict from :func:`evaluate_methods` / :func:`load_results`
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


# ----------------------------------------------------------------------------- drift


def long_sequence_errors(model, sequence, keypoint_dim: int | None = None) -> np.ndarray:
    """Per-frame L2-V (cm) of one model on one (long) sequence.

    Parameters
    ----------
    model : object with ``animate(rest_vertices, faces, keypoints) -> (T, n, 3)``
    sequence : duck-typed sequence (see the module docstring)
    keypoint_dim : int, optional
        2 or 3; default ``model.config.keypoint_dim``.

    Returns
    -------
    (T,) float64 array, L2-V of every frame in centimetres.
    """
    D = keypoint_dim if keypoint_dim is not None else _keypoint_dim(model)
    with torch.no_grad():
        if hasattr(model, "animate_sequence"):  # the baselines read the rest keypoints
            pred = model.animate_sequence(sequence, _keypoints_for(sequence, D))
        else:
            pred = model.animate(sequence.rest_vertices, sequence.faces,
                                 _keypoints_for(sequence, D))
    X = _as_tensor(pred, "predicted")
    X_gt = _as_tensor(sequence.vertices, "sequence.vertices")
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


# ----------------------------------------------------------------------------- command line


def add_evaluate_arguments(parser) -> None:
    """Arguments of ``python -m smf_lite evaluate`` (added to an argparse parser)."""
    parser.add_argument("--checkpoint", action="append", default=None, metavar="[NAME=]CKPT",
                        help="a trained model; repeat for several methods. NAME defaults "
                             "to the method stored in the checkpoint, else the file name")
    parser.add_argument("--baseline", action="append", default=None,
                        choices=["keypoint_rig", "standing_still"],
                        help="also evaluate a method without learning (smf_lite.baselines; "
                             "both need the keypoints located on the rest mesh, the rig a "
                             "humanoid bone tree); repeat for both")
    parser.add_argument("--split", default="unseen-motion",
                        choices=["unseen-motion", "unseen-shape", "train", "long"],
                        help="which sequences of the dataset to evaluate on")
    parser.add_argument("--data", default=None, metavar="DIR",
                        help="dataset folder (python -m data_tools build --out DIR); default: "
                             "the cache folder of --preset")
    parser.add_argument("--preset", default="small", help="dataset preset when --data is not given")
    parser.add_argument("--json", default=None, metavar="OUT", help="write the results here")
    parser.add_argument("--markdown", default=None, metavar="OUT.md",
                        help="also write the markdown table here")
    parser.add_argument("--max-sequences", type=int, default=None,
                        help="evaluate only the first N sequences of the split")
    parser.add_argument("--long", action="store_true",
                        help="also run the long-sequence drift test on the dataset's 'long' "
                             "split if it has --long-frames frames, else on a sequence of "
                             "that length made (once, cached) with data_tools")
    parser.add_argument("--long-frames", type=int, default=4000,
                        help="frames of the long sequence made when the dataset has none")
    parser.add_argument("--drift-plot", default=None, metavar="OUT.png",
                        help="write the drift plot here (with --long)")
    parser.add_argument("--threads", type=int, default=1, help="torch threads (shared CPUs)")


def _load_methods(specs) -> dict:
    from smf_lite.models import SMF

    methods = {}
    for spec in specs:
        name, _, path = spec.rpartition("=") if "=" in spec else ("", "", spec)
        if not Path(path).is_file():
            raise ValueError(f"--checkpoint {path!r}: no such file")
        model, extra = SMF.load(path, return_extra=True)
        name = name or (extra or {}).get("method") or Path(path).stem
        if name in methods:
            raise ValueError(f"--checkpoint: method name {name!r} given twice; use NAME=CKPT")
        methods[name] = model
    return methods


def _baseline_methods(names, keypoint_names) -> dict:
    from smf_lite.baselines import KeypointRig, StandingStill

    make = {"keypoint_rig": lambda: KeypointRig(keypoint_names), "standing_still": StandingStill}
    return {name: make[name]() for name in dict.fromkeys(names)}


def _dataset_keypoint_names(args) -> list:
    from data_tools.dataset import load_dataset

    return list(load_dataset(args.data if args.data is not None else args.preset).keypoint_names)


def _load_split(args, split: str):
    from data_tools.dataset import load_dataset  # the command line is the one place that
    # reads a dataset: the library itself never imports data_tools

    dataset = load_dataset(args.data if args.data is not None else args.preset)
    for name in (split, split.replace("-", "_")):
        try:
            seqs = list(dataset.split(name))
        except (KeyError, ValueError):
            continue
        if seqs:
            return seqs
    return []


def run_evaluate(args) -> dict:
    """``python -m smf_lite evaluate``: print (and write) the table; returns the results."""
    torch.set_num_threads(max(1, int(args.threads)))
    if not args.checkpoint and not args.baseline:
        raise ValueError("give at least one --checkpoint CKPT or --baseline NAME")
    methods = _load_methods(args.checkpoint or [])
    if args.baseline:
        for name, method in _baseline_methods(args.baseline, _dataset_keypoint_names(args)).items():
            if name in methods:
                raise ValueError(f"--baseline {name}: a checkpoint already has that method name")
            methods[name] = method
    t0 = time.perf_counter()
    results = {"schema": SCHEMA, "metrics": list(METRICS), "units": _units(), "methods": {}}
    if args.split != "long":
        sequences = _load_split(args, args.split)
        if args.max_sequences is not None:
            sequences = sequences[: args.max_sequences]
        if not sequences:
            raise ValueError(f"--split {args.split}: the dataset has no such sequences")
        results = evaluate_methods(methods, sequences)
        results["split"] = args.split
        print(f"\n{args.split}: {len(sequences)} sequences, "
              f"{sum(len(s.vertices) for s in sequences)} frames\n")
        print(markdown_table(results))
        print()
        print(quality_table(results))
    if args.long or args.split == "long":
        long_seqs = [s for s in _load_split(args, "long") if len(s.vertices) >= args.long_frames]
        seq = long_seqs[0] if long_seqs else _make_long_sequence(args)
        drift, errors = {}, {}
        for name, model in methods.items():
            e = long_sequence_errors(model, seq)
            errors[name] = e
            drift[name] = {**drift_statistics(e), "per_frame_l2_v": [float(v) for v in e]}
            print(f"long sequence ({len(e)} frames) {name}: mean L2-V {drift[name]['mean']:.3f} cm, "
                  f"slope {drift[name]['slope']:+.3f} cm / 1000 frames "
                  f"({100 * drift[name]['relative_slope']:+.1f}% of the mean)")
        results["long_sequence"] = {"motion": str(getattr(seq, "motion", "long")),
                                    "body": str(getattr(seq, "body", "")), "methods": drift}
        if args.drift_plot:
            import matplotlib

            matplotlib.use("Agg")
            import matplotlib.pyplot as plt

            fig, ax = plt.subplots(figsize=(9, 3.5))
            plot_drift(errors, ax=ax, smooth=15)
            ax.set_title(f"per-frame L2-V over a {len(seq.vertices)}-frame sequence")
            fig.tight_layout()
            atomic_savefig(fig, args.drift_plot, dpi=110)
            plt.close(fig)
            print(f"wrote {args.drift_plot}")
    results["seconds"] = time.perf_counter() - t0
    if args.json:
        save_results(results, args.json)
        print(f"wrote {args.json}")
    if args.markdown and results["methods"]:
        text = markdown_table(results) + "\n"
        if "quality_metrics" in results:
            text += "\n" + quality_table(results) + "\n"
        atomic_write_text(args.markdown, text)
        print(f"wrote {args.markdown}")
    return results


def _make_long_sequence(args):
    """A ``--long-frames`` blend of the preset's training motions on its first training
    body, posed by data_tools and cached next to the dataset (built once, minutes)."""
    import dataclasses
    import types

    from data_tools import build as data_build
    from data_tools import presets
    from data_tools.dataset import resolve_dir

    preset = dataclasses.replace(presets.get_preset(args.preset), long_sequences=1,
                                 long_frames=int(args.long_frames))
    spec = next(s for s in presets.plan_sequences(preset) if s.split == "long")
    cache = Path(resolve_dir(args.data or args.preset)).parent / "long" / f"{spec.id}.npz"
    if cache.is_file():
        arrays = dict(np.load(cache))
    else:
        print(f"posing a {spec.n_frames}-frame long sequence (cached at {cache}) ...")
        arrays = data_build.compute_sequence(spec)
        cache.parent.mkdir(parents=True, exist_ok=True)
        data_build.write_npz_atomic(cache, arrays)
    return types.SimpleNamespace(
        vertices=arrays["vertices"], faces=arrays["faces"],
        rest_vertices=arrays["rest_vertices"], keypoints=arrays["keypoints"],
        keypoints_2d=arrays["keypoints_2d"], fps=float(arrays["fps"]),
        motion=spec.motion, body=spec.body.name)
