"""A small, model-agnostic training loop, and the stages that use it.

:class:`Trainer` knows nothing about the model: it receives a ``step_fn(model, batch)``
that returns the loss (or ``(loss, logs)``), and an iterable of batches that it walks
once per epoch. It keeps a loss history (``trainer.history``, a list of dicts ready for
matplotlib: :func:`plot_history`), shows a ``tqdm.auto`` progress bar, calls callbacks
after every step and epoch, writes a checkpoint every ``checkpoint_every`` steps and on
an interruption (Ctrl-C), and resumes from the last checkpoint when started again with
the same ``out_dir``.

The stages of SMF (paper Sec. 3):

* stage 1, :func:`kinetic_code_stage`: the kinetic-code autoencoder alone (Eq. 6);
* stage 2, :func:`deformation_stage`: the per-frame deformation f_D with the encoder
  frozen, loss = vertex + ``JACOBIAN_WEIGHT`` * Jacobian (Eq. 11, alpha = 0.05);
* stage 3, :func:`end_to_end_stage`: the temporal correction on crops of several
  windows; by default f_D stays frozen and the correction fits the ground truth's
  dynamic part (what no per-frame function of the pose explains), or, as in the paper,
  everything end to end on the vertices (``target="vertices"``).

:func:`train_smf` runs them in order with the budget of a :class:`TrainingPreset`.

The stage helpers take *sequences* duck-typed: any object with ``keypoints`` (T, K, D)
(and, for stage 2, ``vertices`` (T, n, 3), ``rest_vertices`` (n, 3), ``faces`` (m, 3)).
``data_tools`` sequences fit, but this module never imports ``data_tools``.
"""
from __future__ import annotations

import math
import random
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
import torch

from smf_lite.checkpoint import atomic_torch_save

__all__ = [
    "JACOBIAN_WEIGHT",
    "STAGE3_TARGETS",
    "TRAINING_PRESETS",
    "Callback",
    "CorrectionWindows",
    "FrameWindows",
    "KeypointBatches",
    "LambdaCallback",
    "Trainer",
    "TrainerConfig",
    "TrainingPreset",
    "deformation_stage",
    "dynamic_part_loss",
    "end_to_end_stage",
    "kinetic_code_stage",
    "plot_history",
    "train_on_crops",
    "train_smf",
    "vertex_jacobian_loss",
    "with_correction",
]

JACOBIAN_WEIGHT = 0.05  # alpha of the paper's loss: L = L_vertex + alpha * L_Jacobian (Eq. 11)


@dataclass
class TrainerConfig:
    """Settings of one training run."""

    max_steps: int = 1000           # optimiser steps in total (over all epochs)
    lr: float = 1e-3                # Adam learning rate
    weight_decay: float = 0.0       # Adam weight decay
    cosine_decay: bool = True       # anneal the learning rate to lr_min with a cosine
    lr_min: float = 1e-5            # final learning rate when cosine_decay
    grad_clip: float | None = 1.0   # clip the gradient norm (None: off)
    checkpoint_every: int = 200     # steps between checkpoints (needs out_dir)
    out_dir: str | None = None      # where <name>_last.pt lives; None: no checkpoints
    name: str = "train"             # file prefix and progress-bar label
    resume: bool = True             # continue from out_dir/<name>_last.pt if present
    seed: int = 0                   # seeds python, numpy and torch at the start of fit()
    progress: bool = True           # show a tqdm.auto bar

    def __post_init__(self):
        if self.max_steps < 0:
            raise ValueError(f"TrainerConfig.max_steps must be >= 0, got {self.max_steps}")
        if self.lr <= 0:
            raise ValueError(f"TrainerConfig.lr must be > 0, got {self.lr}")
        if self.checkpoint_every < 1:
            raise ValueError(
                f"TrainerConfig.checkpoint_every must be >= 1, got {self.checkpoint_every}")


