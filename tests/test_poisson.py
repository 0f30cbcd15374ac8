"""Tests for the Poisson core: Jacobians, the batched solve, its gradient, components."""
import numpy as np
import pytest
import scipy.sparse as sp
import torch

from smf_lite.geometry import (
    PoissonSolver,
    face_frames,
    gradient_operator,
    laplacian,
    lift_jacobians,
    pinned_laplacian,
    rest_jacobians,
    restrict_jacobians,
    stretch_and_rotation,
)

pv = pytest.importorskip("pyvista")


def _ant():
    ant = pv.examples.load_ant().triangulate().clean()
    return np.asarray(ant.points, dtype=np.float64), np.asarray(ant.regular_faces)


def _sphere(nsub=2):
    s = pv.Icosphere(nsub=nsub, radius=1.0)
    return np.asarray(s.points, dtype=np.float64), np.asarray(s.regular_faces)


def _rotation(axis, degrees):
    axis = np.asarray(axis, float) / np.linalg.norm(axis)
    K = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    t = np.deg2rad(degrees)
    return np.eye(3) + np.sin(t) * K + (1 - np.cos(t)) * K @ K


def _rel_err(a, b):
    return float((a - b).norm() / b.norm())


def test_single_triangle_jacobian_by_hand():
    V = np.array([[0.0, 0, 0], [1, 0, 0], [0, 1, 0]])
    F = np.array([[0, 1, 2]])
    A = np.array([[2.0, 1, 0], [0, 3, 0], [1, 0, 1]])  # any linear map of space
    solver = PoissonSolver(V, F)
    J = solver.jacobians(torch.tensor(V @ A.T))  # (1,3,3)
    # J e = A e on the plane z = 0, and J n = 0 for the normal n = e_z
    expected = A.copy()
    expected[:, 2] = 0.0
    np.testing.assert_allclose(J[0].numpy(), expected, atol=1e-14)
    # every rest edge maps to its deformed edge
    for a, b in [(0, 1), (1, 2), (2, 0)]:
        e, d = V[b] - V[a], (V @ A.T)[b] - (V @ A.T)[a]
        np.testing.assert_allclose(J[0].numpy() @ e, d, atol=1e-14)


def test_jacobians_equal_gradient_operator_and_rest_is_projector():
    V, F = _ant()
    solver = PoissonSolver(V, F)
    X = torch.tensor(V) + 0.01 * torch.randn(V.shape, dtype=torch.float64,
                                             generator=torch.Generator().manual_seed(0))
    J = solver.jacobians(X)
    GX = (gradient_operator(V, F) @ X.numpy()).reshape(-1, 3, 3).transpose(0, 2, 1)
    np.testing.assert_allclose(J.numpy(), GX, atol=1e-10)
    J0 = solver.jacobians(V)
    np.testing.assert_allclose(J0.numpy(), rest_jacobians(V, F), atol=1e-12)
    frames = torch.tensor(face_frames(V, F))
    local = frames.transpose(1, 2) @ J0 @ frames  # identity on the face plane
    np.testing.assert_allclose(local.numpy(), np.broadcast_to(np.diag([1.0, 1, 0]), local.shape),
                               atol=1e-12)


@pytest.mark.parametrize("mesh", ["ant", "noisy_sphere"])
def test_round_trip_float64(mesh):
    if mesh == "ant":
        V, F = _ant()
        X = V
    else:
        V, F = _sphere(3)
        X = V + 0.05 * np.random.default_rng(1).normal(size=V.shape)  # a different shape
    solver = PoissonSolver(V, F)
    X = torch.tensor(X)
    back = solver.solve(solver.jacobians(X))
    assert _rel_err(back, solver.centre(X)) < 1e-6
    # each component of the result has mean zero; `like` restores the positions
    assert solver.component_means(back).abs().max() < 1e-10
    assert _rel_err(solver.solve(solver.jacobians(X), like=X), X) < 1e-6


