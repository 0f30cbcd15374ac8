"""smf_lite: Self-supervised Motion Fields, built step by step for teaching.

Given a character's rest mesh (any triangulation, no rig, no template) and a motion
given only as keypoints over time, produce the animated mesh.
"""

__version__ = "0.1.0"
