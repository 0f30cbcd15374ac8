"""Per-face local frames, rest Jacobians, and reading a Jacobian as stretch + rotation.

Jacobian convention used everywhere in smf_lite
-----------------------------------------------
For a rest mesh (V, F) and a deformed mesh X with the same faces, the Jacobian of face
f is the 3x3 matrix ``J[f]`` with ``J[f, i, j] = dX_i / dx_j``: the gradient of the
deformed coordinates with respect to the rest coordinates, in the ambient 3D frame.
For every rest edge e of face f, ``J[f] @ e`` is the matching deformed edge.

A triangle only spans a plane, so the derivative along the rest normal n_f is not
determined by the vertices. Like NJF and ``igl.grad`` we set it to zero:
``J[f] @ n_f = 0``. Consequently the Jacobian of the rest mesh itself is not the
identity but the projector onto the tangent plane, ``P_f = I - n_f n_f^T``. In the
face's own frame (t1, t2, n) this is ``diag(1, 1, 0)``, i.e. the identity on the
plane: that is what "the rest Jacobian is the identity in the face frame" means.

The 3x2 *restricted* view ``J[f] @ [t1 t2]`` drops the zero normal column: its two
columns are where the deformation sends the face's two tangent axes.
"""
from __future__ import annotations

import numpy as np
import torch

from .mesh import as_numpy_mesh, face_normals

__all__ = [
    "face_frames",
    "lift_jacobians",
    "moving_face_frames",
    "nearest_rotation",
    "rest_jacobians",
    "restrict_jacobians",
    "rotation_matrix",
    "stretch_and_rotation",
]


def face_frames(V, F) -> np.ndarray:
    """Orthonormal right-handed frame (t1, t2, n) of every face.

    t1 points along the first edge (v1 - v0), n is the unit normal (right-hand rule on
    v0, v1, v2) and t2 = n x t1.

    Parameters
    ----------
    V : (n,3) array or tensor
    F : (m,3) int array or tensor

    Returns
    -------
    frames : (m,3,3) float64 ndarray
        ``frames[f, :, 0] = t1``, ``frames[f, :, 1] = t2``, ``frames[f, :, 2] = n``
        (the axes are the columns, so ``frames[f]`` is a rotation matrix that maps
        face-local coordinates to world coordinates).
    """
    V, F = as_numpy_mesh(V, F)
    return moving_face_frames(torch.from_numpy(V), torch.from_numpy(F)).numpy()


def moving_face_frames(X: torch.Tensor, F: torch.Tensor) -> torch.Tensor:
    """:func:`face_frames` of a surface over time: (..., n, 3) tensor of vertices,
    (m, 3) int tensor of faces -> (..., m, 3, 3) tensor, columns (t1, t2, n) (the
    dtype and device of X, differentiable). For a mesh its caller has checked."""
    a, b, c = (X[..., F[:, i], :] for i in range(3))
    t1 = torch.nn.functional.normalize(b - a, dim=-1)
    n = torch.nn.functional.normalize(torch.linalg.cross(b - a, c - a, dim=-1), dim=-1)
    return torch.stack([t1, torch.linalg.cross(n, t1, dim=-1), n], -1)


def nearest_rotation(M: torch.Tensor, iterations: int = 4, tol: float = 1e-5) -> torch.Tensor:
    """The orthogonal matrix nearest to each of (..., 3, 3) matrices, ``U @ Vh`` of their
    SVD (the polar decomposition's orthogonal factor): for the sum of two frames less
    than 180 degrees apart, the rotation half-way between them.

    Newton's iteration ``X <- (X + X^-T) / 2``, with ``X^-T`` from the cofactors, doubles
    the correct digits each step from a matrix whose singular values lie near 1 (four
    steps reach float32 precision for two frames up to 90 degrees apart; from the second
    on it stops once every matrix is orthonormal to round-off) and costs a few elementwise
    products; the matrices it leaves more than ``tol`` from orthonormal are done by the
    SVD instead.
    """
    # on Y = X^T, whose rows (contiguous) are X's columns: Y <- (Y + Y^-T) / 2 is the same step
    Y = (M / (M.square().sum((-2, -1), keepdim=True) / 3.0).sqrt().clamp_min(1e-30)
         ).transpose(-1, -2).contiguous()
    eye = torch.eye(3, dtype=M.dtype, device=M.device)

    def off_orthonormal(Y):  # max |Y Y^T - I| = max |X^T X - I| per matrix
        return (torch.einsum("...ij,...kj->...ik", Y, Y) - eye).abs().amax((-2, -1))

    off = None
    for step in range(iterations):
        a, b, c = Y.unbind(-2)                                             # X's columns
        cof = torch.stack([torch.linalg.cross(b, c, dim=-1), torch.linalg.cross(c, a, dim=-1),
                           torch.linalg.cross(a, b, dim=-1)], -2)          # det * Y^-T
        det = (a * cof[..., 0, :]).sum(-1)[..., None, None]
        Y = 0.5 * (Y + cof / det)
        if step >= 1:  # from the second step on, stop once every matrix is orthonormal to
            # round-off (a further step would change nothing)
            off = off_orthonormal(Y)
            if bool((off <= 16 * torch.finfo(Y.dtype).eps).all()):
                break
    if off is None:
        off = off_orthonormal(Y)
    X = Y.transpose(-1, -2)
    bad = ~(off <= tol)
    if bool(bad.any()):
        U, _, Vh = torch.linalg.svd(M[bad])
        X = X.clone()
        X[bad] = U @ Vh
    return X


