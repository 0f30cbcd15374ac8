"""Coarse Jacobians on a fine mesh: predict on a few thousand faces, solve on many more.

A network predicts one Jacobian per face of a coarse (learning) mesh; a fine mesh whose
every face f has a coarse parent face ``parent[f]`` (a subdivision, or the full-resolution
mesh the learning mesh was made from) can borrow them. Each coarse J (3x3, zero along the
coarse rest normal n0) is first extended to 3D by sending n0 to the deformed unit normal
scaled by the square root of the face's area stretch, then every fine face gets its
parent's extended J restricted to its own tangent plane (``J_ext @ P_f``, P_f the fine
face's projector), and the fine Poisson system is solved. Each connected component of the
fine mesh is finally placed so that its faces' centroids sit, area-weighted, where the
coarse parent faces moved by J_ext put them (first order about the parent centroid).

How it is computed (the same result, to rounding, as the formula above; the test in
``tests/test_coarse.py`` writes the formula out): everything after J_ext is linear in
J_ext, so :meth:`FineMesh.prepare` folds it into sparse operators and no per-fine-face
(T, mf, 3, 3) tensor is ever built. The Poisson right-hand side ``G^T M J_fine`` is
``H @ Z`` with Z the coarse J_ext as a (3m, 3T) matrix, ``H = (G^T M) S`` (nf, 3m) and S
summing each fine face's gradient columns into its parent's (the projector ``P_f`` drops
out: G's rows are already tangent to face f). The placement is three more sparse maps to
the (C, 3T) per-component shifts. Frames are processed :data:`CHUNK_FRAMES` at a time,
with the solver's float32 factor for float32 Jacobians. With autograd on (J requiring
grad), the straightforward differentiable formula is used instead.
"""
from __future__ import annotations

import dataclasses

import numpy as np
import scipy.sparse as sp
import torch

from .frames import face_frames
from .mesh import face_areas, validate_mesh
from .poisson import PoissonSolver

__all__ = ["CHUNK_FRAMES", "FineMesh", "fine_solve"]

CHUNK_FRAMES = 32
"""Frames per block in :func:`fine_solve` (bounds memory; the result does not depend on it)."""


