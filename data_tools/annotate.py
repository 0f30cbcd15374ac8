"""One-time keypoint annotation of the Anny template (writes ``assets/anny_keypoints.json``).

Run once (the result is committed; nothing calls this at build time)::

    python -m data_tools.annotate

A keypoint is the centroid of a set of faces of Anny's full-resolution template mesh
(13,718 vertices, 27,420 faces, rest A-pose, neutral phenotype). The faces of a joint are
chosen from the rig:

- ``ring``: a thin slab across the limb at the joint. The joint centre ``p`` is a rest bone
  head, the axis ``a`` the bone direction there (mean of the two adjacent bone directions).
  A face belongs to the ring when its dominant skinning bone is one of the joint's bones,
  ``|(c - p) . a| < half_width`` and its distance from the axis is below ``radius``
  (c the face centroid). The centroid of a ring lies inside the limb, near the joint.
- ``patch``: faces within ``radius`` of a surface point (the heels: the most posterior
  vertex of the foot's lower part).

Left is ``.L`` in the rig, on +x; the body faces -y; z is up.
"""
from __future__ import annotations

import json
import os

import numpy as np

ASSET = os.path.join(os.path.dirname(__file__), "assets", "anny_keypoints.json")

# name: (kind, centre bones (averaged heads), axis (from bone, to bone) pairs, allowed bones
#        by prefix, half_width m, radius m)
_CENTRAL = [
    ("pelvis", "ring", ["upperleg01.L", "upperleg01.R"], [("spine05", "spine03")],
     ["root", "pelvis", "spine05", "spine04", "upperleg01"], 0.015, 0.30),
    ("spine", "ring", ["spine03"], [("spine04", "spine02")],
     ["spine04", "spine03", "spine02"], 0.015, 0.25),
    ("chest", "ring", ["spine01"], [("spine02", "neck01")],
     ["spine02", "spine01", "clavicle", "shoulder01"], 0.015, 0.25),
    ("neck", "ring", ["neck02"], [("neck01", "head")], ["neck"], 0.012, 0.12),
    ("head", "ring", ["head"], [("neck03", "head")], ["head"], 0.015, 0.15),
]
_SIDED = [
    ("shoulder", "ring", ["upperarm01"], [("upperarm01", "lowerarm01")],
     ["shoulder01", "upperarm01", "clavicle"], 0.012, 0.09),
    ("elbow", "ring", ["lowerarm01"], [("upperarm01", "lowerarm01"), ("lowerarm01", "wrist")],
     ["upperarm01", "upperarm02", "lowerarm01", "lowerarm02"], 0.012, 0.08),
    ("wrist", "ring", ["wrist"], [("lowerarm02", "wrist"), ("wrist", "finger3-1")],
     ["lowerarm02", "wrist"], 0.010, 0.06),
    ("hand", "ring", ["finger3-1"], [("wrist", "finger3-1")],
     ["metacarpal", "finger", "wrist"], 0.010, 0.07),
    ("hip", "ring", ["upperleg01"], [("upperleg01", "lowerleg01")],
     ["upperleg01", "upperleg02", "pelvis"], 0.012, 0.11),
    ("knee", "ring", ["lowerleg01"], [("upperleg01", "lowerleg01"), ("lowerleg01", "foot")],
     ["upperleg02", "lowerleg01", "lowerleg02"], 0.012, 0.10),
    ("ankle", "ring", ["foot"], [("lowerleg01", "foot")], ["lowerleg02", "foot"], 0.010, 0.08),
    ("toe", "ring", ["toe3-1"], [("foot", "toe3-1")], ["foot", "toe"], 0.010, 0.08),
    ("heel", "patch", ["foot"], [], ["foot", "lowerleg02"], 0.0, 0.03),
]


