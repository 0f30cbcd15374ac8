"""The sample character and motion shipped in ``smf_lite/assets`` (the newcomer's files).

    python -m data_tools.samples --out smf_lite/assets

writes, from the ``tiny`` dataset (built if missing):

* ``sample_body.obj``: the held-out child body at learning resolution (1,229 vertices,
  2,454 faces), metres, z up, facing -y: the mesh format ``animate --mesh`` reads;
* ``sample_walk.npy``: a (90, 23, 3) float32 walk of the same body (metres, z up), in
  ``KEYPOINT_NAMES`` order: the keypoint format ``animate --keypoints`` reads;
* ``sample_body_keypoints.json``: the body's keypoint annotation (faces per keypoint), the
  format ``animate --annotation`` reads;
* ``sample_kick.npy``: a (90, 23, 3) float32 kick of another body (``f_average``), a motion
  category every shipped checkpoint was trained without (held out of ``small``), for
  notebook 06's characters.

To make your own: export your character as OBJ/PLY/STL/OFF/GLB; give 23 keypoints per
frame in the order ``python -m smf_lite animate --list-keypoints`` prints, as an array
saved with ``numpy.save``.
"""
from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np


def obj_text(V, F, header: str = "smf_lite sample character") -> str:
    """A triangle mesh as OBJ text (1-based faces), with a comment line naming its frame."""
    lines = [f"# {header}: metres, z up, facing -y"]
    lines += [f"v {x:.6f} {y:.6f} {z:.6f}" for x, y, z in V]
    lines += [f"f {a + 1} {b + 1} {c + 1}" for a, b, c in F]
    return "\n".join(lines) + "\n"


def write_samples(out, data="tiny") -> list[Path]:
    """Write the four sample files into ``out``; returns their paths."""
    from smf_lite.io import atomic_write, atomic_write_text
    from smf_lite.io.keypoints import save_annotation

    from .dataset import load_dataset
    from .keypoints import KEYPOINT_NAMES

    ds = load_dataset(data, build_if_missing=True)
    seq = next(s for s in ds.split("unseen_shape") if s.source == "mocap" and "walk" in s.motion)
    kick = next(s for s in ds.split("unseen_motion") if s.motion == "mocap_kick"
                and s.body == "f_average")
    out = Path(out)
    V = np.asarray(seq.rest_vertices, dtype=np.float64)
    F = np.asarray(seq.faces, dtype=np.int64)
    paths = [atomic_write_text(out / "sample_body.obj", obj_text(V, F)),
             atomic_write(out / "sample_walk.npy",
                          lambda fh: np.save(fh, np.asarray(seq.keypoints, np.float32))),
             save_annotation(out / "sample_body_keypoints.json",
                             {n: np.asarray(f, dtype=np.int64)
                              for n, f in zip(KEYPOINT_NAMES, seq.annotation.faces)},
                             n_faces=len(F)),
             atomic_write(out / "sample_kick.npy",
                          lambda fh: np.save(fh, np.asarray(kick.keypoints, np.float32)))]
    return paths


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m data_tools.samples", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--out", default="smf_lite/assets", help="folder to write into")
    p.add_argument("--data", default="tiny", help="dataset preset or folder")
    args = p.parse_args(argv)
    for path in write_samples(args.out, args.data):
        print(f"wrote {path} ({path.stat().st_size / 1e3:.0f} kB)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
