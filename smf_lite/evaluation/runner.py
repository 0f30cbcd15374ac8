"""Evaluation: the paper's metrics per motion and method.

The paper (Sec. 4.2, Tables 1-2) reports, per unseen motion and per method,

- L2-V   vertex error,
- L2-dV  vertex-velocity error (temporal coherence),
- L2-J   Jacobian error (local deformation),
- L2-N   angle between predicted and ground-truth face normals, in degrees,

all computed here by :mod:`smf_lite.evaluation.metrics` (see there for the exact definitions and
units). :func:`evaluate_methods` runs any number of trained models ("methods") over a list
of sequences and averages per motion category (over bodies and clips); the results'
tables and JSON file are :mod:`smf_lite.evaluation.results`; long-sequence drift is
:mod:`smf_lite.evaluation.drift`.

Sequences are duck-typed (``vertices`` (T, n, 3), ``faces`` (m, 3), ``rest_vertices``
(n, 3), ``keypoints`` (T, K, 3), ``keypoints_2d`` (T, K, 2), ``motion``, ``body``); this
module never imports ``data_tools``: the ``evaluate`` command (`smf_lite.cli.evaluate`)
loads the dataset and hands its sequences to :func:`evaluate_methods`.

Beyond the paper's four, every method also gets the :data:`QUALITY_METRICS` (see
:func:`quality_metrics`): volume ratio (mean and worst frame), bone-length error at the
keypoints, foot sliding, acceleration error and the dynamic-part error. They read more of
the sequence when it has it: ``annotation`` (``names`` and per-keypoint ``faces``, for
keypoints measured on the predicted mesh), ``skinned_vertices`` (T, n, 3) (the ground
truth without soft-tissue dynamics) and ``fps``; what a sequence lacks is reported as NaN
(``null`` in JSON, ``n/a`` in tables). A method is anything with
``animate(rest_vertices, faces, keypoints)``, or with ``animate_sequence(sequence,
keypoints)`` when it needs more of the sequence (the baselines of
:mod:`smf_lite.evaluation.baselines` read ``rest_keypoints``).
"""
from __future__ import annotations

import time
from collections.abc import Mapping

import numpy as np
import torch

from smf_lite.evaluation import metrics, quality
from smf_lite.evaluation.results import (
    METRICS,
    QUALITY_METRICS,
    QUALITY_UNITS,
    SCHEMA,
    UNITS,
)
from smf_lite.geometry import JacobianOperator
from smf_lite.units import CM_PER_M

__all__ = [
    "error_split",
    "evaluate_methods",
    "predict",
    "quality_metrics",
    "sequence_metrics",
]

