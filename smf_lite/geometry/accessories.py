"""Accessories (a hat, glasses, a belt buckle) that stay on their body part.

SMF solves each connected component of a mesh separately (one Poisson solve per
component, each placed by its mean): a separate hat gets its own Jacobians from f_D, which
was trained on bodies only, so it drifts off the head and turns on its own, and its area
shifts where the body is placed. Here small components are taken out before SMF runs and
put back afterwards by **nearest-surface binding**:

1. :func:`split_components` calls a component an accessory when its surface area is below
   ``max_area_fraction`` of the largest component's; everything else is the body.
2. :func:`bind_accessories` finds, for each accessory, the body vertices near it (within
   its own nearest distance plus its radius, at least ``min_anchors`` of them), and records
   its rest position relative to them.
3. :func:`apply_binding` moves each accessory, frame by frame, with the best rigid motion
   (Kabsch) of its anchor vertices from rest to the animated body.

So the body is animated exactly as if the accessory were not there, and each accessory
moves as a rigid piece with the part it sits on.
"""
from __future__ import annotations

import dataclasses

import numpy as np
import torch

from smf_lite.geometry.mesh import connected_components, face_areas
from smf_lite.geometry.rotations import kabsch

__all__ = ["Binding", "animate_with_accessories", "apply_binding", "bind_accessories",
           "body_mesh", "component_areas", "rigid_motions", "split_components"]


def component_areas(V, F):
    """The connected component of every vertex, (n,) int64, and every component's surface
    area, (C,) float64, of a mesh (V (n, 3), F (m, 3))."""
    V, F = np.asarray(V, dtype=np.float64), np.asarray(F, dtype=np.int64)
    C, labels = connected_components(F, len(V))
    return labels, np.bincount(labels[F[:, 0]], weights=face_areas(V, F), minlength=C)


def split_components(V, F, max_area_fraction: float = 0.1):
    """Which vertices belong to accessories.

    Parameters
    ----------
    V : (n, 3) array
    F : (m, 3) int array
    max_area_fraction : float
        A component whose area is below this fraction of the largest component's area is
        an accessory.

    Returns
    -------
    labels : (n,) int64 array, the component of each vertex
    accessory : (C,) bool array, True for the components that are accessories
    """
    if not (0.0 <= max_area_fraction < 1.0):
        raise ValueError(f"max_area_fraction should be in [0, 1), got {max_area_fraction!r}")
    labels, area = component_areas(V, F)
    return labels, area < max_area_fraction * area.max()


@dataclasses.dataclass
class Binding:
    """Accessory vertices bound to body anchors (indices into the full mesh).

    Attributes
    ----------
    body : (n_b,) int64 array, body vertex indices (in mesh order)
    parts : list of (vertices (a,), anchors (k,), rest_vertices (a, 3), rest_anchors (k, 3))
    """

    body: np.ndarray
    parts: list


def bind_accessories(V, F, max_area_fraction: float = 0.1, min_anchors: int = 12) -> Binding:
    """Bind every accessory component to the body vertices near it (rest pose).

    Parameters
    ----------
    V : (n, 3) array, rest vertices
    F : (m, 3) int array
    max_area_fraction : float, see :func:`split_components`
    min_anchors : int
        At least this many nearest body vertices anchor each accessory.

    Returns
    -------
    Binding
    """
    from scipy.spatial import cKDTree

    V = np.asarray(V, dtype=np.float64)
    labels, accessory = split_components(V, F, max_area_fraction)
    is_acc = accessory[labels]
    body = np.flatnonzero(~is_acc)
    tree = cKDTree(V[body])
    parts = []
    for c in np.flatnonzero(accessory):
        idx = np.flatnonzero(labels == c)
        P = V[idx]
        d, _ = tree.query(P)
        radius = float(np.linalg.norm(P - P.mean(0), axis=1).max())
        near = tree.query_ball_point(P, r=float(d.min()) + radius)
        anchors = np.unique(np.concatenate([np.asarray(a, dtype=np.int64) for a in near]))
        if len(anchors) < min_anchors:
            _, nn = tree.query(P.mean(0), k=min(min_anchors, len(body)))
            anchors = np.unique(np.concatenate([anchors, np.atleast_1d(nn)]))
        anchors = body[anchors]
        parts.append((idx, anchors, P.copy(), V[anchors].copy()))
    return Binding(body=body, parts=parts)


def rigid_motions(A, B):
    """Rotations (T, 3, 3) and translations (T, 3) with B_t ~ A R_t^T + t_t (Kabsch).

    A : (k, 3) rest anchors; B : (T, k, 3) animated anchors.
    """
    A, B = np.asarray(A, dtype=np.float64), np.asarray(B, dtype=np.float64)
    ca, cb = A.mean(0), B.mean(1)                                     # (3,), (T, 3)
    R = kabsch(torch.from_numpy(A - ca), torch.from_numpy(B - cb[:, None])).numpy()
    t = cb - np.einsum("tij,j->ti", R, ca)
    return R, t


def apply_binding(binding: Binding, X_body, n_vertices: int) -> np.ndarray:
    """Full animated mesh (T, n, 3) from the animated body (T, n_b, 3) and the binding."""
    X_body = np.asarray(X_body, dtype=np.float64)
    T = X_body.shape[0]
    X = np.zeros((T, n_vertices, 3))
    X[:, binding.body] = X_body
    for idx, anchors, P, A in binding.parts:
        R, t = rigid_motions(A, X[:, anchors])
        X[:, idx] = np.einsum("tij,aj->tai", R, P) + t[:, None]
    return X


def body_mesh(binding: Binding, F) -> np.ndarray:
    """Faces (m_b, 3) of the body alone, indexing ``binding.body``'s vertices."""
    F = np.asarray(F, dtype=np.int64)
    new = np.full(int(F.max()) + 1, -1, dtype=np.int64)
    new[binding.body] = np.arange(len(binding.body))
    return new[F[(new[F] >= 0).all(axis=1)]]


def animate_with_accessories(model, V, F, keypoints, *, max_area_fraction: float = 0.1,
                             min_anchors: int = 12, binding: Binding | None = None,
                             **animate_kwargs) -> np.ndarray:
    """``model.animate`` on the body only, accessories bound to it (module docstring).

    Parameters
    ----------
    model : smf_lite.models.SMF
    V : (n, 3) array, rest vertices; F : (m, 3) int array
    keypoints : (T, K, D) array
    max_area_fraction, min_anchors : see :func:`bind_accessories`
    binding : Binding, optional; a precomputed :func:`bind_accessories` of (V, F)
    **animate_kwargs : passed to ``model.animate`` (e.g. ``context``, a prepared body mesh)

    Returns
    -------
    X : (T, n, 3) float32 array
    """
    V = np.asarray(V, dtype=np.float64)
    F = np.asarray(F, dtype=np.int64)
    binding = binding or bind_accessories(V, F, max_area_fraction, min_anchors)
    if not binding.parts:
        return np.asarray(model.animate(V, F, keypoints, **animate_kwargs), dtype=np.float32)
    X_body = model.animate(V[binding.body], body_mesh(binding, F), keypoints, **animate_kwargs)
    return apply_binding(binding, X_body, len(V)).astype(np.float32)
