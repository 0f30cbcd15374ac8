"""A small training loop that knows nothing about SMF (in the spirit of minGPT's trainer).

:class:`Trainer` receives a ``step_fn(model, batch)`` that returns the loss (or ``(loss,
logs)``) and an iterable of batches that it walks once per epoch. It keeps a loss
history (``trainer.history``, a list of dicts ready for matplotlib: :func:`plot_history`),
shows a ``tqdm.auto`` progress bar, calls callbacks after every step and epoch, writes a
checkpoint every ``checkpoint_every`` steps and on an interruption (Ctrl-C), and resumes
from the last checkpoint when started again with the same ``out_dir``. SMF's stages are
in :mod:`smf_lite.training.stages`.

Several processes (``torchrun --nproc_per_node=N``, on one machine or several): when a
``torch.distributed`` process group is initialised (``python -m smf_lite train`` starts
gloo: the stages train on CPU tensors), the step runs inside PyTorch's
``DistributedDataParallel``, which averages the gradients of all processes before every
optimiser step. Every process draws the same batches (the
same seed); :func:`shard_batch`, the distributed sampler, gives each process its part of
every batch (a list of crops: process r takes items r, r + N, ...), so N processes take
the same steps as one process with the same global batch. The values logged are means
over processes; only rank 0 shows progress and writes checkpoints (:meth:`Trainer.save`
is collective: every process calls it), and on a restart rank 0 reads the last one and
sends it to the others.
"""
from __future__ import annotations

import math
import random
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
import torch

from smf_lite.io.checkpoint import atomic_torch_save

__all__ = ["Callback", "LambdaCallback", "Trainer", "TrainerConfig", "plot_history",
           "process_group", "shard_batch"]


def process_group() -> tuple[int, int]:
    """(rank, world size) of the initialised ``torch.distributed`` group, else (0, 1)."""
    import torch.distributed as dist

    if dist.is_available() and dist.is_initialized():
        return dist.get_rank(), dist.get_world_size()
    return 0, 1


def shard_batch(batch, rank: int, world: int):
    """This process's part of a batch: items ``rank, rank + world, ...`` of a list.

    With one process the batch itself. A batch that is not a list, or whose length
    ``world`` does not divide, cannot be split into equal parts: ValueError saying so."""
    if world == 1:
        return batch
    if not isinstance(batch, list) or len(batch) % world:
        what = f"a list of {len(batch)}" if isinstance(batch, list) else type(batch).__name__
        raise ValueError(f"with {world} processes every batch must be a list whose length is "
                         f"a multiple of {world} (e.g. crops_per_batch); got {what}")
    return batch[rank::world]


class _Step(torch.nn.Module):
    """The step as a module, so that DistributedDataParallel sees one forward per step."""

    def __init__(self, model: torch.nn.Module, step_fn):
        super().__init__()
        self.model, self.step_fn = model, step_fn

    def forward(self, batch):
        return self.step_fn(self.model, batch)


@dataclass
class TrainerConfig:
    """Settings of one training run."""

    max_steps: int = 1000           # optimiser steps in total (over all epochs)
    lr: float = 1e-3                # Adam learning rate
    weight_decay: float = 0.0       # Adam weight decay
    cosine_decay: bool = True       # anneal the learning rate to lr_min with a cosine
    lr_min: float = 1e-5            # final learning rate when cosine_decay
    warmup_steps: int = 0           # the learning rate rises linearly over these first steps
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
        if not isinstance(self.warmup_steps, int) or self.warmup_steps < 0:
            raise ValueError(f"TrainerConfig.warmup_steps must be an int >= 0, got {self.warmup_steps!r}")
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
        self.rank, self.world = process_group()
        self._step = _Step(model, step_fn)
        if self.world > 1:  # gradients averaged over the processes, every step
            from torch.nn.parallel import DistributedDataParallel

            self._step = DistributedDataParallel(self._step, find_unused_parameters=True,
                                                 broadcast_buffers=False)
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
        """Write model, optimiser, step, history and RNG states (atomically; with several
        processes rank 0 writes, the others wait for it)."""
        path = Path(path) if path is not None else self.checkpoint_path
        if path is None:
            raise ValueError("no path given and TrainerConfig.out_dir is None")
        if self.world > 1:
            import torch.distributed as dist

            if self.rank == 0:
                self._write(path)
            dist.barrier()
            return path
        return self._write(path)

    def _write(self, path: Path) -> Path:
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
        self._apply(torch.load(path, map_location="cpu", weights_only=False))

    def _resume(self, path: Path) -> None:
        """Continue from ``path`` if it exists. With several processes rank 0 (which wrote
        it) reads it and sends it to the others, so their disks need not be shared."""
        if self.world == 1:
            if path.is_file():
                self.load(path)
            return
        import torch.distributed as dist

        box = [torch.load(path, map_location="cpu", weights_only=False)
               if self.rank == 0 and path.is_file() else None]
        dist.broadcast_object_list(box, src=0)
        if box[0] is not None:
            self._apply(box[0])

    def _apply(self, state: dict) -> None:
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
        warm = min(1.0, (self.step + 1) / c.warmup_steps) if c.warmup_steps else 1.0
        if not c.cosine_decay or c.max_steps <= 1:
            return warm * c.lr
        frac = min(self.step / (c.max_steps - 1), 1.0)
        return warm * (c.lr_min + 0.5 * (c.lr - c.lr_min) * (1 + math.cos(math.pi * frac)))

    def fit(self) -> list[dict]:
        """Train until ``max_steps``; returns the history (one dict per step)."""
        c = self.config
        random.seed(c.seed)
        np.random.seed(c.seed)
        torch.manual_seed(c.seed)
        path = self.checkpoint_path
        if c.resume and path is not None and self.step == 0:
            self._resume(path)
        if self.step >= c.max_steps:
            return self.history
        from tqdm.auto import tqdm

        bar = tqdm(total=c.max_steps, initial=self.step, desc=c.name, disable=not c.progress or self.rank != 0,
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
        except KeyboardInterrupt:  # (no barrier here: the other processes may be mid-step)
            if path is not None and self.rank == 0:
                self._write(path)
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
        out = self._step(shard_batch(batch, self.rank, self.world))
        loss, extra = (out if isinstance(out, tuple) else (out, {}))
        value = loss.detach().clone()
        names = sorted(extra)
        if self.world > 1:  # the means over processes: the loss of the global batch
            import torch.distributed as dist

            packed = torch.tensor([float(value)] + [float(extra[k]) for k in names],
                                  dtype=torch.float64)
            dist.all_reduce(packed)
            packed /= self.world
            value = packed[0]
            extra = dict(zip(names, packed[1:].tolist()))
        if not torch.isfinite(value):
            raise FloatingPointError(f"loss became {value.item()} at step {self.step}")
        self.optimizer.zero_grad(set_to_none=True)
        loss.backward()
        if self.config.grad_clip is not None:
            torch.nn.utils.clip_grad_norm_(self.parameters, self.config.grad_clip)
        self.optimizer.step()
        self.step += 1
        self.elapsed += time.perf_counter() - t0
        logs = {"step": self.step, "epoch": self.epoch, "loss": float(value),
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
