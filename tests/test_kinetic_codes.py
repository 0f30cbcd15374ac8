"""Kinetic-code autoencoder: displacements, masking, training, D = 2 and 3, bad input."""
import itertools

import numpy as np
import pytest
import torch

from smf_lite.models.kinetic_codes import (
    KineticAutoencoder,
    KineticCodeConfig,
    chunk_bounds,
    frame_rotations,
    image_size,
    keypoint_displacements,
)
from smf_lite.training.data import pad_sequences
from smf_lite.training.stages import kinetic_code_stage
from smf_lite.training.trainer import TrainerConfig


def _motion(T, K=5, D=3, seed=0, freq=1.0):
    """A smooth synthetic keypoint motion (T, K, D) with a drifting root."""
    rng = np.random.default_rng(seed)
    t = np.arange(T)[:, None, None] / 30.0
    base = rng.normal(size=(1, K, D))
    amp = rng.uniform(0.05, 0.2, size=(1, K, D))
    phase = rng.uniform(0, 2 * np.pi, size=(1, K, D))
    root = np.zeros((T, 1, D))
    root[:, 0, 0] = 0.5 * t[:, 0, 0]
    return torch.tensor(base + amp * np.sin(2 * np.pi * freq * t + phase) + root,
                        dtype=torch.float32)


def test_displacements_start_at_zero_and_ignore_translation():
    kp = _motion(20)
    delta, centroid = keypoint_displacements(kp, centre=True)
    assert torch.all(delta[0] == 0)
    assert centroid.shape == (20, 3)
    shifted = kp + torch.linspace(0, 3, 20)[:, None, None]  # any per-frame translation
    d2, _ = keypoint_displacements(shifted, centre=True)
    torch.testing.assert_close(d2, delta, atol=1e-5, rtol=0)
    raw, _ = keypoint_displacements(kp, centre=False)
    torch.testing.assert_close(raw, kp - kp[:1])


@pytest.mark.parametrize("D", [2, 3])
def test_rotation_is_recovered_and_removed(D):
    """A keypoint cloud turning rigidly (and drifting) has R_k = its rotation and zero
    canonical displacements."""
    kp0 = _motion(1, D=D)[0]                                           # (K, D)
    angles = torch.linspace(0, 2.5, 8)
    c, s = torch.cos(angles), torch.sin(angles)
    if D == 2:
        R = torch.stack([torch.stack([c, -s], -1), torch.stack([s, c], -1)], -2)
    else:
        z, o = torch.zeros_like(c), torch.ones_like(c)
        R = torch.stack([torch.stack([c, -s, z], -1), torch.stack([s, c, z], -1),
                         torch.stack([z, z, o], -1)], -2)              # about z
    centre = kp0.mean(0)
    kp = (kp0 - centre) @ R.transpose(-1, -2) + centre + torch.linspace(0, 1, 8)[:, None, None]
    R_est = frame_rotations(kp)
    torch.testing.assert_close(R_est, R, atol=1e-5, rtol=0)
    delta, _, _ = keypoint_displacements(kp, rotation=True)
    assert delta.abs().max() < 1e-5
    with pytest.raises(ValueError, match="centre"):
        keypoint_displacements(kp, centre=False, rotation=True)


@pytest.mark.parametrize("D", [2, 3])
def test_padding_does_not_change_codes(D):
    torch.manual_seed(0)
    model = KineticAutoencoder(KineticCodeConfig(), n_keypoints=5, keypoint_dim=D).eval()
    seqs = [_motion(T, D=D, seed=T) for T in (23, 9, 16)]
    batch, lengths = pad_sequences(seqs)
    # garbage in the padded frames must not leak into valid ones
    for b, T in enumerate(lengths.tolist()):
        batch[b, T:] = 100.0
    with torch.no_grad():
        z, rec = model(batch, lengths=lengths)
        for b, s in enumerate(seqs):
            z1, rec1 = model(s)
            T = s.shape[0]
            assert z1.shape == (T, 5 * D)  # the code has the size of gamma_k
            torch.testing.assert_close(z[b, :T], z1, atol=1e-5, rtol=0)
            torch.testing.assert_close(rec[b, :T], rec1, atol=1e-5, rtol=0)


