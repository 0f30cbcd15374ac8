"""The Anny rig as plain numpy arrays, and the pose convention every motion here uses.

Pose convention (used by :mod:`data_tools.motions`, :mod:`data_tools.retarget`,
:mod:`data_tools.procedural` and :mod:`data_tools.posing`)
---------------------------------------------------------------------------------------
A pose of the 104-bone Anny rig is

- ``rotations`` : (T, nb, 3, 3) -- for every bone c its *world* rotation relative to its
  rest orientation, Delta_c. Delta = I for every bone is the rest pose (Anny's A-pose).
- ``root_translation`` : (T, 3) metres -- displacement of the root bone's head (the
  pelvis) from its rest position.

Positions follow by forward kinematics on the rest bone heads h (nb, 3)::

    x_root = h_root + root_translation
    x_c    = x_p + Delta_p (h_c - h_p)          # p = parent of c

so every bone is moved rigidly and parent-child head distances never change. The posed
bone pose Anny's ``forward(..., pose_parameterization="world")`` consumes is
``W_c = [Delta_c R_c | x_c]`` with ``R_c`` the rest orientation.

Frame: Anny's own. Metres, z up, the body faces -y, its left side (bones ``*.L``) on +x,
the rest root head at the pelvis (about 5 cm above the origin), the rest soles at about
z = -0.82 m for the default phenotype.

Local rotations ("world-aligned axes relative to the parent", as in Anny's ``local-ref``
parameterization for a rig whose reference orientations are its rest orientations) are
``D_c = Delta_p^T Delta_c``; :func:`world_from_local` / :func:`local_from_world` convert.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

LEG_BONES = ("upperleg01", "lowerleg01", "foot")


@dataclass(frozen=True)
class AnnyRig:
    """Rest state of one Anny body, as numpy arrays (float64).

    Attributes
    ----------
    labels : tuple of str, length nb
        Bone labels, Anny's order (index 0 is ``root``).
    parents : (nb,) int array
        Parent index of each bone; -1 for the root. Parents precede children.
    heads : (nb, 3) array
        Rest bone heads, metres, Anny frame (z up, facing -y, left on +x).
    orientations : (nb, 3, 3) array
        Rest bone orientations R_c (columns: the bone's axes in world coordinates).
    floor_z : float
        z of the lowest rest vertex (the soles), metres.
    """

    labels: tuple
    parents: np.ndarray
    heads: np.ndarray
    orientations: np.ndarray
    floor_z: float

    @property
    def n_bones(self) -> int:
        return len(self.labels)

    def index(self, label: str) -> int:
        """Index of bone ``label``; raises ValueError naming the known labels otherwise."""
        try:
            return self.labels.index(label)
        except ValueError:
            raise ValueError(
                f"bone label {label!r} is not in the Anny rig; expected one of "
                f"{', '.join(self.labels[:8])}, ... ({self.n_bones} bones)"
            ) from None

    @property
    def leg_length(self) -> float:
        """Hip height of this body standing with straight vertical legs, metres.

        Mean over both sides of |hip - ankle| + (ankle height above the floor). Root motion
        scales with it (a shorter body takes shorter steps and its pelvis moves lower).
        """
        lengths = []
        for side in ("L", "R"):
            hip, ankle = (self.heads[self.index(f"{b}.{side}")] for b in ("upperleg01", "foot"))
            lengths.append(np.linalg.norm(hip - ankle) + (ankle[2] - self.floor_z))
        return float(np.mean(lengths))


def anny_rig(model, phenotype: dict | None = None) -> AnnyRig:
    """Rest rig of an Anny body.

    Parameters
    ----------
    model : anny.Anny
        The Anny model (``anny.Anny()``).
    phenotype : dict of str -> float, optional
        Phenotype kwargs (gender, age, muscle, weight, height, proportions in [0, 1]);
        missing ones take Anny's default 0.5.

    Returns
    -------
    AnnyRig
    """
    import torch

    with torch.no_grad():
        out = model(phenotype_kwargs=dict(phenotype or {}))
    parents = np.asarray([int(p) for p in model.bone_parents], dtype=np.int64)
    parents[0] = -1
    return AnnyRig(
        labels=tuple(model.bone_labels),
        parents=parents,
        heads=out["rest_bone_heads"][0].double().cpu().numpy(),
        orientations=out["rest_bone_poses"][0, :, :3, :3].double().cpu().numpy(),
        floor_z=float(out["rest_vertices"][0, :, 2].min()),
    )


def world_from_local(parents: np.ndarray, local: np.ndarray) -> np.ndarray:
    """World rotations Delta from local ones D (Delta_c = Delta_p D_c, Delta_root = D_root).

    Parameters
    ----------
    parents : (nb,) int array, parents before children, root -1
    local : (T, nb, 3, 3) array

    Returns
    -------
    (T, nb, 3, 3) array
    """
    world = np.empty_like(local)
    world[:, 0] = local[:, 0]
    for c in range(1, len(parents)):
        world[:, c] = world[:, parents[c]] @ local[:, c]
    return world


def local_from_world(parents: np.ndarray, world: np.ndarray) -> np.ndarray:
    """Inverse of :func:`world_from_local`: D_c = Delta_p^T Delta_c. Shapes (T, nb, 3, 3)."""
    local = world.copy()
    p = parents[1:]
    local[:, 1:] = np.swapaxes(world[:, p], -1, -2) @ world[:, 1:]
    return local


def posed_heads(rig: AnnyRig, rotations: np.ndarray, root_translation: np.ndarray) -> np.ndarray:
    """Posed bone heads by forward kinematics (the convention in the module docstring).

    Parameters
    ----------
    rig : AnnyRig
    rotations : (T, nb, 3, 3) array, world rotations Delta
    root_translation : (T, 3) array, metres

    Returns
    -------
    (T, nb, 3) array, metres, Anny frame
    """
    T = rotations.shape[0]
    x = np.empty((T, rig.n_bones, 3))
    x[:, 0] = rig.heads[0] + root_translation
    for c in range(1, rig.n_bones):
        p = rig.parents[c]
        x[:, c] = x[:, p] + rotations[:, p] @ (rig.heads[c] - rig.heads[p])
    return x


def rotvec_to_matrix(rotvec: np.ndarray) -> np.ndarray:
    """Rotation vectors (..., 3) (axis times angle, radians) to matrices (..., 3, 3)."""
    from scipy.spatial.transform import Rotation

    rotvec = np.asarray(rotvec, dtype=np.float64)
    return Rotation.from_rotvec(rotvec.reshape(-1, 3)).as_matrix().reshape(rotvec.shape + (3,))


def matrix_to_rotvec(matrix: np.ndarray) -> np.ndarray:
    """Rotation matrices (..., 3, 3) to rotation vectors (..., 3)."""
    from scipy.spatial.transform import Rotation

    matrix = np.asarray(matrix, dtype=np.float64)
    return Rotation.from_matrix(matrix.reshape(-1, 3, 3)).as_rotvec().reshape(matrix.shape[:-1])