class Callback:
    """Hooks called by :class:`Trainer`; override the ones you need."""

    def on_step_end(self, trainer: Trainer, step: int, logs: dict) -> None:
        pass

    def on_epoch_end(self, trainer: Trainer, epoch: int, logs: dict) -> None:
        pass


class LambdaCallback(Callback):
    """A callback from plain functions: ``LambdaCallback(on_step_end=fn)``."""

    def __init__(self, on_step_end=None, on_epoch_end=None):
        self._step, self._epoch = on_step_end, on_epoch_end

    def on_step_end(self, trainer, step, logs):
        if self._step is not None:
            self._step(trainer, step, logs)

    def on_epoch_end(self, trainer, epoch, logs):
        if self._epoch is not None:
            self._epoch(trainer, epoch, logs)


class Trainer:
    """Generic loop: ``Trainer(config, model, step_fn, data).fit()``.

    Parameters
    ----------
    config : TrainerConfig
    model : torch.nn.Module
    step_fn : callable
        ``step_fn(model, batch) -> loss`` or ``-> (loss, logs)`` with ``logs`` a dict of
        floats; ``loss`` is a scalar tensor to minimise.
    data : iterable
        Walked once per epoch (``iter(data)`` is called again for every epoch).
    parameters : iterable of tensors, optional
        What to optimise (default: the model's parameters that require grad).
    callbacks : list of Callback
    """

    def __init__(self, config: TrainerConfig, model: torch.nn.Module, step_fn, data,
                 parameters=None, callbacks=()):
        if not isinstance(config, TrainerConfig):
            raise TypeError(f"config must be a TrainerConfig, got {type(config).__name__}")
        if not callable(step_fn):
            raise TypeError(f"step_fn must be callable, got {type(step_fn).__name__}")
        self.config, self.model, self.step_fn, self.data = config, model, step_fn, data
        params = [p for p in (parameters if parameters is not None else model.parameters())
                  if p.requires_grad]
        if not params:
            raise ValueError("Trainer got no parameters that require grad")
        self.parameters = params
        self.optimizer = torch.optim.Adam(params, lr=config.lr,
                                          weight_decay=config.weight_decay)
        self.callbacks = list(callbacks)
        self.history: list[dict] = []
        self.step = 0
        self.epoch = 0
        self.elapsed = 0.0  # seconds of training, accumulated over resumes

    # ------------------------------------------------------------- checkpoints
    @property
    def checkpoint_path(self) -> Path | None:
        if self.config.out_dir is None:
            return None
        return Path(self.config.out_dir) / f"{self.config.name}_last.pt"

    def save(self, path=None) -> Path:
        """Write model, optimiser, step, history and RNG states (atomically)."""
        path = Path(path) if path is not None else self.checkpoint_path
        if path is None:
            raise ValueError("no path given and TrainerConfig.out_dir is None")
        state = {
            "trainer_config": asdict(self.config),
            "model": self.model.state_dict(),
            "optimizer": self.optimizer.state_dict(),
            "step": self.step, "epoch": self.epoch, "elapsed": self.elapsed,
            "history": self.history,
            "rng": {"torch": torch.get_rng_state(), "numpy": np.random.get_state(),
                    "python": random.getstate()},
        }
        return atomic_torch_save(state, path)

    def load(self, path) -> None:
        """Restore a state written by :meth:`save`."""
        state = torch.load(path, map_location="cpu", weights_only=False)
        self.model.load_state_dict(state["model"])
        self.optimizer.load_state_dict(state["optimizer"])
        self.step, self.epoch = state["step"], state["epoch"]
        self.elapsed = state.get("elapsed", 0.0)
        self.history = list(state["history"])
        torch.set_rng_state(state["rng"]["torch"])
        np.random.set_state(state["rng"]["numpy"])
        random.setstate(state["rng"]["python"])

    # ------------------------------------------------------------- the loop
    def _lr(self) -> float:
        c = self.config
        if not c.cosine_decay or c.max_steps <= 1:
            return c.lr
        frac = min(self.step / (c.max_steps - 1), 1.0)
        return c.lr_min + 0.5 * (c.lr - c.lr_min) * (1 + math.cos(math.pi * frac))

    def fit(self) -> list[dict]:
        """Train until ``max_steps``; returns the history (one dict per step)."""
        c = self.config
        random.seed(c.seed)
        np.random.seed(c.seed)
        torch.manual_seed(c.seed)
        path = self.checkpoint_path
        if c.resume and path is not None and path.is_file() and self.step == 0:
            self.load(path)
        if self.step >= c.max_steps:
            return self.history
        from tqdm.auto import tqdm

        bar = tqdm(total=c.max_steps, initial=self.step, desc=c.name, disable=not c.progress,
                   leave=True)
        self.model.train()
        try:
            while self.step < c.max_steps:
                epoch_losses = []
                n_batches = 0
                for batch in self.data:
                    if self.step >= c.max_steps:
                        break
                    logs = self._one_step(batch)
                    n_batches += 1
                    epoch_losses.append(logs["loss"])
                    bar.update(1)
                    bar.set_postfix(loss=f"{logs['loss']:.4g}")
                    for cb in self.callbacks:
                        cb.on_step_end(self, self.step, logs)
                    if path is not None and self.step % c.checkpoint_every == 0:
                        self.save()
                if n_batches == 0:
                    raise ValueError("data yielded no batches")
                self.epoch += 1
                epoch_logs = {"epoch": self.epoch, "loss": float(np.mean(epoch_losses))}
                for cb in self.callbacks:
                    cb.on_epoch_end(self, self.epoch, epoch_logs)
        except KeyboardInterrupt:
            if path is not None:
                self.save()
            raise
        finally:
            bar.close()
        if path is not None:
            self.save()
        self.model.eval()
        return self.history

    def _one_step(self, batch) -> dict:
        t0 = time.perf_counter()
        for group in self.optimizer.param_groups:
            group["lr"] = self._lr()
        out = self.step_fn(self.model, batch)
        loss, extra = (out if isinstance(out, tuple) else (out, {}))
        if not torch.isfinite(loss):
            raise FloatingPointError(f"loss became {loss.item()} at step {self.step}")
        self.optimizer.zero_grad(set_to_none=True)
        loss.backward()
        if self.config.grad_clip is not None:
            torch.nn.utils.clip_grad_norm_(self.parameters, self.config.grad_clip)
        self.optimizer.step()
        self.step += 1
        self.elapsed += time.perf_counter() - t0
        logs = {"step": self.step, "epoch": self.epoch, "loss": float(loss.detach()),
                "lr": self.optimizer.param_groups[0]["lr"]}
        logs.update({k: float(v) for k, v in extra.items()})
        self.history.append(logs)
        return logs