def test_attention_sees_the_whole_sequence():
    """A change in the last frame changes the code of the first frames (full context)."""
    torch.manual_seed(0)
    model = KineticAutoencoder(KineticCodeConfig(), n_keypoints=5).eval()
    kp = _motion(12)
    kp2 = kp.clone()
    kp2[-1, 2] += 0.3  # one keypoint (a uniform shift would be centred away)
    with torch.no_grad():
        assert (model.encode(kp)[1] - model.encode(kp2)[1]).abs().max() > 1e-4


@pytest.mark.parametrize("T", [20, 32, 33, 100])
def test_chunks_cover_every_frame_in_order(T):
    bounds = chunk_bounds(T, 32)
    assert bounds[0][0] == 0 and bounds[-1][1] == T
    assert all(e - s == min(T, 32) for s, e in bounds)
    assert all(s1 < s2 < e1 for (s1, e1), (s2, _) in itertools.pairwise(bounds))


def test_long_sequences_are_encoded_in_chunks_of_max_context():
    """Beyond ``max_context`` frames each chunk is encoded on its own: the first chunk's
    interior equals encoding those frames alone, no code depends on frames more than
    one chunk away, and ``max_context=None`` attends over everything."""
    torch.manual_seed(0)
    chunked = KineticAutoencoder(KineticCodeConfig(max_context=32), n_keypoints=5).eval()
    whole = KineticAutoencoder(KineticCodeConfig(max_context=None), n_keypoints=5).eval()
    whole.load_state_dict(chunked.state_dict())
    kp = _motion(100)
    kp2 = kp.clone()
    kp2[-1, 2] += 0.3
    with torch.no_grad():
        z = chunked.encode(kp)
        first = chunked.encoder(chunked.displacements(kp[None])[:, :32], None)[0]
        torch.testing.assert_close(z[:24], first[:24])   # before the first overlap
        torch.testing.assert_close(chunked.encode(kp2)[:50], z[:50])
        assert (whole.encode(kp2)[1] - whole.encode(kp)[1]).abs().max() > 1e-4
        torch.testing.assert_close(chunked.encode(kp[:32]), whole.encode(kp[:32]))
        batch = chunked.encode(torch.stack([kp, kp]), lengths=[100, 60])
        torch.testing.assert_close(batch[0], z)
        torch.testing.assert_close(batch[1, :60], chunked.encode(kp[:60]))
        assert torch.isfinite(chunked.decode(z)).all()


def test_reconstruction_error_falls_during_training():
    torch.manual_seed(0)
    seqs = [_motion(40, seed=s, freq=f) for s, f in [(0, 0.7), (1, 1.0), (2, 1.4)]]
    model = KineticAutoencoder(KineticCodeConfig(), n_keypoints=5)
    model.fit_scale(seqs)
    with torch.no_grad():
        before = float(np.mean([model.loss(s) for s in seqs]))
    trainer = kinetic_code_stage(model, seqs, TrainerConfig(max_steps=120, lr=2e-3,
                                                            progress=False),
                                 batch_size=4, max_len=40)
    model.eval()
    with torch.no_grad():
        after = float(np.mean([model.loss(s) for s in seqs]))
    assert len(trainer.history) == 120
    assert after < 0.2 * before, (before, after)


def test_scale_is_rms_displacement():
    seqs = [_motion(30, seed=1)]
    model = KineticAutoencoder(KineticCodeConfig(), n_keypoints=5)
    s = model.fit_scale(seqs)
    delta, _, _ = keypoint_displacements(seqs[0].double(), rotation=True)
    assert s == pytest.approx(float(delta.pow(2).mean().sqrt()), rel=1e-5)


