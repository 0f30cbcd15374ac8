"""Procedural motions written directly as Anny bone rotations.

The categories follow the AMASS motion categories the SMF paper trains and tests on
(AMASS itself is licensed, so these are written from scratch): ``CATEGORIES`` = walk, running, jumping_jacks, punching,
one_leg_jump, chicken_wings, shake_shoulders, knees, shake_arms, shake_hips,
jiggle_on_toes. Each is a few sinusoids of joint angles; a seeded
``numpy.random.Generator`` varies its amplitude (x0.75..1.25), tempo (x0.8..1.25) and
phase, so every seed gives a different performance of the same category.

How a pose is built (convention of :mod:`data_tools.rig`):

1. the arms are first lowered from Anny's A-pose to hang 10 degrees out from vertical
   (the same swing-only alignment :mod:`data_tools.retarget` uses), the neutral stance;
2. each category gives joint rotations in world-aligned axes relative to the parent
   (x = the body's left, y = backwards, z = up): hip flexion turns the thigh forward,
   knee flexion the shin backward, and so on (helpers ``_flex``, ``_abduct`` ...);
3. feet that should stay flat get a world orientation directly;
4. the root is lowered or raised every frame so the lowest foot contact point (heel or
   ball of either foot) touches the rest floor, then a category's hop height is added;
   walking and running move forward (along -y) at the speed their stride implies.
"""

from __future__ import annotations

import numpy as np

from data_tools.motion import Motion
from data_tools.retarget import RetargetConfig, rest_alignment
from data_tools.rig import AnnyRig, posed_heads

CATEGORIES = (
    "walk", "running", "jumping_jacks", "punching", "one_leg_jump", "chicken_wings",
    "shake_shoulders", "knees", "shake_arms", "shake_hips", "jiggle_on_toes",
)  # fmt: skip

ARM_HANG_DEG = 10.0  # neutral arms: this far out from vertical


def _axis_rotation(axis: int, angle: np.ndarray) -> np.ndarray:
    """Rotations (T, 3, 3) by ``angle`` (T,) radians about coordinate axis 0, 1 or 2."""
    angle = np.asarray(angle, dtype=np.float64)
    c, s = np.cos(angle), np.sin(angle)
    R = np.zeros(angle.shape + (3, 3))
    i, j = [(1, 2), (2, 0), (0, 1)][axis]
    R[..., axis, axis] = 1.0
    R[..., i, i], R[..., i, j], R[..., j, i], R[..., j, j] = c, -s, s, c
    return R


def _flex(angle):
    """Pitch forward: a limb hanging down swings to the front (rotation about -x)."""
    return _axis_rotation(0, -np.asarray(angle))


def _knee(angle):
    """Knee flexion: the shin swings backward (rotation about +x)."""
    return _axis_rotation(0, np.asarray(angle))


def _abduct(angle, side: str):
    """Swing a hanging limb (or a clavicle) of ``side`` out and up, away from the body."""
    return _axis_rotation(1, -np.asarray(angle) if side == "L" else np.asarray(angle))


def _twist(angle):
    """Turn about the vertical axis (positive: towards the body's left)."""
    return _axis_rotation(2, np.asarray(angle))


def _lean(angle, side: str = "L"):
    """Tilt an upright segment towards ``side``."""
    return _axis_rotation(1, np.asarray(angle) if side == "L" else -np.asarray(angle))


def _rad(deg):
    return np.deg2rad(deg)


