"""The generic Trainer: loss falls, callbacks, history, checkpoints, resume after Ctrl-C."""
import numpy as np
import pytest
import torch

from smf_lite.training import (
    LambdaCallback,
    Trainer,
    TrainerConfig,
    plot_history,
    vertex_jacobian_loss,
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


def test_vertex_jacobian_loss_is_the_papers_weighted_sum():
    X, Xg = torch.zeros(2, 5, 3), torch.ones(2, 5, 3)
    J, Jg = torch.zeros(2, 4, 3, 3), torch.full((2, 4, 3, 3), 2.0)
    loss, logs = vertex_jacobian_loss(X, Xg, J, Jg)
    assert logs["vertex"] == pytest.approx(3.0)       # sum over xyz, mean over vertices
    assert logs["jacobian"] == pytest.approx(36.0)    # 9 entries * 4
    assert float(loss) == pytest.approx(3.0 + 0.05 * 36.0)
    assert np.isfinite(float(loss))


def test_frame_windows_several_crops_from_one_group():
    from smf_lite.training import FrameWindows

    lengths = [10, 20, 30, 40]
    batches = list(FrameWindows(lengths, window=4, batches=60, seed=0, crops_per_batch=3,
                                groups=[0, 0, 1, 1]))
    assert len(batches) == 60
    for batch in batches:
        assert len(batch) == 3
        assert len({i // 2 for i, _, _ in batch}) == 1          # one group per batch
        assert all(stop - start == 4 and 0 <= start and stop <= lengths[i]
                   for i, start, stop in batch)
    assert {i for b in batches for i, _, _ in b} == {0, 1, 2, 3}
    with pytest.raises(ValueError, match="crops_per_batch"):
        FrameWindows(lengths, crops_per_batch=0)
    with pytest.raises(ValueError, match="groups"):
        FrameWindows(lengths, crops_per_batch=2, groups=[0, 1])
