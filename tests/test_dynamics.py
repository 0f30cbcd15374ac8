"""Soft-tissue dynamics: the exact recursion against analytic answers, invariances, the
history it carries, where the body is soft, and the errors for bad parameters."""
import dataclasses

import numpy as np
import pytest

from data_tools import dynamics as D
from data_tools.motions import Motion, get_motion

FPS = 30.0


def _world(T, fps=FPS, f=3.0, zeta=0.2, path=None):
    """Lag of one vertex moving along ``path`` (T, 3), world-frame oscillator."""
    return D.lag_response(path[:, None, :], fps, f, zeta)[:, 0]


def _free_energy(z, fps, f, zeta):
    """Oscillator energy 1/2 z'^2 + 1/2 omega^2 z^2 at frames 0..T-2 of a free response,
    z' recovered exactly from two consecutive samples of the free solution."""
    h, w = 1 / fps, 2 * np.pi * f
    wd = w * np.sqrt(1 - zeta**2)
    e = np.exp(-zeta * w * h)
    phi11 = e * (np.cos(wd * h) + zeta * w / wd * np.sin(wd * h))
    phi12 = e * np.sin(wd * h) / wd
    v = (z[1:] - phi11 * z[:-1]) / phi12
    return 0.5 * (v**2).sum(-1) + 0.5 * w**2 * (z[:-1] ** 2).sum(-1)


def _rot_z(a):
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1.0]])


# ----------------------------------------------------------------------------- the recursion


def test_velocity_step_gives_the_analytic_decaying_oscillation():
    T, k0, v, f, zeta = 120, 10, np.array([0.3, -1.2, 2.0]), 3.5, 0.18
    t = np.arange(T) / FPS
    path = np.where(np.arange(T)[:, None] > k0, (t[:, None] - t[k0]) * v, 0.0)
    y = _world(T, f=f, zeta=zeta, path=path)
    w = 2 * np.pi * f
    wd = w * np.sqrt(1 - zeta**2)
    tau = np.clip(t - t[k0], 0, None)[:, None]
    exact = -v * np.exp(-zeta * w * tau) * np.sin(wd * tau) / wd
    assert np.abs(y - exact).max() <= 1e-6 * np.abs(exact).max()
    assert np.abs(y[: k0 + 1]).max() == 0  # nothing before the step


def test_matches_a_fine_ode_integration_of_the_piecewise_linear_path():
    from scipy.integrate import solve_ivp

    rng = np.random.default_rng(0)
    T, f, zeta = 25, 4.0, 0.2
    path = np.cumsum(rng.normal(size=(T, 3)) * 0.02, axis=0)
    y = _world(T, f=f, zeta=zeta, path=path)
    w, h = 2 * np.pi * f, 1 / FPS
    vel = np.diff(path, axis=0) / h
    state = np.zeros(6)  # starts moving with the skin
    for k in range(1, T - 1):  # impulse -(vel[k] - vel[k-1]) in velocity at each frame
        state[3:] -= vel[k] - vel[k - 1]
        sol = solve_ivp(lambda _, x: np.r_[x[3:], -2 * zeta * w * x[3:] - w * w * x[:3]],
                        (0, h), state, rtol=1e-12, atol=1e-14)
        state = sol.y[:, -1]
        assert np.abs(state[:3] - y[k + 1]).max() < 1e-10


def test_steady_translation_gives_no_lag():
    t = np.arange(60) / FPS
    path = np.stack([0.7 * t, -1.1 * t, 0.2 + 0.0 * t], axis=1)
    assert np.abs(_world(60, path=path)).max() < 1e-12


def test_energy_decreases_once_the_motion_stops():
    rng = np.random.default_rng(1)
    f, zeta = 3.0, 0.2
    path = np.cumsum(np.cumsum(rng.normal(size=(40, 3)), axis=0), axis=0) * 1e-3
    path = np.concatenate([path, np.repeat(path[-1:], 60, axis=0)])  # then stands still
    y = _world(len(path), f=f, zeta=zeta, path=path)
    E = _free_energy(y[41:], FPS, f, zeta)  # free from frame 41 on
    assert E[0] > 1e-8
    assert np.all(np.diff(E) < 0)
    assert E[-1] < 1e-3 * E[0]


