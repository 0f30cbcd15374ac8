"""What the stages train on: batches of keypoint crops (stage 1), crops of frames of
sequences prepared once per mesh (stages 2-3), and the turned copies a 2D model trains on.

Sequences are duck-typed (see :mod:`smf_lite.training.stages`); this module never imports
``data_tools``.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
import torch

if TYPE_CHECKING:
    from smf_lite.geometry.mesh_context import MeshContext
    from smf_lite.models.inputs import MotionInputs

__all__ = [
    "CorrectionCrops",
    "FrameCrops",
    "KeypointBatches",
    "PreparedSequence",
    "pad_sequences",
    "prepare_sequences",
    "turned_views",
]


class KeypointBatches:
    """Random batches of keypoint crops, for stage 1 (one epoch = ``batches``): each a
    list of ``batch_size`` (L_i, K, D) tensors, padded by the step.

    Parameters
    ----------
    keypoint_sequences : list of (T_i, K, D) arrays or tensors
    batch_size : int
    max_len : int
        Longest crop; shorter sequences are used whole and padded.
    batches : int
        Batches per epoch.
    min_len : int
        Shortest crop (variable lengths teach the masks).
    """

    def __init__(self, keypoint_sequences, batch_size=8, max_len=128, batches=50, min_len=16,
                 seed=0):
        if len(keypoint_sequences) == 0:
            raise ValueError("KeypointBatches needs at least one sequence")
        self.seqs = [torch.as_tensor(np.asarray(s), dtype=torch.float32)
                     for s in keypoint_sequences]
        self.batch_size, self.max_len, self.batches = batch_size, max_len, batches
        self.min_len = min_len
        self.rng = np.random.default_rng(seed)

    def __iter__(self):
        for _ in range(self.batches):
            crops = []
            for i in self.rng.integers(0, len(self.seqs), self.batch_size):
                s = self.seqs[i]
                T = s.shape[0]
                L = int(self.rng.integers(min(self.min_len, T), min(self.max_len, T) + 1))
                start = int(self.rng.integers(0, T - L + 1))
                crops.append(s[start:start + L])
            yield crops


def pad_sequences(sequences):
    """(T_b, K, D) tensors -> a (B, T_max, K, D) batch and its (B,) lengths; padded frames
    repeat the last valid one (the masks keep them out of every attention)."""
    if len(sequences) == 0:
        raise ValueError("pad_sequences needs at least one sequence")
    lengths = torch.tensor([s.shape[0] for s in sequences])
    T = int(lengths.max())
    out = [torch.cat([s, s[-1:].expand(T - s.shape[0], *s.shape[1:])]) for s in sequences]
    return torch.stack(out), lengths


class FrameCrops:
    """Random crops of frames from mesh sequences, for stage 2 and 3.

    Each crop is ``(sequence_index, start, stop)``: one sequence, ``crop_frames``
    consecutive frames (the whole sequence if shorter). With probability ``p_start`` a
    crop starts
    at frame 0 (the test-time situation for the temporal correction, whose state is zero
    at a sequence's first frame), else anywhere. A batch is one crop, or with
    ``crops_per_batch`` c > 1 a list of c crops from c random sequences (more motions per
    step: a less noisy gradient). With ``groups`` (one label per sequence, e.g. its body)
    the c crops of a batch come from one random group, so they share one mesh's
    time-independent work. One epoch = ``batches`` batches.
    """

    def __init__(self, lengths, crop_frames=16, batches=50, seed=0, p_start: float = 0.0,
                 crops_per_batch: int = 1, groups=None):
        if len(lengths) == 0:
            raise ValueError(f"{type(self).__name__} needs at least one sequence")
        if not 0.0 <= p_start <= 1.0:
            raise ValueError(f"p_start must lie in [0, 1], got {p_start!r}")
        if not isinstance(crops_per_batch, int) or crops_per_batch < 1:
            raise ValueError(f"crops_per_batch must be a positive int, got {crops_per_batch!r}")
        self.lengths = [int(t) for t in lengths]
        if not isinstance(crop_frames, int) or crop_frames < 1:
            raise ValueError(f"crop_frames must be a positive int, got {crop_frames!r}")
        self.crop_frames, self.batches = crop_frames, int(batches)
        self.p_start = float(p_start)
        self.crops_per_batch = crops_per_batch
        if groups is not None and len(groups) != len(self.lengths):
            raise ValueError(f"groups has {len(groups)} entries for {len(self.lengths)} "
                             f"sequences")
        self.members = None if groups is None else [
            np.flatnonzero(np.asarray(groups) == g) for g in sorted(set(groups))]
        self.rng = np.random.default_rng(seed)

    def _crop(self, pool=None):
        i = int(self.rng.integers(0, len(self.lengths)) if pool is None else self.rng.choice(pool))
        T = self.lengths[i]
        n = min(self.crop_frames, T)
        at_zero = self.p_start > 0 and self.rng.random() < self.p_start
        start = 0 if at_zero else int(self.rng.integers(0, T - n + 1))
        return i, start, start + n

    def __iter__(self):
        for _ in range(self.batches):
            if self.crops_per_batch == 1:
                yield self._crop()
            else:
                pool = (None if self.members is None
                        else self.members[int(self.rng.integers(0, len(self.members)))])
                yield [self._crop(pool) for _ in range(self.crops_per_batch)]


@dataclass
class PreparedSequence:
    """One training sequence with everything time-independent precomputed (stages 2-3)."""

    ctx: MeshContext
    motion: MotionInputs          # frozen encoder: the codes do not change during training
    vertices: torch.Tensor        # (T, n, 3) ground truth
    skinned: torch.Tensor | None = None    # (T, n, 3) the same motion without soft tissue

    @property
    def n_frames(self) -> int:
        return self.motion.n_frames


@torch.no_grad()
def prepare_sequences(model, sequences, contexts: dict | None = None) -> list[PreparedSequence]:
    """Stages 2-3 precompute, per rest mesh, the SMF model's mesh context (shared by the
    sequences of one body) and, per sequence, its motion inputs (the codes of the frozen
    encoder), checking each sequence's arrays once."""
    contexts = {} if contexts is None else contexts
    out = []
    for seq in sequences:
        rest = np.asarray(seq.rest_vertices, dtype=np.float64)
        faces = np.asarray(seq.faces, dtype=np.int64)
        rest_keypoints = getattr(seq, "rest_keypoints", None) if model.needs_rest_keypoints else None
        key = (getattr(seq, "body", None), rest.shape, faces.shape,
               hash(rest.tobytes()), hash(faces.tobytes()),
               None if rest_keypoints is None else hash(np.asarray(rest_keypoints).tobytes()))
        if key not in contexts:
            contexts[key] = model.prepare(rest, faces, rest_keypoints)
        ctx = contexts[key]
        motion = model.motion_inputs(np.asarray(seq.keypoints if model.config.keypoint_dim == 3
                                                else seq.keypoints_2d, dtype=np.float32))
        X = torch.as_tensor(np.asarray(seq.vertices, dtype=np.float32))
        if X.shape[1:] != (ctx.n_vertices, 3) or X.shape[0] != motion.n_frames:
            raise ValueError(f"sequence vertices {tuple(X.shape)} do not match "
                             f"{motion.n_frames} frames of a {ctx.n_vertices}-vertex mesh")
        skinned = getattr(seq, "skinned_vertices", None)
        if skinned is not None:
            skinned = torch.as_tensor(np.asarray(skinned, dtype=np.float32))
            if skinned.shape != X.shape:
                raise ValueError(f"sequence skinned_vertices {tuple(skinned.shape)} do not "
                                 f"match its vertices {tuple(X.shape)}")
        out.append(PreparedSequence(ctx, motion, X, skinned))
    return out


