"""The ``Motion`` record: a motion of the Anny rig, body independent.

Per-frame world rotations of Anny's bones relative to their rest orientations plus the
pelvis displacement, in the convention of :mod:`data_tools.rig` (Anny's frame: metres, z
up, facing -y, left on +x). Mocap (:mod:`data_tools.retarget`), procedural
(:mod:`data_tools.procedural`) and blended motions (:mod:`data_tools.motions`) are all
``Motion`` records, and :func:`data_tools.posing.pose_body` turns one into vertices of any
Anny body. It lives in its own module so that the modules that make motions and the
registry that names them import it without importing each other.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

DEFAULT_FPS = 30.0
SOURCES = ("mocap", "procedural", "blend")


@dataclass
class Motion:
    """A motion of the Anny rig (convention of :mod:`data_tools.rig`).

    Attributes
    ----------
    name : str
        Registry name, e.g. ``"mocap_walk"``.
    category : str
        Motion category, e.g. ``"walk"`` (unseen-motion splits hold out categories).
    source : str
        ``"mocap"``, ``"procedural"`` or ``"blend"``.
    fps : float
        Frames per second.
    rotations : (T, nb, 3, 3) float32 array
        World rotation of each bone relative to its rest orientation (Delta_c).
    root_translation : (T, 3) float32 array
        Displacement of the root (pelvis) head from its rest position, metres, for a body
        of leg length ``leg_length``; :func:`data_tools.posing.pose_body` scales it by the
        posed body's leg length over this one.
    leg_length : float
        Leg length (metres, :attr:`data_tools.rig.AnnyRig.leg_length`) of the body the
        root motion was made for.
    segments : list of (str, int, int)
        For blends and loops: (motion name, first frame, end frame) of each piece.
    """

    name: str
    category: str
    source: str
    fps: float
    rotations: np.ndarray
    root_translation: np.ndarray
    leg_length: float
    segments: list = field(default_factory=list)

    def __post_init__(self):
        if self.source not in SOURCES:
            raise ValueError(f"source must be one of {SOURCES}; got {self.source!r}")
        if not self.fps > 0:
            raise ValueError(f"fps must be > 0; got {self.fps}")
        R, t = np.asarray(self.rotations), np.asarray(self.root_translation)
        if R.ndim != 4 or R.shape[-2:] != (3, 3):
            raise ValueError(f"rotations must have shape (T, nb, 3, 3); got {R.shape}")
        if t.shape != (R.shape[0], 3):
            raise ValueError(f"root_translation must have shape ({R.shape[0]}, 3); got {t.shape}")
        self.rotations = R.astype(np.float32, copy=False)
        self.root_translation = t.astype(np.float32, copy=False)
        if not self.segments:
            self.segments = [(self.name, 0, R.shape[0])]

    @property
    def n_frames(self) -> int:
        return self.rotations.shape[0]

    @property
    def duration(self) -> float:
        """Seconds."""
        return self.n_frames / self.fps

    def frames(self, start: int, stop: int) -> Motion:
        """The frames [start, stop) as a new Motion."""
        if not 0 <= start < stop <= self.n_frames:
            raise ValueError(
                f"need 0 <= start < stop <= {self.n_frames}; got start={start}, stop={stop}"
            )
        return replace(
            self,
            rotations=self.rotations[start:stop],
            root_translation=self.root_translation[start:stop],
            segments=[],
        )
