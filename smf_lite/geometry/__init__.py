"""Geometry core: meshes, the gradient operator, Jacobians, the Poisson solve, features.

Public API::

    validate_mesh, connected_components, face_areas, face_normals, face_centroids
    gradient_operator, mass_matrix, laplacian
    face_frames, moving_face_frames, rest_jacobians, restrict_jacobians, lift_jacobians,
    stretch_and_rotation, rotation_matrix, kabsch
    JacobianOperator (J = G X per face, shared by metrics, losses and the solver)
    PoissonSolver, PoissonSolve, pinned_laplacian
    FineMesh, fine_solve (coarse Jacobians solved on a finer mesh)
    CoarseMesh, coarse_mesh, LEARNING_FACES (the learning-resolution mesh of a user's mesh)
    MeshContext (what the model reads of a rest mesh, computed once)
    frame_rotations, image_size (where a frame of keypoints stands)
    wave_kernel_signature, laplacian_eigenpairs, face_features

Jacobian convention: ``J[f, i, j] = dX_i/dx_j`` (m,3,3), zero along the rest normal;
see :mod:`smf_lite.geometry.frames`.
"""
from .coarse import LEARNING_FACES, CoarseMesh, coarse_mesh
from .features import face_features, laplacian_eigenpairs, wave_kernel_signature
from .fine import FineMesh, fine_solve
from .frames import (
    face_frames,
    lift_jacobians,
    moving_face_frames,
    rest_jacobians,
    restrict_jacobians,
    rotation_matrix,
    stretch_and_rotation,
)
from .grad import gradient_operator, laplacian, mass_matrix
from .jacobians import JacobianOperator
from .keypoint_frames import frame_rotations, image_size
from .mesh import (
    connected_components,
    edge_face_counts,
    face_areas,
    face_centroids,
    face_normals,
    validate_mesh,
)
from .mesh_context import MeshContext
from .poisson import PoissonSolve, PoissonSolver, pinned_laplacian
from .rotations import kabsch

__all__ = [
    "LEARNING_FACES",
    "CoarseMesh",
    "FineMesh",
    "JacobianOperator",
    "MeshContext",
    "PoissonSolve",
    "PoissonSolver",
    "coarse_mesh",
    "connected_components",
    "edge_face_counts",
    "face_areas",
    "face_centroids",
    "face_features",
    "face_frames",
    "face_normals",
    "fine_solve",
    "frame_rotations",
    "gradient_operator",
    "image_size",
    "kabsch",
    "laplacian",
    "laplacian_eigenpairs",
    "lift_jacobians",
    "mass_matrix",
    "moving_face_frames",
    "pinned_laplacian",
    "rest_jacobians",
    "restrict_jacobians",
    "rotation_matrix",
    "stretch_and_rotation",
    "validate_mesh",
    "wave_kernel_signature",
]