def test_resampling_from_30_to_60_fps_gives_the_same_lag_at_shared_instants():
    clip = get_motion("mocap_jump", n_frames=60)
    # a real path: the pelvis of the clip; any piecewise-linear path works
    path = clip.root_translation.astype(np.float64)
    fine = np.empty((2 * len(path) - 1, 3))
    fine[0::2] = path
    fine[1::2] = 0.5 * (path[1:] + path[:-1])  # same piecewise-linear path at 60 fps
    y30 = _world(len(path), fps=30.0, path=path)
    y60 = _world(len(fine), fps=60.0, path=fine)
    assert np.abs(y30).max() > 1e-3
    assert np.abs(y60[0::2] - y30).max() < 1e-12 + 1e-9 * np.abs(y30).max()


def test_steady_rotation_in_the_skinning_frame_gives_no_lag():
    T, omega = 50, 2.5  # rad/s about a tilted axis through the origin
    from scipy.spatial.transform import Rotation

    axis = np.array([0.3, -0.2, 1.0]) / np.linalg.norm([0.3, -0.2, 1.0])
    R = Rotation.from_rotvec(np.arange(T)[:, None] / FPS * omega * axis)
    p = np.random.default_rng(2).normal(size=(7, 3)) * 0.2
    path = R.as_matrix() @ p.T  # (T, 3, 7)
    path = path.transpose(0, 2, 1)
    q = np.repeat(R.as_quat()[:, None], 7, axis=1)
    y = D.lag_response(path, FPS, 3.0, 0.2, frames=q)
    assert np.abs(y).max() < 1e-12
    # the same path with a world-frame oscillator feels the centripetal acceleration
    assert np.abs(D.lag_response(path, FPS, 3.0, 0.2)).max() > 1e-3


# ----------------------------------------------------------------------------- on a body


@pytest.fixture(scope="module")
def body(model):
    from data_tools.bodies import get_body, learning_mesh, rest_full

    b = get_body("f_average")
    mesh = learning_mesh(b.topology)
    full = D.soft_tissue(model, b.full_phenotype())
    rest = mesh.from_full(rest_full(b.full_phenotype(), model))
    return b, mesh, full, full.on_learning_mesh(mesh, rest)


def _skinned(model, b, mesh, motion):
    from data_tools.build import pose_learning

    return pose_learning(b, motion, model).astype(np.float64)


def test_gain_is_zero_on_the_bones_and_largest_on_the_belly(body):
    _, _, full, _ = body
    cfg = full.config
    assert full.gain.min() == 0 and 0 < full.gain.max() <= 1
    near = full.bone_distance < cfg.bone_clearance_m
    assert near.any() and np.all(full.gain[near] == 0)
    belly = full.regions[:, D.REGIONS.index("belly")] > 0.9
    assert full.gain[belly].mean() > full.gain[full.gain > 0].mean()
    assert np.median(full.frequency_hz[belly]) == pytest.approx(cfg.frequency_hz["belly"], abs=0.05)


def test_phenotype_scales_the_gain(model):
    light = D.soft_tissue(model, {"weight": 0.2, "muscle": 0.5})
    heavy = D.soft_tissue(model, {"weight": 0.9, "muscle": 0.5})
    firm = D.soft_tissue(model, {"weight": 0.9, "muscle": 0.9})
    assert heavy.gain.max() > light.gain.max() and firm.gain.max() < heavy.gain.max()


def test_vertices_on_the_bones_do_not_move_and_zero_gain_gives_the_skinned_mesh(model, body):
    b, mesh, _, tissue = body
    clip = get_motion("mocap_jump", n_frames=60)
    s = _skinned(model, b, mesh, clip)
    off = tissue.offsets(s, clip.rotations, clip.fps)
    assert np.abs(off[:, tissue.gain == 0]).max() == 0
    assert np.abs(off[:, tissue.soft]).max() > 0.01  # but the belly lags by centimetres
    zero = dataclasses.replace(tissue, gain=np.zeros_like(tissue.gain))
    assert np.array_equal(s + zero.offsets(s, clip.rotations, clip.fps), s)
    # the offsets have no mass-weighted mean
    assert np.abs((tissue.mass[None, :, None] * off).sum(1)).max() < 1e-12


def _motion(rotations, root, fps=FPS):
    return Motion(name="test", category="test", source="procedural", fps=fps,
                  rotations=rotations, root_translation=root, leg_length=0.9)


