"""Tests for smf_lite.geometry.mesh: validation errors, components, per-face quantities."""
import numpy as np
import pytest
import torch

from smf_lite.geometry import (
    connected_components,
    face_areas,
    face_centroids,
    face_normals,
    validate_mesh,
)

# Two triangles sharing the edge (1, 2): a unit square in the z = 0 plane.
V_SQ = np.array([[0.0, 0, 0], [1, 0, 0], [0, 1, 0], [1, 1, 0]])
F_SQ = np.array([[0, 1, 2], [1, 3, 2]])


def test_single_triangle_by_hand():
    V = np.array([[0.0, 0, 0], [2, 0, 0], [0, 3, 0]])
    F = np.array([[0, 1, 2]])
    np.testing.assert_allclose(face_areas(V, F), [3.0])
    np.testing.assert_allclose(face_normals(V, F), [[0, 0, 1]])
    np.testing.assert_allclose(face_centroids(V, F), [[2 / 3, 1.0, 0]])
    # reversing the winding flips the normal
    np.testing.assert_allclose(face_normals(V, F[:, ::-1]), [[0, 0, -1]])


def test_validate_accepts_good_mesh_and_tensors():
    V, F = validate_mesh(torch.tensor(V_SQ, dtype=torch.float32), torch.tensor(F_SQ))
    assert V.dtype == np.float64 and F.dtype == np.int64 and V.shape == (4, 3)


@pytest.mark.parametrize(
    "V, F, message",
    [
        (V_SQ[:, :2], F_SQ, "`V` should have shape \\(n,3\\)"),
        (V_SQ, np.array([[0, 1, 2, 3]]), "should hold triangles"),
        (V_SQ, np.array([0, 1, 2]), "`F` should have shape \\(m,3\\)"),
        (V_SQ, F_SQ.astype(float), "integer vertex indices"),
        (V_SQ, np.array([[0, 1, 2], [1, 4, 2]]), "indices should lie in \\[0, 4\\)"),
        (V_SQ, np.array([[0, 1, 2], [-1, 3, 2]]), "indices should lie in"),
        (np.where(np.arange(12).reshape(4, 3) == 4, np.nan, V_SQ), F_SQ, "NaN or inf"),
        (np.where(np.arange(12).reshape(4, 3) == 4, np.inf, V_SQ), F_SQ, "NaN or inf"),
        (V_SQ, np.array([[0, 1, 2], [1, 1, 2]]), "degenerate"),
        (np.vstack([V_SQ, [[2.0, 0, 0]]]), np.array([[0, 1, 2], [1, 3, 2], [0, 1, 4]]),
         "degenerate"),
        (np.vstack([V_SQ, [[5.0, 5, 5]]]), F_SQ, "unreferenced"),
    ],
    ids=["V-shape", "quads", "F-1d", "F-float", "index-high", "index-negative", "nan", "inf",
         "repeated-index", "collinear", "unreferenced"],
)
def test_each_bad_input_has_its_own_error(V, F, message):
    with pytest.raises((ValueError, TypeError), match=message):
        validate_mesh(V, F)


def test_nonmanifold_edge_detected_and_flag():
    # three triangles on the edge (0, 1)
    V = np.array([[0.0, 0, 0], [1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1]])
    F = np.array([[0, 1, 2], [1, 0, 3], [0, 1, 4]])
    with pytest.raises(ValueError, match="non-manifold edges.*edge \\(0, 1\\) in 3 faces"):
        validate_mesh(V, F)
    validate_mesh(V, F, allow_nonmanifold=True)  # no error


def test_connected_components_labels():
    # square (vertices 0-3) + a separate triangle (4-6), listed first in F
    V = np.vstack([V_SQ, V_SQ[:3] + 5.0])
    F = np.vstack([[4, 5, 6], F_SQ])
    k, labels = connected_components(F, len(V))
    assert k == 2
    np.testing.assert_array_equal(labels, [0, 0, 0, 0, 1, 1, 1])


def test_ant_components_match_pyvista():
    pv = pytest.importorskip("pyvista")
    ant = pv.examples.load_ant().triangulate().clean()
    V, F = validate_mesh(ant.points, ant.regular_faces)
    k, labels = connected_components(F, len(V))
    region = ant.connectivity().point_data["RegionId"]
    assert k == region.max() + 1 > 1
    # same partition (labels may be permuted): each of our components maps to one region
    pairs = set(zip(labels.tolist(), region.tolist()))
    assert len(pairs) == k