class CorrectionCrops(FrameCrops):
    """Random crops of ``crop_frames`` consecutive frames (several windows), for stage 3.

    A crop starts at frame 0 with probability ``p_start`` (the test-time situation: the
    corrective state is zero at the sequence's first frame), else anywhere. Each batch is
    ``(sequence_index, start, stop)``, or with ``crops_per_batch`` > 1 a list of crops;
    one epoch = ``batches`` batches.
    """

    def __init__(self, lengths, crop_frames: int, batches: int = 50, p_start: float = 0.5,
                 seed=0, crops_per_batch: int = 1):
        super().__init__(lengths, crop_frames=crop_frames, batches=batches, seed=seed,
                         p_start=p_start, crops_per_batch=crops_per_batch)


def turned_views(sequences, views: int) -> list:
    """Each sequence and ``views - 1`` copies of its motion turned about the vertical axis,
    at 360 / ``views`` degree steps: the training views of a 2D model.

    A dataset's camera sees every clip from about the body's front, so a model reading 2D
    keypoints rarely sees a body side-on or from behind, and on a test motion that turns it
    guesses. Each copy is ``sequence.turned(degrees)`` (``data_tools`` sequences have it:
    the ground truth and 3D keypoints turned, the rest mesh not, the 2D keypoints those the
    dataset's camera rule sees of the turned motion). The originals come first, then the
    copies sequence by sequence. ``views = 1`` returns the sequences as they are.
    """
    if isinstance(views, bool) or not isinstance(views, (int, np.integer)) or views < 1:
        raise ValueError(f"views must be a positive int, got {views!r}")
    sequences = list(sequences)
    if views == 1:
        return sequences
    lacking = next((s for s in sequences if not callable(getattr(s, "turned", None))), None)
    if lacking is not None:
        raise ValueError(f"views = {views}: each training sequence must have a "
                         f"turned(degrees) method (data_tools sequences do), got a "
                         f"{type(lacking).__name__} without one; use views = 1 to train on "
                         f"the clips as they are")
    views = int(views)
    return sequences + [s.turned(k * 360.0 / views) for s in sequences for k in range(1, views)]
