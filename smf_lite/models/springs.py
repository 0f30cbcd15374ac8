"""Second-order soft tissue: damped springs driven by how each face accelerates.

The temporal correction (:mod:`smf_lite.models.correction`) reads two things of f_D's own
per-frame surface: the *drive*, each face's centroid :func:`acceleration` (cm per frame^2), a
token of E_P; and, with ``CorrectionConfig.spring``, each face's change of velocity seen in its
own frame (:func:`local_drive`) run through a bank of damped springs (:data:`SPRING_BANK`)
stepped exactly (:func:`spring_coefficients`). The springs ring (overshoot and swing back after
a landing), a second-order response that a first-order state can lag but not reproduce; the
correction mixes them with a learned per-face gain.

Everything here is an input: fixed, not trained. Shapes: T frames, w frames of a window,
n vertices, m faces, S springs.
"""
from __future__ import annotations

import numpy as np
import torch

from smf_lite.geometry.frames import moving_face_frames, nearest_rotation
from smf_lite.units import CM_PER_M

__all__ = ["DRIVE_SCALE", "SPRING_BANK", "acceleration", "bank_response", "local_drive",
           "spring_coefficients", "spring_drive", "spring_response", "surface_acceleration"]

DRIVE_SCALE = CM_PER_M
"""Metres per frame^2 -> the units of the drive: cm per frame^2 (at 30 frames/s,
1 cm/frame^2 = 9 m/s^2, about one g), so a landing reads about 1."""


def acceleration(x: torch.Tensor) -> torch.Tensor:
    """(T, ...) positions (metres) -> (T, ...) second difference x_{k+1} - 2 x_k + x_{k-1}
    times :data:`DRIVE_SCALE`. The first and last frames take their neighbour's value; all
    zeros if T < 3 (no acceleration can be read)."""
    if x.shape[0] < 3:
        return torch.zeros_like(x)
    a = x[2:] - 2 * x[1:-1] + x[:-2]
    return torch.cat([a[:1], a, a[-1:]]) * DRIVE_SCALE


def surface_acceleration(vertices: torch.Tensor, faces: torch.Tensor) -> torch.Tensor:
    """(T, n, 3) surface over time, (m, 3) faces -> (T, m, 3) :func:`acceleration` of the
    face centroids."""
    return acceleration(vertices[:, faces].mean(2))


def spring_coefficients(omega, zeta):
    """(a1, a2, b), each of the inputs' shape: the exact one-frame step of damped springs of
    natural frequency ``omega`` (radians per frame, in (0, pi)) and damping ratio ``zeta`` (in
    [0, 1)), numpy arrays or torch tensors of matching shapes (the result is of the same kind).

    For u'' + 2 zeta omega u' + omega^2 u = a(t), time in frames, driven by impulses a[k] at the
    frames (the change of velocity at frame k, which the second difference of a path linear
    between frames measures), exactly u[k+1] = a1 u[k] + a2 u[k-1] + b a[k], where
    omega_d = omega sqrt(1 - zeta^2), a1 = 2 e^(-zeta omega) cos(omega_d),
    a2 = -e^(-2 zeta omega) and b = e^(-zeta omega) sin(omega_d) / omega_d. Unlike Euler's step
    (unstable for omega > 2 zeta per frame) it is stable for every omega and zeta and rings at
    the right frequency. The data's soft tissue (`data_tools.dynamics`) uses the same step.
    """
    xp = torch if isinstance(omega, torch.Tensor) else np
    omega_d = omega * xp.sqrt(1 - zeta * zeta)
    decay = xp.exp(-zeta * omega)
    return 2 * decay * xp.cos(omega_d), -decay * decay, decay * xp.sin(omega_d) / omega_d


def spring_response(drive: torch.Tensor, coefficients, state=None):
    """Step the springs of :func:`spring_coefficients` over w frames: (w, m, 3) drive (cm per
    frame^2), ``coefficients`` (a1, a2, b) each (m,) -> (w, m, 3) displacements u (cm) and the
    state just before the frame after the last. ``state`` = (u[k-1], u[k-2], a[k-1]), each
    (m, 3), is the springs just before the first frame; None: at rest and undriven, so u = 0
    at the first frame."""
    a1, a2, b = (c[:, None] for c in coefficients[:3])
    if state is None:
        zero = torch.zeros_like(drive[0])
        state = (zero, zero, zero)
    prev, prev2, pushed = state
    us = []
    for k in range(drive.shape[0]):
        u = a1 * prev + a2 * prev2 + b * pushed
        us.append(u)
        prev, prev2, pushed = u, prev, drive[k]
    return torch.stack(us), (prev, prev2, pushed)


SPRING_BANK = ((0.534, 0.2), (0.84, 0.2), (1.165, 0.2))
"""(omega in radians per frame, zeta) of the damped springs every face carries with
``CorrectionConfig.spring``: 2.55, 4 and 5.56 Hz at 30 frames/s, soft tissue's range. Fixed:
only the gains that mix their responses are learned."""


def bank_response(drive: torch.Tensor, state=None):
    """(w, m, 3) drive (:func:`local_drive`) through each spring of :data:`SPRING_BANK` ->
    (w, m, 3 S) responses (spring s's displacement in columns 3s:3s+3) and the state just
    before the frame after the last; pass it back as ``state`` (None: at rest)."""
    w, m, _ = drive.shape
    bank = torch.tensor(SPRING_BANK, dtype=drive.dtype, device=drive.device)      # (S, 2)
    coefficients = spring_coefficients(bank[:, 0], bank[:, 1])                    # (S,) each
    S = len(SPRING_BANK)
    per_face = tuple(c.repeat_interleave(m) for c in coefficients)                # (S m,)
    u, state = spring_response(drive.repeat(1, S, 1), per_face, state)           # (w, S m, 3)
    return u.reshape(w, S, m, 3).permute(0, 2, 1, 3).reshape(w, m, 3 * S), state


def local_drive(paths: torch.Tensor, frames: torch.Tensor) -> torch.Tensor:
    """(T, m, 3) face centroids (metres), (T, m, 3, 3) face frames
    (:func:`smf_lite.geometry.moving_face_frames`) -> (T, m, 3) impulses driving each face's
    springs (cm per frame^2, :data:`DRIVE_SCALE`): the velocity over the interval after the
    frame minus the one before, each seen in the face's frame half-way through its interval
    (the nearest rotation to the mean of its two ends); zero at the first and last frames. A
    face moving steadily, or turning steadily with its limb, feels nothing, as in the ground
    truth's soft tissue."""
    T = paths.shape[0]
    if T < 3:
        return torch.zeros_like(paths)
    half_way = nearest_rotation(frames[1:] + frames[:-1])                  # (T-1, m, 3, 3)
    seen = torch.einsum("tmji,tmj->tmi", half_way, paths[1:] - paths[:-1])  # (T-1, m, 3)
    zero = torch.zeros_like(seen[:1])
    return torch.cat([zero, seen[1:] - seen[:-1], zero]) * DRIVE_SCALE


@torch.no_grad()
def spring_drive(surface: torch.Tensor, faces: torch.Tensor):
    """What the springs read of a (T, n, 3) surface with (m, 3) faces: each face's
    :func:`local_drive` (T, m, 3) and the faces' frames in world axes (T, m, 3, 3)
    (`smf_lite.geometry.moving_face_frames`), which turn the responses back."""
    frames = moving_face_frames(surface, faces)
    return local_drive(surface[:, faces].mean(2), frames), frames
