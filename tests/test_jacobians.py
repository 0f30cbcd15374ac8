"""Tests of smf_lite.geometry.jacobians: J = G X per face, and of a per-face field."""
import numpy as np
import pytest
import torch
import trimesh

from smf_lite.geometry import JacobianOperator, PoissonSolver, gradient_operator


@pytest.fixture(scope="module")
def mesh():
    m = trimesh.creation.icosphere(subdivisions=2)
    return np.asarray(m.vertices, dtype=np.float64), np.asarray(m.faces, dtype=np.int64)


def test_equals_the_gradient_operator_and_the_solver(mesh):
    V, F = mesh
    X = torch.as_tensor(V * [1.0, 2.0, 0.5] + 0.1 * np.sin(3 * V))
    G = JacobianOperator(V, F)
    J = G(X)
    # G X is face-major: (G @ X).reshape(m, 3, 3)[f, j, i] = dX_i/dx_j
    expected = (gradient_operator(V, F) @ X.numpy()).reshape(-1, 3, 3).transpose(0, 2, 1)
    np.testing.assert_allclose(J.numpy(), expected, atol=1e-10)
    np.testing.assert_allclose(PoissonSolver(V, F).jacobians(X).numpy(), J.numpy(), atol=0)
    assert G(X[None].repeat(2, 1, 1)).shape == (2, len(F), 3, 3)


def test_jacobians_of_face_displacements(mesh):
    V, F = mesh
    G = JacobianOperator(V, F)
    shift = torch.ones(3, len(F), 3, dtype=torch.float64) * torch.tensor([0.1, -0.2, 0.3])
    assert G.of_face_displacements(shift).abs().max() < 1e-12  # a translation: no strain
    # they are the Jacobians of the area-weighted vertex average of the face values: the
    # Poisson solve returns that average (up to its mean)
    d = torch.as_tensor(np.random.default_rng(0).normal(size=(2, len(F), 3)))
    J = G.of_face_displacements(d)
    X = PoissonSolver(V, F).solve(J)
    S = G.as_tensor("face_to_vertex", torch.float64, "cpu")
    X_avg = torch.stack([S @ d[k] for k in range(2)])
    np.testing.assert_allclose((X - X.mean(1, keepdim=True)).numpy(),
                               (X_avg - X_avg.mean(1, keepdim=True)).numpy(), atol=1e-8)
    np.testing.assert_allclose(torch.sparse.sum(S, 1).to_dense().numpy(), 1.0, atol=1e-12)


def test_a_bad_mesh_is_named():
    with pytest.raises(ValueError, match="F"):
        JacobianOperator(np.zeros((3, 3)), np.array([[0, 1, 5]]))
