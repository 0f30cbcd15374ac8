"""Keypoint annotations: where the K keypoints sit on a character's rest mesh
(``animate --annotation``).

The file: ``{"format": "smf_lite.annotation/1", "n_faces": M, "keypoints": {name: {"faces":
[f, ...]} or {"point": [x, y, z]}}}``. A keypoint given by faces is the mean of their
centroids (as the training data define it); a point is in the mesh file's units and axes.
:func:`fit_motion_to_rest` then scales, turns (about the vertical) and moves the motion so
its first frame fits those rest keypoints.
"""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from smf_lite.io.errors import InputError, one_line
from smf_lite.io.files import atomic_write_text

__all__ = ["ANNOTATION_FORMAT", "fit_motion_to_rest", "load_annotation", "save_annotation"]

ANNOTATION_FORMAT = "smf_lite.annotation/1"


def save_annotation(path, keypoints: dict, n_faces: int | None = None):
    """Write an annotation JSON atomically.

    Parameters
    ----------
    path : str or Path
    keypoints : dict name -> list of face indices, or name -> (3,) point
    n_faces : int, optional
        m of the mesh the faces index (checked when the annotation is read).
    """
    out = {}
    for k, v in keypoints.items():
        v = np.asarray(v)
        out[str(k)] = ({"faces": [int(f) for f in v.ravel()]} if v.dtype.kind in "iu"
                       else {"point": [float(x) for x in v.ravel()]})
    doc = {"format": ANNOTATION_FORMAT, "n_faces": n_faces, "keypoints": out}
    return atomic_write_text(path, json.dumps(doc, indent=1))


def load_annotation(path, mesh, names, *, name: str = "--annotation",
                    warnings: list | None = None) -> np.ndarray:
    """Rest keypoints (K, 3) of a character, metres and z up, from an annotation JSON.

    Parameters
    ----------
    path : str or Path
    mesh : smf_lite.io.meshes.LoadedMesh
        The character the annotation belongs to (faces index ``mesh.file_faces``).
    names : sequence of str
        The K names the model needs; all must be placed.
    name : str
    warnings : list, optional
        Receives one line naming the placed keypoints the model does not read (a typo or
        another rig's name; they are ignored).

    Returns
    -------
    (K, 3) float64 array in ``names`` order.
    """
    path = Path(path)
    if not path.is_file():
        raise InputError(f"{name} {path}: no such file")
    try:
        doc = json.loads(path.read_text(encoding="utf-8"))
    except Exception as exc:
        raise InputError(f"{name} {path}: not a JSON annotation ({one_line(exc, 100)})"
                         ) from exc
    if not isinstance(doc, dict) or doc.get("format") != ANNOTATION_FORMAT \
            or not isinstance(doc.get("keypoints"), dict):
        raise InputError(f"{name} {path}: expected a JSON object with format "
                         f"{ANNOTATION_FORMAT!r} and a 'keypoints' mapping")
    M = len(mesh.file_faces)
    if doc.get("n_faces") not in (None, M):
        raise InputError(f"{name} {path}: written for a mesh of {doc['n_faces']} faces, the "
                         f"mesh has {M}")
    kp = doc["keypoints"]
    missing = [n for n in names if n not in kp]
    if missing:
        raise InputError(f"{name} {path}: {len(missing)} of the {len(names)} keypoints are not "
                         f"placed: {missing}")
    extra = [n for n in kp if n not in names]
    if extra and warnings is not None:
        warnings.append(f"{name} {path.name}: keypoints {extra} are not among the model's "
                        f"{len(names)} and are ignored (python -m smf_lite animate "
                        "--list-keypoints prints the names)")
    centroids = mesh.file_vertices[mesh.file_faces].mean(1)           # (M, 3), file frame
    rest = []
    for n in names:
        entry = kp[n]
        try:
            if "faces" in entry:
                f = np.asarray(entry["faces"], dtype=np.int64)
                if f.size == 0 or f.min() < 0 or f.max() >= M:
                    raise ValueError(f"faces should be indices in 0..{M - 1}")
                rest.append(centroids[f].mean(0))
            else:
                p = np.asarray(entry["point"], dtype=np.float64)
                if p.shape != (3,) or not np.isfinite(p).all():
                    raise ValueError("a point should be 3 finite numbers")
                rest.append(p)
        except Exception as exc:
            raise InputError(f"{name} {path}: keypoint {n!r}: {exc} (got {entry!r:.80})"
                             ) from exc
    return mesh.to_model(np.asarray(rest))


def fit_motion_to_rest(keypoints, rest) -> tuple[np.ndarray, dict]:
    """Scale, turn about z and move a motion so its first frame fits rest keypoints.

    Least squares (Umeyama, rotation restricted to the vertical axis) of
    ``s R_z(theta) x + t`` from ``keypoints[0]`` to ``rest``, applied to every frame.

    Parameters
    ----------
    keypoints : (T, K, 3) array, metres, z up
    rest : (K, 3) array, the character's keypoints

    Returns
    -------
    (T, K, 3) float32 array, and a dict with ``scale``, ``yaw_degrees``, ``translation``.
    """
    X = np.asarray(keypoints, dtype=np.float64)
    Y = np.asarray(rest, dtype=np.float64)
    a, b = X[0], Y
    ca, cb = a.mean(0), b.mean(0)
    A, B = a - ca, b - cb
    # best yaw: maximise sum of (R A)_xy . B_xy
    sxx = (A[:, 0] * B[:, 0] + A[:, 1] * B[:, 1]).sum()
    sxy = (A[:, 0] * B[:, 1] - A[:, 1] * B[:, 0]).sum()
    theta = float(np.arctan2(sxy, sxx))
    c, s_ = np.cos(theta), np.sin(theta)
    R = np.array([[c, -s_, 0.0], [s_, c, 0.0], [0.0, 0.0, 1.0]])
    RA = A @ R.T
    scale = float((RA * B).sum() / max((A ** 2).sum(), 1e-12))
    if scale <= 0:
        raise InputError("--annotation: the motion's first frame does not match the annotated "
                         "keypoints (best-fit scale is not positive); check the keypoint order")
    t = cb - scale * (ca @ R.T)
    out = scale * (X @ R.T) + t
    return out.astype(np.float32), {"scale": scale, "yaw_degrees": float(np.degrees(theta)),
                                    "translation": t.tolist()}
