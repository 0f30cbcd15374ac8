"""Keypoints: centroids of annotated faces, their transfer to other meshes, 2D projection.

The template annotation (``assets/anny_keypoints.json``, written once by
``python -m data_tools.annotate``) lists, for each of the K = 23 keypoints in
`KEYPOINT_NAMES`, a set of faces of Anny's full-resolution mesh. A keypoint on a posed mesh
is the mean of the centroids of its faces, so it moves with the surface and needs no rig.

Other meshes get the annotation by surface correspondence: after aligning the rest meshes,
each annotated face is replaced by the face of the other mesh closest to its centroid
(`transfer_annotation`).

2D keypoints come from a pinhole `Camera` (`project`), and noisy 2D tracks can be smoothed
with a Savitzky-Golay filter (`smooth_keypoints_2d`).
"""
from __future__ import annotations

import dataclasses
import functools
import json
import os

import numpy as np

from smf_lite.io.keypoints import HUMANOID_BONES

ASSET = os.path.join(os.path.dirname(__file__), "assets", "anny_keypoints.json")

KEYPOINT_NAMES = (
    "pelvis", "spine", "chest", "neck", "head",
    "shoulder.L", "elbow.L", "wrist.L", "hand.L", "hip.L", "knee.L", "ankle.L", "toe.L", "heel.L",
    "shoulder.R", "elbow.R", "wrist.R", "hand.R", "hip.R", "knee.R", "ankle.R", "toe.R", "heel.R",
)
"""Keypoint order (K = 23). ``.L`` is the body's own left (+x in Anny's rest frame)."""

SKELETON = HUMANOID_BONES
"""Pairs of keypoint names to draw as lines (a stick figure): the bone tree of
:data:`smf_lite.io.keypoints.HUMANOID_BONES`, the keypoint rig's."""


def skeleton_indices() -> np.ndarray:
    """`SKELETON` as (E, 2) int indices into `KEYPOINT_NAMES`."""
    return np.array([[KEYPOINT_NAMES.index(a), KEYPOINT_NAMES.index(b)] for a, b in SKELETON])


def face_labels(annotation: KeypointAnnotation) -> np.ndarray:
    """(m,) float array: the keypoint index of each annotated face, NaN elsewhere (for
    colouring a mesh by its annotation; a face in several sets keeps the last)."""
    labels = np.full(annotation.n_faces, np.nan)
    for k, f in enumerate(annotation.faces):
        labels[f] = k
    return labels


@dataclasses.dataclass(frozen=True)
class KeypointAnnotation:
    """Faces of each keypoint on one mesh.

    Attributes
    ----------
    names : tuple of str, length K
    faces : tuple of (L_k,) int64 arrays
        Face indices of keypoint k (into the mesh's (m, 3) faces).
    n_faces : int
        Number of faces m of the mesh the annotation belongs to.
    """

    names: tuple
    faces: tuple
    n_faces: int

    def __post_init__(self):
        if len(self.names) != len(self.faces):
            raise ValueError(
                f"names and faces must have the same length, got {len(self.names)} and "
                f"{len(self.faces)}"
            )
        for name, f in zip(self.names, self.faces):
            f = np.asarray(f)
            if f.ndim != 1 or f.size == 0:
                raise ValueError(f"faces of keypoint {name!r} must be a non-empty 1D array")
            if f.min() < 0 or f.max() >= self.n_faces:
                raise ValueError(
                    f"faces of keypoint {name!r} must index [0, {self.n_faces}), "
                    f"got range [{f.min()}, {f.max()}]"
                )

    @property
    def K(self) -> int:
        return len(self.names)

    def padded(self) -> np.ndarray:
        """(K, L_max) int64 face indices, padded with -1 (for storing in .npz files)."""
        L = max(len(f) for f in self.faces)
        out = np.full((self.K, L), -1, dtype=np.int64)
        for k, f in enumerate(self.faces):
            out[k, : len(f)] = f
        return out

    @classmethod
    def from_padded(cls, padded: np.ndarray, n_faces: int, names=KEYPOINT_NAMES):
        """Inverse of `padded`."""
        padded = np.asarray(padded)
        if padded.ndim != 2 or padded.shape[0] != len(names):
            raise ValueError(
                f"padded must have shape ({len(names)}, L), got {padded.shape}"
            )
        faces = tuple(row[row >= 0].astype(np.int64) for row in padded)
        return cls(names=tuple(names), faces=faces, n_faces=int(n_faces))


