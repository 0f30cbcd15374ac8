"""Characters that are not Anny: stylised figures built from primitives.

SMF promises any character, with no rig and no template; these figures check that promise
on meshes that share nothing with the training bodies but the rough layout of a person.
A `Figure` is a smooth union of capsules (limbs, torso, neck, feet) and spheres (head,
hands) laid over a skeleton of SMF's 23 keypoints (A-pose, metres, z up, facing -y, left on
+x), optionally with a hole through the torso (in the spirit of the paper's Hole Man) and
two eyes as separate components. `build_figure` meshes it as the zero level set of its
signed distance (libigl's marching cubes on a regular grid; one watertight surface, genus
1 with a hole) and simplifies that with libigl's QSlim, so its triangulation is its own.
It also returns a keypoint annotation: for each keypoint, faces around the skeleton point
whose centroids' mean is that point (a ring around a limb; through a big head or a wide
torso, the ring a plane cuts through the point: `smf_lite.viz.picker.faces_around`), the
format ``python -m smf_lite animate --annotation`` reads.

``HOLE_MAN`` is an adult-sized figure with a hole through the belly and two eyes;
``CHIBI`` a strongly stylised one (a head as wide as its shoulders, short thick limbs), whose
proportions no motion of an Anny body matches. To try them from a terminal:

    python -m data_tools.characters --out chars
    python -m smf_lite animate --mesh chars/hole_man.obj --annotation chars/hole_man_keypoints.json \
        --keypoints smf_lite/assets/sample_kick.npy --out hole_man.gif
"""
from __future__ import annotations

import argparse
import dataclasses
from pathlib import Path

import numpy as np

from data_tools.keypoints import KEYPOINT_NAMES

SEGMENTS = (  # (from, to, radius key): the capsules of the limbs
    ("shoulder", "elbow", "upper_arm"), ("elbow", "wrist", "forearm"),
    ("hip", "knee", "thigh"), ("knee", "ankle", "shin"), ("heel", "toe", "foot"),
)


@dataclasses.dataclass(frozen=True)
class Figure:
    """A stylised figure over a 23-keypoint skeleton.

    Attributes
    ----------
    name : str
    joints : dict name -> (x, y, z)
        The left side and the midline (pelvis, spine, chest, neck, head); right-side joints
        are the mirror images of the left ones (x -> -x).
    radii : dict
        Capsule radii (m): ``torso``, ``neck``, ``upper_arm``, ``forearm``, ``thigh``,
        ``shin``, ``foot``, and the sphere radii ``head`` and ``hand``.
    hole_radius : float
        Radius (m) of a hole through the torso along y, its lower edge 3 cm above the spine
        keypoint (which stays inside the body); 0 for none.
    eye_radius : float
        Radius (m) of two eye spheres, separate components 1 cm in front of the head; 0 for
        none.
    blend : float
        Smooth-union width (m): how round the joins between parts are.
    grid : float
        Marching-cubes grid step (m).
    n_faces : int
        Faces of the body after simplification (the eyes add their own).
    """

    name: str
    joints: dict
    radii: dict
    hole_radius: float = 0.0
    eye_radius: float = 0.0
    blend: float = 0.03
    grid: float = 0.02
    n_faces: int = 4000

    def __post_init__(self):
        needed = [n for n in KEYPOINT_NAMES if not n.endswith(".R")]
        missing = [n for n in needed if n not in self.joints]
        if missing:
            raise ValueError(f"Figure {self.name!r}: joints must give {needed}; missing {missing}")
        radii = ("torso", "neck", "head", "hand") + tuple(r for _, _, r in SEGMENTS)
        bad = [r for r in radii if not self.radii.get(r, 0) > 0]
        if bad:
            raise ValueError(f"Figure {self.name!r}: radii must be > 0 for {list(radii)}; "
                             f"not for {bad}")
        for field in ("hole_radius", "eye_radius"):
            if getattr(self, field) < 0:
                raise ValueError(f"Figure {self.name!r}: {field} must be >= 0, got "
                                 f"{getattr(self, field)}")
        for field in ("blend", "grid"):
            if not getattr(self, field) > 0:
                raise ValueError(f"Figure {self.name!r}: {field} must be > 0, got "
                                 f"{getattr(self, field)}")
        if self.n_faces < 100:
            raise ValueError(f"Figure {self.name!r}: n_faces must be >= 100, got {self.n_faces}")

    def skeleton(self) -> np.ndarray:
        """(23, 3) keypoints in ``KEYPOINT_NAMES`` order (the right side mirrored)."""
        out = []
        for n in KEYPOINT_NAMES:
            if n.endswith(".R"):
                x, y, z = self.joints[n[:-1] + "L"]
                out.append((-x, y, z))
            else:
                out.append(self.joints[n])
        return np.asarray(out, dtype=np.float64)


