"""The learning-resolution mesh of a user's mesh, the lean fine solve and prepare_large."""
from pathlib import Path

import numpy as np
import pytest
import torch
import trimesh

from smf_lite.geometry import (
    LEARNING_FACES,
    CoarseMesh,
    FineMesh,
    coarse_mesh,
    connected_components,
    face_normals,
    fine_solve,
)
from smf_lite.geometry.coarse import MIN_COMPONENT_FACES
from smf_lite.large_mesh import prepare_large

ASSETS = Path(__file__).resolve().parents[1] / "smf_lite" / "assets"


@pytest.fixture(scope="module")
def body():
    m = trimesh.load(ASSETS / "sample_body.obj", process=False)
    return np.asarray(m.vertices, dtype=np.float64), np.asarray(m.faces, dtype=np.int64)


@pytest.fixture(scope="module")
def fine_body(body):
    """The sample body subdivided once: 4,910 vertices, 9,816 faces."""
    V, F = trimesh.remesh.subdivide(*body)
    return np.asarray(V), np.asarray(F, dtype=np.int64)


@pytest.fixture(scope="module")
def coarse(fine_body):
    return coarse_mesh(*fine_body, n_faces=1000)


def test_face_count_near_target_and_parents_nearby(fine_body, coarse):
    V, F = fine_body
    assert isinstance(coarse, CoarseMesh)
    assert 900 <= coarse.n_faces <= 1050
    assert coarse.vertices.dtype == np.float64 and coarse.faces.dtype == np.int64
    p = coarse.face_parent
    assert p.shape == (len(F),) and p.dtype == np.int64
    assert p.min() >= 0 and p.max() < coarse.n_faces
    # each fine face sits near its parent: within two coarse edge lengths of its centroid
    Vc, Fc = coarse.vertices, coarse.faces
    edge = np.linalg.norm(Vc[Fc[:, 1]] - Vc[Fc[:, 0]], axis=1).mean()
    dist = np.linalg.norm(V[F].mean(1) - Vc[Fc].mean(1)[p], axis=1)
    assert np.quantile(dist, 0.99) < 2 * edge, (np.quantile(dist, 0.99), edge)
    # and faces the same way (the normal check)
    agree = np.einsum("ij,ij->i", face_normals(V, F), face_normals(Vc, Fc)[p]) > 0
    assert agree.mean() > 0.995
    # the coarse mesh is usable by the solver (no degenerate face, all vertices used)
    FineMesh.prepare(V, F, p, Vc, Fc)


def test_every_component_is_kept(fine_body):
    V, F = fine_body
    ball = trimesh.creation.icosphere(subdivisions=3)  # 1,280 faces, 3 cm across
    Vb = np.asarray(ball.vertices) * 0.015 + np.array([0.5, 0.0, 1.0])
    V2 = np.concatenate([V, V + np.array([1.0, 0.0, 0.0]), Vb])
    F2 = np.concatenate([F, F + len(V), np.asarray(ball.faces) + 2 * len(V)])
    c = coarse_mesh(V2, F2, n_faces=1200)
    n_fine, fine_labels = connected_components(F2, len(V2))
    n_coarse, coarse_labels = connected_components(c.faces, len(c.vertices))
    assert n_fine == n_coarse == 3
    fine_of_face = fine_labels[F2[:, 0]]
    coarse_of_face = coarse_labels[c.faces[:, 0]]
    # every fine face's parent lies in the matching coarse component
    assert np.array_equal(coarse_of_face[c.face_parent], fine_of_face)
    sizes = np.bincount(coarse_of_face)
    assert sizes.min() >= MIN_COMPONENT_FACES  # the small ball keeps a few faces
    assert abs(sizes[0] - sizes[1]) <= 0.1 * sizes[0]  # equal areas, equal shares


def test_small_mesh_is_returned_unchanged(body):
    V, F = body
    c = coarse_mesh(V, F)  # 2,454 faces <= LEARNING_FACES
    assert np.array_equal(c.faces, F) and np.array_equal(c.vertices, V)
    assert np.array_equal(c.face_parent, np.arange(len(F)))


@pytest.mark.parametrize("args, name", [
    ((np.zeros((4, 2)), np.array([[0, 1, 2]])), "vertices"),
    ((np.eye(3), np.array([[0, 1, 2, 0]])), "faces"),
    ((np.eye(3), np.array([[0, 1, 5]])), "faces"),
    ((np.array([[0, 0, 0], [1, 0, 0], [np.nan, 1, 0]]), np.array([[0, 1, 2]])), "vertices"),
    ((np.eye(3), np.array([[0, 1, 2]]), 3), "n_faces"),
    ((np.eye(3), np.array([[0, 1, 2]]), "many"), "n_faces"),
])
def test_bad_arguments_give_one_line_errors(args, name):
    with pytest.raises(ValueError, match=name) as err:
        coarse_mesh(*args)
    assert "\n" not in str(err.value)