@dataclasses.dataclass
class FineMesh:
    """A fine mesh prepared to receive a coarse mesh's Jacobians (`fine_solve`).

    Attributes
    ----------
    solver : PoissonSolver of the fine mesh
    projectors : (mf, 3, 3) float32 tensor, each fine face's tangent projector (its rest
        Jacobian)
    parent : (mf,) int64 tensor, the coarse face of every fine face
    lever : (mf, 3) float32 tensor, fine face centroid minus its parent's centroid (rest)
    area : (mf,) float32 tensor, fine face areas
    faces : (mf, 3) int64 tensor
    coarse_faces : (m, 3) int64 tensor
    coarse_frames : (m, 3, 3) float32 tensor, the coarse faces' (t1, t2, n0) columns
    rhs : (nf, 3m) scipy csr float64, the Poisson right-hand side from coarse J_ext
        (module docstring)
    place_coarse, place_jacobian, place_fine : scipy csr float64 of shapes (C, n),
        (C, 3m), (C, nf): area-weighted sums, per fine component, of the parents' moved
        centroids, of J_ext @ lever and of the solved fine centroids
    place_weight : (C,) float64 array, each fine component's area
    """

    solver: PoissonSolver
    projectors: torch.Tensor
    parent: torch.Tensor
    lever: torch.Tensor
    area: torch.Tensor
    faces: torch.Tensor
    coarse_faces: torch.Tensor
    coarse_frames: torch.Tensor
    rhs: sp.csr_matrix = None
    place_coarse: sp.csr_matrix = None
    place_jacobian: sp.csr_matrix = None
    place_fine: sp.csr_matrix = None
    place_weight: np.ndarray = None

    def __post_init__(self):
        self._cast: dict = {}

    def operators(self, dtype) -> tuple:
        """(rhs, place_coarse, place_jacobian, place_fine, 1/place_weight) in dtype, cached."""
        key = np.dtype(dtype).name
        if key not in self._cast:
            self._cast[key] = tuple(a.astype(dtype) for a in (
                self.rhs, self.place_coarse, self.place_jacobian, self.place_fine,
                1.0 / self.place_weight))
        return self._cast[key]

    @classmethod
    def prepare(cls, fine_vertices, fine_faces, face_parent, coarse_vertices,
                coarse_faces) -> FineMesh:
        """Factorise the fine mesh and relate it to the coarse one.

        Parameters
        ----------
        fine_vertices : (nf, 3) array; fine_faces : (mf, 3) int array
        face_parent : (mf,) int array, the coarse face of every fine face
        coarse_vertices : (n, 3) array; coarse_faces : (m, 3) int array
        """
        Vf, Ff = validate_mesh(fine_vertices, fine_faces, allow_nonmanifold=True)
        Vc = np.asarray(coarse_vertices, dtype=np.float64)
        Fc = np.asarray(coarse_faces, dtype=np.int64)
        parent = np.asarray(face_parent, dtype=np.int64)
        if parent.shape != (Ff.shape[0],):
            raise ValueError(f"face_parent should have shape ({Ff.shape[0]},), got {parent.shape}")
        if parent.min() < 0 or parent.max() >= len(Fc):
            raise ValueError(f"face_parent values must index the {len(Fc)} coarse faces, "
                             f"got range [{parent.min()}, {parent.max()}]")
        solver = PoissonSolver(Vf, Ff)
        mf, m, nf, nc = Ff.shape[0], Fc.shape[0], Vf.shape[0], Vc.shape[0]
        fine_c = Vf[Ff].mean(1)
        coarse_c = Vc[Fc].mean(1)
        lever = fine_c - coarse_c[parent]                                     # (mf, 3)
        area = face_areas(Vf, Ff)                                             # (mf,)
        parent_columns = (3 * parent[:, None] + np.arange(3)).ravel()        # (3 mf,)
        # S: fine gradient column (f, j) -> coarse column (parent[f], j)
        S = sp.csr_matrix((np.ones(3 * mf), (np.arange(3 * mf), parent_columns)),
                          shape=(3 * mf, 3 * m))
        rhs = (solver.GtM @ S).tocsr()                                       # (nf, 3m)
        C = solver.n_components
        label = solver.component_labels[Ff[:, 0]]                             # (mf,)
        rows3 = np.repeat(label, 3)
        third = np.repeat(area / 3.0, 3)

        def op(cols, vals, width):
            return sp.csr_matrix((vals, (rows3, cols)), shape=(C, width))

        place_coarse = op(Fc[parent].ravel(), third, nc)
        place_jacobian = op(parent_columns, (area[:, None] * lever).ravel(), 3 * m)
        place_fine = op(Ff.ravel(), third, nf)
        return cls(
            solver=solver,
            projectors=solver.jacobians(torch.as_tensor(Vf)).to(torch.float32),
            parent=torch.as_tensor(parent),
            lever=torch.as_tensor(lever, dtype=torch.float32),
            area=torch.as_tensor(area, dtype=torch.float32),
            faces=torch.as_tensor(Ff, dtype=torch.int64),
            coarse_faces=torch.as_tensor(Fc, dtype=torch.int64),
            coarse_frames=torch.as_tensor(face_frames(Vc, Fc), dtype=torch.float32),
            rhs=rhs, place_coarse=place_coarse, place_jacobian=place_jacobian,
            place_fine=place_fine,
            place_weight=np.bincount(label, weights=area, minlength=C),
        )


def extend_jacobians(fine: FineMesh, J: torch.Tensor) -> torch.Tensor:
    """(T, m, 3, 3) coarse Jacobians -> J_ext, the rest normal n0 sent to the deformed unit
    normal times the square root of the area stretch (module docstring)."""
    frames = fine.coarse_frames.to(J)
    t1, t2, n0 = (frames[..., i] for i in range(3))                            # (m, 3) each
    a1, a2 = J @ t1[..., None], J @ t2[..., None]                              # (T, m, 3, 1)
    nd = torch.linalg.cross(a1[..., 0], a2[..., 0])                            # (T, m, 3)
    s = nd.norm(dim=-1, keepdim=True).clamp_min(1e-12)
    nd = nd / s * s.sqrt()                                                     # length ~ stretch
    return J + nd[..., :, None] * n0[None, :, None, :]                         # (T, m, 3, 3)


