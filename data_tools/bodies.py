"""Bodies: Anny phenotypes, the learning-resolution meshes and their correspondence.

Anny (PyPI ``anny``) is a parametric human body: six phenotype values in [0, 1]
(``gender``, ``age``, ``muscle``, ``weight``, ``height``, ``proportions``) give a rest mesh
of n_full = 13,718 vertices and m_full = 27,420 triangles (body, tongue and two eyes).

Training at full resolution is slow on a laptop CPU, so the dataset stores every sequence
at a *learning resolution* of 1-3k faces. The coarse meshes are the decimated bodies that
ship with anny (``anny/data/topology/notoes_collapse{3,5,10}pc.obj``) and an independent
QSlim decimation (libigl) of Anny's body: they lie on the template surface within a few
millimetres, so every coarse vertex is written once as a
barycentric combination of three full-resolution vertices (closest point on the template
surface). Because all Anny bodies share one topology, that map gives the coarse mesh of any
phenotype in any pose from the full-resolution Anny output, exactly and consistently.
The other way, every full-resolution face is assigned its nearest coarse face and every
full-resolution vertex a barycentric position on the coarse surface, so results computed
on the coarse mesh can be viewed (``LearningMesh.lift_vertices``) or carried to full
resolution (``LearningMesh.lift_face_values``, e.g. per-face Jacobians).

Age in Anny: 0 = baby, 1/3 = child, 2/3 = young adult, 1 = elder (anny's anchors).
Gender in Anny: 0 = male, 1 = female.
"""
from __future__ import annotations

import dataclasses
import functools
import math
import os
import sys

import numpy as np

PHENOTYPE_LABELS = ("gender", "age", "muscle", "weight", "height", "proportions")
"""The six Anny phenotype parameters a `Body` sets (each in [0, 1]; missing ones are 0.5)."""

SPLITS = ("train", "unseen_shape")
"""Body splits: bodies seen in training, and held-out bodies (unseen shapes)."""

TOPOLOGIES = {
    "collapse3pc": "notoes_collapse3pc",
    "collapse5pc": "notoes_collapse5pc",
    "collapse10pc": "notoes_collapse10pc",
    "qslim2k": "qslim:2000",
}
"""Learning-resolution meshes: our name -> source. ``notoes_collapse*``: anny's decimated
bodies (``anny/data/topology/*.obj``; triangulated 734 / 1,226 / 2,454 faces).
``qslim:<m>``: an independent triangulation, libigl's QSlim decimation of Anny's body
surface (template, eyes and tongue left out) to m faces."""


@dataclasses.dataclass(frozen=True)
class Body:
    """One character: an Anny phenotype on one learning-resolution mesh.

    Attributes
    ----------
    name : str
        Unique name, used in file names and the manifest.
    phenotype : dict
        Anny phenotype values in [0, 1], keys from `PHENOTYPE_LABELS` (missing keys: 0.5).
    split : str
        ``"train"`` or ``"unseen_shape"``.
    topology : str
        Learning mesh, a key of `TOPOLOGIES`. A body on a mesh other than the training one
        is "another triangulation with ground truth".
    description : str
        One line for tables.
    """

    name: str
    phenotype: dict
    split: str = "train"
    topology: str = "collapse10pc"
    description: str = ""

    def __post_init__(self):
        if not isinstance(self.name, str) or not self.name:
            raise ValueError(f"name must be a non-empty string, got {self.name!r}")
        if not isinstance(self.phenotype, dict):
            raise TypeError(f"phenotype must be a dict, got {type(self.phenotype).__name__}")
        for key, value in self.phenotype.items():
            if key not in PHENOTYPE_LABELS:
                raise ValueError(
                    f"phenotype key must be one of {PHENOTYPE_LABELS}, got {key!r}"
                )
            if not (isinstance(value, (int, float)) and 0.0 <= float(value) <= 1.0):
                raise ValueError(f"phenotype[{key!r}] must be a number in [0, 1], got {value!r}")
        if self.split not in SPLITS:
            raise ValueError(f"split must be one of {SPLITS}, got {self.split!r}")
        if self.topology not in TOPOLOGIES:
            raise ValueError(f"topology must be one of {tuple(TOPOLOGIES)}, got {self.topology!r}")

    def full_phenotype(self) -> dict:
        """All six phenotype values (defaults 0.5 filled in), as floats."""
        return {k: float(self.phenotype.get(k, 0.5)) for k in PHENOTYPE_LABELS}


