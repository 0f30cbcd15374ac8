"""Tests for smf_lite.models.smoothing: the zero-lag keypoint smoother."""
import numpy as np
import pytest

from smf_lite.evaluation.quality import lag_frames
from smf_lite.models.smoothing import estimate_noise, smooth_keypoints


def _walk():
    """The shipped sample walk, (T, 23, 3) metres."""
    from smf_lite.cli.animate import SAMPLE_KEYPOINTS

    return np.load(SAMPLE_KEYPOINTS).astype(np.float64)


def _accel(x):
    return np.linalg.norm(x[2:] - 2 * x[1:-1] + x[:-2], axis=-1).mean()


def test_noisy_walk_comes_back_closer_without_lag():
    walk = _walk()
    noisy = walk + 0.02 * np.random.default_rng(0).standard_normal(walk.shape)
    out = smooth_keypoints(noisy)
    assert out.shape == walk.shape and out.dtype == np.float32
    before = np.linalg.norm(noisy - walk, axis=-1).mean()
    after = np.linalg.norm(out - walk, axis=-1).mean()
    assert after < 0.6 * before
    # the jitter (acceleration error) falls several-fold
    assert _accel(out - walk) < 0.25 * _accel(noisy - walk)
    # zero phase: the smoothed motion does not trail the input
    assert abs(lag_frames(out, walk)) < 0.25  # a causal filter of this strength trails by frames


def test_the_noise_estimate_follows_the_noise():
    walk = _walk()
    rng = np.random.default_rng(1)
    low, _ = estimate_noise(walk + 0.005 * rng.standard_normal(walk.shape))
    high, jerk = estimate_noise(walk + 0.02 * rng.standard_normal(walk.shape))
    assert 0.01 < high < 0.04 and low < 0.5 * high
    assert jerk.shape == (walk.shape[1],) and (jerk > 0).all()


def test_units_do_not_change_the_result():
    """The grids are relative to the clip's size: centimetres smooth like metres."""
    walk = _walk()
    noisy = walk + 0.01 * np.random.default_rng(2).standard_normal(walk.shape)
    np.testing.assert_allclose(smooth_keypoints(100 * noisy), 100 * smooth_keypoints(noisy),
                               rtol=1e-4, atol=1e-3)


def test_given_noise_and_2d_keypoints():
    walk = _walk()
    noisy = walk + 0.01 * np.random.default_rng(3).standard_normal(walk.shape)
    out = smooth_keypoints(noisy[..., :2], noise=0.01)
    assert out.shape == walk[..., :2].shape
    assert np.linalg.norm(out - walk[..., :2], axis=-1).mean() < \
        np.linalg.norm(noisy[..., :2] - walk[..., :2], axis=-1).mean()
    np.testing.assert_array_equal(smooth_keypoints(noisy, noise=0), noisy.astype(np.float32))


def test_short_clips_come_back_as_they_came():
    walk = _walk()[:3]
    np.testing.assert_array_equal(smooth_keypoints(walk), walk.astype(np.float32))
    with pytest.raises(ValueError, match="at least 4 frames"):
        estimate_noise(walk)


@pytest.mark.parametrize("noise, match", [("loud", "'auto' or a standard deviation"),
                                          (-0.01, "'auto' or a standard deviation"),
                                          (float("nan"), "'auto' or a standard deviation")])
def test_bad_noise_is_named(noise, match):
    with pytest.raises(ValueError, match=match):
        smooth_keypoints(_walk(), noise=noise)


def test_bad_keypoints_are_named():
    with pytest.raises(ValueError, match=r"shape \(T, K, D\)"):
        smooth_keypoints(np.zeros((10, 3)))
    bad = _walk()
    bad[4, 2, 1] = np.nan
    with pytest.raises(ValueError, match="NaN"):
        smooth_keypoints(bad)
