"""The generic Trainer: loss falls, callbacks, history, checkpoints, resume after Ctrl-C."""
import math

import pytest
import torch

from smf_lite.training.trainer import (
    LambdaCallback,
    Trainer,
    TrainerConfig,
    plot_history,
    shard_batch,
)


def _problem(seed=0):
    g = torch.Generator().manual_seed(seed)
    x = torch.randn(64, 3, generator=g)
    y = x @ torch.tensor([[1.0], [-2.0], [0.5]]) + 0.3
    return [(x, y)] * 4  # one epoch = 4 identical full batches (deterministic)


def _step(model, batch):
    x, y = batch
    loss = ((model(x) - y) ** 2).mean()
    return loss, {"half": 0.5 * float(loss.detach())}


def _fresh():
    torch.manual_seed(0)
    return torch.nn.Linear(3, 1)


def test_loss_falls_and_history_and_callbacks():
    steps, epochs = [], []
    cb = LambdaCallback(on_step_end=lambda t, s, logs: steps.append(s),
                        on_epoch_end=lambda t, e, logs: epochs.append((e, logs["loss"])))
    trainer = Trainer(TrainerConfig(max_steps=10, lr=0.5, grad_clip=None, progress=False),
                      _fresh(), _step,
                      _problem(), callbacks=[cb])
    history = trainer.fit()
    assert steps == list(range(1, 11))
    assert [e for e, _ in epochs] == [1, 2, 3]  # 4 + 4 + 2 steps
    assert len(history) == 10 and history[-1]["loss"] < 0.2 * history[0]["loss"]
    assert history[3]["half"] == pytest.approx(0.5 * history[3]["loss"])
    assert history[0]["lr"] == pytest.approx(0.5)          # cosine schedule starts at lr
    assert history[-1]["lr"] == pytest.approx(1e-5)        # and ends at lr_min
    import matplotlib

    matplotlib.use("Agg")
    ax = plot_history(history, keys=("loss", "half"))
    assert len(ax.lines) == 2


def test_warmup_raises_the_learning_rate_linearly_then_decays():
    trainer = Trainer(TrainerConfig(max_steps=10, lr=0.4, warmup_steps=4, progress=False),
                      _fresh(), _step, _problem())
    lrs = [h["lr"] for h in trainer.fit()]
    cosine = [1e-5 + 0.5 * (0.4 - 1e-5) * (1 + math.cos(math.pi * k / 9)) for k in range(10)]
    assert lrs == pytest.approx([min(1, (k + 1) / 4) * c for k, c in enumerate(cosine)])
    assert lrs[0] == pytest.approx(0.1) and lrs[-1] == pytest.approx(1e-5)
    with pytest.raises(ValueError, match="warmup_steps"):
        TrainerConfig(warmup_steps=-1)


def test_resume_after_interruption_matches_an_uninterrupted_run(tmp_path):
    cfg = {"max_steps": 12, "lr": 0.05, "progress": False, "checkpoint_every": 5}
    ref = Trainer(TrainerConfig(**cfg), _fresh(), _step, _problem())
    ref.fit()

    def interrupt(trainer, step, logs):
        if step == 7:
            raise KeyboardInterrupt

    first = Trainer(TrainerConfig(out_dir=str(tmp_path), **cfg), _fresh(), _step, _problem(),
                    callbacks=[LambdaCallback(on_step_end=interrupt)])
    with pytest.raises(KeyboardInterrupt):
        first.fit()
    assert (tmp_path / "train_last.pt").is_file()
    model = torch.nn.Linear(3, 1)  # different weights: must come from the checkpoint
    second = Trainer(TrainerConfig(out_dir=str(tmp_path), **cfg), model, _step, _problem())
    second.fit()
    assert second.step == 12 and len(second.history) == 12
    for a, b in zip(ref.model.parameters(), model.parameters()):
        torch.testing.assert_close(a, b)
    assert not list(tmp_path.glob("*.tmp"))  # atomic writes leave no temporary file


def test_bad_configuration_and_non_finite_loss():
    with pytest.raises(ValueError, match="max_steps"):
        TrainerConfig(max_steps=-1)
    with pytest.raises(TypeError, match="TrainerConfig"):
        Trainer({"lr": 1}, _fresh(), _step, _problem())
    with pytest.raises(ValueError, match="no batches"):
        Trainer(TrainerConfig(max_steps=3, progress=False), _fresh(), _step, []).fit()

    def nan_step(model, batch):
        return model(batch[0]).sum() * float("nan")

    with pytest.raises(FloatingPointError, match="step 0"):
        Trainer(TrainerConfig(max_steps=3, progress=False), _fresh(), nan_step,
                _problem()).fit()


def test_shard_batch_is_the_distributed_sampler():
    batch = list(range(8))
    assert shard_batch(batch, 0, 1) is batch
    assert shard_batch(batch, 0, 2) == [0, 2, 4, 6] and shard_batch(batch, 1, 2) == [1, 3, 5, 7]
    with pytest.raises(ValueError, match="a multiple of 3 .* got a list of 8"):
        shard_batch(batch, 0, 3)
    with pytest.raises(ValueError, match="got tuple"):
        shard_batch((0, 1), 0, 2)


@pytest.mark.slow
def test_two_processes_under_torchrun_equal_one_with_the_same_global_batch(tmp_path):
    """``torchrun --nproc_per_node=2 -m smf_lite train`` on tiny: the two processes end
    with identical weights, equal to one process's with the same global batch (stage 2's
    8 crops a step: 4 on each process)."""
    import os
    import subprocess
    import sys

    from smf_lite.models import SMF

    args = ["-m", "smf_lite", "train", "--preset", "tiny", "--kinetic-steps", "0",
            "--deformation-steps", "4", "--quiet"]
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    two = subprocess.run([sys.executable, "-m", "torch.distributed.run", "--standalone",
                          "--nproc_per_node=2", *args, "--out", str(tmp_path / "two.pt")],
                         check=False, capture_output=True, text=True, env=env, timeout=600)
    assert two.returncode == 0, two.stderr[-3000:]
    one = subprocess.run([sys.executable, *args, "--out", str(tmp_path / "one.pt")],
                         check=False, capture_output=True, text=True, env=env, timeout=600)
    assert one.returncode == 0, one.stderr[-3000:]
    a, extra = SMF.load(tmp_path / "two.pt", return_extra=True)
    b, extra_one = SMF.load(tmp_path / "one.pt", return_extra=True)
    assert extra["processes"] == 2 and extra_one["processes"] == 1
    assert extra["weight_spread_over_processes"] == 0.0  # both ranks: the same weights
    for (name, x), y in zip(a.state_dict().items(), b.state_dict().values()):
        torch.testing.assert_close(x, y, atol=2e-6, rtol=1e-5, msg=name)
    # f_D's head starts at zero: four steps moved it (not a comparison of two fresh models)
    assert a.deformation.head.weight.abs().max() > 1e-4