@dataclasses.dataclass
class Character:
    """A built figure: its mesh, its skeleton and its keypoint annotation.

    Attributes
    ----------
    name : str
    vertices : (n, 3) float64, metres, z up
    faces : (m, 3) int64
    skeleton : (23, 3) float64, the figure's keypoints in ``KEYPOINT_NAMES`` order
    annotation : dict name -> (k,) int64 face indices
    body_faces : int, the first ``body_faces`` faces are the body, the rest the eyes
    """

    name: str
    vertices: np.ndarray
    faces: np.ndarray
    skeleton: np.ndarray
    annotation: dict
    body_faces: int


def _capsule(P, a, b, r):
    ab = b - a
    t = np.clip((P - a) @ ab / (ab @ ab), 0.0, 1.0)
    return np.linalg.norm(P - a - t[:, None] * ab, axis=1) - r


def _smooth_min(a, b, k):
    """Polynomial smooth minimum of two distances (a rounded union, width k)."""
    h = np.clip(0.5 + 0.5 * (b - a) / k, 0.0, 1.0)
    return b * (1 - h) + a * h - k * h * (1 - h)


def _head_centre(fig: Figure, J: dict) -> np.ndarray:
    return J["head"] + [0.0, 0.0, 0.4 * fig.radii["head"]]


def figure_distance(fig: Figure, points) -> np.ndarray:
    """Signed distance-like field of the body (negative inside), at (P, 3) points."""
    P = np.asarray(points, dtype=np.float64)
    K = fig.skeleton()
    J = dict(zip(KEYPOINT_NAMES, K))
    r = fig.radii
    parts = [_capsule(P, J["pelvis"], J["chest"], r["torso"]),
             _capsule(P, J["neck"] - [0, 0, 0.05], J["neck"] + [0, 0, 0.03], r["neck"]),
             np.linalg.norm(P - _head_centre(fig, J), axis=1) - r["head"]]
    for s in "LR":
        for a, b, key in SEGMENTS:
            lift = [0, 0, r["foot"] * 0.6] if key == "foot" else 0.0
            parts.append(_capsule(P, J[f"{a}.{s}"] + lift, J[f"{b}.{s}"] + lift, r[key]))
        parts.append(np.linalg.norm(P - 0.5 * (J[f"wrist.{s}"] + J[f"hand.{s}"]), axis=1)
                     - r["hand"])
    d = parts[0]
    for p in parts[1:]:
        d = _smooth_min(d, p, fig.blend)
    if fig.hole_radius > 0:
        c = J["spine"] + [0.0, 0.0, fig.hole_radius + 0.03]
        hole = np.linalg.norm((P - c)[:, [0, 2]], axis=1) - fig.hole_radius
        d = -_smooth_min(-d, hole, 0.5 * fig.blend)  # smooth subtraction
    return d


def _annotation(V, F, skeleton) -> dict:
    """Each keypoint's faces: the ring around its skeleton point whose centroids' mean is
    that point (`smf_lite.viz.picker.faces_around`, the rule the keypoint picker uses for a
    click)."""
    from smf_lite.viz.picker import faces_around

    return {name: faces_around(V, F, p) for name, p in zip(KEYPOINT_NAMES, skeleton)}


def build_figure(fig: Figure) -> Character:
    """Mesh a figure (marching cubes, then QSlim to ``fig.n_faces``), add its eyes, annotate
    its keypoints."""
    import igl
    import trimesh

    K = fig.skeleton()
    pad = 2 * max(fig.radii.values()) + 2 * fig.grid
    lo = K.min(0) - pad
    hi = K.max(0) + pad
    hi[2] = max(hi[2], _head_centre(fig, dict(zip(KEYPOINT_NAMES, K)))[2] + fig.radii["head"]
                + 2 * fig.grid)
    n = np.ceil((hi - lo) / fig.grid).astype(int) + 1
    axes = [lo[i] + fig.grid * np.arange(n[i]) for i in range(3)]
    # libigl's grid order: x fastest, then y, then z
    G = np.stack(np.meshgrid(*axes, indexing="ij"), -1).transpose(2, 1, 0, 3).reshape(-1, 3)
    S = figure_distance(fig, G)
    V, F = igl.marching_cubes(S, G, int(n[0]), int(n[1]), int(n[2]), 0.0)[:2]
    body = trimesh.Trimesh(V, F, process=True)  # merge the grid's duplicate vertices
    body = max(body.split(only_watertight=False), key=lambda m: m.area)
    V, F = np.asarray(body.vertices), np.asarray(body.faces)
    if len(F) > fig.n_faces:
        V, F = igl.qslim(V, F.astype(np.int32), fig.n_faces)[:2]
    V, F = np.asarray(V, dtype=np.float64), np.asarray(F, dtype=np.int64)
    body_faces = len(F)
    if fig.eye_radius > 0:
        J = dict(zip(KEYPOINT_NAMES, K))
        centre = _head_centre(fig, J)
        for side in (1, -1):
            direction = np.array([0.35 * side, -1.0, 0.25])
            direction /= np.linalg.norm(direction)
            eye = trimesh.creation.icosphere(subdivisions=2, radius=fig.eye_radius)
            eye.apply_translation(centre + direction * (fig.radii["head"] + fig.eye_radius + 0.01))
            F = np.vstack([F, eye.faces + len(V)])
            V = np.vstack([V, eye.vertices])
    annotation = _annotation(V, F[:body_faces], K)
    return Character(fig.name, V, F, K, annotation, body_faces)