def test_round_trip_batched_matches_frame_loop_and_float32():
    V, F = _ant()
    solver = PoissonSolver(V, F)
    g = torch.Generator().manual_seed(0)
    X = torch.tensor(V)[None] + 0.02 * torch.randn((5,) + V.shape, dtype=torch.float64, generator=g)
    J = solver.jacobians(X)  # (5, m, 3, 3)
    assert J.shape == (5, len(F), 3, 3)
    batched = solver.solve(J)
    loop = torch.stack([solver.solve(J[b]) for b in range(5)])
    assert _rel_err(batched, loop) < 1e-12
    assert _rel_err(batched, solver.centre(X)) < 1e-6
    b32 = solver.solve(J.float())
    assert b32.dtype == torch.float32 and b32.shape == X.shape
    assert _rel_err(b32.double(), solver.centre(X)) < 1e-4
    # strided (non-contiguous) tensors and numpy arrays are accepted too
    assert _rel_err(solver.solve(J[::2]), batched[::2]) < 1e-12
    assert _rel_err(solver.solve(J.numpy()), batched) < 1e-12
    assert _rel_err(solver.jacobians(X.numpy()), J) < 1e-12


def test_solve_is_the_weighted_least_squares_minimiser():
    """Against an independent dense reference: min-norm lstsq of sqrt(M) G X = sqrt(M) J."""
    V, F = _ant()
    solver = PoissonSolver(V, F)
    J = torch.randn((len(F), 3, 3), dtype=torch.float64, generator=torch.Generator().manual_seed(2))
    X = solver.solve(J)
    G = gradient_operator(V, F).toarray()
    w = np.sqrt(np.repeat(solver.areas, 3))[:, None]
    rhs = J.numpy().transpose(0, 2, 1).reshape(-1, 3)  # rows 3f + j, columns i
    ref, *_ = np.linalg.lstsq(w * G, w * rhs, rcond=None)  # min-norm = components centred
    assert _rel_err(X, torch.tensor(ref)) < 1e-8


def test_scipy_backend_agrees_with_cholespy():
    V, F = _sphere(2)
    g = torch.Generator().manual_seed(3)
    J = torch.randn((2, len(F), 3, 3), dtype=torch.float64, generator=g)
    a = PoissonSolver(V, F, backend="cholespy").solve(J)
    b = PoissonSolver(V, F, backend="scipy").solve(J)
    c = PoissonSolver(V, F, block_columns=None).solve(J)
    assert _rel_err(a, b) < 1e-10 and _rel_err(a, c) < 1e-12


def _two_tetrahedra():
    V = np.array([[0.0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]])
    F = np.array([[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]])
    return np.vstack([V, V * 0.5 + 2.0]), np.vstack([F, F + 4])


def test_gradcheck_solve_float64_two_components():
    V, F = _two_tetrahedra()
    solver = PoissonSolver(V, F)
    assert solver.n_components == 2
    J = torch.randn((2, len(F), 3, 3), dtype=torch.float64, requires_grad=True,
                    generator=torch.Generator().manual_seed(4))
    assert torch.autograd.gradcheck(solver.solve, (J,), eps=1e-6, atol=1e-8)
    like = torch.tensor(V) + 1.0
    assert torch.autograd.gradcheck(lambda j: solver.solve(j, like=like), (J[0],), eps=1e-6,
                                    atol=1e-8)
    X = torch.tensor(V, requires_grad=True)
    assert torch.autograd.gradcheck(solver.jacobians, (X,), eps=1e-6, atol=1e-8)


def test_gradient_float32_matches_float64():
    V, F = _sphere(1)
    solver = PoissonSolver(V, F)
    target = torch.tensor(V) * 1.3
    for dtype in (torch.float64, torch.float32):
        J = solver.jacobians(torch.tensor(V)).to(dtype).requires_grad_(True)
        ((solver.solve(J) - target.to(dtype)) ** 2).sum().backward()
        if dtype == torch.float64:
            g64 = J.grad
        else:
            assert J.grad.dtype == torch.float32
            assert _rel_err(J.grad.double(), g64) < 1e-4


def test_one_pin_for_several_components_is_singular():
    V, F = _ant()
    solver = PoissonSolver(V, F)
    L = laplacian(V, F)
    one_pin = pinned_laplacian(L, solver.pins[:1]).toarray()
    all_pins = pinned_laplacian(L, solver.pins).toarray()
    e1, e_all = np.linalg.eigvalsh(one_pin), np.linalg.eigvalsh(all_pins)
    tol = 1e-10 * e1.max()
    assert np.sum(e1 < tol) == solver.n_components - 1 > 0
    assert e_all.min() > tol
    cholespy = pytest.importorskip("cholespy")
    A = sp.coo_matrix(one_pin)
    with pytest.raises(ValueError, match="not positive definite"):
        cholespy.CholeskySolverD(len(V), A.row.astype(np.int32), A.col.astype(np.int32), A.data,
                                 cholespy.MatrixType.COO)