MALE, FEMALE = 0.0, 1.0
"""Anny's ``gender`` phenotype: 0 is male, 1 is female (checked by rendering)."""


def _adult(gender, **kw):
    return {"gender": gender, "age": 2 / 3, **kw}


TRAIN_BODIES = (
    Body("f_average", _adult(FEMALE), description="adult woman, average build"),
    Body("m_average", _adult(MALE), description="adult man, average build"),
    Body("f_slim_tall", _adult(0.9, weight=0.25, height=0.75), description="slim, tallish woman"),
    Body("m_muscular", _adult(0.1, muscle=0.9, weight=0.6), description="muscular man"),
    Body("f_curvy", _adult(0.8, weight=0.75, proportions=0.8), description="curvy woman"),
    Body("m_lean_short", _adult(0.2, muscle=0.3, weight=0.3, height=0.3),
         description="lean, shortish man"),
    Body("n_teen", {"gender": 0.5, "age": 0.5}, description="androgynous teenager"),
    Body("m_older_heavy", {"gender": MALE, "age": 0.85, "weight": 0.7, "muscle": 0.4},
         description="older, heavier man"),
    Body("f_athletic", _adult(0.7, muscle=0.75, weight=0.45, proportions=0.3),
         description="athletic woman"),
    Body("m_tallish_slim", _adult(0.3, weight=0.2, height=0.65, proportions=0.6),
         description="slim, tallish man"),
)
"""Training bodies: a spread over gender, age, muscle, weight, height and proportions."""

UNSEEN_BODIES = (
    Body("child", {"gender": 0.5, "age": 0.3}, "unseen_shape", description="child (extreme age)"),
    Body("elder", {"gender": FEMALE, "age": 1.0, "muscle": 0.2}, "unseen_shape",
         description="elderly woman"),
    Body("heavy", _adult(0.4, weight=1.0, muscle=0.2), "unseen_shape",
         description="very heavy body"),
    Body("very_tall", _adult(MALE, height=1.0, weight=0.4), "unseen_shape",
         description="very tall man"),
    Body("very_short", _adult(FEMALE, height=0.0), "unseen_shape",
         description="very short woman"),
    Body("m_average_coarse", _adult(MALE, muscle=0.6), "unseen_shape", topology="collapse5pc",
         description="adult man on another triangulation (1,226 faces)"),
    Body("heavy_coarse", _adult(0.6, weight=0.9), "unseen_shape", topology="collapse5pc",
         description="heavy woman on another triangulation (1,226 faces)"),
    Body("f_athletic_qslim", _adult(0.8, muscle=0.7, weight=0.4, height=0.6), "unseen_shape",
         topology="qslim2k",
         description="athletic woman on an independent triangulation (QSlim, 2,000 faces)"),
)
"""Held-out bodies (unseen shapes): extremes, and bodies on another triangulation."""

ALL_BODIES = TRAIN_BODIES + UNSEEN_BODIES


def list_bodies(split: str | None = None) -> list[Body]:
    """The predefined bodies, optionally only those of one split (``"train"``, ``"unseen_shape"``)."""
    if split is not None and split not in SPLITS:
        raise ValueError(f"split must be None or one of {SPLITS}, got {split!r}")
    return [b for b in ALL_BODIES if split is None or b.split == split]