def _compose(rig: AnnyRig, T: int, local: dict, world: dict) -> np.ndarray:
    """World rotations Delta (T, nb, 3, 3) on the neutral stance.

    ``local`` maps bone label -> (T, 3, 3) rotation relative to the parent (world axes);
    ``world`` maps bone label -> (T, 3, 3) world orientation overriding the chain. Other
    bones follow their parent. The neutral arm alignment is applied last.
    """
    align = rest_alignment(rig, RetargetConfig(arm_abduction_deg=ARM_HANG_DEG))
    arm_bones = [b for b in align if "arm" in b or "wrist" in b]
    delta = np.empty((T, rig.n_bones, 3, 3))
    delta[:, 0] = local.get("root", np.eye(3))
    for c in range(1, rig.n_bones):
        label = rig.labels[c]
        if label in world:
            delta[:, c] = world[label]
        else:
            delta[:, c] = delta[:, rig.parents[c]] @ local.get(label, np.eye(3))
    # Neutral stance: Delta_total = Delta A, A the alignment of the bone or of its nearest
    # aligned ancestor (the hands and fingers keep the forearm's), I elsewhere.
    A = [np.eye(3)] * rig.n_bones
    for c in range(1, rig.n_bones):
        label = rig.labels[c]
        A[c] = align[label] if label in arm_bones else A[rig.parents[c]]
    return delta @ np.stack(A)


def _contact_points(rig: AnnyRig) -> list:
    """(bone index, rest point) pairs: heel and ball of each foot, on the rest floor."""
    points = []
    for side in ("L", "R"):
        foot = rig.index(f"foot.{side}")
        ball = rig.heads[rig.index(f"toe1-1.{side}")].copy()
        heel = rig.heads[foot].copy()
        heel[1] += 0.03  # behind the ankle
        for p in (heel, ball):
            p[2] = rig.floor_z
            points.append((foot, p))
    return points


def contact_heights(rig: AnnyRig, rotations: np.ndarray, root: np.ndarray) -> np.ndarray:
    """Height (metres, (T,)) of the lowest heel/ball point above the rest floor."""
    heads = posed_heads(rig, rotations, root)
    z = [
        heads[:, b, 2] + (rotations[:, b] @ (p - rig.heads[b]))[:, 2]
        for b, p in _contact_points(rig)
    ]
    return np.min(np.stack(z, 1), axis=1) - rig.floor_z


def generate(
    category: str, rig: AnnyRig, n_frames: int, fps: float = 30.0, seed: int = 0
) -> Motion:
    """A procedural motion of ``category`` (one of ``CATEGORIES``).

    Parameters
    ----------
    category : str
    rig : AnnyRig
        The body it is made for (root motion; rotations suit every body).
    n_frames : int
    fps : float
    seed : int
        Seeds ``numpy.random.default_rng`` for amplitude, tempo and phase.

    Returns
    -------
    Motion
        ``name=f"proc_{category}"``, ``source="procedural"``.
    """
    if category not in CATEGORIES:
        raise ValueError(f"category must be one of {', '.join(CATEGORIES)}; got {category!r}")
    if not isinstance(n_frames, (int, np.integer)) or n_frames < 1:
        raise ValueError(f"n_frames must be a positive int; got {n_frames!r}")
    if not fps > 0:
        raise ValueError(f"fps must be > 0; got {fps}")
    rng = np.random.default_rng(seed)
    amp = rng.uniform(0.75, 1.25)
    tempo = rng.uniform(0.8, 1.25)
    phase = rng.uniform(0.0, 2 * np.pi)
    t = np.arange(n_frames) / fps
    local, world, hop, speed = _CATEGORY_FUNCTIONS[category](t, amp, tempo, phase, rng, rig)
    rotations = _compose(rig, n_frames, local, world)
    root = np.zeros((n_frames, 3))
    root[:, 1] = -np.cumsum(np.full(n_frames, speed / fps)) + speed / fps  # forward is -y
    root[:, 2] -= contact_heights(rig, rotations, root)
    root[:, 2] += hop
    return Motion(
        name=f"proc_{category}",
        category=category,
        source="procedural",
        fps=float(fps),
        rotations=rotations,
        root_translation=root,
        leg_length=rig.leg_length,
    )


# --------------------------------------------------------------------------- categories
# Each returns (local, world, hop (T,), forward speed m/s). theta = the cycle phase.


