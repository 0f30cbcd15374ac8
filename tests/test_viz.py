"""Tests for smf_lite.viz: off-screen renders are real images of the mesh."""
import numpy as np
import pytest

pv = pytest.importorskip("pyvista")

from smf_lite.viz import default_camera, render_mesh, render_meshes, to_polydata


def _sphere():
    s = pv.Icosphere(nsub=2, radius=1.0)
    return np.asarray(s.points), np.asarray(s.regular_faces)


def _foreground(img):
    return np.any(img != img[0, 0], axis=-1)  # pixels that differ from the corner (background)


def test_render_mesh_draws_the_mesh_in_the_middle():
    V, F = _sphere()
    img = render_mesh(V, F, window_size=(120, 100))
    assert img.shape == (100, 120, 3) and img.dtype == np.uint8
    fg = _foreground(img)
    assert 0.05 < fg.mean() < 0.9  # something drawn, not everything
    assert fg[50, 60]  # the sphere covers the centre of the image


def test_scalars_per_face_and_per_vertex_change_the_colours():
    V, F = _sphere()
    plain = render_mesh(V, F, window_size=(80, 80), scalar_bar=False)
    per_face = render_mesh(V, F, np.arange(len(F), dtype=float), window_size=(80, 80),
                           scalar_bar=False)
    per_vertex = render_mesh(V, F, V[:, 2], window_size=(80, 80), scalar_bar=False)
    assert not np.array_equal(plain, per_face) and not np.array_equal(per_face, per_vertex)
    mesh = to_polydata(V, F, np.arange(len(F)))
    assert mesh.n_cells == len(F) and "values" in mesh.cell_data
    assert len(render_meshes([(V, F), (V * 0.5, F, V[:, 0])], window_size=(40, 40))) == 2


def test_default_camera_fits_the_bounding_sphere():
    V, _ = _sphere()
    pos, focal, _up = default_camera(V + 3.0)
    np.testing.assert_allclose(focal, [3.0, 3.0, 3.0], atol=0.1)
    assert pos[1] < focal[1]  # looks from -y
    radius = 0.5 * np.linalg.norm(np.ptp(V, axis=0))
    assert np.linalg.norm(np.subtract(pos, focal)) == pytest.approx(radius / np.sin(np.radians(15)))


def test_bad_scalars_length():
    V, F = _sphere()
    with pytest.raises(ValueError, match="one value per face \\(m=320\\) or per vertex"):
        render_mesh(V, F, np.zeros(7))


def test_frame_slider_renders_the_first_frame(monkeypatch):
    pytest.importorskip("ipywidgets")
    import matplotlib

    matplotlib.use("Agg")
    from smf_lite import viz

    V, F = _sphere()
    frames = np.stack([V, 1.5 * V, 2.0 * V])  # (T=3, n, 3)
    seen = []
    real_render = viz.render_mesh

    def spy(X, *args, **kwargs):
        seen.append((np.asarray(X).copy(), kwargs["camera"]))
        return real_render(X, *args, **kwargs)

    monkeypatch.setattr(viz, "render_mesh", spy)
    viz.frame_slider(frames, F, window_size=(40, 40))
    assert len(seen) == 1 and np.array_equal(seen[0][0], frames[0])
    # one camera for all frames: it frames the largest (last) frame too
    assert seen[0][1] == default_camera(frames)
    with pytest.raises(ValueError, match="`frames_vertices` should have shape \\(T,n,3\\)"):
        viz.frame_slider(V, F)
