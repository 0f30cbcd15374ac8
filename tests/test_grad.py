"""Tests for smf_lite.geometry.grad: G, M, L against hand values, identities and libigl."""
import igl
import numpy as np
import pytest

from smf_lite.geometry import connected_components, gradient_operator, laplacian, mass_matrix


def _sphere(subdivisions=2):
    pv = pytest.importorskip("pyvista")
    s = pv.Icosphere(nsub=subdivisions, radius=1.0)
    return np.asarray(s.points, dtype=np.float64), np.asarray(s.regular_faces)


def _ant():
    pv = pytest.importorskip("pyvista")
    ant = pv.examples.load_ant().triangulate().clean()
    return np.asarray(ant.points, dtype=np.float64), np.asarray(ant.regular_faces)


def test_hand_computed_triangle():
    # right triangle (0,0,0), (2,0,0), (0,3,0): hat functions 1 - x/2 - y/3, x/2, y/3
    V = np.array([[0.0, 0, 0], [2, 0, 0], [0, 3, 0]])
    F = np.array([[0, 1, 2]])
    G = gradient_operator(V, F).toarray()  # (3, 3): rows x, y, z of face 0
    expected = np.array([[-1 / 2, 1 / 2, 0], [-1 / 3, 0, 1 / 3], [0, 0, 0]])
    np.testing.assert_allclose(G, expected, atol=1e-15)
    np.testing.assert_allclose(mass_matrix(V, F).diagonal(), [3.0, 3.0, 3.0])
    # Dirichlet energy of u = x/2 (the hat of corner 1) = area * |grad|^2 = 3 * 1/4
    u = np.array([0.0, 1.0, 0.0])
    assert u @ laplacian(V, F) @ u == pytest.approx(0.75)


def test_gradient_of_linear_field_is_exact():
    V, F = _sphere()
    rng = np.random.default_rng(0)
    a, c = rng.normal(size=3), 0.7
    g = (gradient_operator(V, F) @ (V @ a + c)).reshape(-1, 3)  # (m, 3)
    n = np.cross(V[F[:, 1]] - V[F[:, 0]], V[F[:, 2]] - V[F[:, 0]])
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    tangent_a = a[None] - (n @ a)[:, None] * n  # projection of a onto each face plane
    np.testing.assert_allclose(g, tangent_a, atol=1e-12)


def test_matches_igl_grad():
    V, F = _ant()
    m = F.shape[0]
    G_igl = igl.grad(V, F)  # rows ordered d*m + f
    perm = (np.arange(3)[None, :] * m + np.arange(m)[:, None]).ravel()  # ours: 3f + d
    diff = G_igl[perm] - gradient_operator(V, F)
    assert abs(diff).max() < 1e-10 * abs(G_igl).max()


@pytest.mark.parametrize("mesh", [_sphere, _ant], ids=["sphere", "ant"])
def test_laplacian_is_minus_igl_cotmatrix(mesh):
    V, F = mesh()
    L = laplacian(V, F)
    C = igl.cotmatrix(V, F)
    assert abs(L + C).max() < 1e-10 * abs(C).max()


@pytest.mark.parametrize("mesh", [_sphere, _ant], ids=["sphere", "ant"])
def test_laplacian_symmetric_psd_nullspace_per_component(mesh):
    V, F = mesh()
    L = laplacian(V, F)
    assert abs(L - L.T).max() == 0.0
    k, labels = connected_components(F, len(V))
    evals = np.linalg.eigvalsh(L.toarray())
    scale = evals.max()
    assert evals.min() > -1e-12 * scale  # PSD
    assert np.sum(evals < 1e-10 * scale) == k  # one zero eigenvalue per component
    assert evals[k] > 1e-6 * scale
    # and the null space is spanned by the component indicators
    for c in range(k):
        ind = (labels == c).astype(float)
        assert np.abs(L @ ind).max() < 1e-10 * scale


def test_sparse_shapes():
    V, F = _sphere(1)
    G = gradient_operator(V, F)
    assert G.shape == (3 * len(F), len(V))
    assert G.nnz == 9 * len(F)  # three corners x three components per face
    assert np.abs(G @ np.ones(len(V))).max() < 1e-12  # gradient of a constant
