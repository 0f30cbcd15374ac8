"""Views driven by widgets, one core for two modes: a live trame view updated in place, or a
static image re-rendered (:func:`frame_slider`, :func:`mesh_slider`)."""
from __future__ import annotations

import traceback
from collections.abc import Callable, Mapping

import numpy as np

from smf_lite.viz.modes import keep_offline, main_thread_caller, view_mode
from smf_lite.viz.render import (
    add_styled_mesh,
    default_camera,
    render_mesh,
    show_image,
    to_numpy,
    to_polydata,
)


class LiveScene:
    """One pyvista plotter with one renderer per view, updated in place.

    Parameters
    ----------
    views : list of (V (n,3), scalars (m,)/(n,) or None)
    faces : list of (m,3) int arrays, one per view
    titles : list of str or None, one per view
    camera : pyvista camera position shared by all views (their cameras are linked)
    window_size : (width, height) of each view
    style : dict
        :func:`render_mesh`'s styling keywords (cmap, clim, color, show_edges, title,
        scalar_bar, extra_meshes).
    off_screen : bool
        True for tests; the live notebook view renders through trame either way.
    """

    def __init__(self, views, faces, titles, camera, window_size=(400, 400), style=None,
                 off_screen=None):
        import pyvista as pv

        style = dict(style or {})
        title = style.pop("title", None)
        w, h = window_size
        self.plotter = pv.Plotter(shape=(1, len(views)), window_size=[w * len(views), h],
                                  notebook=off_screen is None, off_screen=off_screen,
                                  border=False)
        self.meshes = []
        for i, (V, s) in enumerate(views):
            self.plotter.subplot(0, i)
            mesh = to_polydata(V, faces[i], s)
            label = titles[i] if titles[i] is not None else title
            add_styled_mesh(self.plotter, mesh, s is not None, title=label,
                             bar_title=title or f"view {i}", **style)
            self.plotter.camera_position = camera
            self.meshes.append(mesh)
        if len(views) > 1:
            self.plotter.link_views()

    def update(self, views) -> None:
        """Move each view's mesh to new vertices (and scalars), then render.

        Parameters
        ----------
        views : list of (V (n,3), scalars or None), as given to the constructor
        """
        for mesh, (V, s) in zip(self.meshes, views):
            mesh.points = to_numpy(V).astype(np.float64)
            if s is not None:
                data = mesh.cell_data if "values" in mesh.cell_data else mesh.point_data
                data["values"] = to_numpy(s)
                mesh.set_active_scalars("values", preference="cell"
                                        if data is mesh.cell_data else "point")
        self.plotter.render()

    def screenshot(self) -> np.ndarray:
        """The current image, (height, width, 3) uint8."""
        return self.plotter.screenshot(return_img=True)

    def widget(self):
        """The trame view of this plotter as a Jupyter widget (starts the trame server)."""
        keep_offline()
        return self.plotter.show(jupyter_backend="trame", return_viewer=True,
                                 jupyter_kwargs={"collapse_menu": True})


def _control(name, abbrev):
    import ipywidgets

    if isinstance(abbrev, ipywidgets.Widget):
        if hasattr(abbrev, "description") and not abbrev.description:
            abbrev.description = name  # as ipywidgets.interactive labels its sliders
        return abbrev
    widget = ipywidgets.interactive.widget_from_abbrev(abbrev)
    if widget is None:
        raise ValueError(f"slider `{name}`: expected an ipywidgets widget or an interact "
                         f"abbreviation such as (0.0, 1.0, 0.1); got {abbrev!r}")
    widget.description = name
    return widget


def mesh_views(compute, faces, controls: Mapping, *, titles=None, camera=None,
                width: float = 5.0, caption=None, show: bool = True, **style):
    """Widgets -> meshes, live or static by :func:`view_mode`.

    ``compute(**values)`` returns a list of (V, scalars or None), one per view;
    ``caption(**values)``, if given, returns HTML shown above the views.
    """
    import ipywidgets
    from IPython.display import display

    controls = {name: _control(name, w) for name, w in controls.items()}
    k = len(faces)
    titles = list(titles) if titles is not None else [None] * k
    window_size = style.pop("window_size", (400, 400))

    if view_mode() != "live":
        html = ipywidgets.HTML() if caption is not None else None

        def _show(**values):
            if html is not None:
                html.value = caption(**values)
            images = [render_mesh(V, f, s, camera=camera, window_size=window_size,
                                  **({**style, "title": t} if t is not None else style))
                      for (V, s), f, t in zip(compute(**values), faces, titles)]
            show_image(images[0] if k == 1 else np.hstack(images), width)

        box = ipywidgets.interactive(_show, **controls)
        if html is not None:  # the caption between the controls and the image
            box.children = (*box.children[:-1], html, box.children[-1])
        if not show:
            return box
        display(box)
        return None

    values = {name: w.value for name, w in controls.items()}
    scene = LiveScene(compute(**values), faces, titles, camera, window_size, style)
    html = ipywidgets.HTML(caption(**values)) if caption is not None else None
    errors = ipywidgets.Output()
    call = main_thread_caller()

    def _refresh(_change=None):
        def run():
            try:
                now = {name: w.value for name, w in controls.items()}
                if html is not None:
                    html.value = caption(**now)
                scene.update(compute(**now))
            except Exception:  # noqa: BLE001 - shown under the view (no cell is running)
                errors.append_stderr(traceback.format_exc())

        call(run)

    for w in controls.values():
        w.observe(_refresh, names="value")
    box = ipywidgets.VBox([*controls.values(), *([html] if html is not None else []),
                           scene.widget(), errors])
    box.scene = scene  # the plotter stays alive as long as the widget
    if not show:
        return box
    display(box)
    return None