def keypoint_specs():
    """The annotation recipe as a list of dicts, in `KEYPOINT_NAMES` order."""
    specs = []
    for name, kind, centre, axes, bones, hw, r in _CENTRAL:
        specs.append({"name": name, "kind": kind, "centre": centre, "axes": axes, "bones": bones,
                          "half_width": hw, "radius": r})
    for side in ("L", "R"):
        for name, kind, centre, axes, bones, hw, r in _SIDED:
            specs.append({
                "name": f"{name}.{side}", "kind": kind, "centre": [f"{c}.{side}" for c in centre],
                "axes": [(f"{a}.{side}", f"{b}.{side}") for a, b in axes],
                "bones": bones, "side": side, "half_width": hw, "radius": r,
            })
    return specs


def _allowed(label: str, prefixes, side):
    base, _, bone_side = label.partition(".")
    if side is not None and bone_side and bone_side != side:
        return False
    return any(base.startswith(p) for p in prefixes)


def annotate_template(model=None) -> dict:
    """Select the faces of every keypoint on the Anny template.

    Returns
    -------
    dict
        JSON-ready: ``{"version", "mesh", "n_vertices", "n_faces", "keypoints": [{"name",
        "faces", "kind", ...}]}``.
    """
    from data_tools.bodies import anny_model

    model = anny_model() if model is None else model
    V = model.template_vertices.double().cpu().numpy()  # (n_full, 3)
    F = model.faces.cpu().numpy().astype(np.int64)  # (m_full, 3)
    labels = list(model.bone_labels)
    heads = model.template_bone_heads.double().cpu().numpy()  # (nb, 3)
    weights = model.vertex_bone_weights.cpu().numpy()
    indices = model.vertex_bone_indices.cpu().numpy()
    vertex_bone = indices[np.arange(len(V)), np.argmax(weights, axis=1)]  # (n_full,)
    # a face's dominant bone: the most common dominant bone of its three vertices
    fb = vertex_bone[F]
    face_bone = np.where(fb[:, 1] == fb[:, 2], fb[:, 1], fb[:, 0])
    centroids = V[F].mean(axis=1)  # (m_full, 3)

    def head(label):
        return heads[labels.index(label)]

    out = []
    for spec in keypoint_specs():
        side = spec.get("side")
        allowed_bones = np.array([_allowed(lab, spec["bones"], side) for lab in labels])
        ok = allowed_bones[face_bone]
        p = np.mean([head(c) for c in spec["centre"]], axis=0)
        if spec["kind"] == "ring":
            axis = np.zeros(3)
            for a, b in spec["axes"]:
                d = head(b) - head(a)
                axis += d / np.linalg.norm(d)
            axis /= np.linalg.norm(axis)
            rel = centroids - p
            along = rel @ axis
            radial = np.linalg.norm(rel - along[:, None] * axis, axis=1)
            sel = ok & (np.abs(along) < spec["half_width"]) & (radial < spec["radius"])
        else:  # patch at the heel: most posterior (+y) vertex of the foot's lower part
            foot = np.flatnonzero(allowed_bones[vertex_bone] & (V[:, 2] < p[2] - 0.03))
            anchor = V[foot[np.argmax(V[foot, 1])]]
            sel = ok & (np.linalg.norm(centroids - anchor, axis=1) < spec["radius"])
        faces = np.flatnonzero(sel)
        if faces.size < 8:
            raise RuntimeError(f"keypoint {spec['name']}: only {faces.size} faces selected")
        entry = {k: v for k, v in spec.items() if k != "side"}
        entry["axes"] = [list(a) for a in spec["axes"]]
        entry["faces"] = faces.tolist()
        out.append(entry)
    return {
        "version": 1,
        "mesh": "anny template (topology 'anny', rig 'anny', neutral phenotype)",
        "n_vertices": int(V.shape[0]),
        "n_faces": int(F.shape[0]),
        "definition": "keypoint = mean of the centroids of its faces",
        "keypoints": out,
    }


def main(path: str = ASSET) -> str:
    """Annotate and write the JSON atomically; returns the path."""
    data = annotate_template()
    os.makedirs(os.path.dirname(path), exist_ok=True)
    tmp = path + ".tmp"
    with open(tmp, "w") as fh:
        json.dump(data, fh, separators=(",", ":"))
    os.replace(tmp, path)
    return path


if __name__ == "__main__":
    print(main())