@functools.lru_cache(maxsize=1)
def template_annotation(path: str = ASSET) -> KeypointAnnotation:
    """The committed annotation of Anny's full-resolution template (m_full = 27,420 faces)."""
    if not os.path.exists(path):
        raise FileNotFoundError(
            f"keypoint annotation not found: {path} (regenerate it with "
            "`python -m data_tools.annotate`)"
        )
    with open(path) as fh:
        data = json.load(fh)
    names = tuple(kp["name"] for kp in data["keypoints"])
    if names != KEYPOINT_NAMES:
        raise ValueError(f"{path}: keypoint names {names} differ from KEYPOINT_NAMES")
    faces = tuple(np.asarray(kp["faces"], dtype=np.int64) for kp in data["keypoints"])
    return KeypointAnnotation(names=names, faces=faces, n_faces=int(data["n_faces"]))


def keypoints_from_faces(vertices, faces, annotation: KeypointAnnotation) -> np.ndarray:
    """Keypoints as centroids of their annotated faces.

    Parameters
    ----------
    vertices : (..., n, 3) array
        One mesh or a sequence (T, n, 3).
    faces : (m, 3) int array
    annotation : KeypointAnnotation
        Annotation on this mesh (``annotation.n_faces == m``).

    Returns
    -------
    (..., K, 3) array: keypoint k is the mean over its faces f of (v_f0 + v_f1 + v_f2) / 3.
    """
    vertices = np.asarray(vertices)
    faces = np.asarray(faces)
    if vertices.ndim < 2 or vertices.shape[-1] != 3:
        raise ValueError(f"vertices must have shape (..., n, 3), got {vertices.shape}")
    if faces.ndim != 2 or faces.shape[1] != 3:
        raise ValueError(f"faces must have shape (m, 3), got {faces.shape}")
    if annotation.n_faces != faces.shape[0]:
        raise ValueError(
            f"annotation is for a mesh with {annotation.n_faces} faces, faces has {faces.shape[0]}"
        )
    out = []
    for f in annotation.faces:
        tri = faces[f]  # (L, 3)
        corners = vertices[..., tri.reshape(-1), :]  # (..., 3L, 3)
        out.append(corners.mean(axis=-2))
    return np.stack(out, axis=-2)


def align_rest(vertices, reference) -> np.ndarray:
    """Translate and uniformly scale a rest mesh onto a reference rest mesh.

    Matches the bounding-box centre and the height (z extent). Both meshes must be in the
    same frame convention (z up, facing -y), as all Anny meshes are.

    Parameters
    ----------
    vertices : (n, 3) array
    reference : (n_ref, 3) array

    Returns
    -------
    (n, 3) float64 array
    """
    vertices = np.asarray(vertices, dtype=np.float64)
    reference = np.asarray(reference, dtype=np.float64)
    for arg, a in (("vertices", vertices), ("reference", reference)):
        if a.ndim != 2 or a.shape[1] != 3:
            raise ValueError(f"{arg} must have shape (n, 3), got {a.shape}")
    c = 0.5 * (vertices.min(0) + vertices.max(0))
    cr = 0.5 * (reference.min(0) + reference.max(0))
    s = np.ptp(reference[:, 2]) / np.ptp(vertices[:, 2])
    return (vertices - c) * s + cr


