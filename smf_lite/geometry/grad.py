"""The gradient operator G, the face-area mass M, and the Laplacian L = G^T M G.

A function that takes a value at every vertex and is linear inside each triangle has a
constant gradient on each face. Stacking these gradients gives the sparse operator

    G : (3m, n),    (G u)[3 f + d] = d/dx_d of u on face f      (d = 0, 1, 2 for x, y, z)

Rows are **face-major** (the three components of face f are rows 3f, 3f+1, 3f+2), so
``(G @ X).reshape(m, 3, 3)[f, j, i] = dX_i/dx_j``. libigl's ``igl.grad`` returns the
same matrix with rows ordered coordinate-major (row ``d*m + f``); the tests check the
two agree after that permutation.

The gradient of each hat function lies in its face's plane, so G X never has a
component along the rest normal. With the face-area mass ``M = diag(area_f, 3 times)``
the Dirichlet energy of u is ``u^T L u`` with ``L = G^T M G``, the (positive
semi-definite) cotangent Laplacian, equal to ``-igl.cotmatrix(V, F)``.
"""
from __future__ import annotations

import numpy as np
import scipy.sparse as sp

from .mesh import as_numpy_mesh, face_areas

__all__ = ["gradient_operator", "laplacian", "mass_matrix"]


def gradient_operator(V, F) -> sp.csr_matrix:
    """Sparse gradient operator G of piecewise-linear functions on a triangle mesh.

    For face f with corners (v0, v1, v2), unit normal nf and area Af, the gradient of
    the hat function of corner k is ``nf x e_k / (2 Af)``, where e_k is the edge opposite
    corner k, oriented counter-clockwise around nf (e_0 = v2 - v1, e_1 = v0 - v2,
    e_2 = v1 - v0).

    Parameters
    ----------
    V : (n,3) array or tensor
        Rest vertex positions.
    F : (m,3) int array or tensor
        Triangles.

    Returns
    -------
    G : (3m, n) scipy.sparse.csr_matrix, float64
        Face-major rows: ``(G @ u)[3*f + d]`` is the d-th component of the gradient of
        u on face f. Units: 1 / (units of V).
    """
    V, F = as_numpy_mesh(V, F)
    m, n = F.shape[0], V.shape[0]
    v0, v1, v2 = V[F[:, 0]], V[F[:, 1]], V[F[:, 2]]  # (m,3) each
    cross = np.cross(v1 - v0, v2 - v0)  # (m,3), = 2 A n
    dbl_area_sq = np.einsum("fi,fi->f", cross, cross)  # (m,), = (2A)^2
    # n x e / (2A) = cross x e / (2A)^2
    edges = np.stack([v2 - v1, v0 - v2, v1 - v0], axis=1)  # (m,3 corners,3 xyz)
    grads = np.cross(cross[:, None, :], edges) / dbl_area_sq[:, None, None]  # (m,3,3)
    # grads[f, k, d] = d-th component of the gradient of corner k's hat function.
    rows = (3 * np.arange(m)[:, None, None] + np.arange(3)[None, None, :]).repeat(3, axis=1)
    cols = np.broadcast_to(F[:, :, None], (m, 3, 3))
    G = sp.coo_matrix((grads.ravel(), (rows.ravel(), cols.ravel())), shape=(3 * m, n))
    return G.tocsr()


def mass_matrix(V, F) -> sp.dia_matrix:
    """Face-area mass M matching the row layout of :func:`gradient_operator`.

    Parameters
    ----------
    V : (n,3) array
    F : (m,3) int array

    Returns
    -------
    M : (3m, 3m) scipy.sparse diagonal matrix
        ``M[3f+d, 3f+d] = area of face f`` (units of V squared).
    """
    V, F = as_numpy_mesh(V, F)
    return sp.diags(np.repeat(face_areas(V, F), 3))


def laplacian(V, F, G: sp.spmatrix | None = None) -> sp.csr_matrix:
    """Cotangent Laplacian ``L = G^T M G`` (symmetric, positive semi-definite).

    Parameters
    ----------
    V : (n,3) array
    F : (m,3) int array
    G : (3m, n) sparse matrix, optional
        A precomputed :func:`gradient_operator` of the same mesh.

    Returns
    -------
    L : (n, n) scipy.sparse.csr_matrix, float64
        Dimensionless (the cotangent weights). Its null space holds the functions that
        are constant on each connected component.
    """
    V, F = as_numpy_mesh(V, F)
    if G is None:
        G = gradient_operator(V, F)
    L = (G.T @ mass_matrix(V, F) @ G).tocsr()
    return ((L + L.T) * 0.5).tocsr()  # exact symmetry, removes round-off asymmetry
