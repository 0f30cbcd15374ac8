"""The learning-resolution mesh of a user's mesh: decimate it, and give every face a parent.

f_D was trained on meshes of a few thousand faces (:data:`LEARNING_FACES`); an artist's
character has 20k-80k vertices (40k-160k faces). Running f_D on every face of such a mesh
is slow and memory-hungry, and it is outside what the network saw. The coarse-to-fine
trick (:mod:`smf_lite.geometry.fine`) predicts on a coarse mesh and solves Poisson on the
fine one; :func:`coarse_mesh` builds that coarse mesh for any triangle mesh:

* each connected component is decimated with libigl's QSlim (``igl.qslim``) to a share
  of the face budget proportional to its area, but never below
  :data:`MIN_COMPONENT_FACES` (an eye or a button keeps a few faces; a component that
  small is kept as it is). QSlim keeps the shape (total area within 0.5% on the
  subdivided sample body). On a flat-shaded or midpoint-subdivided mesh, though, its
  quadric error is zero along whole planes and it can leave flat caps (a vertex on the
  opposite edge, quality ~1e-7) whose float32 Cholesky factor fails: a component whose
  QSlim result has a face below :data:`MIN_QUALITY` is decimated instead by
  shortest-edge collapse (``igl.decimate``: near-uniform triangles, but fine details go
  first, so the coarse body loses area and f_D does worse on it than on QSlim's);
* the coarse mesh is then translated so that its area-weighted centroid is the fine
  mesh's: SMF places that point (the model's ``anchor + offset``), and the fine mesh
  follows its coarse parents, so the fine mesh's own centroid lands there;
* every fine face's parent is the coarse face of the same component closest to its
  centroid (``igl.point_mesh_squared_distance``), unless that face's normal points the
  other way (an inner thigh whose nearest coarse face lies on the other leg, a thin
  sheet's back side): then the nearest coarse face, by centroid, among the 16 nearest
  whose normal agrees.

A mesh already at or below the budget is returned unchanged, with ``face_parent =
arange(m)``.
"""
from __future__ import annotations

import dataclasses

import numpy as np

from .mesh import connected_components, face_areas, face_normals, validate_mesh

__all__ = ["LEARNING_FACES", "MIN_COMPONENT_FACES", "CoarseMesh", "coarse_mesh"]

LEARNING_FACES = 2500
"""Default face budget of the coarse mesh. The dataset's learning meshes
(``data_tools.bodies.TOPOLOGIES``) have 734, 1,226, 2,000 and 2,454 faces, and the
shipped checkpoints were trained mostly on the 2,454-face one (which is also
``smf_lite/assets/sample_body.obj``): 2,500 puts a user's character at the densest
resolution f_D has seen, where its per-face features (WKS, eigenvectors) look most like
the training meshes'; ``benchmarks/large_mesh.py`` measures what a frame costs there."""

MIN_COMPONENT_FACES = 16
"""A connected component keeps at least this many faces (or all of its own, if fewer)."""

MIN_QUALITY = 1e-3
"""A decimation leaving a face of lower quality (4 sqrt(3) area / sum of squared edges; 1
for an equilateral triangle) is rejected (module docstring)."""

_CANDIDATES = 16  # coarse faces examined when the closest one faces the wrong way


@dataclasses.dataclass
class CoarseMesh:
    """A coarse (learning-resolution) mesh of a fine mesh.

    Attributes
    ----------
    vertices : (nc, 3) float64 array
    faces : (mc, 3) int64 array
    face_parent : (m,) int64 array, the coarse face of every fine face
    undecimated_faces : int, faces of the components above their share that could not be
        decimated (non-manifold edges) and are kept as they are
    """

    vertices: np.ndarray
    faces: np.ndarray
    face_parent: np.ndarray
    undecimated_faces: int = 0

    @property
    def n_faces(self) -> int:
        return int(self.faces.shape[0])


def _check(vertices, faces, n_faces) -> tuple[np.ndarray, np.ndarray]:
    if isinstance(n_faces, bool) or not isinstance(n_faces, (int, np.integer)) \
            or n_faces < MIN_COMPONENT_FACES:
        raise ValueError(f"coarse_mesh: n_faces should be an int >= {MIN_COMPONENT_FACES}, "
                         f"got {n_faces!r}")
    for name, x in (("vertices", vertices), ("faces", faces)):
        shape = tuple(x.shape) if hasattr(x, "shape") else np.shape(x)
        if len(shape) != 2 or shape[1] != 3 or shape[0] == 0:
            rows = "n" if name == "vertices" else "m"
            raise ValueError(f"coarse_mesh: {name} should have shape ({rows}, 3) with at "
                             f"least one row, got {shape}")
    try:
        return validate_mesh(vertices, faces, allow_nonmanifold=True)
    except (ValueError, TypeError) as exc:  # validate_mesh names them V and F
        msg = str(exc).replace("`V`", "vertices").replace("`F`", "faces")
        raise ValueError(f"coarse_mesh: {msg}") from None


def _quality(V: np.ndarray, F: np.ndarray) -> np.ndarray:
    """Per-face shape quality 4 sqrt(3) area / sum of squared edges: 1 equilateral, 0 flat."""
    e2 = ((V[F[:, [1, 2, 0]]] - V[F]) ** 2).sum(-1).sum(-1)
    return 4.0 * np.sqrt(3.0) * face_areas(V, F) / np.maximum(e2, np.finfo(float).tiny)