def get_body(name: str) -> Body:
    """The predefined body called ``name`` (see `list_bodies`)."""
    for body in ALL_BODIES:
        if body.name == name:
            return body
    raise ValueError(f"name must be one of {[b.name for b in ALL_BODIES]}, got {name!r}")


# ----------------------------------------------------------------------------- Anny model


def _quiet_warp() -> None:
    """Initialise warp (anny's skinning backend) without its banner and, on machines
    without a GPU, without the CUDA-driver warning its C library prints to stderr (so that
    notebook cells stay free of warnings). Real errors still raise."""
    try:
        import warp
    except ImportError:
        return
    warp.config.log_level = max(warp.config.log_level, warp.LOG_WARNING)
    sys.stderr.flush()
    saved, devnull = os.dup(2), os.open(os.devnull, os.O_WRONLY)
    try:
        os.dup2(devnull, 2)
        warp.init()
    finally:
        os.dup2(saved, 2)
        os.close(saved)
        os.close(devnull)


@functools.lru_cache(maxsize=4)
def anny_model(topology: str = "anny"):
    """The Anny model (cached per process), rig ``anny``, the six phenotypes, float64.

    The first call ever builds the model data (about 3 minutes on 2 CPU cores) and caches it
    under ``ANNY_CACHE_DIR`` (default ``~/.cache/anny``); later processes load it in seconds.

    Parameters
    ----------
    topology : str
        Anny topology name (``"anny"``: 13,718 vertices, 27,420 faces).
    """
    if not isinstance(topology, str):
        raise TypeError(f"topology must be a str, got {type(topology).__name__}")
    import warnings

    _quiet_warp()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        import anny

        model = anny.Anny(topology=topology)
    model.eval()
    for p in model.parameters():
        p.requires_grad_(False)
    return model


def rest_full(phenotype: dict, model=None) -> np.ndarray:
    """Full-resolution rest vertices of one phenotype.

    Parameters
    ----------
    phenotype : dict
        Phenotype values (keys from `PHENOTYPE_LABELS`, missing ones 0.5).
    model : anny.Anny, optional
        Defaults to `anny_model()`.

    Returns
    -------
    V : (n_full, 3) float64 array
        Rest vertices in metres, z up, facing -y, root at the origin.
    """
    model = anny_model() if model is None else model
    return rest_outputs(model, phenotype)[0].copy()


def rest_outputs(model, phenotype: dict) -> tuple[np.ndarray, np.ndarray]:
    """Full-resolution rest vertices (n_full, 3) and bone heads (nb, 3), float64, read-only,
    of one phenotype: one model evaluation per (model, phenotype), shared by the build's
    rest meshes and the soft-tissue parameters (a build asks for each body's rest mesh
    once per sequence)."""
    return _rest_outputs(model, tuple(sorted((k, float(v)) for k, v in phenotype.items())))


@functools.lru_cache(maxsize=64)
def _rest_outputs(model, phenotype: tuple):
    import torch

    kwargs = {k: torch.tensor([v], dtype=torch.float64) for k, v in phenotype}
    with torch.no_grad():
        out = model(phenotype_kwargs=kwargs)
    arrays = tuple(out[k][0].double().cpu().numpy() for k in ("rest_vertices", "rest_bone_heads"))
    for a in arrays:
        a.flags.writeable = False
    return arrays


def full_faces(model=None) -> np.ndarray:
    """Full-resolution triangles (m_full, 3) int64 of the Anny model."""
    model = anny_model() if model is None else model
    return model.faces.cpu().numpy().astype(np.int64)


# ----------------------------------------------------------------------------- learning mesh


