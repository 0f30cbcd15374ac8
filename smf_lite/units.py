"""Units. smf_lite works in metres (meshes, keypoints, the model's outputs) with z up;
lengths are reported in centimetres. Files may use other units (:data:`UNITS`)."""

CM_PER_M = 100.0
"""Centimetres per metre: reported lengths (L2-V, foot sliding, ...), the correction's
drive and stage 3's loss are in centimetres."""

UNITS = {"m": 1.0, "cm": 0.01, "mm": 0.001, "in": 0.0254}
"""Length units a file may use, and their size in metres."""

__all__ = ["CM_PER_M", "UNITS"]
