"""Triangle meshes as arrays: validation, connected components, per-face quantities.

A mesh is a pair ``(V, F)``: ``V`` holds the n vertex positions as an (n,3) array and
``F`` the m triangles as an (m,3) array of vertex indices. Everything in
``smf_lite.geometry`` takes this pair; torch tensors are accepted and converted to
numpy here (assembly of operators is done once per mesh in numpy/scipy).
"""
from __future__ import annotations

import numpy as np
import scipy.sparse as sp
from scipy.sparse import csgraph

__all__ = [
    "as_numpy_mesh",
    "connected_components",
    "edge_face_counts",
    "face_areas",
    "face_centroids",
    "face_normals",
    "validate_mesh",
    "vertex_areas",
]

# A face whose area is below this fraction of (bounding-box diagonal)^2 counts as degenerate.
DEGENERATE_AREA_RTOL = 1e-14


def _to_numpy(x, name: str) -> np.ndarray:
    """Convert a numpy array, torch tensor or nested list to numpy (no copy if possible)."""
    if hasattr(x, "detach") and hasattr(x, "cpu"):  # torch.Tensor without importing torch
        x = x.detach().cpu().numpy()
    try:
        return np.asarray(x)
    except Exception as exc:  # pragma: no cover - exotic inputs
        raise TypeError(f"`{name}` should be an array or tensor, got {type(x).__name__}") from exc


def as_numpy_mesh(V, F) -> tuple[np.ndarray, np.ndarray]:
    """Return ``(V, F)`` as float64 / int64 numpy arrays, checking only shapes and dtypes.

    Parameters
    ----------
    V : (n,3) array or tensor
        Vertex positions.
    F : (m,3) integer array or tensor
        Triangle vertex indices.

    Returns
    -------
    V : (n,3) float64 ndarray
    F : (m,3) int64 ndarray
    """
    V = _to_numpy(V, "V")
    F = _to_numpy(F, "F")
    if V.ndim != 2 or V.shape[1] != 3:
        raise ValueError(f"`V` should have shape (n,3), got shape {V.shape}")
    if F.ndim != 2:
        raise ValueError(f"`F` should have shape (m,3), got shape {F.shape}")
    if F.shape[1] != 3:
        raise ValueError(
            f"`F` should hold triangles, shape (m,3); got {F.shape[1]} vertices per face "
            f"(shape {F.shape}). Triangulate the mesh first (e.g. pyvista `.triangulate()`)."
        )
    if not np.issubdtype(V.dtype, np.number) or np.issubdtype(V.dtype, np.complexfloating):
        raise TypeError(f"`V` should hold real numbers, got dtype {V.dtype}")
    if not np.issubdtype(F.dtype, np.integer):
        raise TypeError(f"`F` should hold integer vertex indices, got dtype {F.dtype}")
    if V.shape[0] == 0 or F.shape[0] == 0:
        raise ValueError(f"the mesh is empty: V has shape {V.shape}, F has shape {F.shape}")
    return V.astype(np.float64, copy=False), F.astype(np.int64, copy=False)


def edge_face_counts(F) -> tuple[np.ndarray, np.ndarray]:
    """Undirected edges of a triangle mesh and how many faces share each.

    Parameters
    ----------
    F : (m,3) int array

    Returns
    -------
    edges : (E,2) int64 ndarray
        Unique undirected edges, each as (smaller index, larger index).
    counts : (E,) int64 ndarray
        Number of faces containing each edge: 1 on a boundary, 2 inside a manifold
        surface, 3 or more at a non-manifold edge.
    """
    F = np.asarray(F, dtype=np.int64)
    e = np.concatenate([F[:, [0, 1]], F[:, [1, 2]], F[:, [2, 0]]], axis=0)  # (3m, 2)
    e.sort(axis=1)
    edges, counts = np.unique(e, axis=0, return_counts=True)
    return edges, counts