@pytest.mark.parametrize("spin, drift", [(1.5, (0.0, 0.0, 0.0)), (0.0, (0.4, -0.3, 0.1))])
def test_a_body_spinning_or_drifting_steadily_does_not_wobble(model, body, spin, drift):
    b, mesh, _, tissue = body
    T, nb = 40, len(model.bone_labels)
    R = np.stack([_rot_z(spin * k / FPS) for k in range(T)])  # rad/s about the vertical
    rotations = np.repeat(R[:, None], nb, axis=1)
    root = np.arange(T)[:, None] / FPS * np.array(drift)
    motion = _motion(rotations, root)
    s = _skinned(model, b, mesh, motion)
    sharp = dataclasses.replace(tissue, config=D.SoftTissueConfig(drive_smoothing_s=0.0))
    assert np.abs(sharp.offsets(s, motion.rotations, FPS)).max() < 1e-6  # float32 skin
    # temporal smoothing bends the ends of a curved path a little (point reflection)
    assert np.abs(tissue.offsets(s, motion.rotations, FPS)).max() < 1e-4


def test_two_histories_arriving_at_the_same_pose_give_different_offsets(model, body):
    b, mesh, _, tissue = body
    clip = get_motion("mocap_jump", n_frames=60)
    still = dataclasses.replace(clip, rotations=np.repeat(clip.rotations[-1:], 60, axis=0),
                                root_translation=np.repeat(clip.root_translation[-1:], 60, axis=0))
    s1, s2 = (_skinned(model, b, mesh, m) for m in (clip, still))
    assert np.abs(s1[-1] - s2[-1]).max() < 1e-6  # the same final pose
    o1, o2 = (tissue.offsets(s, m.rotations, FPS)[-1] for s, m in ((s1, clip), (s2, still)))
    assert np.abs(o2).max() < 1e-6 and np.abs(o1[tissue.soft]).max() > 2e-3


def test_playing_a_clip_backwards_does_not_give_the_reversed_offsets(model, body):
    b, mesh, _, tissue = body
    clip = get_motion("mocap_jump", n_frames=60)
    s = _skinned(model, b, mesh, clip)
    fwd = tissue.offsets(s, clip.rotations, FPS)[:, tissue.soft]
    back = tissue.offsets(s[::-1], clip.rotations[::-1], FPS)[::-1][:, tissue.soft]
    corr = np.corrcoef(fwd.ravel(), back.ravel())[0, 1]
    assert corr < 0.5, corr
    assert np.linalg.norm(fwd - back) > 0.5 * np.linalg.norm(fwd)


def test_learning_mesh_agrees_with_full_resolution_carried_over(model, body):
    from data_tools.posing import pose_body

    b, mesh, full, tissue = body
    clip = get_motion("mocap_jump", n_frames=45)
    clip = dataclasses.replace(clip, rotations=np.array(clip.rotations),
                               root_translation=np.array(clip.root_translation))
    s_full = pose_body(model, b.full_phenotype(), clip).astype(np.float64)
    carried = mesh.from_full(full.offsets(s_full, clip.rotations, FPS))
    coarse = tissue.offsets(mesh.from_full(s_full), clip.rotations, FPS)
    soft = tissue.soft
    rel = np.linalg.norm(coarse[:, soft] - carried[:, soft]) / np.linalg.norm(carried[:, soft])
    assert rel < 0.1, rel


@pytest.mark.parametrize("passes", [1, 2])
def test_learning_soft_tissue_equals_the_full_parameters_carried_over(model, body, passes):
    from data_tools.bodies import rest_full

    b, mesh, _, tissue = body
    cfg = D.SoftTissueConfig(smoothing_passes=passes)
    if passes != 1:  # the fixture has the default (one pass)
        rest = mesh.from_full(rest_full(b.full_phenotype(), model))
        tissue = D.soft_tissue(model, b.full_phenotype(), cfg).on_learning_mesh(mesh, rest)
    fast = D.learning_soft_tissue(model, mesh, b.full_phenotype(), cfg)
    for name in ("gain", "frequency_hz", "damping", "regions", "skin_weights", "mass",
                 "bone_distance"):
        np.testing.assert_allclose(getattr(fast, name), getattr(tissue, name), rtol=1e-12,
                                   atol=1e-15, err_msg=name)
    assert (fast.gain > 0).sum() > 100


