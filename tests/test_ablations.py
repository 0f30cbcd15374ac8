"""Tests for smf_lite.evaluation.ablations: the methods are switches on one config, and training works."""
import dataclasses
from dataclasses import dataclass

import numpy as np
import pytest
import torch
import trimesh

from smf_lite.evaluation.ablations import (
    ABLATIONS,
    SWITCHES,
    ablation_config,
    method_name,
    train_methods,
)
from smf_lite.models import SMF, SMFConfig
from smf_lite.models.correction import CorrectionConfig
from smf_lite.models.deformation import DeformationConfig
from smf_lite.training.data import CorrectionCrops, prepare_sequences
from smf_lite.training.recipes import TrainingPreset, train_correction
from smf_lite.training.stages import (
    end_to_end_stage,
    spring_dynamic_part,
    spring_inputs,
    spring_stage,
)
from smf_lite.training.trainer import TrainerConfig

K = 4
SMALL_CORRECTION = CorrectionConfig(window=4, augment=8, width=8, heads=2, hidden=16, leak=2.0)


def _base():
    return SMFConfig(n_keypoints=K, deformation=DeformationConfig(n_wks=4, n_eigen=12, hidden=16),
                     correction=SMALL_CORRECTION)


def test_every_method_is_the_base_with_its_switches():
    base = _base()
    for name, switches in SWITCHES.items():
        cfg = ablation_config(name, base)
        assert cfg.use_kinetic_codes == switches["use_kinetic_codes"]
        assert (cfg.correction is not None) == switches["correction"]
        assert cfg.keypoint_dim == switches.get("keypoint_dim", 3)
        assert cfg.deformation.hidden == 16 and cfg.n_keypoints == K  # sizes kept
        if cfg.correction is not None:
            assert cfg.correction.state_feedback == switches.get("state_feedback", False)
            assert cfg.correction.window == 4
        else:
            assert cfg.correction is None
    # only the switches differ between full SMF and the NJF-style baseline
    a, b = ablation_config("smf_3d", base).to_dict(), ablation_config("njf_per_frame", base).to_dict()
    differ = {k for k in a if a[k] != b[k] and k not in ("deformation",)}
    assert differ == {"use_kinetic_codes", "correction"}
    assert set(ABLATIONS) == set(SWITCHES)
    assert ABLATIONS["smf_3d_state_feedback"].correction.state_feedback is True
    assert ABLATIONS["smf_3d"].correction.augment == 256  # the paper's A
    with pytest.raises(ValueError, match="unknown method 'nope'"):
        ablation_config("nope")
    # a config names its method (what `train` writes into a checkpoint)
    assert {name: method_name(ablation_config(name, base)) for name in SWITCHES} == {
        name: name for name in SWITCHES}
    assert method_name(SMFConfig(n_keypoints=K, keypoint_dim=2, use_kinetic_codes=False)) == "njf_2d"
    assert method_name(dataclasses.replace(ablation_config("smf_2d", base),
                                           use_kinetic_codes=False)) is None
    with pytest.raises(TypeError, match="SMFConfig"):
        ablation_config("smf_3d", base={"n_keypoints": 3})


def test_correction_windows_crops():
    crops = list(CorrectionCrops([10, 50], crop_frames=16, batches=200, p_start=0.5, seed=0))
    assert len(crops) == 200
    for i, start, stop in crops:
        T = [10, 50][i]
        assert 0 <= start < stop <= T and stop - start == min(16, T)
    starts = [s for i, s, _ in crops if i == 1]
    assert 0.3 < np.mean([s == 0 for s in starts]) < 0.8  # about p_start, plus chance zeros
    with pytest.raises(ValueError, match="frames"):
        CorrectionCrops([10], crop_frames=0)
    with pytest.raises(ValueError, match="p_start"):
        CorrectionCrops([10], crop_frames=4, p_start=2.0)


@dataclass
class Seq:
    vertices: np.ndarray
    faces: np.ndarray
    rest_vertices: np.ndarray
    keypoints: np.ndarray
    keypoints_2d: np.ndarray
    skinned_vertices: np.ndarray
    motion: str = "bend"
    body: str = "cylinder"


