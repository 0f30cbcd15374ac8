"""Procedural motion categories: valid rotations, seeded variation, floor contact, left/right
symmetry and the movement each category is named after."""

import numpy as np
import pytest

from data_tools.motions import get_motion, reference_rig
from data_tools.posing import pose_body, rest_body
from data_tools.procedural import CATEGORIES, GRAVITY, ballistic_hops, contact_heights, generate
from data_tools.rig import posed_heads

N = 60  # two seconds at 30 fps


@pytest.fixture(scope="module")
def rig(model):
    return reference_rig(model)


@pytest.fixture(scope="module")
def heads(rig):
    """Posed bone heads (T, nb, 3) of the reference body for every category, seed 0."""
    out = {}
    for c in CATEGORIES:
        m = generate(c, rig, N, seed=0)
        out[c] = posed_heads(rig, m.rotations.astype(float), m.root_translation.astype(float))
    return out


def test_at_least_eight_categories_with_valid_rotations(rig):
    assert len(CATEGORIES) >= 8
    for c in CATEGORIES:
        m = generate(c, rig, N, seed=0)
        assert m.rotations.shape == (N, rig.n_bones, 3, 3) and m.root_translation.shape == (N, 3)
        assert m.source == "procedural" and m.category == c and m.name == f"proc_{c}"
        R = m.rotations.astype(np.float64)
        np.testing.assert_allclose(
            R @ np.swapaxes(R, -1, -2), np.broadcast_to(np.eye(3), R.shape), atol=1e-5
        )
        assert np.all(np.isfinite(m.root_translation))


def test_seeds_vary_amplitude_tempo_and_phase(rig):
    for c in CATEGORIES:
        a, b, a2 = (generate(c, rig, N, seed=s).rotations for s in (0, 1, 0))
        np.testing.assert_array_equal(a, a2)
        assert np.abs(a - b).max() > 1e-2, c


def test_left_wrist_on_the_left_in_the_first_frame(rig, heads):
    L, R = rig.index("upperleg01.L"), rig.index("upperleg01.R")
    for c, h in heads.items():
        left = h[0, L] - h[0, R]
        assert (h[0, rig.index("wrist.L")] - h[0, rig.index("spine01")]) @ left > 0, c
        assert (h[0, rig.index("wrist.R")] - h[0, rig.index("spine01")]) @ left < 0, c


def test_symmetric_categories_are_mirror_symmetric(rig, heads):
    pairs = [(rig.index(l), rig.index(l[:-1] + "R")) for l in rig.labels if l.endswith(".L")]
    left, right = np.array(pairs).T
    for c in ("jumping_jacks", "knees", "chicken_wings"):
        h = heads[c] - heads[c][:, :1]  # relative to the root
        mirrored = h[:, right] * [-1, 1, 1]
        np.testing.assert_allclose(h[:, left], mirrored, atol=2e-3, err_msg=c)


def test_feet_touch_the_floor(model, rig):
    rest, _ = rest_body(model, {})
    floor = rest[:, 2].min()
    for c in (
        "walk",
        "punching",
        "chicken_wings",
        "shake_shoulders",
        "knees",
        "shake_arms",
        "shake_hips",
    ):
        m = get_motion(f"proc_{c}", seed=2, n_frames=N, model=model)
        np.testing.assert_allclose(
            contact_heights(rig, m.rotations.astype(float), m.root_translation.astype(float)),
            0,
            atol=1e-6,
        )
        V = pose_body(model, {}, m)
        lowest = V[:, :, 2].min(1) - floor
        assert np.all(np.abs(lowest) < 0.03), (c, lowest.min(), lowest.max())


def test_each_category_does_what_it_says(rig, heads):
    i = rig.index
    up = lambda h, b: h[:, i(b), 2]
    for c in ("walk", "running"):
        h = heads[c]
        forward = np.cross(h[0, i("upperleg01.L")] - h[0, i("upperleg01.R")], [0, 0, 1])
        assert (h[-1, 0] - h[0, 0]) @ forward / np.linalg.norm(forward) > 1.0, c  # > 1 m in 2 s
    jj = heads["jumping_jacks"]
    assert np.max(up(jj, "wrist.L") - up(jj, "head")) > 0.1  # hands above the head
    kn = heads["knees"]
    assert np.ptp(kn[:, 0, 2]) > 0.15  # the pelvis goes down and up
    toes = generate("jiggle_on_toes", rig, N, seed=0)
    heel_z = posed_heads(rig, toes.rotations.astype(float), toes.root_translation.astype(float))
    assert np.all(
        np.minimum(heel_z[:, i("foot.L"), 2], heel_z[:, i("foot.R"), 2]) - rig.floor_z > 0.1
    )
    hop = heads["one_leg_jump"]
    gap = np.abs(hop[:, i("foot.L"), 2] - hop[:, i("foot.R"), 2])
    assert gap.min() > 0.1  # one foot always held up
    assert np.ptp(hop[:, 0, 2]) > 0.05  # and it hops


def test_bad_inputs(rig):
    with pytest.raises(ValueError, match="category must be one of"):
        generate("moonwalk", rig, 10)
    with pytest.raises(ValueError, match="n_frames must be a positive int"):
        generate("walk", rig, 0)
    with pytest.raises(ValueError, match="fps must be > 0"):
        generate("walk", rig, 10, fps=-1)


def test_a_ballistic_hop_falls_under_gravity_and_lands_at_its_speed():
    rate, height, dt = 2 * np.pi * 0.9, 0.07, 1e-4
    t = np.arange(0, 2 / 0.9, dt)  # two cycles, four hops
    z = ballistic_hops(rate * t, rate, height)
    assert z.max() == pytest.approx(height, rel=1e-6)
    np.testing.assert_allclose(z[np.argmin(np.abs(rate * t - np.pi / 2))], height, rtol=1e-6)
    air = z > 0
    inside = air[:-2] & air[1:-1] & air[2:]
    accel = (z[2:] - 2 * z[1:-1] + z[:-2])[inside] / dt**2
    np.testing.assert_allclose(accel, -GRAVITY, rtol=1e-4)
    flight = np.sqrt(8 * height / GRAVITY)
    assert air.mean() == pytest.approx(flight * 2 * 0.9, abs=2e-3)  # two flights per cycle
    last = np.flatnonzero(air[:-1] & ~air[1:])  # the last sample of each flight
    landing = (z[last - 1] - z[last]) / dt
    np.testing.assert_allclose(landing, np.sqrt(2 * GRAVITY * height), rtol=2e-3)
    np.testing.assert_array_equal(ballistic_hops(rate * t, rate, 0.0), 0.0)


def test_jumping_jacks_stand_on_the_floor_between_hops(rig):
    m = generate("jumping_jacks", rig, N, seed=0)
    lowest = contact_heights(rig, m.rotations.astype(float), m.root_translation.astype(float))
    on_floor = np.abs(lowest) < 1e-6
    assert 0.2 < on_floor.mean() < 0.8
    assert lowest.max() > 0.04  # and leaves it