def _both(local: dict, bone: str, R_left, R_right):
    local[f"{bone}.L"], local[f"{bone}.R"] = R_left, R_right


def _gait(t, amp, tempo, phase, rig, hip_deg, knee_deg, arm_deg, elbow_deg, freq, lean_deg):
    theta = 2 * np.pi * freq * tempo * t + phase
    hip = _rad(hip_deg) * amp
    local = {}
    for side, th in (("L", theta), ("R", theta + np.pi)):
        swing = np.clip(np.cos(th), 0.0, None) ** 1.5  # knee flexes while the leg swings fore
        local[f"upperleg01.{side}"] = _flex(hip * np.sin(th))
        local[f"lowerleg01.{side}"] = _knee(_rad(5) + _rad(knee_deg) * amp * swing)
        local[f"upperarm01.{side}"] = _flex(-_rad(arm_deg) * amp * np.sin(th))
        local[f"lowerarm01.{side}"] = _flex(_rad(elbow_deg) + _rad(10) * np.sin(th) ** 2)
    local["spine03"] = _axis_rotation(0, np.full_like(t, _rad(lean_deg)))
    local["spine05"] = _twist(_rad(4) * amp * np.sin(theta))
    # Stride: each stance sweeps the foot 2 L sin(hip) backwards, two stances per cycle.
    speed = 4 * rig.leg_length * np.sin(hip) * freq * tempo
    return local, theta, speed


def _walk(t, amp, tempo, phase, rng, rig):
    local, _, speed = _gait(t, amp, tempo, phase, rig, 22, 50, 18, 15, 0.9, 2)
    return local, {}, np.zeros_like(t), speed


def _running(t, amp, tempo, phase, rng, rig):
    local, theta, speed = _gait(t, amp, tempo, phase, rig, 35, 95, 35, 85, 1.4, 10)
    hop = 0.04 * amp * np.clip(np.sin(2 * theta), 0.0, None)
    return local, {}, hop, 1.1 * speed


GRAVITY = 9.81
"""m/s^2, for hops that fall as real ones do."""


def ballistic_hops(theta, rate, height):
    """Root height of hops in flight under gravity, one per half cycle of ``theta``.

    Each hop is centred on theta = pi/2 (mod pi) and lasts the flight time of a body thrown
    ``height`` high, sqrt(8 height / g) (at most 90% of the half cycle); the feet are on the
    floor (height 0) in between. It lands at sqrt(2 g height) (1.2 m/s for 7 cm), where a
    |sin theta| hop of the same height at 0.9 Hz lands at 0.4 m/s, too gently for the
    flesh to bounce as it does in a real jumping jack.

    Parameters
    ----------
    theta : (T,) array, the cycle phase (radians)
    rate : float, d theta / dt (radians per second, > 0)
    height : float, apex height (metres, >= 0)

    Returns
    -------
    (T,) array, metres
    """
    half = np.pi / rate  # seconds per half cycle
    flight = min(np.sqrt(8 * height / GRAVITY), 0.9 * half)
    if flight == 0:
        return np.zeros_like(np.asarray(theta, dtype=np.float64))
    from_apex = (np.mod(theta, np.pi) / np.pi - 0.5) * half  # seconds from the apex
    return height * np.clip(1 - (from_apex / (flight / 2)) ** 2, 0.0, None)


def _jumping_jacks(t, amp, tempo, phase, rng, rig):
    rate = 2 * np.pi * 0.9 * tempo
    theta = rate * t + phase
    open_ = 0.5 - 0.5 * np.cos(theta)  # 0 closed, 1 open
    local = {}
    for side in ("L", "R"):
        local[f"upperarm01.{side}"] = _abduct(_rad(140) * min(amp, 1.1) * open_, side)
        local[f"upperleg01.{side}"] = _abduct(_rad(14) * amp * open_, side)
        local[f"foot.{side}"] = _abduct(-_rad(14) * amp * open_, side)
        local[f"lowerleg01.{side}"] = _knee(_rad(8) + _rad(10) * np.abs(np.sin(theta)))
    return local, {}, ballistic_hops(theta, rate, 0.07 * amp), 0.0