def test_image_keypoints_are_read_in_body_units():
    """A camera twice as far (pixels halved) or moved sideways gives the same inputs: each
    sequence of image keypoints is divided by the body's size in it; 3D keypoints and a
    model with ``image_scale=False`` keep their units."""
    kp = 80.0 * _motion(30, D=2, seed=3) + 256.0                   # pixels
    model = KineticAutoencoder(KineticCodeConfig(), n_keypoints=5, keypoint_dim=2)
    near, far = model.in_body_units(kp), model.in_body_units(0.5 * kp + 40.0)
    assert float(image_size(near)) == pytest.approx(1.0, rel=1e-5)
    assert torch.allclose(model.delta(near), model.delta(far), atol=1e-5)
    assert torch.equal(model.in_body_units(near), near / image_size(near))   # idempotent
    assert model.fit_scale([kp]) == pytest.approx(model.fit_scale([0.5 * kp]), rel=1e-5)
    assert isinstance(model.in_body_units(kp.numpy()), np.ndarray)
    raw = KineticAutoencoder(KineticCodeConfig(image_scale=False), n_keypoints=5, keypoint_dim=2)
    assert raw.in_body_units(kp) is kp
    kp3 = _motion(30, D=3)
    assert KineticAutoencoder(KineticCodeConfig(), n_keypoints=5).in_body_units(kp3) is kp3


def test_loss_is_eq6_per_valid_frame():
    """L_gamma: per valid frame, the squared error of the decoded displacements summed over
    keypoints and values (in scaled units); padded frames count for nothing."""
    torch.manual_seed(0)
    model = KineticAutoencoder(KineticCodeConfig(), n_keypoints=5)
    seqs = [_motion(20, seed=0), _motion(12, seed=1)]
    model.fit_scale(seqs)
    batch, lengths = pad_sequences(seqs)
    with torch.no_grad():
        _, rec = model(batch, lengths=lengths)
        per_frame = ((rec - model.delta(batch)) / model.scale).pow(2).sum((-1, -2))
        valid = torch.arange(20)[None] < lengths[:, None]
        expected = float(per_frame[valid].mean())
        assert float(model.loss(batch, lengths=lengths)) == pytest.approx(expected, rel=1e-5)
        batch[1, 12:] += 100.0                                      # padding: ignored
        assert float(model.loss(batch, lengths=lengths)) == pytest.approx(expected, rel=1e-5)


def test_bad_inputs_give_clear_errors():
    model = KineticAutoencoder(KineticCodeConfig(), n_keypoints=5, keypoint_dim=3)
    with pytest.raises(ValueError, match="expected K = 5"):
        model.encode(torch.zeros(10, 4, 3))
    with pytest.raises(ValueError, match="expected D = 3"):
        model.encode(torch.zeros(10, 5, 2))
    bad = torch.zeros(10, 5, 3)
    bad[3, 1, 0] = float("nan")
    with pytest.raises(ValueError, match="NaN"):
        model.encode(bad)
    with pytest.raises(ValueError, match=r"\(T, K, D\)"):
        model.encode(torch.zeros(5, 3))
    with pytest.raises(TypeError, match="torch.Tensor"):
        model.encode([[0.0] * 3] * 5)
    with pytest.raises(TypeError, match="floating point"):
        model.encode(np.zeros((10, 5, 3), dtype=np.int64))
    assert model.encode(np.zeros((10, 5, 3))).dtype == torch.float32  # an array: float32
    with pytest.raises(ValueError, match="lengths"):
        model.encode(torch.zeros(2, 10, 5, 3), lengths=[10, 11])
    with pytest.raises(ValueError, match="divisible"):
        KineticCodeConfig(d_model=30, n_heads=4)
    with pytest.raises(ValueError, match="keypoint_dim must be 2 or 3"):
        KineticAutoencoder(KineticCodeConfig(), n_keypoints=5, keypoint_dim=4)
    with pytest.raises(ValueError, match="max_context"):
        KineticCodeConfig(max_context=4)
