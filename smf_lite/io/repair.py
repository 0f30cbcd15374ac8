"""Repairing a mesh as read from its file: coincident vertices merged, faces that repeat a
vertex, have zero area, are slivers (their huge cotangent weights break the Laplacian's
factorisation) or repeat another face dropped; every file vertex keeps a place."""
from __future__ import annotations

import dataclasses

import numpy as np

from smf_lite.io.errors import InputError

__all__ = ["RepairReport", "repair_mesh"]


@dataclasses.dataclass
class RepairReport:
    """What :func:`load_mesh` changed. Counts refer to the file as read.

    Attributes
    ----------
    file_vertices, file_faces : int
        N and M in the file.
    merged_vertices : int
        Vertices merged into an earlier coincident one.
    degenerate_faces : int
        Faces that repeat a vertex or have zero area (after merging).
    sliver_faces : int
        Faces with quality ``4 sqrt(3) A / (l1^2 + l2^2 + l3^2)`` below the threshold.
    duplicate_faces : int
        Faces with the same three vertices as an earlier face.
    unreferenced_vertices : int
        Vertices no remaining face uses (they follow their nearest used vertex).
    components : int
        Connected components of the repaired mesh.
    """

    file_vertices: int
    file_faces: int
    merged_vertices: int = 0
    degenerate_faces: int = 0
    sliver_faces: int = 0
    duplicate_faces: int = 0
    unreferenced_vertices: int = 0
    components: int = 1

    @property
    def changed(self) -> bool:
        """True if the repair changed anything."""
        return bool(self.merged_vertices or self.degenerate_faces or self.sliver_faces
                    or self.duplicate_faces or self.unreferenced_vertices)

    def summary(self) -> str:
        """One line: what was repaired, or that nothing needed it."""
        parts = [f"{v} {k.replace('_', ' ')}" for k, v in (
            ("merged_vertices", self.merged_vertices),
            ("degenerate_faces", self.degenerate_faces),
            ("sliver_faces", self.sliver_faces),
            ("duplicate_faces", self.duplicate_faces),
            ("unreferenced_vertices", self.unreferenced_vertices)) if v]
        head = f"{self.file_vertices} vertices, {self.file_faces} faces, " \
               f"{self.components} component{'s' if self.components != 1 else ''}"
        if not parts:
            return head + "; no repair needed"
        return head + "; repaired: " + ", ".join(parts) + " (dropped faces; vertices merged " \
            "or following their nearest neighbour)"


def repair_mesh(V, F, sliver_quality: float):
    """Merge coincident vertices and drop bad faces of a mesh as read from its file, (N, 3)
    vertices and (M, 3) faces: returns the repaired (n, 3) vertices and (m, 3) faces,
    each file vertex's repaired vertex (N,), its offset from it (N, 3) in file units (for
    vertices no face uses) and the :class:`RepairReport`."""
    from scipy.spatial import cKDTree

    from smf_lite.geometry.mesh import connected_components

    N, M = len(V), len(F)
    # 1. coincident vertices (exact; first occurrence kept, order preserved)
    _, first, inverse = np.unique(V, axis=0, return_index=True, return_inverse=True)
    inverse = inverse.reshape(-1)
    rep = first[inverse]                                   # (N,) first file vertex at that spot
    merged = int(N - len(first))
    F1 = rep[F]
    # 2. faces that repeat a vertex, have zero area or are slivers
    repeated = (F1[:, 0] == F1[:, 1]) | (F1[:, 1] == F1[:, 2]) | (F1[:, 2] == F1[:, 0])
    a, b, c = V[F1[:, 0]], V[F1[:, 1]], V[F1[:, 2]]
    area = 0.5 * np.linalg.norm(np.cross(b - a, c - a), axis=1)
    lsq = ((b - a) ** 2).sum(1) + ((c - b) ** 2).sum(1) + ((a - c) ** 2).sum(1)
    diag = float(np.linalg.norm(V.max(0) - V.min(0))) or 1.0
    degenerate = repeated | (area <= 1e-14 * diag ** 2)
    quality = 4.0 * np.sqrt(3.0) * area / np.maximum(lsq, np.finfo(float).tiny)
    sliver = ~degenerate & (quality < sliver_quality)
    keep = ~degenerate & ~sliver
    # 3. duplicated faces (same vertex set)
    key = np.sort(F1, axis=1)
    _, first_face = np.unique(key, axis=0, return_index=True)
    dup = np.ones(M, dtype=bool)
    dup[first_face] = False
    dup &= keep
    keep &= ~dup
    Fk = F1[keep]
    if len(Fk) == 0:
        raise InputError("no face is left after dropping degenerate and sliver faces "
                         f"({int(degenerate.sum())} degenerate, {int(sliver.sum())} slivers "
                         f"of {M})")
    # 4. keep only used vertices, in file order
    used = np.zeros(N, dtype=bool)
    used[Fk.ravel()] = True
    new_index = np.full(N, -1, dtype=np.int64)
    new_index[used] = np.arange(int(used.sum()))
    V_r, F_r = V[used], new_index[Fk]
    vertex_map = new_index[rep]                            # merged vertices -> their first
    offset = np.zeros((N, 3))
    lonely = vertex_map < 0                                 # referenced by no kept face
    unreferenced = int((lonely & (rep == np.arange(N))).sum())
    if lonely.any():
        _, nearest = cKDTree(V_r).query(V[lonely])
        vertex_map[lonely] = nearest
        offset[lonely] = V[lonely] - V_r[nearest]          # file units, converted by caller
    n_comp, _ = connected_components(F_r, len(V_r))
    report = RepairReport(N, M, merged, int(degenerate.sum()), int(sliver.sum()),
                          int(dup.sum()), unreferenced, n_comp)
    return V_r, F_r, vertex_map, offset, report