def _punching(t, amp, tempo, phase, rng, rig):
    theta = 2 * np.pi * 0.8 * tempo * t + phase
    local = {"spine03": _twist(_rad(15) * amp * np.sin(theta))}
    for side, th in (("L", theta), ("R", theta + np.pi)):
        punch = np.clip(np.sin(th), 0.0, None) ** 2
        local[f"upperarm01.{side}"] = _flex(_rad(35) + _rad(50) * amp * punch) @ _abduct(
            np.full_like(t, _rad(10)), side
        )
        local[f"lowerarm01.{side}"] = _flex(_rad(110) * (1 - punch) + _rad(5))
        local[f"upperleg01.{side}"] = _flex(np.full_like(t, _rad(15)))
        local[f"lowerleg01.{side}"] = _knee(np.full_like(t, _rad(25)))
    world = {f"foot.{s}": np.broadcast_to(np.eye(3), (len(t), 3, 3)) for s in "LR"}
    return local, world, np.zeros_like(t), 0.0


def _one_leg_jump(t, amp, tempo, phase, rng, rig):
    theta = 2 * np.pi * 1.2 * tempo * t + phase
    air = np.clip(np.sin(theta), 0.0, None)
    stance, free = ("L", "R") if rng.random() < 0.5 else ("R", "L")
    local = {
        f"upperleg01.{free}": _flex(np.full_like(t, _rad(35) * amp)),
        f"lowerleg01.{free}": _knee(np.full_like(t, _rad(80) * amp)),
        f"upperleg01.{stance}": _flex(_rad(20) * (1 - air)),
        f"lowerleg01.{stance}": _knee(_rad(35) * (1 - air) + _rad(3)),
        f"foot.{stance}": _flex(-_rad(15) * (1 - air)),
    }
    for side in ("L", "R"):
        local[f"upperarm01.{side}"] = _abduct(_rad(25) + _rad(25) * amp * air, side)
        local[f"lowerarm01.{side}"] = _flex(np.full_like(t, _rad(20)))
    return local, {}, 0.12 * amp * air, 0.0


def _chicken_wings(t, amp, tempo, phase, rng, rig):
    theta = 2 * np.pi * 2.0 * tempo * t + phase
    local = {"neck01": _flex(-_rad(12) * amp * np.sin(2 * theta) - _rad(5))}
    for side in ("L", "R"):
        local[f"upperarm01.{side}"] = _abduct(_rad(45) + _rad(30) * amp * np.sin(theta), side)
        local[f"lowerarm01.{side}"] = _flex(np.full_like(t, _rad(140)))
        local[f"lowerleg01.{side}"] = _knee(_rad(12) + _rad(8) * np.sin(theta) ** 2)
        local[f"upperleg01.{side}"] = _flex(_rad(6) + _rad(4) * np.sin(theta) ** 2)
    world = {f"foot.{s}": np.broadcast_to(np.eye(3), (len(t), 3, 3)) for s in "LR"}
    return local, world, np.zeros_like(t), 0.0


def _shake_shoulders(t, amp, tempo, phase, rng, rig):
    theta = 2 * np.pi * 2.5 * tempo * t + phase
    local = {"spine02": _twist(_rad(12) * amp * np.sin(theta))}
    for side, th in (("L", theta), ("R", theta + np.pi)):
        local[f"clavicle.{side}"] = _abduct(_rad(12) * amp * np.clip(np.sin(th), 0, None), side)
        local[f"lowerarm01.{side}"] = _flex(np.full_like(t, _rad(30)))
    return local, {}, np.zeros_like(t), 0.0


