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
"""
from __future__ import annotations

import dataclasses

import numpy as np
import torch

from .frames import face_frames
from .mesh import face_areas, validate_mesh
from .poisson import PoissonSolver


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
    """

    solver: PoissonSolver
    projectors: torch.Tensor
    parent: torch.Tensor
    lever: torch.Tensor
    area: torch.Tensor
    faces: torch.Tensor
    coarse_faces: torch.Tensor
    coarse_frames: torch.Tensor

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
        fine_c = Vf[Ff].mean(1)
        coarse_c = Vc[Fc].mean(1)
        return cls(
            solver=solver,
            projectors=solver.jacobians(torch.as_tensor(Vf)).to(torch.float32),
            parent=torch.as_tensor(parent),
            lever=torch.as_tensor(fine_c - coarse_c[parent], dtype=torch.float32),
            area=torch.as_tensor(face_areas(Vf, Ff), dtype=torch.float32),
            faces=torch.as_tensor(Ff, dtype=torch.int64),
            coarse_faces=torch.as_tensor(Fc, dtype=torch.int64),
            coarse_frames=torch.as_tensor(face_frames(Vc, Fc), dtype=torch.float32),
        )


def fine_solve(fine: FineMesh, J: torch.Tensor, X_coarse: torch.Tensor) -> torch.Tensor:
    """(T, m, 3, 3) coarse Jacobians and the (T, n, 3) coarse solution placed -> (T, nf, 3)
    fine vertices (module docstring)."""
    t1, t2, n0 = (fine.coarse_frames[..., i] for i in range(3))                 # (m, 3) each
    a1, a2 = J @ t1[..., None], J @ t2[..., None]                              # (T, m, 3, 1)
    nd = torch.linalg.cross(a1[..., 0], a2[..., 0])                            # (T, m, 3)
    s = nd.norm(dim=-1, keepdim=True).clamp_min(1e-12)
    nd = nd / s * s.sqrt()                                                     # length ~ stretch
    J_ext = J + nd[..., :, None] * n0[None, :, None, :]                        # (T, m, 3, 3)
    X = fine.solver.solve(J_ext[:, fine.parent] @ fine.projectors)             # (T, nf, 3)
    # place every fine component where the coarse parents, moved by J_ext, put its faces
    centres = X_coarse[:, fine.coarse_faces].mean(2)                           # (T, m, 3)
    target = centres[:, fine.parent] + (J_ext[:, fine.parent]
                                        @ fine.lever[None, :, :, None])[..., 0]
    got = X[:, fine.faces].mean(2)                                             # (T, mf, 3)
    labels = torch.as_tensor(fine.solver.component_labels)
    face_label = labels[fine.faces[:, 0]]                                      # (mf,)
    C = fine.solver.n_components
    diff = (target - got) * fine.area[None, :, None]
    shift = torch.zeros(J.shape[0], C, 3).index_add_(1, face_label, diff)
    weight = torch.zeros(C).index_add_(0, face_label, fine.area)
    return X + (shift / weight[None, :, None])[:, labels]