def plot_history(history, keys=("loss",), ax=None, log=True, smooth: int = 1):
    """Plot logged values against the step with matplotlib; returns the axes."""
    import matplotlib.pyplot as plt

    if ax is None:
        _, ax = plt.subplots(figsize=(6, 3.5))
    steps = np.array([h["step"] for h in history])
    for key in keys:
        y = np.array([h.get(key, np.nan) for h in history], dtype=float)
        if smooth > 1 and len(y) >= smooth:
            y = np.convolve(y, np.ones(smooth) / smooth, mode="valid")
            ax.plot(steps[smooth - 1:], y, label=key)
        else:
            ax.plot(steps, y, label=key)
    if log:
        ax.set_yscale("log")
    ax.set_xlabel("step")
    ax.legend()
    return ax


# ====================================================================== data
class KeypointBatches:
    """Random padded batches of keypoint crops, for stage 1 (one epoch = ``batches``).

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
        from smf_lite.models.kinetic_codes import pad_sequences

        for _ in range(self.batches):
            crops = []
            for i in self.rng.integers(0, len(self.seqs), self.batch_size):
                s = self.seqs[i]
                T = s.shape[0]
                L = int(self.rng.integers(min(self.min_len, T), min(self.max_len, T) + 1))
                start = int(self.rng.integers(0, T - L + 1))
                crops.append(s[start:start + L])
            yield pad_sequences(crops)


def kinetic_code_stage(autoencoder, keypoint_sequences, config: TrainerConfig,
                       batch_size=8, max_len=128, callbacks=()):
    """Stage 1: fit the displacement scale, then train the autoencoder on Eq. 6.

    Returns the :class:`Trainer` (its ``history`` holds the losses).
    """
    if not any(True for _ in autoencoder.parameters()):
        raise ValueError("autoencoder has no parameters")
    if config.resume is False or config.out_dir is None or not (
            Path(config.out_dir) / f"{config.name}_last.pt").is_file():
        autoencoder.fit_scale(keypoint_sequences)
    data = KeypointBatches(keypoint_sequences, batch_size=batch_size, max_len=max_len,
                           batches=max(1, min(100, config.max_steps)), seed=config.seed)

    def step_fn(model, batch):
        kp, lengths = batch
        return model.loss(kp, lengths=lengths)

    trainer = Trainer(config, autoencoder, step_fn, data, callbacks=callbacks)
    trainer.fit()
    return trainer


def vertex_jacobian_loss(X, X_gt, J, J_gt, jacobian_weight: float = JACOBIAN_WEIGHT):
    """The paper's loss (Eq. 11): mean over frames of sum_i ||X_i - X_i^GT||^2 / n
    plus ``jacobian_weight`` times the same over faces for the 3x3 Jacobians.

    X, X_gt : (..., n, 3); J, J_gt : (..., m, 3, 3). Returns (loss, logs).
    """
    l_vertex = ((X - X_gt) ** 2).sum(-1).mean()
    l_jac = ((J - J_gt) ** 2).sum((-1, -2)).mean()
    loss = l_vertex + jacobian_weight * l_jac
    return loss, {"vertex": float(l_vertex.detach()), "jacobian": float(l_jac.detach())}


class FrameWindows:
    """Random windows of frames from mesh sequences, for stage 2 and 3.

    Each crop is ``(sequence_index, start, stop)``: one sequence, ``window`` consecutive
    frames (the whole sequence if shorter). With probability ``p_start`` a window starts
    at frame 0 (the test-time situation for the temporal correction, whose state is zero
    at a sequence's first frame), else anywhere. A batch is one crop, or with
    ``crops_per_batch`` c > 1 a list of c crops from c random sequences (more motions per
    step: a less noisy gradient). With ``groups`` (one label per sequence, e.g. its body)
    the c crops of a batch come from one random group, so they share one mesh's
    time-independent work. One epoch = ``batches`` batches.
    """

    def __init__(self, lengths, window=16, batches=50, seed=0, p_start: float = 0.0,
                 crops_per_batch: int = 1, groups=None):
        if len(lengths) == 0:
            raise ValueError(f"{type(self).__name__} needs at least one sequence")
        if not 0.0 <= p_start <= 1.0:
            raise ValueError(f"p_start must lie in [0, 1], got {p_start!r}")
        if not isinstance(crops_per_batch, int) or crops_per_batch < 1:
            raise ValueError(f"crops_per_batch must be a positive int, got {crops_per_batch!r}")
        self.lengths = [int(t) for t in lengths]
        self.window, self.batches, self.p_start = window, int(batches), float(p_start)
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
        W = min(self.window, T)
        at_zero = self.p_start > 0 and self.rng.random() < self.p_start
        start = 0 if at_zero else int(self.rng.integers(0, T - W + 1))
        return i, start, start + W

    def __iter__(self):
        for _ in range(self.batches):
            if self.crops_per_batch == 1:
                yield self._crop()
            else:
                pool = (None if self.members is None
                        else self.members[int(self.rng.integers(0, len(self.members)))])
                yield [self._crop(pool) for _ in range(self.crops_per_batch)]


def deformation_stage(model, sequences, config: TrainerConfig, window=16,
                      jacobian_weight: float = JACOBIAN_WEIGHT, callbacks=(),
                      crops_per_batch: int = 1, same_mesh: bool = False):
    """Stage 2: train f_D (and the per-face PointNet) with the encoder frozen.

    ``model`` is an :class:`smf_lite.models.SMF`; ``sequences`` duck-typed as in the module
    docstring. Per mesh the context (features, factorisation, GT Jacobians) and per
    sequence the frozen kinetic codes are computed once, before the loop.
    Returns the :class:`Trainer`.
    """
    model.freeze_kinetic_codes()
    prepared = model.prepare_training_sequences(sequences)
    meshes = {id(p.ctx): k for k, p in enumerate(prepared)}
    data = FrameWindows([p.n_frames for p in prepared], window=window,
                        batches=max(1, min(100, config.max_steps)), seed=config.seed,
                        crops_per_batch=crops_per_batch,
                        groups=[meshes[id(p.ctx)] for p in prepared] if same_mesh else None)
    return train_on_crops(model, prepared, data, config, jacobian_weight, callbacks)


def train_on_crops(model, prepared, data, config: TrainerConfig,
                   jacobian_weight: float = JACOBIAN_WEIGHT, callbacks=()):
    """Train all but the (frozen) kinetic codes on crops of prepared sequences.

    Each batch of ``data`` is a crop ``(sequence_index, start, stop)`` or a list of them;
    the step runs the model on those frames of ``prepared[sequence_index]`` and minimises
    the paper's loss, vertex + ``jacobian_weight`` * Jacobian (Sec. 3.4), averaged over the
    crops. Shared by stage 2 (:func:`deformation_stage`) and stage 3
    (``smf_lite.ablations.end_to_end_stage``), which differ only in the crops they draw.
    Returns the fitted :class:`Trainer`.
    """

    def crop_loss(m, i, start, stop, face_terms):
        p = prepared[i]
        if id(p.ctx) not in face_terms:  # once per mesh and step
            face_terms[id(p.ctx)] = m.deformation.face_term(p.ctx)
        X, J = m(p.ctx, p.motion.crop(start, stop), face_term=face_terms[id(p.ctx)])
        X_gt = p.vertices[start:stop]
        J_gt = p.ctx.solver.jacobians(X_gt)           # (w, m, 3, 3), cheap: a gather + matmul
        return vertex_jacobian_loss(X, X_gt, J, J_gt, jacobian_weight)

    def step_fn(m, batch):
        crops = [batch] if isinstance(batch[0], int) else batch
        face_terms = {}
        losses, logs = zip(*(crop_loss(m, *crop, face_terms) for crop in crops))
        return (sum(losses) / len(crops),
                {k: float(np.mean([g[k] for g in logs])) for k in logs[0]})

    params = [p for n, p in model.named_parameters() if not n.startswith("kinetic.")]
    trainer = Trainer(config, model, step_fn, data, parameters=params, callbacks=callbacks)
    trainer.fit()
    return trainer


# ====================================================================== stage 3


class CorrectionWindows(FrameWindows):
    """Random crops of ``frames`` consecutive frames (several windows), for stage 3.

    A crop starts at frame 0 with probability ``p_start`` (the test-time situation: the
    corrective state is zero at the sequence's first frame), else anywhere. Each batch is
    ``(sequence_index, start, stop)``; one epoch = ``batches`` crops.
    """

    def __init__(self, lengths, frames: int, batches: int = 50, p_start: float = 0.5, seed=0):
        if not isinstance(frames, int) or frames < 1:
            raise ValueError(f"frames must be a positive int, got {frames!r}")
        super().__init__(lengths, window=frames, batches=batches, seed=seed, p_start=p_start)
        self.frames = frames


STAGE3_TARGETS = ("dynamic_part", "vertices")
"""What stage 3 fits: the dynamic part (default) or, as in the paper, the vertices."""


def dynamic_part_loss(model, p, start: int, stop: int, face_term,
                      jacobian_weight: float = JACOBIAN_WEIGHT, distance: bool = True):
    """Stage-3 loss on the dynamic part of frames [start, stop) of a prepared sequence.

    The correction's own contribution, X - X_static (its output minus the same frames'
    quasi-static prediction, a linear function of the correctives), is fitted to the
    ground truth's dynamic part, X_gt - X_skinned. With ``distance`` (default) the vertex
    term is the mean distance in cm, the dynamic-part metric itself: over half of a body
    has no dynamic part at all (bones, head, hands, feet), and a squared error, which
    forgives many small errors, lets the correction stir them; the distance does not.
    Without it, the paper's squared vertex + Jacobian loss. Returns (loss, logs)."""
    if p.skinned is None:
        raise ValueError("stage 3 with target='dynamic_part' needs sequences with "
                         "skinned_vertices (a dataset built with --dynamics soft)")
    X, J, X_static, J_static = model(p.ctx, p.motion.crop(start, stop), face_term=face_term,
                                     return_static=True)
    X_gt, X_sk = p.vertices[start:stop], p.skinned[start:stop]
    solver = p.ctx.solver
    J_dyn_gt = solver.jacobians(X_gt) - solver.jacobians(X_sk)
    # in cm^2: the dynamic part is millimetres, so in m^2 its gradients (~1e-10) would sit
    # below Adam's epsilon (1e-8) and the optimiser would barely move
    loss, logs = vertex_jacobian_loss(DYNAMIC_LOSS_SCALE * (X - X_static),
                                      DYNAMIC_LOSS_SCALE * (X_gt - X_sk),
                                      DYNAMIC_LOSS_SCALE * (J - J_static),
                                      DYNAMIC_LOSS_SCALE * J_dyn_gt, jacobian_weight)
    if distance:  # sqrt(|e|^2 + eps^2): the distance, with a finite gradient at zero
        error = DYNAMIC_LOSS_SCALE * ((X - X_static) - (X_gt - X_sk))
        loss = ((error ** 2).sum(-1) + 1e-6).sqrt().mean()
        logs["distance"] = float(loss.detach())
        if jacobian_weight:
            loss = loss + jacobian_weight * (
                (DYNAMIC_LOSS_SCALE * (J - J_static - J_dyn_gt)) ** 2).sum((-1, -2)).mean()
    return loss, logs


DYNAMIC_LOSS_SCALE = 100.0
"""Stage 3 on the dynamic part measures it in centimetres (see :func:`dynamic_part_loss`)."""

DYNAMIC_JACOBIAN_WEIGHT = 0.0
"""alpha of stage 3 on the dynamic part. The default correction's corrective is the
gradient of a displacement field, so the vertex term already fits its Jacobians; the
ground truth's Jacobian difference is dominated by face-level strain that no smooth
displacement has (on one jump, fitting it raised the vertex error), so it is left out."""


def end_to_end_stage(model, sequences, config: TrainerConfig, frames: int = 64,
                     jacobian_weight: float | None = None, callbacks=(), prepared=None,
                     target: str = "dynamic_part"):
    """Stage 3: the temporal correction on crops of several windows.

    The kinetic codes stay frozen. Each step runs f_D, the temporal correction and the
    Poisson solve on a crop of ``frames`` consecutive frames of one sequence (a few
    windows, so the correction sees a previous window).

    ``target="dynamic_part"`` (default): f_D stays frozen too (the per-frame twin is the
    stage-2 model itself) and only the correction is trained, on the ground truth's
    dynamic part (:func:`dynamic_part_loss`): what no per-frame function of the pose can
    explain. Fitting the vertices instead would also teach the correction f_D's own
    per-frame errors wherever a window predicts them, which is not dynamics.
    ``target="vertices"``: the paper's end-to-end training, f_D and the correction on the
    vertex + ``jacobian_weight`` * Jacobian loss (Eq. 14); on a model without correction
    the same loop is plain per-frame training on the same crops.

    Parameters
    ----------
    model : SMF
    sequences : list of sequences (``vertices``, ``faces``, ``rest_vertices``,
        ``keypoints`` / ``keypoints_2d``)
    config : TrainerConfig
    frames : int
        Crop length (e.g. 2 windows of ``model.config.correction.window`` frames).
    prepared : list of PreparedSequence, optional
        Reuse what :meth:`SMF.prepare_training_sequences` returned.

    Returns
    -------
    Trainer
    """
    if target not in STAGE3_TARGETS:
        raise ValueError(f"target must be one of {STAGE3_TARGETS}, got {target!r}")
    if jacobian_weight is None:
        jacobian_weight = DYNAMIC_JACOBIAN_WEIGHT if target == "dynamic_part" else JACOBIAN_WEIGHT
    model.freeze_kinetic_codes()
    if prepared is None:
        prepared = model.prepare_training_sequences(sequences)
    data = CorrectionWindows([p.n_frames for p in prepared], frames=frames,
                             batches=max(1, min(100, config.max_steps)), seed=config.seed)
    if target == "vertices":
        return train_on_crops(model, prepared, data, config, jacobian_weight, callbacks)
    if model.correction is None:
        raise ValueError("stage 3 with target='dynamic_part' trains the correction, but the "
                         "model has none (use_correction=False)")
    for p in model.deformation.parameters():
        p.requires_grad_(False)

    def step_fn(m, batch):
        i, start, stop = batch
        with torch.no_grad():
            face_term = m.deformation.face_term(prepared[i].ctx)
        return dynamic_part_loss(m, prepared[i], start, stop, face_term, jacobian_weight)

    trainer = Trainer(config, model, step_fn, data,
                      parameters=list(model.correction.parameters()), callbacks=callbacks)
    try:
        trainer.fit()
    finally:
        for p in model.deformation.parameters():
            p.requires_grad_(True)
    return trainer


# ====================================================================== presets, pipeline
@dataclass
class TrainingPreset:
    """How long and on what windows each stage trains (named instances below)."""

    name: str
    kinetic_steps: int = 600       # stage 1 optimiser steps
    kinetic_lr: float = 2e-3
    kinetic_batch: int = 16        # sequences (random crops) per stage-1 batch
    kinetic_max_len: int = 128     # longest stage-1 crop
    deformation_steps: int = 1500  # stage 2 optimiser steps
    deformation_lr: float = 2e-3
    window: int = 16               # frames per stage-2 crop
    crops_per_batch: int = 1       # stage-2 crops (from random sequences) per step
    same_mesh: bool = False        # the crops of a step come from one body (shared work)
    correction_steps: int = 300    # stage 3 optimiser steps (models with a correction)
    correction_lr: float = 3e-3
    correction_frames: int = 64    # frames per stage-3 crop: two windows of W = 32
    correction_target: str = "dynamic_part"  # what stage 3 fits (see end_to_end_stage)


TRAINING_PRESETS = {
    "tiny": TrainingPreset("tiny", kinetic_steps=150, deformation_steps=150, window=1,
                           crops_per_batch=8, same_mesh=True),
    "small": TrainingPreset("small", kinetic_steps=1500, deformation_steps=4000, window=1,
                            crops_per_batch=8, same_mesh=True, deformation_lr=3e-3),
}


def train_smf(model, train_sequences, preset: TrainingPreset, out_dir=None, progress=True,
              callbacks=(), seed: int = 0, correction: bool = False):
    """Stages 1 and 2 on ``train_sequences`` (duck-typed, see module docstring), then with
    ``correction`` stage 3 (:func:`end_to_end_stage`, on the dynamic part).

    With ``out_dir`` every stage checkpoints there and resumes after an interruption.
    With ``correction`` a model without one gets the default correction after stage 2
    (a new :class:`~smf_lite.models.SMF` holding the per-frame weights).
    Returns ``{"model": the trained SMF, "kinetic": Trainer or None, "deformation":
    Trainer, "correction": Trainer or None, "seconds": float}``.
    """
    t0 = time.perf_counter()
    sequences = list(train_sequences)
    if not sequences:
        raise ValueError("train_smf needs at least one training sequence")
    kp_attr = "keypoints" if model.config.keypoint_dim == 3 else "keypoints_2d"
    keypoints = [np.asarray(getattr(s, kp_attr), dtype=np.float32) for s in sequences]
    kin = None
    if model.config.use_kinetic_codes:
        kin = kinetic_code_stage(
            model.kinetic, keypoints,
            TrainerConfig(max_steps=preset.kinetic_steps, lr=preset.kinetic_lr, out_dir=out_dir,
                          name="stage1_kinetic", progress=progress, seed=seed),
            batch_size=preset.kinetic_batch, max_len=preset.kinetic_max_len,
            callbacks=callbacks)
    else:
        model.kinetic.fit_scale(keypoints)  # the raw-displacement baseline still scales them
    fd = deformation_stage(
        model, sequences,
        TrainerConfig(max_steps=preset.deformation_steps, lr=preset.deformation_lr,
                      out_dir=out_dir, name="stage2_deformation", progress=progress, seed=seed),
        window=preset.window, callbacks=callbacks, crops_per_batch=preset.crops_per_batch,
        same_mesh=preset.same_mesh)
    tc = None
    if correction:
        model, tc = train_correction(model, sequences, preset, out_dir=out_dir,
                                     progress=progress, callbacks=callbacks, seed=seed)
    model.eval()
    return {"model": model, "kinetic": kin, "deformation": fd, "correction": tc,
            "seconds": time.perf_counter() - t0}


def train_correction(model, train_sequences, preset: TrainingPreset, out_dir=None,
                     progress=True, callbacks=(), seed: int = 0):
    """Stage 3 alone (:func:`end_to_end_stage`) on a trained per-frame model.

    A model without a correction gets the default one first (:func:`with_correction`, its
    initial weights from ``seed`` alone). Checkpoints as ``stage3_correction`` in
    ``out_dir`` (resumes). Returns (the model in eval mode, the stage's Trainer)."""
    if model.correction is None:
        torch.manual_seed(seed)
        model = with_correction(model)
    trainer = end_to_end_stage(
        model, list(train_sequences),
        TrainerConfig(max_steps=preset.correction_steps, lr=preset.correction_lr,
                      out_dir=out_dir, name="stage3_correction", progress=progress,
                      seed=seed),
        frames=preset.correction_frames, callbacks=callbacks, target=preset.correction_target)
    model.eval()
    return model, trainer


def with_correction(model, correction=None):
    """A new SMF: ``model``'s config with the temporal correction on (``correction``, a
    CorrectionConfig, default the defaults) and ``model``'s weights; the correction starts
    as built (its output layer at zero: the per-frame result, unchanged)."""
    import dataclasses

    from smf_lite.models import SMF
    from smf_lite.models.correction import CorrectionConfig

    config = dataclasses.replace(model.config, use_correction=True,
                                 correction=correction or CorrectionConfig())
    out = SMF(config)
    result = out.load_state_dict(model.state_dict(), strict=False)
    if result.unexpected_keys or not all(k.startswith("correction.")
                                         for k in result.missing_keys):
        raise ValueError(f"with_correction: the weights do not fit: {result}")
    return out.to(next(model.parameters()).device)