def _knees(t, amp, tempo, phase, rng, rig):
    theta = 2 * np.pi * 0.6 * tempo * t + phase
    bend = 0.5 - 0.5 * np.cos(theta)
    local = {"spine04": _axis_rotation(0, _rad(20) * amp * bend)}
    for side in ("L", "R"):
        local[f"upperleg01.{side}"] = _flex(_rad(55) * amp * bend)
        local[f"lowerleg01.{side}"] = _knee(_rad(90) * amp * bend)
        local[f"upperarm01.{side}"] = _flex(_rad(70) * amp * bend)
    world = {f"foot.{s}": np.broadcast_to(np.eye(3), (len(t), 3, 3)) for s in "LR"}
    return local, world, np.zeros_like(t), 0.0


def _shake_arms(t, amp, tempo, phase, rng, rig):
    local = {}
    for side in ("L", "R"):
        f1, f2 = rng.uniform(2.5, 4.0, size=2) * tempo
        p1, p2 = rng.uniform(0, 2 * np.pi, size=2) + phase
        local[f"upperarm01.{side}"] = _flex(
            _rad(30) + _rad(25) * amp * np.sin(2 * np.pi * f1 * t + p1)
        ) @ _abduct(_rad(25) + _rad(15) * amp * np.sin(2 * np.pi * f2 * t + p2), side)
        local[f"lowerarm01.{side}"] = _flex(
            _rad(35) + _rad(25) * amp * np.sin(2 * np.pi * f2 * t + p1)
        )
        local[f"wrist.{side}"] = _flex(_rad(25) * amp * np.sin(2 * np.pi * f1 * t + p2))
    return local, {}, np.zeros_like(t), 0.0


def _shake_hips(t, amp, tempo, phase, rng, rig):
    theta = 2 * np.pi * 1.5 * tempo * t + phase
    root = _lean(_rad(9) * amp * np.sin(theta)) @ _twist(_rad(10) * amp * np.cos(theta))
    local = {"root": root, "spine05": np.swapaxes(root, -1, -2)}  # chest stays still
    for side in ("L", "R"):
        local[f"lowerleg01.{side}"] = _knee(np.full_like(t, _rad(12)))
        local[f"upperleg01.{side}"] = _flex(np.full_like(t, _rad(6)))
        local[f"lowerarm01.{side}"] = _flex(np.full_like(t, _rad(45)))
    world = {f"foot.{s}": np.broadcast_to(np.eye(3), (len(t), 3, 3)) for s in "LR"}
    return local, world, np.zeros_like(t), 0.0


def _jiggle_on_toes(t, amp, tempo, phase, rng, rig):
    theta = 2 * np.pi * 3.0 * tempo * t + phase
    local = {}
    for side in ("L", "R"):
        local[f"lowerleg01.{side}"] = _knee(_rad(8) + _rad(6) * amp * np.sin(theta) ** 2)
        local[f"upperarm01.{side}"] = _abduct(_rad(8) + _rad(6) * amp * np.sin(theta + 1), side)
        local[f"lowerarm01.{side}"] = _flex(_rad(20) + _rad(10) * np.sin(theta))
    # On tiptoe: feet pitched toes-down (about the ankle); the ground step puts the balls down.
    world = {
        f"foot.{s}": _axis_rotation(0, np.full_like(t, _rad(28) * min(amp, 1.1))) for s in "LR"
    }
    hop = 0.025 * amp * np.clip(np.sin(theta), 0.0, None)
    return local, world, hop, 0.0


_CATEGORY_FUNCTIONS = {
    "walk": _walk,
    "running": _running,
    "jumping_jacks": _jumping_jacks,
    "punching": _punching,
    "one_leg_jump": _one_leg_jump,
    "chicken_wings": _chicken_wings,
    "shake_shoulders": _shake_shoulders,
    "knees": _knees,
    "shake_arms": _shake_arms,
    "shake_hips": _shake_hips,
    "jiggle_on_toes": _jiggle_on_toes,
}
assert tuple(_CATEGORY_FUNCTIONS) == CATEGORIES