def transfer_annotation(annotation: KeypointAnnotation, src_vertices, src_faces,
                        dst_vertices, dst_faces, align: bool = True) -> KeypointAnnotation:
    """Carry an annotation to another triangulation by closest-point correspondence.

    Parameters
    ----------
    annotation : KeypointAnnotation
        On the source mesh.
    src_vertices : (n_s, 3) array
        Source rest vertices.
    src_faces : (m_s, 3) int array
    dst_vertices : (n_d, 3) array
        Destination rest vertices (same rest pose).
    dst_faces : (m_d, 3) int array
    align : bool
        First align the destination onto the source with `align_rest`.

    Returns
    -------
    KeypointAnnotation
        On the destination mesh: for each keypoint the distinct destination faces closest
        to the centroids of its source faces.
    """
    from data_tools.bodies import closest_point_correspondence

    src_vertices = np.asarray(src_vertices, dtype=np.float64)
    src_faces = np.asarray(src_faces, dtype=np.int64)
    dst_vertices = np.asarray(dst_vertices, dtype=np.float64)
    dst_faces = np.asarray(dst_faces, dtype=np.int64)
    if annotation.n_faces != src_faces.shape[0]:
        raise ValueError(
            f"annotation is for {annotation.n_faces} faces, src_faces has {src_faces.shape[0]}"
        )
    if align:
        dst_vertices = align_rest(dst_vertices, src_vertices)
    centroids = src_vertices[src_faces].mean(axis=1)
    faces = []
    for f in annotation.faces:
        _, _, _, nearest = closest_point_correspondence(centroids[f], dst_vertices, dst_faces)
        faces.append(np.unique(nearest))
    return KeypointAnnotation(names=annotation.names, faces=tuple(faces),
                              n_faces=int(dst_faces.shape[0]))


def learning_annotation(mesh) -> KeypointAnnotation:
    """The template annotation on a `data_tools.bodies.LearningMesh`.

    Each annotated full-resolution face is replaced by its parent coarse face
    (``mesh.face_parent``: the coarse face closest to it on the aligned rest surfaces).
    """
    ann = template_annotation()
    if mesh.face_parent.shape[0] != ann.n_faces:
        raise ValueError(
            f"mesh.face_parent must have {ann.n_faces} entries, got {mesh.face_parent.shape[0]}"
        )
    faces = tuple(np.unique(mesh.face_parent[f]) for f in ann.faces)
    return KeypointAnnotation(names=ann.names, faces=faces, n_faces=mesh.n_faces)


# ----------------------------------------------------------------------------- camera


@dataclasses.dataclass(frozen=True)
class Camera:
    """A pinhole camera.

    Attributes
    ----------
    position : (3,) tuple
        Camera centre, metres, world frame.
    target : (3,) tuple
        Point it looks at (on the optical axis).
    up : (3,) tuple
        World up direction (z).
    focal : float
        Focal length in pixels (same for both axes, no skew, no distortion).
    width, height : int
        Image size in pixels; the principal point is the image centre.

    Pixel coordinates: u to the right, v down, origin at the top-left corner of the image.
    """

    position: tuple
    target: tuple
    up: tuple = (0.0, 0.0, 1.0)
    focal: float = 800.0
    width: int = 512
    height: int = 512

    def rotation(self) -> np.ndarray:
        """(3, 3) world-to-camera rotation; camera axes x right, y down, z forward."""
        forward = np.asarray(self.target, float) - np.asarray(self.position, float)
        forward /= np.linalg.norm(forward)
        right = np.cross(forward, np.asarray(self.up, float))
        right /= np.linalg.norm(right)
        down = np.cross(forward, right)
        return np.stack([right, down, forward])

    def to_array(self) -> np.ndarray:
        """(12,) float64: position, target, up, focal, width, height."""
        return np.concatenate([self.position, self.target, self.up,
                               [self.focal, self.width, self.height]]).astype(np.float64)

    @classmethod
    def from_array(cls, a) -> Camera:
        a = np.asarray(a, dtype=np.float64)
        if a.shape != (12,):
            raise ValueError(f"a must have shape (12,), got {a.shape}")
        return cls(tuple(a[0:3]), tuple(a[3:6]), tuple(a[6:9]), float(a[9]), int(a[10]),
                   int(a[11]))


