"""Turned views: the same motions seen from other sides, for training the 2D model.

Every sequence of a dataset is seen by one camera, 20 degrees off the body's front
(`data_tools.keypoints.default_camera`), and most clips face it. A model that reads 2D
keypoints then learns the body's pose mostly from the front, and when a test motion turns
the body side-on it has seen few such images: it guesses, and the mesh flattens.

`TurnedSequence` (what ``Sequence.turned(degrees)`` returns) is a copy of the whole motion
turned about the vertical axis (z) through the pelvis's first position; the training
stages ask each clip for such copies (``TrainingPreset.views_2d``). The ground truth turns
with it (the vertices, the skinned vertices and the 3D keypoints), the rest mesh does not,
and the 2D keypoints are those the dataset's camera rule sees of the turned motion. Turning the body
by an angle in front of the fixed camera is the same as walking the camera round the body
by the opposite angle, so the world frame the model predicts in stays the camera's, as at
test time.
"""
from __future__ import annotations

import numpy as np

from data_tools.keypoints import default_camera, project

__all__ = ["FROM_ORIGINAL", "TurnedSequence", "turn_matrix"]

FROM_ORIGINAL = ("body", "motion", "category", "source", "split", "n_frames", "fps", "seed",
                 "topology", "dynamics", "faces", "rest_vertices", "rest_keypoints",
                 "annotation", "mesh", "full_rest_vertices")
"""What a turned copy reads from its original: the rest state and the metadata."""


def turn_matrix(degrees: float) -> np.ndarray:
    """(3, 3) rotation by ``degrees`` about the z (up) axis, counter-clockwise from above."""
    a = np.radians(float(degrees))
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


class TurnedSequence:
    """A dataset sequence with its motion turned by ``degrees`` about the vertical axis
    through its pelvis's first position (the first keypoint at frame 0).

    The motion's arrays are turned (``vertices``, ``skinned_vertices``, ``keypoints``,
    ``root_translation``; ``keypoints_2d`` and ``camera`` are the camera rule's for the
    turned keypoints), the rest state and the metadata are the original's
    (:data:`FROM_ORIGINAL`), and anything else of a dataset sequence (``load()``, the motion
    spec's own posing) is refused rather than silently unturned. The turned arrays are
    computed when read and not kept, except the keypoints and camera (small).
    """

    def __init__(self, sequence, degrees: float):
        if not np.isfinite(degrees):
            raise ValueError(f"degrees must be finite, got {degrees!r}")
        self.original = sequence
        self.degrees = float(degrees)
        self.id = f"{sequence.id}@turn{self.degrees:g}"
        self._rotation = turn_matrix(self.degrees)
        self._pivot = None
        self._keypoints = None
        self._camera = None

    def __getattr__(self, name):
        if name in FROM_ORIGINAL:
            return getattr(self.original, name)
        raise AttributeError(f"a turned sequence has no {name!r}: only its motion's arrays "
                             f"and {', '.join(FROM_ORIGINAL)} (the original's)")

    def __repr__(self):
        return f"TurnedSequence({self.original!r}, degrees={self.degrees:g})"

    def _turn(self, points) -> np.ndarray:
        if self._pivot is None:
            kp0 = np.asarray(self.original.keypoints[0, 0], dtype=np.float64)
            self._pivot = np.array([kp0[0], kp0[1], 0.0])
        p = np.asarray(points, dtype=np.float64)
        return ((p - self._pivot) @ self._rotation.T + self._pivot).astype(np.float32)

    @property
    def vertices(self) -> np.ndarray:
        return self._turn(self.original.vertices)

    @property
    def skinned_vertices(self) -> np.ndarray | None:
        skinned = self.original.skinned_vertices
        return None if skinned is None else self._turn(skinned)

    @property
    def keypoints(self) -> np.ndarray:
        if self._keypoints is None:
            self._keypoints = self._turn(self.original.keypoints)
        return self._keypoints

    @property
    def root_translation(self) -> np.ndarray:
        """(T, 3) the turned pelvis keypoint minus its rest position."""
        rest_pelvis = np.asarray(self.original.keypoints[0, 0], dtype=np.float64) - np.asarray(
            self.original.root_translation[0], dtype=np.float64)
        return (self.keypoints[:, 0].astype(np.float64) - rest_pelvis).astype(np.float32)

    def lift(self, vertices=None) -> np.ndarray:
        """Vertices at full resolution (default: the turned ground truth)."""
        return self.original.lift(self.vertices if vertices is None else vertices)

    @property
    def camera(self):
        if self._camera is None:
            self._camera = default_camera(self.keypoints)
        return self._camera

    @property
    def keypoints_2d(self) -> np.ndarray:
        return project(self.keypoints, self.camera).astype(np.float32)

    def turned(self, degrees: float) -> TurnedSequence:
        """The original turned by this copy's angle plus ``degrees``."""
        return TurnedSequence(self.original, self.degrees + float(degrees))

    def release(self) -> None:
        self._keypoints = self._camera = None
        release = getattr(self.original, "release", None)
        if release is not None:
            release()