def _as_views(arg, k, name):
    """One array for every view, or a list with one per view."""
    if isinstance(arg, (list, tuple)):
        if len(arg) != k:
            raise ValueError(f"`{name}` should have one entry per view ({k}); got {len(arg)}")
        return list(arg)
    return [arg] * k


def frame_slider(frames_vertices, faces, scalars=None, *, camera=None, description="frame",
                 titles=None, width: float = 5.0, show: bool = True, **render_kwargs):
    """Slider over the frames of an animation: a live view or a static image.

    Parameters
    ----------
    frames_vertices : (T,n,3) array or tensor, or a list of them
        Vertices of every frame; a list shows several sequences side by side (e.g. the
        ground truth and a prediction), all with the same T.
    faces : (m,3) int array or tensor, or a list with one per sequence
    scalars : (T,m) / (T,n) or (m,) / (n,) array, optional, or a list (None entries allowed)
        Per-frame or fixed colouring (e.g. the per-vertex error). Unless ``clim`` is given,
        the colour scale is the range over all frames, so it stays fixed.
    camera : optional
        Shared by all views; default one :func:`default_camera` framing every frame of
        every sequence, so the view stays put. In a live view the cameras are linked:
        rotating one rotates all.
    description : str
        Slider label.
    titles : list of str, optional
        One per sequence.
    width : float
        Width in inches of the static image.
    show : bool
        False returns the widget instead of displaying it.
    **render_kwargs
        :func:`render_mesh`'s styling (cmap, clim, color, show_edges, window_size of each
        view, title, scalar_bar, extra_meshes).

    Returns
    -------
    None, or the widget when ``show=False``. In a static notebook only the first frame is
    rendered by a headless run: start the cell with ``# NBVAL_IGNORE_OUTPUT``.
    """
    import ipywidgets

    several = isinstance(frames_vertices, (list, tuple))
    seqs = [to_numpy(x) for x in (frames_vertices if several else [frames_vertices])]
    k = len(seqs)
    for i, X in enumerate(seqs):
        if X.ndim != 3 or X.shape[-1] != 3 or X.shape[0] != seqs[0].shape[0]:
            where = f"[{i}]" if several else ""
            raise ValueError(f"`frames_vertices{where}` should have shape (T,n,3) with the "
                             f"same T for every sequence, got {X.shape}")
    face_list = [to_numpy(f) for f in _as_views(faces, k, "faces")]
    S = [None if s is None else to_numpy(s) for s in _as_views(scalars, k, "scalars")]
    cam = default_camera(np.concatenate([X.reshape(-1, 3) for X in seqs])) \
        if camera is None else camera
    given = [s for s in S if s is not None]
    if given and "clim" not in render_kwargs:
        render_kwargs["clim"] = (float(min(s.min() for s in given)),
                                 float(max(s.max() for s in given)))

    def compute(**values):
        t = values[description]
        return [(X[t], None if s is None else (s[t] if s.ndim == 2 else s))
                for X, s in zip(seqs, S)]

    slider = ipywidgets.IntSlider(value=0, min=0, max=seqs[0].shape[0] - 1, step=1,
                                  description=description, continuous_update=False)
    return mesh_views(compute, face_list, {description: slider}, titles=titles, camera=cam,
                       width=width, show=show, **render_kwargs)


def mesh_slider(update: Callable, faces, sliders: Mapping, scalars=None, *, camera=None,
                titles=None, width: float = 5.0, show: bool = True, **render_kwargs):
    """Sliders that recompute a mesh's vertices: a live view or a static image.

    Parameters
    ----------
    update : callable
        ``update(**values) -> (n,3)`` vertices (array or tensor), or a list of them to show
        several meshes side by side; called on every slider move.
    faces : (m,3) int array or tensor, or a list with one per mesh
    sliders : mapping name -> ipywidgets widget or interact abbreviation
        e.g. ``{"bend": ipywidgets.FloatSlider(60, min=-90, max=120, step=15)}``.
    scalars : (m,) or (n,) array, optional, or a list with one per mesh
        Fixed colouring.
    camera : optional
        Shared by all views; default :func:`default_camera` of the first result.
    titles : list of str, optional
    width : float
        Width in inches of the static image.
    show : bool
        False returns the widget instead of displaying it.
    **render_kwargs
        :func:`render_mesh`'s styling.

    Returns
    -------
    None, or the widget when ``show=False``.
    """
    controls = {name: _control(name, w) for name, w in sliders.items()}
    first = update(**{name: w.value for name, w in controls.items()})
    k = len(first) if isinstance(first, (list, tuple)) else 1
    face_list = [to_numpy(f) for f in _as_views(faces, k, "faces")]
    S = [None if s is None else to_numpy(s) for s in _as_views(scalars, k, "scalars")]
    if camera is None:
        camera = default_camera(np.concatenate(
            [to_numpy(v).reshape(-1, 3) for v in (first if k > 1 else [first])]))

    def compute(**values):
        out = update(**values)
        out = list(out) if isinstance(out, (list, tuple)) else [out]
        if len(out) != k:
            raise ValueError(f"`update` returned {len(out)} meshes, expected {k} as at first")
        return list(zip(out, S))

    return mesh_views(compute, face_list, controls, titles=titles, camera=camera,
                       width=width, show=show, **render_kwargs)
