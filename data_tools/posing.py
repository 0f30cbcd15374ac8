"""Ground truth: Anny bodies posed by a :class:`~data_tools.motion.Motion` with Anny's own
linear-blend skinning.

All outputs are float32 numpy arrays in Anny's frame: metres, z up, the body facing -y,
its left side on +x; the rest mesh (:func:`rest_body`) is in the same frame, so
``pose_body`` of a motion whose rotations are identity and whose root translation is zero
returns the rest vertices exactly.

Per body: Anny's forward pass without a pose gives the rest vertices, rest bone heads h and
rest orientations R; forward kinematics (:func:`data_tools.rig.posed_heads`, here in
torch) places the bone heads x_c; the skinning transforms are
``[Delta_c | x_c - Delta_c h_c]`` -- the transforms Anny's
``forward(..., pose_parameterization="world")`` builds from the posed bone poses
``[Delta_c R_c | x_c]`` -- and ``model.get_skinned_vertices`` skins ``batch`` frames at a
time (memory bounded by ``batch * n * 3``). The motion's root translation is scaled by
this body's leg length over the motion's (a short body takes short steps).
"""

from __future__ import annotations

import numpy as np
import torch

from data_tools.motion import Motion
from data_tools.rig import AnnyRig

PHENOTYPE_KEYS = ("gender", "age", "muscle", "weight", "height", "proportions")


def check_phenotype(phenotype, name: str = "phenotype") -> dict:
    """A phenotype dict (name -> float) checked, or {} for None; a TypeError/ValueError
    names ``name``."""
    if phenotype is None:
        return {}
    if not isinstance(phenotype, dict):
        raise TypeError(f"{name} must be a dict of str -> float; got {type(phenotype).__name__}")
    for key, value in phenotype.items():
        if key not in PHENOTYPE_KEYS:
            raise ValueError(f"{name} key must be one of {PHENOTYPE_KEYS}; got {key!r}")
        if not 0.0 <= float(value) <= 1.0:
            raise ValueError(f"{name}[{key!r}] must lie in [0, 1]; got {value}")
    return {k: float(v) for k, v in phenotype.items()}


def _rest(model, phenotype: dict) -> dict:
    with torch.no_grad():
        out = model(phenotype_kwargs=check_phenotype(phenotype))
    return {k: out[k][0] for k in ("rest_vertices", "rest_bone_heads", "rest_bone_poses")}


def _faces(model) -> np.ndarray:
    faces = model.faces
    if faces.shape[-1] != 3:
        faces = model.get_triangular_faces()
    return faces.detach().cpu().numpy().astype(np.int64)