@dataclasses.dataclass
class LearningMesh:
    """A coarse mesh with its correspondence to Anny's full resolution.

    Attributes
    ----------
    name : str
        Key of `TOPOLOGIES`.
    faces : (m, 3) int64 array
        Coarse triangles (outward orientation, like Anny's).
    vertex_source : (n, 3) int64 array
        For each coarse vertex, the three full-resolution vertices it is interpolated from.
    vertex_weights : (n, 3) float64 array
        Their barycentric weights (rows sum to 1).
    full_faces : (m_full, 3) int64 array
        Anny's full-resolution triangles.
    face_parent : (m_full,) int64 array
        For each full-resolution face, the coarse face nearest to its centroid at rest.
    lift_source : (n_full, 3) int64 array
        For each full-resolution vertex, the three coarse vertices of its closest point on
        the coarse rest surface.
    lift_weights : (n_full, 3) float64 array
        Barycentric weights of that closest point.
    """

    name: str
    faces: np.ndarray
    vertex_source: np.ndarray
    vertex_weights: np.ndarray
    full_faces: np.ndarray
    face_parent: np.ndarray
    lift_source: np.ndarray
    lift_weights: np.ndarray

    @property
    def n_vertices(self) -> int:
        return int(self.vertex_source.shape[0])

    @property
    def n_faces(self) -> int:
        return int(self.faces.shape[0])

    @property
    def n_full_vertices(self) -> int:
        return int(self.lift_source.shape[0])

    def from_full(self, full_vertices: np.ndarray) -> np.ndarray:
        """Coarse vertices from full-resolution ones (exact for any Anny body and pose).

        Parameters
        ----------
        full_vertices : (..., n_full, 3) array

        Returns
        -------
        (..., n, 3) array, same dtype.
        """
        full_vertices = np.asarray(full_vertices)
        if full_vertices.ndim < 2 or full_vertices.shape[-2:] != (self.n_full_vertices, 3):
            raise ValueError(
                f"full_vertices must have shape (..., {self.n_full_vertices}, 3), "
                f"got {full_vertices.shape}"
            )
        w = self.vertex_weights.astype(full_vertices.dtype)
        gathered = full_vertices[..., self.vertex_source, :]  # (..., n, 3, 3)
        return np.einsum("...nkd,nk->...nd", gathered, w)

    def lift_vertices(self, vertices: np.ndarray) -> np.ndarray:
        """Full-resolution vertices interpolated from coarse ones (for viewing).

        Parameters
        ----------
        vertices : (..., n, 3) array

        Returns
        -------
        (..., n_full, 3) array.
        """
        vertices = np.asarray(vertices)
        if vertices.ndim < 2 or vertices.shape[-2:] != (self.n_vertices, 3):
            raise ValueError(
                f"vertices must have shape (..., {self.n_vertices}, 3), got {vertices.shape}"
            )
        w = self.lift_weights.astype(vertices.dtype)
        return np.einsum("...nkd,nk->...nd", vertices[..., self.lift_source, :], w)

    def lift_face_values(self, values: np.ndarray) -> np.ndarray:
        """Per-face values on the coarse mesh carried to the full-resolution faces.

        Parameters
        ----------
        values : (m, ...) array, the face axis first, e.g. (m, 3, 3) Jacobians.

        Returns
        -------
        (m_full, ...) array: each full face takes its parent coarse face's value.
        """
        values = np.asarray(values)
        if values.ndim < 1 or values.shape[0] != self.n_faces:
            raise ValueError(
                f"values must have shape ({self.n_faces}, ...), got {values.shape}"
            )
        return values[self.face_parent]

    def to_arrays(self) -> dict:
        """The arrays, keyed by field name (for ``np.savez``)."""
        return {f.name: getattr(self, f.name) for f in dataclasses.fields(self) if f.name != "name"}

    @classmethod
    def from_arrays(cls, name: str, arrays) -> LearningMesh:
        """Inverse of `to_arrays`."""
        fields = [f.name for f in dataclasses.fields(cls) if f.name != "name"]
        missing = [k for k in fields if k not in arrays]
        if missing:
            raise ValueError(f"arrays is missing the keys {missing}")
        return cls(name=name, **{k: np.asarray(arrays[k]) for k in fields})


