"""The learned parts of SMF: kinetic codes, per-frame deformation, the assembled model.

(The temporal correction lives in :mod:`smf_lite.models.correction`, its ANODE parts in
:mod:`smf_lite.models.anode` and its springs and drives in :mod:`smf_lite.models.springs`;
the configuration in :mod:`smf_lite.models.config`, what the model reads of the keypoints
in :mod:`smf_lite.models.inputs`.)
"""
from smf_lite.geometry.mesh_context import MeshContext

from .config import SMFConfig
from .deformation import DeformationConfig, DeformationNet, prepare_mesh
from .inputs import MotionInputs
from .kinetic_codes import KineticAutoencoder, KineticCodeConfig, keypoint_displacements
from .smf import SMF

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