def _fine_solve_formula(fine: FineMesh, J, X_coarse):
    """Module docstring of smf_lite.geometry.fine, written out: extend, copy to the fine
    faces, restrict to their planes, solve, place each component."""
    t1, t2, n0 = (fine.coarse_frames.to(J)[..., i] for i in range(3))
    nd = torch.linalg.cross(J @ t1[..., None], J @ t2[..., None], dim=-2)[..., 0]
    s = nd.norm(dim=-1, keepdim=True)
    J_ext = J + (nd / s * s.sqrt())[..., :, None] * n0[None, :, None, :]
    p = fine.parent
    X = fine.solver.solve(J_ext[:, p] @ fine.projectors.to(J))
    target = X_coarse[:, fine.coarse_faces].mean(2)[:, p] \
        + (J_ext[:, p] @ fine.lever.to(J)[None, :, :, None])[..., 0]
    got = X[:, fine.faces].mean(2)
    labels = torch.as_tensor(fine.solver.component_labels)
    out = X.clone()
    for c in range(fine.solver.n_components):
        f = labels[fine.faces[:, 0]] == c
        a = fine.area.to(J)[f][None, :, None]
        out[:, labels == c] += ((target[:, f] - got[:, f]) * a).sum(1, keepdim=True) / a.sum()
    return out


@pytest.mark.parametrize("dtype, atol", [(torch.float64, 1e-7), (torch.float32, 1e-4)])
def test_fine_solve_equals_the_formula(fine_body, coarse, dtype, atol):
    V, F = fine_body
    # two components, so that the per-component placement is exercised
    V2, F2 = np.concatenate([V, V + 1.0]), np.concatenate([F, F + len(V)])
    c = coarse_mesh(V2, F2, n_faces=1000)
    fine = FineMesh.prepare(V2, F2, c.face_parent, c.vertices, c.faces)
    g = torch.Generator().manual_seed(0)
    T, m = 5, c.n_faces
    frames = fine.coarse_frames.double()
    J = (torch.eye(3, dtype=torch.float64) + 0.2 * torch.randn(T, m, 3, 3, generator=g,
                                                                dtype=torch.float64))
    J = J @ (frames[..., :2] @ frames[..., :2].transpose(-1, -2))  # zero along n0
    Xc = torch.as_tensor(c.vertices)[None] + 0.05 * torch.randn(T, len(c.vertices), 3,
                                                               generator=g, dtype=torch.float64)
    J, Xc = J.to(dtype), Xc.to(dtype)
    with torch.no_grad():
        got = fine_solve(fine, J, Xc, chunk=2)
        expect = _fine_solve_formula(fine, J.double(), Xc.double())
    assert got.shape == (T, len(V2), 3) and got.dtype == dtype
    torch.testing.assert_close(got.double(), expect, atol=atol, rtol=0)
    # with autograd: the differentiable path, same numbers
    Jg = J.clone().requires_grad_(True)
    out = fine_solve(fine, Jg, Xc)
    out.sum().backward()
    assert Jg.grad is not None
    torch.testing.assert_close(out.detach().double(), expect, atol=atol, rtol=0)


def test_prepare_large_animates_close_to_every_face(fine_body):
    from smf_lite.models import SMF

    torch.set_num_threads(1)
    V, F = fine_body
    model = SMF.load(ASSETS / "smf_small_full.pt")
    kp = np.load(ASSETS / "sample_walk.npy")[:10].astype(np.float32)
    ctx, fine, info = prepare_large(model, V, F)
    assert fine is not None and not info["every_face"]
    assert info["fine_faces"] == len(F) and info["coarse_faces"] <= 1.05 * LEARNING_FACES
    X = model.animate(V, F, kp, context=ctx, fine=fine)
    assert X.shape == (10, len(V), 3) and np.isfinite(X).all()
    ctx_all, none, info_all = prepare_large(model, V, F, every_face=True)
    assert none is None and info_all["coarse_faces"] == len(F)
    X_all = model.animate(V, F, kp, context=ctx_all)
    err = np.linalg.norm(X - X_all, axis=-1).mean()
    assert err < 0.03, err


def test_prepare_large_small_mesh_and_bad_flag(body):
    from smf_lite.models import SMF

    V, F = body
    model = SMF.load(ASSETS / "smf_small_full.pt")
    ctx, fine, info = prepare_large(model, V, F)
    assert fine is None and info["every_face"] and ctx.n_faces == len(F)
    with pytest.raises(TypeError, match="every_face"):
        prepare_large(model, V, F, every_face="yes")
