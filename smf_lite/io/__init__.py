"""Reading and writing: the user's files in, the results out.

- ``files``: atomic writes (a temporary file renamed into place), used by every writer;
  re-exported here.
- ``meshes``: a character's mesh from OBJ/PLY/GLB/..., its units and up axis.
- ``keypoints``: keypoint sequences (BVH, C3D, JSON, NPZ, CSV) matched to a mesh.
- ``checkpoint``: the model's file format; ``upgrade`` rewrites an old one.
- ``export``: the animated mesh as a GLB, an OBJ sequence or an MP4; ``video``: keypoints
  from a video.
"""
from .files import atomic_path, atomic_savefig, atomic_savez, atomic_write, atomic_write_text

__all__ = ["atomic_path", "atomic_savefig", "atomic_savez", "atomic_write", "atomic_write_text"]