def rest_jacobians(V, F) -> np.ndarray:
    """Jacobians of the rest mesh with respect to itself: tangent-plane projectors.

    Parameters
    ----------
    V : (n,3) array
    F : (m,3) int array

    Returns
    -------
    J0 : (m,3,3) float64 ndarray
        ``J0[f] = I - n_f n_f^T`` (equal to ``PoissonSolver(V, F).jacobians(V)``).
    """
    n = face_normals(*as_numpy_mesh(V, F))
    return np.eye(3)[None] - n[:, :, None] * n[:, None, :]


def _frames_like(frames, J: torch.Tensor) -> torch.Tensor:
    return torch.as_tensor(frames).to(dtype=J.dtype, device=J.device)


def restrict_jacobians(J, frames) -> torch.Tensor:
    """3x3 Jacobians -> the 3x2 view ``J @ [t1 t2]`` in each face's tangent frame.

    Parameters
    ----------
    J : (..., m, 3, 3) tensor or array
        Jacobians in the module's convention.
    frames : (m,3,3) array or tensor
        From :func:`face_frames` of the rest mesh.

    Returns
    -------
    J32 : (..., m, 3, 2) tensor, dtype/device of J (float64 if J was numpy)
    """
    J = torch.as_tensor(J)
    if J.shape[-2:] != (3, 3):
        raise ValueError(f"`J` should have shape (..., m, 3, 3), got {tuple(J.shape)}")
    R = _frames_like(frames, J)
    if R.shape != (J.shape[-3], 3, 3):
        raise ValueError(f"`frames` should have shape ({J.shape[-3]}, 3, 3), got {tuple(R.shape)}")
    return J @ R[..., :2]


def lift_jacobians(J32, frames) -> torch.Tensor:
    """Inverse of :func:`restrict_jacobians`: ``J = J32 @ [t1 t2]^T`` (zero on the normal).

    Parameters
    ----------
    J32 : (..., m, 3, 2) tensor or array
    frames : (m,3,3) array or tensor

    Returns
    -------
    J : (..., m, 3, 3) tensor, dtype/device of J32
    """
    J32 = torch.as_tensor(J32)
    if J32.shape[-2:] != (3, 2):
        raise ValueError(f"`J32` should have shape (..., m, 3, 2), got {tuple(J32.shape)}")
    R = _frames_like(frames, J32)
    if R.shape != (J32.shape[-3], 3, 3):
        raise ValueError(
            f"`frames` should have shape ({J32.shape[-3]}, 3, 3), got {tuple(R.shape)}"
        )
    return J32 @ R[..., :2].transpose(-1, -2)


def stretch_and_rotation(J, frames) -> tuple[torch.Tensor, torch.Tensor]:
    """Split each Jacobian into its in-plane stretches and its rotation angle.

    With the thin SVD of the restricted view, ``J @ [t1 t2] = U S W^T`` (U: 3x2), the
    singular values S are the stretch factors of the face along its principal directions
    (1 = no stretch). The closest rotation (polar decomposition) sends the rest frame
    (t1, t2, n) to (u1, u2, u1 x u2) with ``[u1 u2] = U W^T``; its angle is reported.

    Parameters
    ----------
    J : (..., m, 3, 3) tensor or array
    frames : (m,3,3) array or tensor
        Rest frames from :func:`face_frames`.

    Returns
    -------
    stretch : (..., m, 2) tensor
        Singular values, largest first (dimensionless).
    angle : (..., m) tensor
        Rotation angle in degrees, in [0, 180].
    """
    A = restrict_jacobians(J, frames)  # (..., m, 3, 2)
    U, S, Wh = torch.linalg.svd(A, full_matrices=False)  # U (...,m,3,2), S (...,m,2)
    Q = U @ Wh  # (..., m, 3, 2) orthonormal columns
    q3 = torch.linalg.cross(Q[..., 0], Q[..., 1], dim=-1)  # (..., m, 3)
    Rnew = torch.stack([Q[..., 0], Q[..., 1], q3], dim=-1)  # (..., m, 3, 3)
    R0 = _frames_like(frames, A)
    Rot = Rnew @ R0.transpose(-1, -2)  # world rotation, (..., m, 3, 3)
    cos = ((Rot.diagonal(dim1=-2, dim2=-1).sum(-1) - 1.0) / 2.0).clamp(-1.0, 1.0)
    return S, torch.rad2deg(torch.arccos(cos))


def rotation_matrix(axis, degrees) -> torch.Tensor:
    """Rotation matrices about one axis (Rodrigues' formula), batched over angles.

    Parameters
    ----------
    axis : (3,) array or tensor
        Rotation axis (normalised here).
    degrees : float or (...,) array or tensor
        Angles, right-handed about ``axis``.

    Returns
    -------
    R : (..., 3, 3) tensor, float64 unless ``degrees`` is a floating tensor
    """
    t = degrees if isinstance(degrees, torch.Tensor) else torch.as_tensor(
        np.asarray(degrees, dtype=np.float64))
    a = torch.as_tensor(np.asarray(axis, dtype=np.float64) if not isinstance(axis, torch.Tensor)
                        else axis).to(dtype=t.dtype, device=t.device)
    if a.shape != (3,) or float(a.norm()) == 0.0:
        raise ValueError(f"`axis` should be a nonzero 3-vector, got {tuple(a.shape)} {a}")
    a = a / a.norm()
    K = torch.zeros(3, 3, dtype=t.dtype, device=t.device)  # cross-product matrix [a]_x
    K[0, 1], K[0, 2], K[1, 0], K[1, 2], K[2, 0], K[2, 1] = -a[2], a[1], a[2], -a[0], -a[1], a[0]
    rad = torch.deg2rad(t)[..., None, None]
    eye = torch.eye(3, dtype=t.dtype, device=t.device)
    return eye + torch.sin(rad) * K + (1 - torch.cos(rad)) * (K @ K)
