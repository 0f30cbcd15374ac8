"""The learned parts of SMF: kinetic codes, per-frame deformation, the assembled model.

(The temporal correction lives in :mod:`smf_lite.models.correction`.)
"""
from .config import SMFConfig
from .deformation import DeformationConfig, DeformationNet, MeshContext, prepare_mesh
from .kinetic_codes import KineticAutoencoder, KineticCodeConfig, keypoint_displacements
from .smf import SMF, MotionInputs

__all__ = [
    "SMF",
    "DeformationConfig",
    "DeformationNet",
    "KineticAutoencoder",
    "KineticCodeConfig",
    "MeshContext",
    "MotionInputs",
    "SMFConfig",
    "keypoint_displacements",
    "prepare_mesh",
]