def _floats(joints: dict) -> dict:
    return {k: tuple(float(x) for x in v) for k, v in joints.items()}


HOLE_MAN = Figure(
    name="hole_man",
    joints=_floats({
        "pelvis": (0, -0.02, -0.17), "spine": (0, -0.04, -0.05), "chest": (0, -0.03, 0.22),
        "neck": (0, -0.02, 0.42), "head": (0, -0.06, 0.53),
        "shoulder.L": (0.17, -0.02, 0.31), "elbow.L": (0.33, -0.04, 0.10),
        "wrist.L": (0.46, -0.18, -0.02), "hand.L": (0.50, -0.27, -0.09),
        "hip.L": (0.13, -0.02, -0.17), "knee.L": (0.15, -0.05, -0.58),
        "ankle.L": (0.19, 0.0, -0.99), "toe.L": (0.20, -0.14, -1.05),
        "heel.L": (0.20, 0.05, -1.03)}),
    radii={"torso": 0.17, "neck": 0.06, "head": 0.14, "hand": 0.065, "upper_arm": 0.065,
           "forearm": 0.055, "thigh": 0.09, "shin": 0.07, "foot": 0.045},
    hole_radius=0.075,
    eye_radius=0.025,
)
"""About 1.8 m, a hole through the belly, two eyes as separate components."""

CHIBI = Figure(
    name="chibi",
    joints=_floats({
        "pelvis": (0, -0.02, -0.10), "spine": (0, -0.03, 0.0), "chest": (0, -0.03, 0.14),
        "neck": (0, -0.02, 0.26), "head": (0, -0.05, 0.40),
        "shoulder.L": (0.15, -0.02, 0.20), "elbow.L": (0.25, -0.04, 0.06),
        "wrist.L": (0.33, -0.12, -0.04), "hand.L": (0.36, -0.18, -0.09),
        "hip.L": (0.10, -0.02, -0.12), "knee.L": (0.12, -0.04, -0.34),
        "ankle.L": (0.14, 0.0, -0.56), "toe.L": (0.15, -0.13, -0.62),
        "heel.L": (0.15, 0.05, -0.60)}),
    radii={"torso": 0.17, "neck": 0.07, "head": 0.24, "hand": 0.06, "upper_arm": 0.06,
           "forearm": 0.055, "thigh": 0.08, "shin": 0.07, "foot": 0.05},
)
"""About 1.3 m, half of it head and torso: legs and arms far shorter than any body's."""

FIGURES = {f.name: f for f in (HOLE_MAN, CHIBI)}


def write_character(fig: Figure, out) -> list[Path]:
    """Build a figure and write ``<out>/<name>.obj`` (metres, z up) and its annotation
    ``<out>/<name>_keypoints.json``, each atomically; returns the two paths."""
    from smf_lite.io import atomic_write_text
    from smf_lite.io.keypoints import save_annotation

    from .samples import obj_text

    c = build_figure(fig)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    return [atomic_write_text(out / f"{c.name}.obj",
                              obj_text(c.vertices, c.faces, f"smf_lite figure {c.name}")),
            save_annotation(out / f"{c.name}_keypoints.json", c.annotation, n_faces=len(c.faces))]


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m data_tools.characters",
                                description="Write the stylised figures (OBJ + keypoint annotation).")
    p.add_argument("--out", required=True, help="folder to write into")
    p.add_argument("--figure", choices=sorted(FIGURES), action="append",
                   help="which figure (repeatable; default all)")
    args = p.parse_args(argv)
    for name in args.figure or sorted(FIGURES):
        for path in write_character(FIGURES[name], args.out):
            print(f"wrote {path} ({path.stat().st_size / 1e3:.0f} kB)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