SCALE = CM_PER_M  # the data are in metres: L2-V and L2-dV are reported in centimetres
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
    :mod:`smf_lite.evaluation.metrics`), and ``"frames"``.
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
    G = _jacobian_operator(V0, F)
    if X.shape[1] != G.n_vertices:
        raise ValueError(f"predicted has {X.shape[1]} vertices per frame, but the rest mesh "
                         f"has {G.n_vertices}")
    J, J_gt = G(X), G(X_gt)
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
        Bones are the pairs of :data:`smf_lite.io.keypoints.HUMANOID_BONES` whose names are
        all present; feet are :data:`FOOT_KEYPOINTS`.
    skinned : (T, n, 3) array, optional
        The ground truth without soft-tissue dynamics (for the dynamic-part error).
    predicted_static : (T, n, 3) array, optional
        The method's own quasi-static prediction (default: ``predicted``, a method with no
        dynamic part). See :func:`smf_lite.evaluation.quality.dynamic_part_error`.

    Returns
    -------
    dict with a float (NaN where an input is missing) for each of :data:`QUALITY_METRICS`
    (units: :data:`QUALITY_UNITS`), and ``"Foot contacts"``: the number of (foot point,
    step) pairs the ground truth keeps planted (the weight of ``"Foot slide"`` when
    averaging).
    """
    from smf_lite.io.keypoints import HUMANOID_BONES

    X = _as_tensor(predicted, "predicted")
    X_gt = _as_tensor(ground_truth, "ground_truth")
    if X.dim() != 3 or X.shape != X_gt.shape:
        raise ValueError(f"predicted and ground_truth must both have shape (T, n, 3), got "
                         f"{tuple(X.shape)} and {tuple(X_gt.shape)}")
    nan = float("nan")
    ratios = quality.volume_ratios(X, X_gt, np.asarray(faces))
    out = {**error_split(X, X_gt),
           "Vol mean": float(ratios.mean()), "Vol worst": float(ratios.min()),
           "Bone-len": nan, "Foot slide": nan, "Foot contacts": 0,
           "Accel": quality.acceleration_error(X, X_gt, scale=SCALE) if len(X) > 2 else nan,
           "Dyn-part": nan}
    if keypoint_faces is not None and keypoint_names is not None:
        names = [str(n) for n in keypoint_names]
        if len(names) != len(keypoint_faces):
            raise ValueError(f"keypoint_names has {len(names)} names, keypoint_faces "
                             f"{len(keypoint_faces)} face sets")
        P = quality.face_set_centroids(X, faces, keypoint_faces)            # (T, K, 3)
        P_gt = quality.face_set_centroids(X_gt, faces, keypoint_faces)
        bones = [(names.index(a), names.index(b)) for a, b in HUMANOID_BONES
                 if a in names and b in names]
        if bones:
            out["Bone-len"] = quality.bone_length_error(P, P_gt, np.array(bones))
        feet = [names.index(n) for n in FOOT_KEYPOINTS if n in names]
        if feet and len(X) > 1:
            out["Foot contacts"] = int(quality.foot_contacts(P_gt[:, feet]).sum())
            out["Foot slide"] = quality.foot_sliding(P[:, feet], P_gt[:, feet], scale=SCALE)
    if skinned is not None:
        out["Dyn-part"] = quality.dynamic_part_error(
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


_OPERATORS: dict = {}


def _mesh_key(V, F) -> tuple:
    V, F = np.ascontiguousarray(V), np.ascontiguousarray(F)
    return (V.shape, F.shape, hash(V.tobytes()), hash(F.tobytes()))


def _jacobian_operator(V, F) -> JacobianOperator:
    """One J = G X operator per rest mesh (the last few kept): many sequences share a body."""
    key = _mesh_key(V, F)
    if key not in _OPERATORS:
        if len(_OPERATORS) >= 8:
            _OPERATORS.pop(next(iter(_OPERATORS)))
        _OPERATORS[key] = JacobianOperator(V, F)
    return _OPERATORS[key]


def _animate(model, sequence, keypoints, contexts: dict, static: bool = False):
    """model.animate, reusing the model's per-mesh context (features, factorisation) when
    the model offers one (``prepare``) -- it depends on the mesh and the config only.
    A method with ``animate_sequence`` (the baselines) reads the sequence itself.

    With ``static``: (prediction, quasi-static prediction), the method's output without
    its temporal part: the prediction itself for per-frame methods (``model.per_frame``
    true, or an SMF without correction), an SMF's uncorrected solve from the same pass,
    None for a method of unknown kind."""
    if hasattr(model, "animate_sequence"):
        pred = model.animate_sequence(sequence, keypoints)
    elif not hasattr(model, "prepare"):
        pred = model.animate(sequence.rest_vertices, sequence.faces, keypoints)
    elif static and getattr(model, "correction", None) is not None:
        return model.animate(sequence.rest_vertices, sequence.faces, keypoints,
                             context=_context(model, sequence, contexts), return_static=True)
    else:
        pred = model.animate(sequence.rest_vertices, sequence.faces, keypoints,
                             context=_context(model, sequence, contexts))
    if not static:
        return pred
    per_frame = getattr(model, "per_frame", False) or hasattr(model, "prepare")
    return pred, (pred if per_frame else None)


def _context(model, sequence, contexts: dict):
    """The model's context of the sequence's rest mesh, prepared once per mesh and config."""
    cfg = getattr(model.config, "deformation", None)
    rest_keypoints = None
    if getattr(model, "needs_rest_keypoints", False):  # a model on the keypoint rig
        rest_keypoints = getattr(sequence, "rest_keypoints", None)
    key = (_mesh_key(sequence.rest_vertices, sequence.faces), repr(cfg),
           None if rest_keypoints is None else np.asarray(rest_keypoints).tobytes())
    if key not in contexts:
        contexts[key] = model.prepare(sequence.rest_vertices, sequence.faces, rest_keypoints)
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
    results = {"schema": SCHEMA, "metrics": list(METRICS), "units": dict(UNITS),
               "methods": {}}
    bar = tqdm(total=len(methods) * len(sequences), desc="evaluate", disable=not progress)
    contexts: dict = {}
    for name, model in methods.items():
        per_sequence = []
        t0 = time.perf_counter()
        frames = 0
        for seq in sequences:
            kp = _keypoints_for(seq, _keypoint_dim(model))
            extra = _sequence_quality_inputs(seq) if quality else {}
            with torch.no_grad():
                pred = _animate(model, seq, kp, contexts, static="skinned" in extra)
            if "skinned" in extra:
                pred, extra["predicted_static"] = pred
            m = sequence_metrics(pred, seq.vertices, seq.faces, seq.rest_vertices)
            if quality:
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


def predict(model, sequence, keypoint_dim: int | None = None):
    """A method's (T, n, 3) prediction on one sequence, from the keypoints it reads
    (``keypoint_dim`` 2 or 3; default the model's ``config.keypoint_dim``)."""
    D = keypoint_dim if keypoint_dim is not None else _keypoint_dim(model)
    with torch.no_grad():
        return _animate(model, sequence, _keypoints_for(sequence, D), {})


def _keypoint_dim(model) -> int:
    cfg = getattr(model, "config", None)
    return int(getattr(cfg, "keypoint_dim", 3))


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
