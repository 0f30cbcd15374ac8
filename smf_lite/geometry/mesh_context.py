"""Everything about one rest mesh that does not change over time, computed once: the
factorised Poisson solver, the per-face features C, the rest Jacobians J_0 and what the
placement needs (the area weights of a triangulation-independent centroid, each
component's place)."""
from __future__ import annotations

import torch

from smf_lite.geometry.features import face_features_checked
from smf_lite.geometry.mesh import vertex_areas
from smf_lite.geometry.poisson import PoissonSolver

__all__ = ["MeshContext", "area_weighted_centroid"]


def area_weighted_centroid(X: torch.Tensor, weights: torch.Tensor) -> torch.Tensor:
    """(..., n, 3) vertices, (n,) weights summing to 1 -> (..., 3) centroid."""
    return (X * weights.to(X)[:, None]).sum(-2)


class MeshContext:
    """Everything about one rest mesh that does not change over time, computed once (float
    tensors are float32): ``vertices`` (n, 3), the rest X0; ``faces`` (m, 3), int64; ``solver``,
    a PoissonSolver factorised once; ``features`` (m, 6 + E), C = [centroid, normal, WKS];
    ``J0`` (m, 3, 3), rest Jacobians (tangent projectors); ``vertex_weights`` (n,), lumped area
    per vertex summing to 1 (for a triangulation-independent centroid); ``rest_offsets`` (n, 3),
    each vertex's component mean minus the whole mesh's weighted centroid at rest, which keeps
    separate components (eyes, ...) placed relative to each other after the solve; ``rig``,
    the keypoint rig's binding to this mesh when the model starts f_D from it (set by
    :meth:`smf_lite.models.SMF.prepare`), else None; ``screened``, a second PoissonSolver of
    the same mesh, screened toward the rig's surface (``DeformationConfig.rig_screen``), else
    None."""

    def __init__(self, vertices, faces, n_wks: int = 16, n_eigen: int = 64):
        self.solver = PoissonSolver(vertices, faces)  # validates the mesh, the one check
        V, F = self.solver.vertices, self.solver.faces
        self.n_vertices, self.n_faces = V.shape[0], F.shape[0]
        self.faces = torch.as_tensor(F, dtype=torch.int64)
        self.vertices = torch.as_tensor(V, dtype=torch.float32)
        self.features = torch.as_tensor(face_features_checked(V, F, n_wks=n_wks, n_eigen=n_eigen))
        J0 = self.solver.jacobians(torch.as_tensor(V))                 # (m, 3, 3), float64
        self.J0 = J0.to(torch.float32)
        w = vertex_areas(V, F)
        self.vertex_weights = torch.as_tensor(w / w.sum(), dtype=torch.float32)
        rest = self.vertices
        comp_mean = self.solver.component_means(rest)[..., self.solver.label_tensor(rest), :]
        self.rest_offsets = comp_mean - area_weighted_centroid(rest, self.vertex_weights)
        self.n_components = self.solver.n_components
        self.rig = None  # a RigBinding when the model starts f_D from the keypoint rig
        self.screened = None  # the solve screened toward the rig's surface (rig_screen)

    def __repr__(self):
        return (f"MeshContext(n={self.n_vertices}, m={self.n_faces}, "
                f"components={self.n_components}, features={tuple(self.features.shape)})")
