"""Per-face geometric features C of a rest mesh (paper Sec. 3.3): centroid, normal, WKS.

The per-frame deformation network reads, for every face, a feature vector that tells it
*where* on the character the face is. Following the paper we use the face centroid, the
face normal and the Wave Kernel Signature (WKS, Aubry, Schlickewei and Cremers 2011).

Wave Kernel Signature
---------------------
Take the k smallest eigenpairs of the cotangent Laplacian with the lumped (barycentric)
vertex mass, ``L phi_i = lambda_i M phi_i`` with ``phi_i^T M phi_i = 1``, dropping the
zero eigenvalues (one per connected component). Each eigenvalue has a log-energy
``log lambda_i``. For E log-energies ``e_1 .. e_E`` spaced evenly between
``log lambda_min`` and ``log lambda_max`` minus 2 % of that range (as in Aubry's code,
which keeps the top band inside the spectrum), with band width
``sigma = wks_variance * (e_E - e_1) / E``,

    WKS(x, e) = sum_i phi_i(x)^2 exp(-(e - log lambda_i)^2 / (2 sigma^2))
                / sum_i exp(-(e - log lambda_i)^2 / (2 sigma^2)).

Small e picks the low, smooth eigenfunctions (coarse position on the body), large e the
oscillating ones (local detail). We compute it on a copy of the mesh scaled to unit
total area, so the WKS does not change when the mesh is scaled (log-energies shift with
scale, and the energies are placed relative to the spectrum). Vertex values are
averaged over each face's three corners.
"""
from __future__ import annotations

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from .grad import laplacian
from .mesh import face_areas, face_centroids, face_normals, validate_mesh, vertex_areas

__all__ = ["face_features", "face_features_checked", "laplacian_eigenpairs",
           "wave_kernel_signature"]


def _vertex_mass(V, F) -> sp.dia_matrix:
    """Lumped barycentric mass: a third of the area of each incident face per vertex."""
    return sp.diags(vertex_areas(V, F))


def laplacian_eigenpairs(V, F, k: int = 64) -> tuple[np.ndarray, np.ndarray]:
    """The k smallest eigenpairs of ``L phi = lambda M phi`` (shift-invert Lanczos).

    Parameters
    ----------
    V : (n,3) array
    F : (m,3) int array
    k : int
        Number of eigenpairs, including the zero ones (one per component); clipped to
        n - 1.

    Returns
    -------
    evals : (k,) ndarray, ascending, >= 0 (units 1 / (units of V)^2)
    evecs : (n, k) ndarray, M-orthonormal columns
    """
    V, F = validate_mesh(V, F, allow_nonmanifold=True)
    return _laplacian_eigenpairs(V, F, k)


def _laplacian_eigenpairs(V: np.ndarray, F: np.ndarray, k: int):
    """:func:`laplacian_eigenpairs` of a mesh already validated (float64 V, int64 F)."""
    n = V.shape[0]
    k = int(min(k, n - 1))
    if k < 1:
        raise ValueError(f"`k` should be at least 1 (and the mesh needs > 1 vertex), got {k}")
    L = laplacian(V, F).tocsc()
    M = _vertex_mass(V, F).tocsc()
    # Shift slightly below zero: L - sigma M is then positive definite, factorisable.
    sigma = -1e-8 * float(L.diagonal().mean() / M.diagonal().mean())
    if n <= 200:  # tiny meshes: dense is faster and more robust
        from scipy.linalg import eigh

        evals, evecs = eigh(L.toarray(), M.toarray())
        evals, evecs = evals[:k], evecs[:, :k]
    else:
        rng = np.random.default_rng(0)  # fixed start vector: deterministic features
        evals, evecs = spla.eigsh(L, k=k, M=M, sigma=sigma, which="LM", v0=rng.random(n))
    order = np.argsort(evals)
    return np.clip(evals[order], 0.0, None), evecs[:, order]


