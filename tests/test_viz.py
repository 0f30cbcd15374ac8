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

    monkeypatch.setattr(viz.live, "render_mesh", spy)  # what the slider calls
    viz.frame_slider(frames, F, window_size=(40, 40))
    assert len(seen) == 1 and np.array_equal(seen[0][0], frames[0])
    # one camera for all frames: it frames the largest (last) frame too
    assert seen[0][1] == default_camera(frames)
    with pytest.raises(ValueError, match="`frames_vertices` should have shape \\(T,n,3\\)"):
        viz.frame_slider(V, F)


# --- live or static -------------------------------------------------------------------


@pytest.fixture
def clean_mode(monkeypatch):
    """No mode variables from the caller; pyvista's backend and our mode restored after."""
    from smf_lite import viz

    for var in ("SMF_VIEWS", "CI", "PYVISTA_JUPYTER_BACKEND"):
        monkeypatch.delenv(var, raising=False)
    import sys

    backend, mode = pv.global_theme.jupyter_backend, viz.modes._state["mode"]
    vtklocal = sys.modules.pop("trame.widgets.vtklocal", "absent")
    yield viz
    pv.global_theme.jupyter_backend, viz.modes._state["mode"] = backend, mode
    sys.modules.pop("trame.widgets.vtklocal", None)
    if vtklocal != "absent":
        sys.modules["trame.widgets.vtklocal"] = vtklocal


def test_notebook_views_picks_static_under_ci_and_for_the_test_suite(clean_mode, monkeypatch):
    viz = clean_mode
    assert viz.view_mode() in viz.VIEW_MODES
    monkeypatch.setenv("CI", "true")
    assert viz.notebook_views() == "static" and viz.view_mode() == "static"
    assert pv.global_theme.jupyter_backend == "static"
    monkeypatch.setenv("CI", "0")  # CI=0 is not CI ...
    monkeypatch.setenv("PYVISTA_JUPYTER_BACKEND", "static")  # ... but the test suite's setting is
    assert viz.notebook_views() == "static"
    monkeypatch.delenv("PYVISTA_JUPYTER_BACKEND")
    assert viz.notebook_views() == "static"  # no Jupyter kernel here: nothing to be live in


def test_notebook_views_explicit_choice_wins(clean_mode, monkeypatch):
    viz = clean_mode
    monkeypatch.setenv("CI", "true")
    monkeypatch.setenv("SMF_VIEWS", "static")
    assert viz.notebook_views() == "static"
    if viz.live_views_available():
        monkeypatch.setenv("SMF_VIEWS", "live")
        assert viz.notebook_views() == "live" and pv.global_theme.jupyter_backend == "trame"
        with pytest.raises(ImportError):  # trame-vtklocal would fetch VTK.wasm online
            from trame.widgets import vtklocal  # noqa: F401
        assert viz.notebook_views("static") == "static"  # the argument beats the variable


def test_notebook_views_bad_input(clean_mode, monkeypatch):
    viz = clean_mode
    with pytest.raises(ValueError, match="`mode` should be 'live' or 'static'; got '3d'"):
        viz.notebook_views("3d")
    monkeypatch.setenv("SMF_VIEWS", "yes")
    with pytest.raises(ValueError, match="`SMF_VIEWS` should be 'live' or 'static'; got 'yes'"):
        viz.notebook_views()
    monkeypatch.setattr(viz.modes, "_LIVE_MODULES", ("ipywidgets", "no_such_module_smf"))
    assert not viz.live_views_available()
    with pytest.raises(ImportError, match=r"`mode`='live' needs the interactive extra .*"
                                          r"missing: no_such_module_smf"):
        viz.notebook_views("live")


def test_main_thread_caller_hands_widget_callbacks_to_the_loop_thread():
    import asyncio
    import threading

    from smf_lite.viz.modes import main_thread_caller

    ran_on = []

    async def main():
        call = main_thread_caller()  # made on this (the "kernel main") thread
        worker = threading.Thread(target=call, args=(lambda: ran_on.append(
            threading.current_thread()),))
        worker.start()
        worker.join()
        for _ in range(100):
            if ran_on:
                break
            await asyncio.sleep(0.01)
        call(lambda: ran_on.append(threading.current_thread()))  # same thread: at once

    asyncio.run(main())
    assert ran_on == [threading.current_thread()] * 2