def _load_obj_polygons(path: str):
    """Vertices (y up, as stored) and polygon index lists of a Wavefront OBJ file."""
    vertices, polygons = [], []
    with open(path) as fh:
        for line in fh:
            if line.startswith("v "):
                vertices.append([float(x) for x in line.split()[1:4]])
            elif line.startswith("f "):
                polygons.append([int(tok.split("/")[0]) - 1 for tok in line.split()[1:]])
    return np.asarray(vertices, dtype=np.float64), polygons


def _triangulate(vertices: np.ndarray, polygons) -> np.ndarray:
    """Fan-free triangulation: quads split along their shorter diagonal."""
    tris = []
    for poly in polygons:
        if len(poly) == 3:
            tris.append(poly)
        elif len(poly) == 4:
            a, b, c, d = poly
            if np.sum((vertices[a] - vertices[c]) ** 2) <= np.sum((vertices[b] - vertices[d]) ** 2):
                tris += [[a, b, c], [a, c, d]]
            else:
                tris += [[a, b, d], [b, c, d]]
        else:
            tris += [[poly[0], poly[i], poly[i + 1]] for i in range(1, len(poly) - 1)]
    return np.asarray(tris, dtype=np.int64)


def _barycentric(points, a, b, c):
    """Barycentric weights (k, 3) of points (k, 3) in triangles (a, b, c), each (k, 3)."""
    v0, v1, v2 = b - a, c - a, points - a
    d00 = np.einsum("ij,ij->i", v0, v0)
    d01 = np.einsum("ij,ij->i", v0, v1)
    d11 = np.einsum("ij,ij->i", v1, v1)
    d20 = np.einsum("ij,ij->i", v2, v0)
    d21 = np.einsum("ij,ij->i", v2, v1)
    denom = d00 * d11 - d01 * d01
    v = (d11 * d20 - d01 * d21) / denom
    w = (d00 * d21 - d01 * d20) / denom
    bary = np.stack([1.0 - v - w, v, w], axis=1)
    bary = np.clip(bary, 0.0, 1.0)
    return bary / bary.sum(axis=1, keepdims=True)


def closest_point_correspondence(points, vertices, faces):
    """Closest point on a triangle mesh, as (vertex indices, barycentric weights, distance).

    Parameters
    ----------
    points : (k, 3) array
    vertices : (n, 3) array
    faces : (m, 3) int array

    Returns
    -------
    source : (k, 3) int64 array
        The vertices of the closest face of each point.
    weights : (k, 3) float64 array
        Barycentric weights of the closest point.
    distance : (k,) float64 array
        Distance to the surface.
    face : (k,) int64 array
        Index of the closest face.
    """
    import igl

    points = np.ascontiguousarray(points, dtype=np.float64)
    vertices = np.ascontiguousarray(vertices, dtype=np.float64)
    faces = np.ascontiguousarray(faces, dtype=np.int64)
    sq, face, closest = igl.point_mesh_squared_distance(points, vertices, faces)
    face = np.asarray(face, dtype=np.int64)
    tri = faces[face]
    weights = _barycentric(closest, vertices[tri[:, 0]], vertices[tri[:, 1]], vertices[tri[:, 2]])
    return tri, weights, np.sqrt(np.maximum(sq, 0.0)), face


def _largest_component_faces(faces: np.ndarray, n: int) -> np.ndarray:
    """Indices of the faces in the largest connected component (the body, not eyes/tongue)."""
    import scipy.sparse
    import scipy.sparse.csgraph

    rows = np.concatenate([faces[:, 0], faces[:, 1], faces[:, 2]])
    cols = np.concatenate([faces[:, 1], faces[:, 2], faces[:, 0]])
    adj = scipy.sparse.coo_matrix((np.ones(rows.size), (rows, cols)), shape=(n, n))
    _, labels = scipy.sparse.csgraph.connected_components(adj, directed=False)
    counts = np.bincount(labels[faces[:, 0]])
    return np.flatnonzero(labels[faces[:, 0]] == np.argmax(counts))