def _decimate(V: np.ndarray, F: np.ndarray, target: int):
    """Decimate one component to about ``target`` faces (module docstring: QSlim, or
    shortest-edge collapse where QSlim leaves a flat triangle); unused vertices dropped.
    Returns (vertices, faces, decimated): the component itself and False if neither gives
    a usable mesh (e.g. non-manifold edges, which both refuse)."""
    import igl

    used = np.unique(F)
    remap = np.full(V.shape[0], -1, dtype=np.int64)
    remap[used] = np.arange(used.size)
    Vc, Fc = V[used], remap[F]
    for method in (igl.qslim, igl.decimate):
        U, G = method(np.asfortranarray(Vc), np.asfortranarray(Fc.astype(np.int32)),
                      int(target))[:2]
        U, G = np.asarray(U, dtype=np.float64), np.asarray(G, dtype=np.int64)
        if G.shape[0] >= 4 and _quality(U, G).min() >= MIN_QUALITY:
            used = np.unique(G)
            remap = np.full(U.shape[0], -1, dtype=np.int64)
            remap[used] = np.arange(used.size)
            return U[used], remap[G], True
    return Vc, Fc, False


def _parents(V, F, Vc, Fc) -> np.ndarray:
    """Coarse face of every fine face of one component (module docstring)."""
    import igl
    from scipy.spatial import cKDTree

    cent = V[F].mean(1)
    _, parent, _ = igl.point_mesh_squared_distance(np.ascontiguousarray(cent),
                                                   np.ascontiguousarray(Vc),
                                                   np.ascontiguousarray(Fc))
    parent = np.asarray(parent, dtype=np.int64)
    n_fine, n_coarse = face_normals(V, F), face_normals(Vc, Fc)
    wrong = np.flatnonzero(np.einsum("ij,ij->i", n_fine, n_coarse[parent]) < 0.0)
    if wrong.size and Fc.shape[0] > 1:
        k = min(_CANDIDATES, Fc.shape[0])
        _, cand = cKDTree(Vc[Fc].mean(1)).query(cent[wrong], k=k)        # nearest first
        cand = cand.reshape(wrong.size, k)
        agree = np.einsum("rkd,rd->rk", n_coarse[cand], n_fine[wrong]) > 0.0
        ok = agree.any(1)
        first = np.argmax(agree, axis=1)
        parent[wrong[ok]] = cand[ok, first[ok]]
    return parent


def coarse_mesh(vertices, faces, n_faces: int = LEARNING_FACES) -> CoarseMesh:
    """The learning-resolution mesh of (vertices, faces) and every face's parent in it.

    Parameters
    ----------
    vertices : (n, 3) array or tensor; faces : (m, 3) int array or tensor
        The user's mesh (validated: finite, indices in range, no degenerate face, every
        vertex used; a component with non-manifold edges is kept undecimated).
    n_faces : int, default :data:`LEARNING_FACES`
        Face budget, shared among the connected components in proportion to their area
        (each keeps at least :data:`MIN_COMPONENT_FACES`, so the total may exceed it
        slightly on a mesh with many small parts).

    Returns
    -------
    CoarseMesh
        Coarse vertices (nc, 3) float64 (area-weighted centroid that of the fine mesh) and
        faces (mc, 3) int64 (each component's faces contiguous, components in the fine
        mesh's order) and ``face_parent`` (m,) int64 in ``[0, mc)``. A mesh with at most
        ``n_faces`` faces comes back unchanged.

    Raises
    ------
    ValueError
        One line naming the argument (``vertices``, ``faces`` or ``n_faces``).
    """
    V, F = _check(vertices, faces, n_faces)
    m = F.shape[0]
    if m <= n_faces:
        return CoarseMesh(V.copy(), F.copy(), np.arange(m, dtype=np.int64))
    n_comp, labels = connected_components(F, V.shape[0])
    face_label = labels[F[:, 0]]
    area = face_areas(V, F)
    comp_area = np.bincount(face_label, weights=area, minlength=n_comp)
    comp_faces = np.bincount(face_label, minlength=n_comp)
    target = np.maximum(MIN_COMPONENT_FACES,
                        np.rint(n_faces * comp_area / comp_area.sum())).astype(np.int64)
    parent = np.empty(m, dtype=np.int64)
    out_V, out_F, n_v, n_f, undecimated = [], [], 0, 0, 0
    for c in range(n_comp):
        idx = np.flatnonzero(face_label == c)
        Fi = F[idx]
        if comp_faces[c] <= target[c]:  # already coarse enough: keep it as it is
            used = np.unique(Fi)
            remap = np.full(V.shape[0], -1, dtype=np.int64)
            remap[used] = np.arange(used.size)
            Vc, Fc = V[used], remap[Fi]
            parent[idx] = n_f + np.arange(idx.size)
        else:
            Vc, Fc, decimated = _decimate(V, Fi, int(target[c]))
            parent[idx] = n_f + _parents(V, Fi, Vc, Fc)
            undecimated += 0 if decimated else int(idx.size)
        out_V.append(Vc)
        out_F.append(Fc + n_v)
        n_v += Vc.shape[0]
        n_f += Fc.shape[0]
    Vc, Fc = np.concatenate(out_V), np.concatenate(out_F)
    ac = face_areas(Vc, Fc)
    shift = (area @ V[F].mean(1)) / area.sum() - (ac @ Vc[Fc].mean(1)) / ac.sum()
    return CoarseMesh(Vc + shift, Fc, parent, undecimated)
