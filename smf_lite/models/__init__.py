"""The learned parts of SMF: kinetic codes, per-frame deformation, the assembled model.

(The temporal correction lives in :mod:`smf_lite.models.correction`.)
"""
from .deformation import DeformationConfig, DeformationNet, MeshContext, prepare_mesh
from .kinetic_codes import KineticAutoencoder, KineticCodeConfig, keypoint_displacements
from .smf import SMF, SMFConfig

__all__ = [
    "SMF",
    "DeformationConfig",
    "DeformationNet",
    "KineticAutoencoder",
    "KineticCodeConfig",
    "MeshContext",
    "SMFConfig",
    "keypoint_displacements",
    "prepare_mesh",
]
