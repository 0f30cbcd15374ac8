"""Baselines without learning: a keypoint rig and "standing still".

These are the methods a practitioner would reach for instead of SMF, listed beside the
learned checkpoints in the evaluation tables (:func:`smf_lite.evaluation.evaluate_methods`
accepts them as methods). Both are pure numpy and per frame.

**The keypoint rig** (:class:`~smf_lite.geometry.keypoint_rig.KeypointRig`,
``keypoint_rig``): linear blend skinning driven by keypoints, with its bones' weights from
distances on the rest mesh; it needs the keypoints located on that mesh
(:mod:`smf_lite.geometry.keypoint_rig`).

**Standing still** (:class:`StandingStill`, ``standing_still``): the rest mesh translated
with the keypoint centroid. The floor every method must beat.

**The skinned oracle** (:class:`SkinnedOracle`, ``skinned_oracle``): the ground truth's
own skinned mesh, the same motion without its soft-tissue dynamic part. Not a method
anyone could run (it reads the answer), but the score of a *perfect* per-frame model on
data with dynamics: what is left of every metric is the dynamic part's share of it, and
so the most a temporal correction that predicted the dynamic part exactly could take off
(the triangle inequality: adding the true dynamic part changes each frame's velocity
error by at most the dynamic part's own velocity).
"""
from __future__ import annotations

import numpy as np

from smf_lite.geometry.keypoint_rig import (
    TWIST_REFERENCES,
    KeypointRig,
    KeypointRigConfig,
    RigBinding,
    animate_on_sequence,
    as_array,
    best_fit_rotations,
    check_shape,
    like_input,
    point_segment_distances,
)

__all__ = [
    "BASELINES",
    "TWIST_REFERENCES",
    "KeypointRig",
    "KeypointRigConfig",
    "RigBinding",
    "SkinnedOracle",
    "StandingStill",
    "baseline_methods",
    "best_fit_rotations",
    "point_segment_distances",
]


class StandingStill:
    """The rest mesh translated with the keypoint centroid (method name ``standing_still``).

    X_k = V_rest + mean_j p_kj - mean_j p^rest_j: no pose at all, only the placement. It
    needs the rest keypoints too (for where the rest mesh's centroid of keypoints is).
    """

    per_frame = True

    def animate(self, rest_vertices, faces, keypoints, *, rest_keypoints):
        """(n, 3) rest vertices, (T, K, 3) keypoints, (K, 3) rest keypoints -> (T, n, 3)."""
        V = as_array(rest_vertices, "rest_vertices")
        check_shape(V, "rest_vertices", "(n, 3)", V.ndim == 2 and V.shape[1] == 3)
        P = as_array(keypoints, "keypoints")
        check_shape(P, "keypoints", "(T, K, 3)", P.ndim == 3 and P.shape[-1] == 3 and P.shape[0] > 0)
        P0 = as_array(rest_keypoints, "rest_keypoints")
        check_shape(P0, "rest_keypoints", f"({P.shape[1]}, 3)", P0.shape == P.shape[1:])
        X = V[None] + (P.mean(1) - P0.mean(0))[:, None, :]
        return like_input(X.astype(np.float32), keypoints)

    def animate_sequence(self, sequence, keypoints=None):
        """:meth:`animate` on a dataset sequence (see :meth:`KeypointRig.animate_sequence`)."""
        return animate_on_sequence(self, sequence, keypoints, "standing still")


class SkinnedOracle:
    """The ground truth without its dynamic part (method name ``skinned_oracle``).

    X_k = the sequence's ``skinned_vertices``: the motion as the dataset's rig poses it,
    before the soft-tissue offsets are added. It reads the ground truth, so it is a
    reference, not a competitor: a perfect per-frame model scores exactly this. Needs a
    sequence built with dynamics (one that carries ``skinned_vertices``).
    """

    per_frame = True

    def animate_sequence(self, sequence, keypoints=None):
        """The sequence's skinned vertices, (T, n, 3); ``keypoints`` is not read."""
        S = getattr(sequence, "skinned_vertices", None)
        if S is None:
            raise ValueError("`sequence` has no skinned_vertices: the skinned oracle needs a "
                             "dataset built with soft-tissue dynamics")
        S = as_array(S, "skinned_vertices")
        G = np.shape(sequence.vertices)
        check_shape(S, "skinned_vertices", f"{tuple(G)} (the shape of the sequence's vertices)",
               S.shape == tuple(G))
        return S.astype(np.float32)


BASELINES = ("keypoint_rig", "standing_still", "skinned_oracle")
"""The baselines by name (``evaluate --baseline NAME``)."""


def baseline_methods(names, keypoint_names) -> dict:
    """name -> a new method of this module (``keypoint_rig``, ``standing_still``,
    ``skinned_oracle``), for the names given, each once."""
    make = {"keypoint_rig": lambda: KeypointRig(keypoint_names), "standing_still": StandingStill,
            "skinned_oracle": SkinnedOracle}
    return {name: make[name]() for name in dict.fromkeys(names)}
