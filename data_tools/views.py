"""Turned views: the same motions seen from other sides, for training the 2D model.

Every sequence of a dataset is seen by one camera, 20 degrees off the body's front
(`data_tools.keypoints.default_camera`), and most clips face it. A model that reads 2D
keypoints then learns the body's pose mostly from the front, and when a test motion turns
the body side-on it has seen few such images: it guesses, and the mesh flattens.

`TurnedSequence` (what ``Sequence.turned(degrees)`` returns) is a copy of the whole motion
turned about the vertical axis (z) through the pelvis's first position; the training
stages ask each clip for such copies (``TrainingPreset.views_2d``). The ground truth turns with it (the
vertices, the skinned vertices and the 3D keypoints), the rest mesh does not, and the 2D
keypoints are those the dataset's camera rule sees of the turned motion. Turning the body
by an angle in front of the fixed camera is the same as walking the camera round the body
by the opposite angle, so the world frame the model predicts in stays the camera's, as at
test time.
"""
from __future__ import annotations

import numpy as np

from data_tools.keypoints import default_camera, project

__all__ = ["TurnedSequence", "turn_matrix"]


def turn_matrix(degrees: float) -> np.ndarray:
    """(3, 3) rotation by ``degrees`` about the z (up) axis, counter-clockwise from above."""
    a = np.radians(float(degrees))
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


class TurnedSequence:
    """A dataset sequence with its motion turned by ``degrees`` about the vertical axis
    through its pelvis's first position (the first keypoint at frame 0).

    It has the attributes the training stages read (``vertices``, ``skinned_vertices``,
    ``keypoints``, ``keypoints_2d``, ``camera``, ``rest_vertices``, ``faces``, ``body``,
    ``n_frames``, ``fps``...); anything else is the original's. The turned arrays are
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

    def __getattr__(self, name):  # metadata and the rest mesh: the original's
        if name.startswith("_") or name == "original":
            raise AttributeError(name)
        return getattr(self.original, name)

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
        return (np.asarray(self.original.root_translation, dtype=np.float64)
                @ self._rotation.T).astype(np.float32)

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