@pytest.fixture(scope="module")
def sequences():
    """A cylinder bending back and forth (a real, if simple, deforming mesh sequence); its
    tip also lags the bend's acceleration by two frames (a stand-in for soft tissue)."""
    m = trimesh.creation.cylinder(radius=0.1, height=1.0, sections=10)
    m = m.subdivide()
    V, F = np.asarray(m.vertices), np.asarray(m.faces)
    out = []
    for seed, T in ((0, 12), (1, 10)):
        t = np.arange(T) / 30.0
        angle = 0.6 * np.sin(2 * np.pi * (1.0 + 0.3 * seed) * t)  # (T,)
        z = V[:, 2] + 0.5  # 0..1 along the axis
        a = angle[:, None] * z[None]  # bend grows along the axis
        X = np.repeat(V[None], T, 0).copy()
        X[..., 0] = V[None, :, 0] * np.cos(a) + z[None] * np.sin(a) * 0.5
        idx = np.linspace(0, len(V) - 1, K).astype(int)
        kp = X[:, idx].astype(np.float32)
        accel = np.gradient(np.gradient(angle))                       # (T,) per frame^2
        lag = np.concatenate([np.zeros(2), accel[:-2]])
        dynamic = X.copy()
        dynamic[..., 1] -= 2.0 * lag[:, None] * z[None] ** 2           # the tip wobbles
        out.append(Seq(dynamic.astype(np.float32), F, V.astype(np.float32), kp,
                       kp[..., :2].copy(), X.astype(np.float32)))
    return out


@pytest.mark.parametrize("target", ["vertices", "dynamic_part"])
def test_end_to_end_stage_lowers_the_loss(sequences, target):
    torch.manual_seed(0)
    model = SMF(ablation_config("smf_3d", _base()))
    model.kinetic.fit_scale([s.keypoints for s in sequences])
    f_D = {k: v.clone() for k, v in model.deformation.state_dict().items()}
    tr = end_to_end_stage(model, sequences, TrainerConfig(max_steps=30, lr=3e-3, progress=False),
                          crop_frames=8, target=target)
    losses = [h["loss"] for h in tr.history]
    assert len(losses) == 30
    # on the dynamic part the loss is a distance (cm), the square root of a squared error:
    # 0.7 of a squared error is about 0.84 of a distance
    bound = 0.7 if target == "vertices" else 0.85
    assert np.mean(losses[-5:]) < bound * np.mean(losses[:5])
    # the correction was trained (its zero-initialised last layer moved)
    assert model.correction.dynamics.rest[-1].weight.abs().max() > 0
    # on the dynamic part f_D stays as it was (and trainable again afterwards)
    same = all(torch.equal(v, model.deformation.state_dict()[k]) for k, v in f_D.items())
    assert same == (target == "dynamic_part")
    assert all(p.requires_grad for p in model.deformation.parameters())


def _springs_model(sequences, seed=0):
    torch.manual_seed(seed)
    model = SMF(ablation_config("smf_3d", _base()))
    model.kinetic.fit_scale([s.keypoints for s in sequences])
    return model


def test_spring_stage_computes_what_the_model_computes(sequences):
    """The spring stage's shortcut (inputs once per clip, no f_D, no solve) gives the full
    model's X - X_static when W_p's output is zero, as it is when the stage runs."""
    model = _springs_model(sequences)
    with torch.no_grad():
        last = model.correction.tissue[-1]
        last.weight.normal_(0, 0.3)
        last.bias.normal_(0, 0.3)
    model.eval()
    p = prepare_sequences(model, sequences[:1])[0]
    with torch.no_grad():
        x = spring_inputs(model, p)
        fast = spring_dynamic_part(model.correction, x, 0, p.n_frames)
        X, _, X_static, _ = model(p.ctx, p.motion, return_static=True)
    full = 100 * (X - X_static)
    assert full.abs().max() > 0.05
    assert torch.allclose(fast, full, atol=1e-3 * float(full.abs().max()))
    part = spring_dynamic_part(model.correction, x, 3, 9)      # a crop: the same frames
    assert torch.allclose(part, fast[3:9], atol=1e-5)


def test_spring_stage_fits_the_dynamic_part_and_stage_3_keeps_it(sequences):
    model = _springs_model(sequences)
    tr = spring_stage(model, sequences, TrainerConfig(max_steps=40, lr=1e-2, progress=False),
                      crops_per_batch=2)
    losses = [h["loss"] for h in tr.history]
    assert np.mean(losses[-5:]) < 0.9 * losses[0]
    assert model.correction.tissue[-1].weight.abs().max() > 0
    # train_correction: the springs first, then the rest of the correction with them held
    preset = TrainingPreset("t", spring_steps=5, spring_clips_per_batch=2, correction_steps=3,
                            correction_crop_frames=8)
    model = _springs_model(sequences, seed=1)
    springs_after = {}

    class Watch:
        def on_step_end(self, trainer, step, logs):
            if trainer.config.name == "stage3_correction" and not springs_after:
                springs_after.update({k: v.clone() for k, v in
                                      model.correction.tissue.state_dict().items()})

        def on_epoch_end(self, trainer, epoch, logs):
            pass

    trained, _ = train_correction(model, sequences, preset, progress=False, callbacks=[Watch()])
    assert springs_after
    assert all(torch.equal(v, trained.correction.tissue.state_dict()[k])
               for k, v in springs_after.items())
    assert all(q.requires_grad for q in trained.correction.parameters())
    with pytest.raises(ValueError, match="has none"):
        spring_stage(SMF(ablation_config("per_frame_codes", _base())), sequences,
                     TrainerConfig(max_steps=1, progress=False))