def test_restricted_view_and_stretch_rotation():
    V, F = _sphere(1)
    R, s = _rotation([1, 2, 3], 30.0), 2.0
    solver = PoissonSolver(V, F)
    J = solver.jacobians(torch.tensor(s * V @ R.T))
    frames = face_frames(V, F)
    J32 = restrict_jacobians(J, frames)
    assert J32.shape == (len(F), 3, 2)
    np.testing.assert_allclose(lift_jacobians(J32, frames).numpy(), J.numpy(), atol=1e-12)
    stretch, angle = stretch_and_rotation(J, frames)
    np.testing.assert_allclose(stretch.numpy(), 2.0, atol=1e-12)
    np.testing.assert_allclose(angle.numpy(), 30.0, atol=1e-8)


def test_metadata_and_bad_inputs():
    V, F = _ant()
    solver = PoissonSolver(V, F)
    assert (solver.n_vertices, solver.n_faces) == (len(V), len(F))
    assert solver.n_components == 15 and solver.component_labels.shape == (len(V),)
    with pytest.raises(ValueError, match="`J` should have shape \\(m,3,3\\) or \\(B,m,3,3\\)"):
        solver.solve(torch.zeros(len(F), 3, 2))
    with pytest.raises(ValueError, match="m=912"):
        solver.solve(torch.zeros(2, 10, 3, 3))
    with pytest.raises(TypeError, match="float32 or float64"):
        solver.solve(torch.zeros(len(F), 3, 3, dtype=torch.float16))
    with pytest.raises(ValueError, match="`X` should have shape \\(n,3\\) or \\(B,n,3\\)"):
        solver.jacobians(torch.zeros(len(V) + 1, 3))
    with pytest.raises(TypeError, match="floating-point"):
        solver.jacobians(torch.zeros(len(V), 3, dtype=torch.int64))
    with pytest.raises(ValueError, match="`like` should have shape"):
        solver.solve(torch.zeros(len(F), 3, 3), like=np.zeros((3, 3)))
    with pytest.raises(ValueError, match="`backend` should be one of"):
        PoissonSolver(V, F, backend="cuda")
    with pytest.raises(ValueError, match="unreferenced"):
        PoissonSolver(np.vstack([V, [[0.0, 0, 0]]]), F)


def test_custom_pins_same_result_and_missing_pin_error():
    V, F = _two_tetrahedra()
    J = torch.randn((len(F), 3, 3), dtype=torch.float64, generator=torch.Generator().manual_seed(5))
    a = PoissonSolver(V, F).solve(J)
    b = PoissonSolver(V, F, pins=[3, 6]).solve(J)
    assert _rel_err(b, a) < 1e-12
    with pytest.raises(ValueError, match="component 1 has 2"):
        PoissonSolver(V, F, pins=[3, 5, 6])
    with pytest.raises(ValueError, match="2 components and 1 have no pin \\(first: component 1\\)"):
        PoissonSolver(V, F, pins=[0])
    with pytest.raises(ValueError, match="`pins` should be vertex indices in \\[0, 8\\)"):
        PoissonSolver(V, F, pins=[0, 8])


def test_rotation_matrix_matches_rodrigues_reference():
    from smf_lite.geometry import rotation_matrix

    R = rotation_matrix([1, 2, 3], torch.tensor([30.0, -75.0], dtype=torch.float64))
    np.testing.assert_allclose(R[0].numpy(), _rotation([1, 2, 3], 30.0), atol=1e-14)
    np.testing.assert_allclose(R[1].numpy(), _rotation([1, 2, 3], -75.0), atol=1e-14)
    with pytest.raises(ValueError, match="nonzero 3-vector"):
        rotation_matrix([0, 0, 0], 10.0)