def test_bone_quaternions_keep_each_bone_in_its_parents_hemisphere(model):
    from scipy.spatial.transform import Rotation

    parents = np.array([int(p) for p in model.bone_parents])
    T, nb = 6, len(parents)
    R = Rotation.random(T * nb, random_state=3).as_matrix().reshape(T, nb, 3, 3)
    q = D.bone_quaternions(R, parents)
    plain = D.matrix_to_quaternion(R)
    np.testing.assert_allclose(np.abs(np.einsum("tbq,tbq->tb", q, plain)), 1.0, atol=1e-12)
    np.testing.assert_allclose(Rotation.from_quat(q.reshape(-1, 4)).as_matrix(),
                               R.reshape(-1, 3, 3), atol=1e-12)
    child = np.flatnonzero((parents >= 0) & (parents < np.arange(nb)))
    assert np.all(np.einsum("tcq,tcq->tc", q[:, child], q[:, parents[child]]) >= 0)


def test_frames_from_the_bones_that_move_the_flesh_equal_those_from_all_bones(model, body):
    import scipy.sparse

    from data_tools.motions import reference_rig

    _, _, _, tissue = body
    parents = reference_rig().parents
    moving, bones, sub, W = tissue._moving(parents)
    assert len(bones) < len(parents)  # fingers, toes, face: not needed
    clip = get_motion("mocap_jump", n_frames=30)
    every = D.vertex_frames(D.bone_quaternions(clip.rotations, parents),
                            scipy.sparse.csr_matrix(tissue.skin_weights[moving]))
    some = D.vertex_frames(D.bone_quaternions(clip.rotations[:, bones], sub), W)
    np.testing.assert_allclose(some, every, atol=1e-14)


def test_cyclic_clips_are_warmed_up():
    T = 61
    t = np.arange(T) / FPS
    path = np.stack([0.05 * np.sin(2 * np.pi * t), 0.3 * t, 0.02 * np.cos(4 * np.pi * t)], 1)
    shift = D.cyclic_shift(path[:, None], 1e-3)  # exactly 2 s: one period of each term
    assert shift is not None and np.allclose(shift, path[-1] - path[0])
    assert D.cyclic_shift(path[:50, None], 1e-3) is None


def test_smoothing_keeps_a_steady_path():
    t = np.arange(30)[:, None] / FPS
    path = np.hstack([t, 2 * t, -t]) + 0.1
    assert np.abs(D.smooth_paths(path, FPS, 0.05) - path).max() < 1e-12


# ----------------------------------------------------------------------------- bad input


@pytest.mark.parametrize("change, match", [
    ({"damping": {**D.SoftTissueConfig().damping, "belly": 1.0}}, r"damping\['belly'\] must be < 1"),
    ({"frequency_hz": {**D.SoftTissueConfig().frequency_hz, "thighs": -5.0}},
     r"frequency_hz\['thighs'\] must be > 0"),
    ({"relative_gain": {**D.SoftTissueConfig().relative_gain, "chest": 1.5}},
     r"relative_gain\['chest'\] must be <= 1"),
    ({"gain_max": -0.1}, "gain_max must be >= 0"),
    ({"damping": {**D.SoftTissueConfig().damping, "belly": 0.1}}, "min_decay_hz"),
    ({"frequency_hz": {"belly": 3.0}}, "frequency_hz must be a dict with the keys"),
])
def test_bad_config_raises_a_clear_error(change, match):
    with pytest.raises(ValueError, match=match):
        D.SoftTissueConfig(**change)


def test_bad_arrays_raise_a_clear_error(body):
    path = np.zeros((10, 2, 3))
    with pytest.raises(ValueError, match=r"damping must lie in \[0, 1\)"):
        D.lag_response(path, FPS, 3.0, 1.0)
    with pytest.raises(ValueError, match="frequency_hz must be > 0"):
        D.lag_response(path, FPS, -3.0, 0.2)
    with pytest.raises(ValueError, match="paths must have shape"):
        D.lag_response(np.zeros((10, 3)), FPS, 3.0, 0.2)
    with pytest.raises(ValueError, match="fps must be > 0"):
        D.lag_response(path, 0.0, 3.0, 0.2)
    _, _, _, tissue = body
    with pytest.raises(ValueError, match=r"gain must be an \(n,\) array in \[0, 1\]"):
        dataclasses.replace(tissue, gain=tissue.gain + 1.0)
    with pytest.raises(ValueError, match="skinned must have shape"):
        tissue.offsets(np.zeros((5, 3, 3)), np.zeros((5, 104, 3, 3)), FPS)


def test_learning_soft_tissue_refuses_a_mesh_of_another_model(model, body):
    _, mesh, _, _ = body
    other = dataclasses.replace(mesh, lift_source=mesh.lift_source[:10])
    with pytest.raises(ValueError, match=r"mesh must map to \d+ full-resolution vertices, got 10"):
        D.learning_soft_tissue(model, other)