def fine_solve(fine: FineMesh, J: torch.Tensor, X_coarse: torch.Tensor,
               chunk: int = CHUNK_FRAMES) -> torch.Tensor:
    """(T, m, 3, 3) coarse Jacobians and the (T, n, 3) coarse solution placed -> (T, nf, 3)
    fine vertices (module docstring), on J's device and in J's dtype (float32 or float64).

    ``chunk`` frames are solved at a time (memory; the result does not depend on it).
    Differentiable in J and X_coarse when they require grad (then in one block).
    """
    if J.ndim != 4 or tuple(J.shape[1:]) != (fine.coarse_faces.shape[0], 3, 3):
        raise ValueError(f"J should have shape (T, {fine.coarse_faces.shape[0]}, 3, 3), "
                         f"got {tuple(J.shape)}")
    if torch.is_grad_enabled() and (J.requires_grad or X_coarse.requires_grad):
        return _fine_solve_autograd(fine, J, X_coarse)
    T, m = J.shape[0], J.shape[1]
    nf = fine.solver.n_vertices
    dtype = np.float32 if J.dtype == torch.float32 else np.float64
    rhs, place_coarse, place_jacobian, place_fine, inv_weight = fine.operators(dtype)
    labels = fine.solver.component_labels
    out = torch.empty(T, nf, 3, dtype=J.dtype)
    for s in range(0, T, chunk):
        B = min(chunk, T - s)
        J_ext = extend_jacobians(fine, J[s:s + B].detach())
        # Z[(c, k), (t, i)] = J_ext[t, c, i, k];  Xc[u, (t, i)] = X_coarse[t, u, i]
        Z = J_ext.permute(1, 3, 0, 2).reshape(3 * m, 3 * B).cpu().numpy().astype(dtype,
                                                                                copy=False)
        Xc = X_coarse[s:s + B].detach().permute(1, 0, 2).reshape(-1, 3 * B).cpu().numpy()
        x = fine.solver.solve_columns(np.asarray(rhs @ Z, dtype=dtype))      # (nf, 3B)
        shift = (place_coarse @ Xc.astype(dtype, copy=False) + place_jacobian @ Z
                 - place_fine @ x) * inv_weight[:, None]                       # (C, 3B)
        x += shift[labels]
        out[s:s + B] = torch.from_numpy(x).view(nf, B, 3).permute(1, 0, 2)
    return out.to(J.device)


def _fine_solve_autograd(fine: FineMesh, J: torch.Tensor, X_coarse: torch.Tensor):
    """The module docstring's formula, step by step, in torch (differentiable; builds
    (T, mf, 3, 3) tensors, so it is only used when gradients are needed)."""
    J_ext = extend_jacobians(fine, J)                                          # (T, m, 3, 3)
    parent = fine.parent.to(J.device)
    X = fine.solver.solve(J_ext[:, parent] @ fine.projectors.to(J))            # (T, nf, 3)
    # place every fine component where the coarse parents, moved by J_ext, put its faces
    centres = X_coarse[:, fine.coarse_faces.to(J.device)].mean(2)              # (T, m, 3)
    target = centres[:, parent] + (J_ext[:, parent]
                                   @ fine.lever.to(J)[None, :, :, None])[..., 0]
    faces = fine.faces.to(J.device)
    got = X[:, faces].mean(2)                                                  # (T, mf, 3)
    labels = torch.as_tensor(fine.solver.component_labels, device=J.device)
    face_label = labels[faces[:, 0]]                                           # (mf,)
    C = fine.solver.n_components
    area = fine.area.to(J)
    diff = (target - got) * area[None, :, None]
    shift = torch.zeros(J.shape[0], C, 3, dtype=J.dtype, device=J.device).index_add_(
        1, face_label, diff)
    weight = torch.zeros(C, dtype=J.dtype, device=J.device).index_add_(0, face_label, area)
    return X + (shift / weight[None, :, None])[:, labels]
