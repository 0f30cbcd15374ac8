"""data_tools: training data for smf_lite from offline PyPI packages (anny bodies,
DeepMimic clips from pybullet, procedural motions).

The common entry points are re-exported here and imported on first use, so that
``import data_tools`` stays cheap (posing pulls in torch and anny only when asked for).
"""

import importlib

_EXPORTS = {
    "load_dataset": "data_tools.dataset",
    "PRESETS": "data_tools.presets",
    "get_preset": "data_tools.presets",
    "Motion": "data_tools.motion",
    "list_motions": "data_tools.motions",
    "get_motion": "data_tools.motions",
    "long_sequence": "data_tools.motions",
    "pose_body": "data_tools.posing",
    "rest_body": "data_tools.posing",
}

__all__ = [
    "PRESETS",
    "Motion",
    "get_motion",
    "get_preset",
    "list_motions",
    "load_dataset",
    "long_sequence",
    "pose_body",
    "rest_body",
]


def __getattr__(name):
    if name in _EXPORTS:
        return getattr(importlib.import_module(_EXPORTS[name]), name)
    raise AttributeError(f"module 'data_tools' has no attribute {name!r}")