def validate_mesh(V, F, *, allow_nonmanifold: bool = False) -> tuple[np.ndarray, np.ndarray]:
    """Check that ``(V, F)`` is a usable triangle mesh; raise a clear error if not.

    Checks, in this order (each raises its own message): shapes (n,3) and (m,3) and
    triangles only; real vertex coordinates and integer indices; finite coordinates
    (no NaN / inf); indices in ``[0, n)``; no degenerate face (a repeated vertex index,
    or an area below ``1e-14 * diag^2`` with ``diag`` the bounding-box diagonal); every
    vertex used by some face; and, unless ``allow_nonmanifold``, no edge shared by more
    than two faces.

    Parameters
    ----------
    V : (n,3) array or tensor
        Vertex positions.
    F : (m,3) integer array or tensor
        Triangle vertex indices.
    allow_nonmanifold : bool, default False
        Accept edges shared by three or more faces. The gradient operator and the Poisson
        solve are well defined on such meshes (``PoissonSolver`` passes True); a surface
        algorithm that walks around edges is not.

    Returns
    -------
    V : (n,3) float64 ndarray
    F : (m,3) int64 ndarray

    Raises
    ------
    ValueError
        Naming the problem, the offending count and the first offending index.
    TypeError
        For non-numeric vertices or non-integer faces.
    """
    V, F = as_numpy_mesh(V, F)
    n = V.shape[0]
    bad = ~np.isfinite(V).all(axis=1)
    if bad.any():
        raise ValueError(
            f"`V` should be finite; {int(bad.sum())} vertices hold NaN or inf "
            f"(first: vertex {int(np.flatnonzero(bad)[0])})"
        )
    lo, hi = int(F.min()), int(F.max())
    if lo < 0 or hi >= n:
        bad_faces = np.flatnonzero(((F < 0) | (F >= n)).any(axis=1))
        raise ValueError(
            f"`F` indices should lie in [0, {n}) for n={n} vertices; got range [{lo}, {hi}] "
            f"({bad_faces.size} faces out of range, first: face {int(bad_faces[0])})"
        )
    repeated = (F[:, 0] == F[:, 1]) | (F[:, 1] == F[:, 2]) | (F[:, 2] == F[:, 0])
    areas = face_areas(V, F)
    diag = float(np.linalg.norm(V.max(axis=0) - V.min(axis=0)))
    tiny = repeated | (areas <= DEGENERATE_AREA_RTOL * max(diag, np.finfo(float).tiny) ** 2)
    if tiny.any():
        raise ValueError(
            f"`F` should hold no degenerate (zero-area) faces; found {int(tiny.sum())} "
            f"(first: face {int(np.flatnonzero(tiny)[0])}). Remove them, e.g. with "
            "pyvista `.clean()` or trimesh `update_faces(nondegenerate_faces())`."
        )
    used = np.zeros(n, dtype=bool)
    used[F.ravel()] = True
    if not used.all():
        unused = np.flatnonzero(~used)
        raise ValueError(
            f"`V` should hold only vertices referenced by `F`; {unused.size} unreferenced "
            f"vertices (first: vertex {int(unused[0])}). Remove them, e.g. with pyvista "
            "`.clean()` or trimesh `remove_unreferenced_vertices()`."
        )
    if not allow_nonmanifold:
        edges, counts = edge_face_counts(F)
        nm = counts > 2
        if nm.any():
            a, b = edges[np.flatnonzero(nm)[0]]
            raise ValueError(
                f"the mesh has {int(nm.sum())} non-manifold edges (shared by more than two "
                f"faces; first: edge ({int(a)}, {int(b)}) in {int(counts[nm][0])} faces). "
                "Pass allow_nonmanifold=True if the algorithm tolerates them."
            )
    return V, F


def connected_components(F, n_vertices: int | None = None) -> tuple[int, np.ndarray]:
    """Label the connected components of a mesh (vertices joined by face edges).

    Parameters
    ----------
    F : (m,3) int array or tensor
        Triangle vertex indices.
    n_vertices : int, optional
        Number of vertices n; default ``F.max() + 1``. A vertex in no face gets a
        component of its own.

    Returns
    -------
    n_components : int
    labels : (n,) int64 ndarray
        Component index of each vertex, in ``[0, n_components)``, numbered in order of
        each component's smallest vertex index (so vertex 0 is in component 0).
    """
    F = _to_numpy(F, "F").astype(np.int64, copy=False)
    n = int(F.max()) + 1 if n_vertices is None else int(n_vertices)
    i = np.concatenate([F[:, 0], F[:, 1], F[:, 2]])
    j = np.concatenate([F[:, 1], F[:, 2], F[:, 0]])
    A = sp.coo_matrix((np.ones_like(i, dtype=np.float64), (i, j)), shape=(n, n)).tocsr()
    n_components, labels = csgraph.connected_components(A, directed=False)
    # csgraph already numbers components by first appearance; make that explicit.
    _, first = np.unique(labels, return_index=True)
    order = np.argsort(np.argsort(first))
    return int(n_components), order[labels].astype(np.int64)


def _face_cross(V, F) -> np.ndarray:
    """(m,3) cross products (v1 - v0) x (v2 - v0): twice the area times the unit normal."""
    V, F = np.asarray(V, dtype=np.float64), np.asarray(F, dtype=np.int64)
    return np.cross(V[F[:, 1]] - V[F[:, 0]], V[F[:, 2]] - V[F[:, 0]])


def face_areas(V, F) -> np.ndarray:
    """Area of every triangle.

    Parameters
    ----------
    V : (n,3) array
    F : (m,3) int array

    Returns
    -------
    areas : (m,) float64 ndarray
        In the units of V squared.
    """
    V, F = _to_numpy(V, "V"), _to_numpy(F, "F")
    return 0.5 * np.linalg.norm(_face_cross(V, F), axis=1)


def vertex_areas(V, F) -> np.ndarray:
    """Lumped barycentric area of every vertex: a third of each incident face's area.

    Returns
    -------
    (n,) float64 ndarray, in the units of V squared (0 for a vertex on no face).
    """
    V, F = _to_numpy(V, "V"), _to_numpy(F, "F")
    return np.bincount(F.ravel(), weights=np.repeat(face_areas(V, F) / 3.0, 3),
                       minlength=V.shape[0])


def face_normals(V, F) -> np.ndarray:
    """Unit normal of every triangle, oriented by the right-hand rule on (v0, v1, v2).

    Parameters
    ----------
    V : (n,3) array
    F : (m,3) int array

    Returns
    -------
    normals : (m,3) float64 ndarray
        Unit vectors; a degenerate face gets the zero vector.
    """
    V, F = _to_numpy(V, "V"), _to_numpy(F, "F")
    c = _face_cross(V, F)
    norm = np.linalg.norm(c, axis=1, keepdims=True)
    return np.divide(c, norm, out=np.zeros_like(c), where=norm > 0)


def face_centroids(V, F) -> np.ndarray:
    """Centroid (mean of the three corners) of every triangle.

    Parameters
    ----------
    V : (n,3) array
    F : (m,3) int array

    Returns
    -------
    centroids : (m,3) float64 ndarray
    """
    V, F = _to_numpy(V, "V"), _to_numpy(F, "F")
    return np.asarray(V, dtype=np.float64)[np.asarray(F, dtype=np.int64)].mean(axis=1)