def test_end_to_end_stage_bad_inputs(sequences):
    model = SMF(ablation_config("per_frame_codes", _base()))
    model.kinetic.fit_scale([s.keypoints for s in sequences])
    cfg = TrainerConfig(max_steps=1, progress=False)
    with pytest.raises(ValueError, match="target must be one of"):
        end_to_end_stage(model, sequences, cfg, crop_frames=8, target="dynamics")
    with pytest.raises(ValueError, match="has none"):
        end_to_end_stage(model, sequences, cfg, crop_frames=8)
    smf = SMF(ablation_config("smf_3d", _base()))
    smf.kinetic.fit_scale([s.keypoints for s in sequences])
    plain = [dataclasses.replace(s, skinned_vertices=None) for s in sequences]
    with pytest.raises(ValueError, match="needs sequences with skinned_vertices"):
        end_to_end_stage(smf, plain, cfg, crop_frames=8)


def test_train_methods_shares_the_trunk(sequences):
    preset = TrainingPreset("test", kinetic_steps=3, deformation_steps=4, deformation_crop_frames=4,
                            correction_steps=2, correction_crop_frames=8, spring_steps=2)
    out = train_methods(["per_frame_codes", "smf_3d", "njf_per_frame"], sequences, base=_base(),
                        preset=preset, progress=False)
    assert set(out) == {"per_frame_codes", "smf_3d", "njf_per_frame"}
    codes, smf, njf = (out[n][0] for n in ("per_frame_codes", "smf_3d", "njf_per_frame"))
    # same stage-1 autoencoder for the two methods on codes
    for (k, a), (_, b) in zip(codes.kinetic.state_dict().items(), smf.kinetic.state_dict().items()):
        assert torch.equal(a, b), k
    assert smf.correction is not None and codes.correction is None and njf.correction is None
    assert out["smf_3d"][1]["history"]["correction"][-1]["step"] == 2
    assert out["per_frame_codes"][1]["history"]["correction"] == []  # f_D frozen: the trunk
    for (k, a), (_, b) in zip(codes.deformation.state_dict().items(),
                              smf.deformation.state_dict().items()):
        assert torch.equal(a, b), k
    X = smf.animate(sequences[0].rest_vertices, sequences[0].faces, sequences[0].keypoints)
    assert X.shape == sequences[0].vertices.shape and np.isfinite(X).all()
    with pytest.raises(ValueError, match="unknown method"):
        train_methods(["smf_4d"], sequences)


def test_checkpoint_round_trip_keeps_the_switches(tmp_path, sequences):
    cfg = ablation_config("smf_3d_state_feedback", _base())
    model = SMF(cfg)
    model.kinetic.fit_scale([s.keypoints for s in sequences])
    with torch.no_grad():
        model.correction.dynamics.rest[-1].weight.normal_(std=0.1)
    model.save(tmp_path / "m.pt", extra={"method": "smf_3d_state_feedback"})
    back, extra = SMF.load(tmp_path / "m.pt", return_extra=True)
    assert extra["method"] == "smf_3d_state_feedback"
    assert back.config.correction.state_feedback is True
    assert dataclasses.asdict(back.config.correction) == dataclasses.asdict(cfg.correction)
    s = sequences[0]
    np.testing.assert_array_equal(back.animate(s.rest_vertices, s.faces, s.keypoints),
                                  model.eval().animate(s.rest_vertices, s.faces, s.keypoints))


def test_train_methods_accepts_own_configs(sequences):
    cfg = ablation_config("smf_3d", _base())
    flipped = dataclasses.replace(cfg, correction=dataclasses.replace(cfg.correction,
                                                                      carry_state=False))
    preset = TrainingPreset("test", kinetic_steps=2, deformation_steps=2, deformation_crop_frames=4,
                            correction_steps=1, correction_crop_frames=8, spring_steps=2)
    out = train_methods({"a": cfg, "b": flipped}, sequences, preset=preset, progress=False)
    assert out["b"][0].config.correction.carry_state is False
    assert out["a"][0].config.correction.carry_state is True
    with pytest.raises(TypeError, match=r"names\['x'\] must be an SMFConfig"):
        train_methods({"x": "smf_3d"}, sequences, preset=preset)