def test_live_scene_moves_meshes_and_colours_in_place():
    from smf_lite.viz.live import LiveScene

    V, F = _sphere()
    cam = default_camera(np.concatenate([V, 1.6 * V]))
    scene = LiveScene([(V, None), (V, V[:, 2])], [F, F], ["a", None], cam, (80, 80),
                       {"clim": (-2.0, 2.0), "scalar_bar": False}, off_screen=True)
    first = scene.screenshot()
    assert first.shape == (80, 160, 3)
    mesh = scene.meshes[1]
    scene.update([(V, None), (1.6 * V, -V[:, 2])])
    np.testing.assert_allclose(mesh.points, 1.6 * V)
    np.testing.assert_allclose(mesh.point_data["values"], -V[:, 2])
    moved = scene.screenshot()
    assert _foreground(moved[:, 80:]).mean() > _foreground(first[:, 80:]).mean()  # bigger
    np.testing.assert_array_equal(moved[:, :80], first[:, :80])  # the other view unchanged
    scene.plotter.close()


def _interact(widget, **values):
    """Set the controls of a static (ipywidgets.interactive) widget and re-run it."""
    for w in widget.kwargs_widgets:
        if w.description in values:
            w.value = values[w.description]
    widget.update()


def _spy_renders(monkeypatch):
    from smf_lite import viz

    seen, real = [], viz.render_mesh

    def spy(X, *args, **kwargs):
        seen.append(np.asarray(X).copy())
        return real(X, *args, **kwargs)

    monkeypatch.setattr(viz.live, "render_mesh", spy)  # what the sliders call
    return seen


def test_frame_slider_side_by_side_and_bad_lengths(monkeypatch):
    import matplotlib

    matplotlib.use("Agg")
    from smf_lite import viz

    V, F = _sphere()
    truth, pred = np.stack([V, 1.2 * V]), np.stack([V, 1.5 * V])
    seen = _spy_renders(monkeypatch)
    w = viz.frame_slider([truth, pred], F, [None, np.ones((2, len(V)))], show=False,
                         titles=["truth", "prediction"], window_size=(40, 40))
    _interact(w, frame=1)
    assert [s.shape for s in seen[-2:]] == [V.shape, V.shape]
    np.testing.assert_allclose(seen[-2], 1.2 * V)
    np.testing.assert_allclose(seen[-1], 1.5 * V)
    with pytest.raises(ValueError, match=r"`frames_vertices\[1\]` should have shape \(T,n,3\) "
                                         r"with the same T"):
        viz.frame_slider([truth, pred[:1]], F)
    with pytest.raises(ValueError, match=r"`scalars` should have one entry per view \(2\); got 3"):
        viz.frame_slider([truth, pred], F, [None, None, None])


def test_mesh_slider_recomputes_the_vertices(monkeypatch):
    import ipywidgets
    import matplotlib

    matplotlib.use("Agg")
    from smf_lite import viz

    V, F = _sphere()
    seen = _spy_renders(monkeypatch)
    slider = ipywidgets.FloatSlider(value=1.0, min=0.5, max=2.0, step=0.5)
    w = viz.mesh_slider(lambda scale: scale * V, F, {"scale": slider}, V[:, 0], show=False,
                        window_size=(40, 40))
    assert slider.description == "scale"  # labelled like ipywidgets.interactive does
    _interact(w, scale=2.0)
    np.testing.assert_allclose(seen[-1], 2.0 * V)
    with pytest.raises(ValueError, match="slider `scale`: expected an ipywidgets widget or an "
                                         "interact abbreviation"):
        viz.mesh_slider(lambda scale: V, F, {"scale": object()})