def _coarse_source(source: str, template: np.ndarray, body_faces: np.ndarray):
    """Coarse vertices (z up, near the template surface) and triangles of a `TOPOLOGIES` source."""
    if source.startswith("qslim:"):
        import igl

        used = np.unique(body_faces)
        remap = np.full(template.shape[0], -1, dtype=np.int64)
        remap[used] = np.arange(used.size)
        out = igl.qslim(template[used], remap[body_faces], int(source.split(":")[1]))
        return np.asarray(out[0], dtype=np.float64), np.asarray(out[1], dtype=np.int64)
    import anny

    path = os.path.join(os.path.dirname(anny.__file__), "data", "topology", source + ".obj")
    if not os.path.exists(path):
        raise FileNotFoundError(f"anny's decimated mesh is missing: {path}")
    coarse_yup, polygons = _load_obj_polygons(path)
    # OBJ files are y up; anny rotates them by +90 degrees about x into its z-up frame.
    c, s = math.cos(math.pi / 2), math.sin(math.pi / 2)
    rot = np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])
    coarse = coarse_yup @ rot.T
    return coarse, _triangulate(coarse, polygons)


@functools.lru_cache(maxsize=8)
def learning_mesh(name: str = "collapse10pc") -> LearningMesh:
    """Build (once per process) a learning-resolution mesh and its correspondence.

    Parameters
    ----------
    name : str
        Key of `TOPOLOGIES`.

    Returns
    -------
    LearningMesh
    """
    if name not in TOPOLOGIES:
        raise ValueError(f"name must be one of {tuple(TOPOLOGIES)}, got {name!r}")
    model = anny_model()
    template = model.template_vertices.double().cpu().numpy()  # (n_full, 3)
    ffaces = full_faces(model)
    body = _largest_component_faces(ffaces, template.shape[0])
    coarse, faces = _coarse_source(TOPOLOGIES[name], template, ffaces[body])

    # Coarse vertex -> closest point on the full body surface (not on the eyes or tongue).
    source, weights, dist, _ = closest_point_correspondence(coarse, template, ffaces[body])
    if dist.max() > 0.02:
        raise RuntimeError(f"{name}: coarse mesh is {dist.max():.3f} m off the Anny template")
    coarse_on_surface = np.einsum("nkd,nk->nd", template[source], weights)

    # Match the orientation of Anny's faces: compare normals with the nearest full faces.
    fn = np.cross(coarse_on_surface[faces[:, 1]] - coarse_on_surface[faces[:, 0]],
                  coarse_on_surface[faces[:, 2]] - coarse_on_surface[faces[:, 0]])
    centroids = coarse_on_surface[faces].mean(axis=1)
    _, _, _, near = closest_point_correspondence(centroids, template, ffaces[body])
    tf = ffaces[body][near]
    tn = np.cross(template[tf[:, 1]] - template[tf[:, 0]], template[tf[:, 2]] - template[tf[:, 0]])
    if np.mean(np.einsum("ij,ij->i", fn, tn) > 0) < 0.5:
        faces = faces[:, [0, 2, 1]]

    # Full face -> nearest coarse face; full vertex -> closest point on the coarse surface.
    fcent = template[ffaces].mean(axis=1)
    _, _, _, face_parent = closest_point_correspondence(fcent, coarse_on_surface, faces)
    lift_source, lift_weights, _, _ = closest_point_correspondence(template, coarse_on_surface, faces)
    return LearningMesh(
        name=name,
        faces=faces,
        vertex_source=source,
        vertex_weights=weights,
        full_faces=ffaces,
        face_parent=face_parent,
        lift_source=lift_source,
        lift_weights=lift_weights,
    )


def rest_coarse(body: Body, model=None) -> np.ndarray:
    """Rest vertices (n, 3) float64 of a body on its learning mesh."""
    if not isinstance(body, Body):
        raise TypeError(f"body must be a Body, got {type(body).__name__}")
    return learning_mesh(body.topology).from_full(rest_full(body.full_phenotype(), model))
