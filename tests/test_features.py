"""Tests for smf_lite.geometry.features: Laplacian spectrum, WKS, per-face features."""
import time
from pathlib import Path

import numpy as np
import pytest

from smf_lite.geometry import face_features, laplacian_eigenpairs, wave_kernel_signature

pv = pytest.importorskip("pyvista")


def _sphere(nsub):
    s = pv.Icosphere(nsub=nsub, radius=1.0)
    return np.asarray(s.points, dtype=np.float64), np.asarray(s.regular_faces)


def _ant():
    ant = pv.examples.load_ant().triangulate().clean()
    return np.asarray(ant.points, dtype=np.float64), np.asarray(ant.regular_faces)


def test_sphere_spectrum_is_l_times_l_plus_1():
    V, F = _sphere(4)  # 2562 vertices: the sparse shift-invert path
    evals, evecs = laplacian_eigenpairs(V, F, k=9)
    # unit sphere: 0 (once), 2 (three times), 6 (five times)
    np.testing.assert_allclose(evals, [0, 2, 2, 2, 6, 6, 6, 6, 6], atol=0.05)
    # M-orthonormal eigenvectors: the first is the constant 1 / sqrt(area)
    assert np.std(evecs[:, 0]) < 1e-6 * np.abs(evecs[:, 0]).mean()


def test_sparse_eigenpairs_match_dense():
    from scipy.linalg import eigh

    from smf_lite.geometry import laplacian
    from smf_lite.geometry.features import _vertex_mass

    V, F = _ant()  # 486 vertices (> 200: sparse path), 15 components
    evals, _ = laplacian_eigenpairs(V, F, k=30)
    ref = eigh(laplacian(V, F).toarray(), _vertex_mass(V, F).toarray(), eigvals_only=True)[:30]
    np.testing.assert_allclose(evals, np.clip(ref, 0, None), atol=1e-8 * ref.max())
    assert np.sum(evals < 1e-8 * evals.max()) == 15  # one zero per component


def test_wks_constant_on_sphere():
    # on a sphere each eigenspace sums phi^2 to a constant, so the WKS is the same everywhere
    V, F = _sphere(3)
    wks = wave_kernel_signature(V, F, n_wks=8, n_eigen=36)
    assert wks.shape == (len(V), 8) and np.all(wks > 0)
    assert np.max(wks.std(axis=0) / wks.mean(axis=0)) < 0.05


def test_wks_distinguishes_places_on_the_ant():
    V, F = _ant()
    wks = wave_kernel_signature(V, F, n_wks=16)
    assert np.isfinite(wks).all() and np.all(wks >= 0)
    assert np.min(wks.std(axis=0) / wks.mean(axis=0)) > 0.1  # varies over the surface


def test_face_features_layout_and_invariance():
    V, F = _ant()
    C = face_features(V, F, n_wks=12)
    assert C.shape == (len(F), 3 + 3 + 12) and C.dtype == np.float32
    np.testing.assert_allclose(np.linalg.norm(C[:, 3:6], axis=1), 1.0, atol=1e-6)
    assert np.abs(C[:, :3]).max() <= 0.5 + 1e-6  # centred, divided by the bbox diagonal
    C2 = face_features(3.7 * V + np.array([1.0, -2.0, 5.0]), F, n_wks=12)
    np.testing.assert_allclose(C2, C, atol=1e-4)  # translation and scale invariant
    assert face_features(V, F, n_wks=0).shape == (len(F), 6)


def test_face_features_fast_on_coarse_anny_body():
    trimesh = pytest.importorskip("trimesh")
    anny = pytest.importorskip("anny")
    path = Path(anny.__file__).parent / "data" / "topology" / "notoes_collapse10pc.obj"
    if not path.exists():
        pytest.skip(f"{path} not shipped")
    mesh = trimesh.load(path, process=False)
    V, F = np.asarray(mesh.vertices), np.asarray(mesh.faces)
    t = time.perf_counter()
    C = face_features(V, F)
    seconds = time.perf_counter() - t
    assert C.shape == (len(F), 6 + 16) and np.isfinite(C).all()
    assert seconds < 5.0, f"face_features took {seconds:.2f} s on {len(F)} faces"


@pytest.mark.parametrize(
    "kwargs, message",
    [({"n_wks": -1}, "`n_wks` should be >= 0"), ({"n_eigen": 2}, "nonzero eigenvalues"),
     ({"wks_variance": 0.0}, "`wks_variance` should be > 0")],
)
def test_bad_arguments(kwargs, message):
    V, F = _sphere(2)
    with pytest.raises(ValueError, match=message):
        face_features(V, F, **kwargs)