def _panel_inputs():
    V, F = _sphere()
    T = 3
    truth = np.stack([V * (1 + 0.1 * t) for t in range(T)])
    preds = {"smf_3d": truth + 0.01, "smf_no_codes": truth + 0.05, "njf_per_frame": truth * 0.9}
    results = {"methods": {n: {"mean": {"L2-V": v, "L2-dV": 1.0, "L2-J": 0.5, "L2-N": 20.0}}
                           for n, v in [("smf_3d", 1.0), ("smf_no_codes", 5.0),
                                        ("njf_per_frame", 9.0), ("per_frame_codes", 3.0)]}}
    return results, preds, F, truth


def test_switch_panel_flips_the_method_table_row_and_mesh(monkeypatch):
    import matplotlib

    matplotlib.use("Agg")
    from smf_lite import viz

    results, preds, F, truth = _panel_inputs()
    seen = _spy_renders(monkeypatch)
    w = viz.switch_panel(results, preds, F, truth, show=False, window_size=(40, 40))
    labels = [c.description for c in w.kwargs_widgets]
    assert labels == ["kinetic codes", "correction", "2D keypoints", "frame"]
    assert [c.value for c in w.kwargs_widgets[:3]] == [True, True, False]  # smf_3d first

    import ipywidgets

    caption = next(c for c in w.children if isinstance(c, ipywidgets.HTML))

    def shown():
        return caption.value

    _interact(w, frame=2)
    np.testing.assert_allclose(seen[-1], preds["smf_3d"][2])
    np.testing.assert_allclose(seen[-2], truth[2])
    assert "these switches are <code>smf_3d</code>" in shown()
    _interact(w, **{"kinetic codes": False})
    np.testing.assert_allclose(seen[-1], preds["smf_no_codes"][2])
    assert "these switches are <code>smf_no_codes</code>" in shown()
    assert 'font-weight:bold"><td>smf_no_codes</td><td>5.00</td>' in shown()
    _interact(w, correction=False)
    assert "<code>njf_per_frame</code>" in shown()
    _interact(w, **{"kinetic codes": True})  # per_frame_codes: in the table, not predicted
    assert "<code>per_frame_codes</code>: no prediction given for it" in shown()
    np.testing.assert_allclose(seen[-1], truth[2])
    _interact(w, **{"2D keypoints": True})  # per_frame_2d: a method, not predicted here
    assert "<code>per_frame_2d</code>: no prediction given for it" in shown()
    _interact(w, **{"kinetic codes": False})  # njf_2d: a method, not predicted here
    assert "<code>njf_2d</code>: no prediction given for it" in shown()
    _interact(w, correction=True)  # the correction on 2D keypoints without codes
    assert "no method has these switches" in shown()


def test_switch_panel_bad_input():
    from smf_lite.viz import switch_panel

    results, preds, F, truth = _panel_inputs()
    with pytest.raises(ValueError, match="`results` should be a results dict with a non-empty "
                                         r"'methods' mapping .*got \['smf_3d'\]"):
        switch_panel({"smf_3d": {}}, preds, F, truth)
    with pytest.raises(ValueError, match=r"`ground_truth` should have shape \(T,n,3\)"):
        switch_panel(results, preds, F, truth[0])
    with pytest.raises(ValueError, match="`predictions` should be a non-empty mapping"):
        switch_panel(results, {}, F, truth)
    with pytest.raises(ValueError, match=r"`predictions\['smf_9d'\]`: no such method in "
                                         "`results`"):
        switch_panel(results, {"smf_9d": truth}, F, truth)
    with pytest.raises(ValueError, match=r"`predictions\['smf_3d'\]` should have the shape of "
                                         r"`ground_truth` \(3, 162, 3\), got \(2, 162, 3\)"):
        switch_panel(results, {"smf_3d": truth[:2]}, F, truth)
    bad = {"methods": {"smf_3d": {"mean": {"L2-V": 1.0}}}}
    with pytest.raises(ValueError, match=r"`results\['methods'\]\['smf_3d'\]\['mean'\]` lacks "
                                         r"\['L2-dV', 'L2-J', 'L2-N'\]"):
        switch_panel(bad, {"smf_3d": preds["smf_3d"]}, F, truth)