def wave_kernel_signature(
    V, F, n_wks: int = 16, n_eigen: int = 64, wks_variance: float = 6.0
) -> np.ndarray:
    """Wave Kernel Signature of every vertex (scale-invariant; see the module docstring).

    Parameters
    ----------
    V : (n,3) array or tensor
    F : (m,3) int array or tensor
    n_wks : int
        E, the number of log-energies.
    n_eigen : int
        k, the number of Laplacian eigenpairs computed (zero ones are dropped).
    wks_variance : float
        Band width factor: sigma = wks_variance * (e_E - e_1) / E.

    Returns
    -------
    wks : (n, n_wks) float64 ndarray
        Dimensionless (computed on the unit-area copy); columns ordered by energy.
    """
    V, F = validate_mesh(V, F, allow_nonmanifold=True)
    return _wave_kernel_signature(V, F, n_wks, n_eigen, wks_variance)


def _wave_kernel_signature(V, F, n_wks: int, n_eigen: int, wks_variance: float) -> np.ndarray:
    """:func:`wave_kernel_signature` of a mesh already validated."""
    if n_wks < 1:
        raise ValueError(f"`n_wks` should be >= 1, got {n_wks}")
    if wks_variance <= 0:
        raise ValueError(f"`wks_variance` should be > 0, got {wks_variance}")
    V = (V - V.mean(axis=0)) / np.sqrt(face_areas(V, F).sum())  # unit total area
    evals, evecs = _laplacian_eigenpairs(V, F, n_eigen)
    keep = evals > 1e-6 * evals.max()  # drop the per-component constants
    if keep.sum() < 2:
        raise ValueError(
            f"`n_eigen`={n_eigen} leaves {int(keep.sum())} nonzero eigenvalues; "
            "the WKS needs at least 2 (raise n_eigen)"
        )
    log_l = np.log(evals[keep])  # (k',)
    phi2 = evecs[:, keep] ** 2  # (n, k')
    span = log_l[-1] - log_l[0]
    e = np.linspace(log_l[0], log_l[-1] - 0.02 * span, n_wks)  # (E,)
    sigma = max(wks_variance * (e[-1] - e[0]) / n_wks, 1e-6)
    w = np.exp(-((e[:, None] - log_l[None, :]) ** 2) / (2 * sigma**2))  # (E, k')
    return phi2 @ w.T / w.sum(axis=1)[None, :]  # (n, E)


def face_features(V, F, n_wks: int = 16, n_eigen: int = 64, wks_variance: float = 6.0):
    """Per-face features C = [centroid, normal, WKS] of a rest mesh.

    Parameters
    ----------
    V : (n,3) array or tensor
        Rest vertices.
    F : (m,3) int array or tensor
    n_wks : int, default 16
        E, number of WKS log-energies (``n_wks=0`` gives centroid + normal only).
    n_eigen : int, default 64
        k, Laplacian eigenpairs computed (the zero ones, one per component, are dropped).
    wks_variance : float, default 6.0
        Band width: sigma = wks_variance * (e_E - e_1) / E (see the module docstring).

    Returns
    -------
    C : (m, 6 + n_wks) float32 ndarray
        Columns 0:3 the face centroid, centred on the mesh's bounding-box centre and
        divided by the bounding-box diagonal (so the features are translation- and
        scale-invariant; values in about [-0.5, 0.5]); columns 3:6 the unit face normal;
        columns 6: the WKS averaged over the face's three corners.
    """
    V, F = validate_mesh(V, F, allow_nonmanifold=True)
    return face_features_checked(V, F, n_wks, n_eigen, wks_variance)


def face_features_checked(V, F, n_wks: int = 16, n_eigen: int = 64, wks_variance: float = 6.0):
    """:func:`face_features` of a mesh already validated (the mesh context's path)."""
    lo, hi = V.min(axis=0), V.max(axis=0)
    centre, diag = 0.5 * (lo + hi), float(np.linalg.norm(hi - lo))
    cols = [(face_centroids(V, F) - centre) / diag, face_normals(V, F)]
    if n_wks > 0:
        wks = _wave_kernel_signature(V, F, n_wks, n_eigen, wks_variance)  # (n, E)
        cols.append(wks[F].mean(axis=1))  # (m, E)
    elif n_wks < 0:
        raise ValueError(f"`n_wks` should be >= 0, got {n_wks}")
    return np.concatenate(cols, axis=1).astype(np.float32)