@pytest.mark.skipif(not torch.cuda.is_available(), reason="needs a CUDA device")
def test_device_follows_the_input():
    V, F = _sphere(1)
    solver = PoissonSolver(V, F)
    X = torch.tensor(V, device="cuda")
    J = solver.jacobians(X)
    back = solver.solve(J, like=X)
    assert J.device.type == "cuda" and back.device.type == "cuda"
    assert _rel_err(back.cpu(), X.cpu()) < 1e-6


def test_nearest_rotation_is_the_svd_polar_factor():
    """Newton's polar iteration gives U @ Vh of the SVD: for sums of two frames up to
    170 degrees apart (the far ones through its SVD fallback), and for any matrix."""
    from smf_lite.geometry.frames import nearest_rotation, rotation_matrix

    gen = torch.Generator().manual_seed(0)
    axes = torch.randn(200, 3, generator=gen, dtype=torch.float64)
    R1 = torch.stack([rotation_matrix(a, float(d)) for a, d in
                      zip(axes, torch.rand(200, generator=gen) * 360)])
    R2 = R1 @ torch.stack([rotation_matrix(a, float(d)) for a, d in
                           zip(axes.flip(0), torch.linspace(0, 170, 200))])
    for M in (R1 + R2, torch.randn(50, 3, 3, generator=gen, dtype=torch.float64)):
        U, _, Vh = torch.linalg.svd(M)
        torch.testing.assert_close(nearest_rotation(M), U @ Vh, atol=1e-5, rtol=0)
    half = nearest_rotation(R1 + R2)                                 # half-way: equal turns

    def angle(A, B):
        trace = (A.transpose(-1, -2) @ B).diagonal(dim1=-2, dim2=-1).sum(-1)
        return torch.arccos(((trace - 1) / 2).clamp(-1, 1))

    torch.testing.assert_close(angle(R1, half), angle(half, R2), atol=1e-4, rtol=0)


def test_screened_solve_returns_the_anchor_and_keeps_a_change_local():
    """Screened (lam = 1 / l^2): the Jacobians of the anchor surface Y give Y itself; a
    change of J on one cap still moves that cap (measured: 0.4x the plain solve's move,
    the anchor holds the rest) and the far side 100x less; the gradient is the transpose solve; bad weights and pins are refused."""
    V, F = _sphere(3)
    plain, screened = PoissonSolver(V, F), PoissonSolver(V, F, screen=1 / 0.3 ** 2)
    Y = torch.as_tensor(V * 1.2 + 0.5)
    JY = screened.jacobians(Y)
    assert torch.allclose(screened.solve(JY) + screened.anchor_term(Y), Y, atol=1e-10)
    cap, far = V[:, 2] > 0.8, V[:, 2] < -0.5
    J = JY.clone()
    J[torch.as_tensor(V[F].mean(1)[:, 2] > 0.8)] *= 1.3  # the top cap grows
    moved_s = screened.solve(J) + screened.anchor_term(Y) - Y
    moved_p = plain.solve(J, like=Y) - Y
    far_s, far_p = (m[torch.as_tensor(far)].norm(dim=-1).mean() for m in (moved_s, moved_p))
    assert far_s < 0.1 * far_p, (float(far_s), float(far_p))  # measured: 0.01x
    assert moved_s[torch.as_tensor(cap)].norm(dim=-1).mean() > 0.25 * \
        moved_p[torch.as_tensor(cap)].norm(dim=-1).mean()
    Jr = J.clone().requires_grad_(True)
    g, d = torch.randn(len(V), 3, dtype=torch.float64), torch.randn_like(J)
    (screened.solve(Jr) * g).sum().backward()
    numeric = ((screened.solve(J + 1e-6 * d) - screened.solve(J - 1e-6 * d)) * g).sum() / 2e-6
    assert float((Jr.grad * d).sum()) == pytest.approx(float(numeric), rel=1e-6)
    for bad in (-1.0, float("inf"), True):
        with pytest.raises(ValueError, match="`screen` should be a finite weight >= 0"):
            PoissonSolver(V, F, screen=bad)
    with pytest.raises(ValueError, match="`pins` and `screen` exclude each other"):
        PoissonSolver(V, F, screen=1.0, pins=[0])
    with pytest.raises(ValueError, match="not screened"):
        plain.anchor_term(Y)