def default_camera(keypoints, azimuth_deg: float = 20.0, elevation_deg: float = 5.0,
                   min_distance: float = 3.0, focal: float = 800.0, size: int = 512,
                   fill: float = 0.9) -> Camera:
    """The dataset's camera for one sequence.

    It looks at the centre of the bounding box of all keypoints over the sequence, from
    the body's front (-y), turned ``azimuth_deg`` towards +x and raised ``elevation_deg``;
    its distance is the smallest (>= ``min_distance``, in steps of 2%) at which every
    keypoint of every frame projects into the central ``fill`` fraction of the image.

    Parameters
    ----------
    keypoints : (T, K, 3) or (K, 3) array
    azimuth_deg, elevation_deg : float
        View direction.
    min_distance : float
        Metres.
    focal : float
        Pixels.
    size : int
        Square image side, pixels.
    fill : float
        In (0, 1]: fraction of the image the keypoints may use.

    Returns
    -------
    Camera
    """
    kp = np.asarray(keypoints, dtype=np.float64).reshape(-1, 3)
    if kp.shape[0] == 0 or not np.isfinite(kp).all():
        raise ValueError("keypoints must be a non-empty array of finite points")
    if not 0 < fill <= 1:
        raise ValueError(f"fill must be in (0, 1], got {fill}")
    lo, hi = kp.min(0), kp.max(0)
    target = 0.5 * (lo + hi)
    az, el = np.radians(azimuth_deg), np.radians(elevation_deg)
    direction = np.array([np.sin(az) * np.cos(el), -np.cos(az) * np.cos(el), np.sin(el)])
    margin = 0.5 * size * (1.0 - fill)
    distance = min_distance
    for _ in range(400):
        cam = Camera(tuple(target + distance * direction), tuple(target), focal=float(focal),
                     width=int(size), height=int(size))
        depth = (kp - np.asarray(cam.position)) @ cam.rotation()[2]
        if depth.min() > 0.1:
            uv = project(kp, cam)
            if uv.min() >= margin and uv.max() <= size - margin:
                return cam
        distance *= 1.02
    raise ValueError("keypoints do not fit any camera distance (spread over > 1 km?)")


def project(points, camera: Camera) -> np.ndarray:
    """Pinhole projection to pixel coordinates.

    Parameters
    ----------
    points : (..., 3) array, world frame
    camera : Camera

    Returns
    -------
    (..., 2) array: u = f x_c / z_c + width / 2, v = f y_c / z_c + height / 2.
    """
    points = np.asarray(points, dtype=np.float64)
    if points.shape[-1] != 3:
        raise ValueError(f"points must have shape (..., 3), got {points.shape}")
    pc = (points - np.asarray(camera.position)) @ camera.rotation().T  # (..., 3)
    if np.any(pc[..., 2] <= 1e-6):
        raise ValueError("points must lie in front of the camera (positive depth)")
    u = camera.focal * pc[..., 0] / pc[..., 2] + 0.5 * camera.width
    v = camera.focal * pc[..., 1] / pc[..., 2] + 0.5 * camera.height
    return np.stack([u, v], axis=-1)


def add_noise_2d(keypoints_2d, sigma_px: float, seed: int = 0) -> np.ndarray:
    """Gaussian pixel noise (standard deviation ``sigma_px``), seeded."""
    if sigma_px < 0:
        raise ValueError(f"sigma_px must be >= 0, got {sigma_px}")
    rng = np.random.default_rng(seed)
    kp = np.asarray(keypoints_2d, dtype=np.float64)
    return kp + rng.normal(scale=sigma_px, size=kp.shape)


def smooth_keypoints_2d(keypoints_2d, window: int = 9, polyorder: int = 2) -> np.ndarray:
    """Savitzky-Golay smoothing along time.

    Parameters
    ----------
    keypoints_2d : (T, K, D) array
    window : int
        Odd window length in frames (shrunk to the largest odd number <= T if T is shorter).
    polyorder : int
        Polynomial order, < window.

    Returns
    -------
    (T, K, D) array
    """
    from scipy.signal import savgol_filter

    kp = np.asarray(keypoints_2d, dtype=np.float64)
    if kp.ndim != 3:
        raise ValueError(f"keypoints_2d must have shape (T, K, D), got {kp.shape}")
    if window < 3 or window % 2 == 0:
        raise ValueError(f"window must be an odd integer >= 3, got {window}")
    T = kp.shape[0]
    w = min(window, T if T % 2 == 1 else T - 1)
    if w <= polyorder:
        return kp.copy()
    return savgol_filter(kp, window_length=w, polyorder=polyorder, axis=0, mode="interp")
