"""Per-face Jacobians of a deformed mesh: the operator J = G X on its own.

For a face f with rest corners (x0, x1, x2) and deformed corners (X0, X1, X2), the
Jacobian of the piecewise-linear map is

    J_f = [X1 - X0, X2 - X0] E_f^+,     E_f = [x1 - x0, x2 - x0]  (3 x 2 rest edges),

the face-f block of G X (``smf_lite.geometry.grad``), zero along the rest normal
(``E_f^+ n_f = 0``). The metrics (L2-J), the training losses and the Poisson solver
all use this one operator; building it needs no factorisation, only the rest edges.

:meth:`JacobianOperator.of_face_displacements` gives the Jacobians of a field given per
face: each vertex takes the area-weighted mean of its faces' values, and the result is
that piecewise-linear field's gradient, so the Poisson solve of these Jacobians returns
the vertex field itself (up to its mean).
"""
from __future__ import annotations

import numpy as np
import torch

from .mesh import face_areas, validate_mesh

__all__ = ["JacobianOperator"]


class JacobianOperator:
    """J = G X for one rest mesh (any batch shape, differentiable, any device).

    Parameters
    ----------
    V : (n, 3) rest vertices; F : (m, 3) triangles (validated with
        ``validate_mesh(V, F, allow_nonmanifold=True)``)
    """

    def __init__(self, V, F):
        self._build(*validate_mesh(V, F, allow_nonmanifold=True))

    @classmethod
    def of_valid_mesh(cls, V: np.ndarray, F: np.ndarray) -> JacobianOperator:
        """The operator of a mesh its caller has validated already (float64 V, int64 F)."""
        op = cls.__new__(cls)
        op._build(V, F)
        return op

    def _build(self, V: np.ndarray, F: np.ndarray) -> None:
        self.n_vertices, self.n_faces = V.shape[0], F.shape[0]
        self.faces = F
        v0, v1, v2 = V[F[:, 0]], V[F[:, 1]], V[F[:, 2]]
        self.edge_pinv = np.linalg.pinv(np.stack([v1 - v0, v2 - v0], axis=2))  # (m, 2, 3)
        self.face_areas = face_areas(V, F)                                     # (m,)
        self._torch: dict = {}

    def as_tensor(self, name: str, dtype, device) -> torch.Tensor:
        """A cached torch copy of one of the operator's arrays."""
        key = (name, dtype, str(device))
        if key not in self._torch:
            if name == "face_to_vertex":
                value = self._face_to_vertex().to(dtype=dtype, device=device)
            else:
                value = torch.as_tensor(getattr(self, name)).to(dtype=dtype, device=device)
            self._torch[key] = value
        return self._torch[key]

    def __call__(self, X: torch.Tensor) -> torch.Tensor:
        """(..., n, 3) deformed vertices -> (..., m, 3, 3) Jacobians ``J[f, i, j] = dX_i/dx_j``
        (the caller checks the shape)."""
        F = self.as_tensor("faces", torch.int64, X.device)
        P = self.as_tensor("edge_pinv", X.dtype, X.device)  # (m, 2, 3)
        x0, x1, x2 = X[..., F[:, 0], :], X[..., F[:, 1], :], X[..., F[:, 2], :]
        return torch.stack([x1 - x0, x2 - x0], dim=-1) @ P                      # (..., m, 3, 3)

    def _face_to_vertex(self) -> torch.Tensor:
        """(n, m) sparse averaging: each vertex the area-weighted mean of its faces."""
        F = torch.as_tensor(self.faces)
        rows = F.reshape(-1)
        cols = torch.arange(self.n_faces).repeat_interleave(3)
        w = torch.as_tensor(self.face_areas).repeat_interleave(3)
        total = torch.zeros(self.n_vertices, dtype=w.dtype).index_add_(0, rows, w)
        return torch.sparse_coo_tensor(torch.stack([rows, cols]), w / total.clamp_min(1e-20)[rows],
                                       (self.n_vertices, self.n_faces),
                                       check_invariants=True).coalesce()

    def vertex_field(self, d: torch.Tensor) -> torch.Tensor:
        """(T, m, 3) per-face values -> (T, n, 3): each vertex the area-weighted mean of
        its faces' values."""
        T, m, _ = d.shape
        S = self.as_tensor("face_to_vertex", d.dtype, d.device)  # (n, m)
        return (S @ d.permute(1, 0, 2).reshape(m, T * 3)).reshape(-1, T, 3).permute(1, 0, 2)

    def of_face_displacements(self, d: torch.Tensor) -> torch.Tensor:
        """(T, m, 3) per-face displacements -> (T, m, 3, 3) Jacobians of the vertex field
        they average to (:meth:`vertex_field`; see the module docstring)."""
        return self(self.vertex_field(d))                                      # (T, m, 3, 3)