def rest_body(model, phenotype: dict | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Rest (A-pose) mesh of one Anny body.

    Parameters
    ----------
    model : anny.Anny
    phenotype : dict of str -> float, optional
        Keys from ``PHENOTYPE_KEYS``, values in [0, 1]; missing ones are 0.5.

    Returns
    -------
    rest_vertices : (n, 3) float32 array, metres, Anny frame
    faces : (m, 3) int64 array (triangles)
    """
    rest = _rest(model, phenotype)
    return rest["rest_vertices"].float().cpu().numpy(), _faces(model)


def rest_bone_heads(model, phenotype: dict | None = None) -> np.ndarray:
    """Rest bone heads (nb, 3) float32, metres, Anny frame (``model.bone_labels`` order)."""
    return _rest(model, phenotype)["rest_bone_heads"].float().cpu().numpy()


def body_rig(model, phenotype: dict | None = None) -> AnnyRig:
    """:class:`~data_tools.rig.AnnyRig` of one body (rest heads, orientations, floor)."""
    from data_tools.rig import anny_rig

    return anny_rig(model, check_phenotype(phenotype))


def _fk_heads(parents, heads, rotations, root):
    """Torch forward kinematics: heads (nb, 3), rotations (B, nb, 3, 3), root (B, 3)."""
    x = [None] * len(parents)
    x[0] = heads[0] + root
    for c in range(1, len(parents)):
        p = parents[c]
        x[c] = x[p] + rotations[:, p] @ (heads[c] - heads[p])
    return torch.stack(x, 1)  # (B, nb, 3)


def _check_motion(model, motion) -> None:
    if not isinstance(motion, Motion):
        raise TypeError(f"motion must be a data_tools.motion.Motion; got {type(motion).__name__}")
    n_bones = len(model.bone_labels)
    if motion.rotations.shape[1] != n_bones:
        raise ValueError(
            f"motion.rotations must have {n_bones} bones for this model; "
            f"got {motion.rotations.shape[1]}"
        )


def _root_scale(model, rest: dict, motion: Motion) -> float:
    """This body's leg length over the motion's (see AnnyRig.leg_length)."""
    heads, floor_z = rest["rest_bone_heads"], rest["rest_vertices"][:, 2].min()
    leg = []
    for side in ("L", "R"):
        hip = heads[model.bone_labels.index(f"upperleg01.{side}")]
        ankle = heads[model.bone_labels.index(f"foot.{side}")]
        leg.append(float(torch.linalg.norm(hip - ankle) + ankle[2] - floor_z))
    return (sum(leg) / 2) / motion.leg_length


def _posed_heads(model, phenotype: dict | None, motion: Motion):
    """The body's rest data, the motion's rotations (T, nb, 3, 3) and the posed bone heads
    (T, nb, 3), as tensors in the model's dtype and device (no autograd)."""
    _check_motion(model, motion)
    rest = _rest(model, phenotype)
    dtype, device = rest["rest_vertices"].dtype, rest["rest_vertices"].device
    R = torch.as_tensor(motion.rotations, dtype=dtype, device=device)
    root = torch.as_tensor(motion.root_translation, dtype=dtype, device=device)
    parents = [int(p) for p in model.bone_parents]
    with torch.no_grad():
        x = _fk_heads(parents, rest["rest_bone_heads"], R, _root_scale(model, rest, motion) * root)
    return rest, R, x


def posed_bone_heads(model, phenotype: dict | None, motion: Motion) -> np.ndarray:
    """Posed bone heads (T, nb, 3) float32, metres, Anny frame, without skinning
    (``model.bone_labels`` order; the same heads :func:`pose_body` uses)."""
    return _posed_heads(model, phenotype, motion)[2].float().cpu().numpy()


def pose_body(
    model,
    phenotype: dict | None,
    motion: Motion,
    batch: int = 32,
    return_heads: bool = False,
):
    """Vertices of one Anny body performing ``motion``.

    Parameters
    ----------
    model : anny.Anny
        Any Anny model with the default 104-bone rig (any topology); its device and
        dtype are used.
    phenotype : dict of str -> float or None
        Keys from ``PHENOTYPE_KEYS``, values in [0, 1]; missing ones are 0.5.
    motion : Motion
    batch : int
        Frames skinned per call (bounds memory to about ``batch * n * 3`` floats).
    return_heads : bool
        Also return the posed bone heads.

    Returns
    -------
    vertices : (T, n, 3) float32 array, metres, Anny frame (z up, facing -y, left +x)
    heads : (T, nb, 3) float32 array, only if ``return_heads``
    """
    _check_motion(model, motion)
    if not isinstance(batch, (int, np.integer)) or batch < 1:
        raise ValueError(f"batch must be a positive int; got {batch!r}")
    rest = _rest(model, phenotype)
    dtype, device = rest["rest_vertices"].dtype, rest["rest_vertices"].device
    heads = rest["rest_bone_heads"]
    parents = [int(p) for p in model.bone_parents]
    scale = _root_scale(model, rest, motion)
    n_bones = len(parents)

    T = motion.n_frames
    vertices = np.empty((T, rest["rest_vertices"].shape[0], 3), dtype=np.float32)
    all_heads = np.empty((T, n_bones, 3), dtype=np.float32) if return_heads else None
    with torch.no_grad():
        for start in range(0, T, batch):
            stop = min(start + batch, T)
            B = stop - start
            R = torch.as_tensor(motion.rotations[start:stop], dtype=dtype, device=device)
            root = torch.as_tensor(motion.root_translation[start:stop], dtype=dtype, device=device)
            x = _fk_heads(parents, heads, R, scale * root)  # (B, nb, 3)
            transforms = torch.zeros(B, n_bones, 4, 4, dtype=dtype, device=device)
            transforms[..., :3, :3] = R
            transforms[..., :3, 3] = x - (R @ heads[:, :, None])[..., 0]
            transforms[..., 3, 3] = 1.0
            v = model.get_skinned_vertices(
                rest["rest_vertices"][None].expand(B, -1, -1), transforms
            )  # (B, n, 3)
            vertices[start:stop] = v.float().cpu().numpy()
            if return_heads:
                all_heads[start:stop] = x.float().cpu().numpy()
    return (vertices, all_heads) if return_heads else vertices


def pose_bodies(model, phenotypes: list, motion: Motion, batch: int = 32) -> np.ndarray:
    """:func:`pose_body` for several phenotypes: (P, T, n, 3) float32."""
    if not isinstance(phenotypes, (list, tuple)) or not phenotypes:
        raise ValueError("phenotypes must be a non-empty list of phenotype dicts")
    return np.stack([pose_body(model, p, motion, batch=batch) for p in phenotypes])


def world_bone_poses(model, phenotype: dict | None, motion: Motion) -> torch.Tensor:
    """The posed bone poses ``[Delta_c R_c | x_c]`` (T, nb, 4, 4), model dtype, that Anny's
    ``model(poses, phenotype_kwargs=phenotype, pose_parameterization="world")`` consumes
    (an independent route to the same vertices as :func:`pose_body`)."""
    rest, R, x = _posed_heads(model, phenotype, motion)
    W = torch.zeros(motion.n_frames, R.shape[1], 4, 4, dtype=R.dtype, device=R.device)
    W[..., :3, :3] = R @ rest["rest_bone_poses"][:, :3, :3]
    W[..., :3, 3] = x
    W[..., 3, 3] = 1.0
    return W
