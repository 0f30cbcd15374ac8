"""Rendering helpers for the notebooks: static pyvista images, grids, and sliders that
are live 3D views in JupyterLab and static images everywhere else.

**Two modes, one helper.** Each notebook calls :func:`notebook_views` once near the top.
With the ``interactive`` extra installed (``pip install "smf_lite[interactive]"``: pyvista's
trame backend) and outside CI it returns ``"live"``: the sliders of this module
(:func:`frame_slider`, :func:`mesh_slider`, :func:`switch_panel`) then show a trame view
of the mesh that can be rotated and zoomed, and moving a slider updates that view. Without
the extra, under CI (``CI`` set) or when ``PYVISTA_JUPYTER_BACKEND=static`` (the test
suite), it returns ``"static"``: the same calls re-render a static image. The notebooks'
text is the same in both modes. ``SMF_VIEWS=live`` or ``SMF_VIEWS=static`` overrides the
choice (the browser test sets ``live``).

Static images render **off screen** to an image array, so they work the same in Jupyter,
in CI (nbval, no display; set ``VTK_DEFAULT_OPENGL_WINDOW=vtkEGLRenderWindow``) and in
scripts. Images are shown with matplotlib, and static sliders are ``ipywidgets`` that
re-render an image (VTK's own slider widgets do not work in a browser). A live view's
re-render always runs on the kernel's main thread, where VTK's OpenGL context lives:
JupyterLab 4 may deliver widget messages on another kernel thread ("comms over
subshells"), and rendering there gives black images.

Typical use::

    VIEWS = notebook_views()                       # "live" or "static"
    img = render_mesh(V, F, scalars=angle_per_face, clim=(0, 90), title="rotation (deg)")
    show_images([img_a, img_b], titles=["rest", "deformed"])
    frame_slider(X_frames, F)                      # (T,n,3) vertices -> slider over k
    frame_slider([X_true, X_pred], F, [None, err], titles=["truth", "prediction"])
    mesh_slider(lambda amount: solve(amount), F, {"amount": (0.0, 1.0, 0.1)})
    image_slider(lambda amount: render_mesh(...), amount=(0.0, 1.0, 0.1))

Argument conventions: ``V`` (n,3) and ``F`` (m,3) as everywhere in smf_lite, numpy or
torch. ``scalars`` may have one value per face (m,) or per vertex (n,); faces win if
m == n. ``camera`` is any pyvista camera position: a string such as ``"xy"``, ``"xz"``,
``"yz"``, ``"iso"``, or a (position, focal point, view up) triple; ``camera=None``
looks along -y with z up (the Anny body's front view).
"""
from __future__ import annotations

import importlib.util
import os
import threading
import traceback
from collections.abc import Callable, Mapping, Sequence

import numpy as np

from smf_lite.units import CM_PER_M

__all__ = [
    "VIEW_MODES",
    "default_camera",
    "frame_slider",
    "image_slider",
    "keep_offline",
    "live_views_available",
    "mesh_slider",
    "notebook_views",
    "render_mesh",
    "render_meshes",
    "show_images",
    "side_by_side",
    "switch_panel",
    "to_polydata",
    "view_mode",
]

VIEW_MODES = ("live", "static")
"""The two view modes :func:`notebook_views` chooses between."""

_LIVE_MODULES = ("trame_pyvista", "anywidget", "ipywidgets")  # what the interactive extra brings
_state = {"mode": None}  # the mode chosen by the last notebook_views() call (None: static)


def _np(x) -> np.ndarray:
    if hasattr(x, "detach"):
        x = x.detach().cpu().numpy()
    return np.asarray(x)


def to_polydata(V, F, scalars=None, name: str = "values"):
    """A ``pyvista.PolyData`` triangle mesh, optionally carrying per-face/vertex scalars.

    Parameters
    ----------
    V : (n,3) array or tensor
    F : (m,3) int array or tensor
    scalars : (m,) or (n,) array, optional
    name : str
        Name of the scalar array.

    Returns
    -------
    pyvista.PolyData
    """
    import pyvista as pv

    V, F = _np(V).astype(np.float64), _np(F).astype(np.int64)
    mesh = pv.PolyData.from_regular_faces(V, F)
    if scalars is not None:
        s = _np(scalars)
        if s.shape[0] == F.shape[0]:
            mesh.cell_data[name] = s
        elif s.shape[0] == V.shape[0]:
            mesh.point_data[name] = s
        else:
            raise ValueError(
                f"`scalars` should have one value per face (m={F.shape[0]}) or per vertex "
                f"(n={V.shape[0]}); got shape {s.shape}"
            )
    return mesh


def default_camera(V, direction=(0.0, -1.0, 0.0), up=(0.0, 0.0, 1.0), margin: float = 1.0):
    """A camera that looks at the bounding box of V from ``direction`` and fits it all.

    Parameters
    ----------
    V : (n,3) or (T,n,3) array or tensor
        Points to frame (pass all frames, so a slider keeps one camera).
    direction : 3 floats
        From the centre towards the camera; default -y (the front of the Anny body).
    up : 3 floats
        View-up vector; default +z.
    margin : float
        1 places the camera so the bounding sphere of V just fits pyvista's 30 degree
        view angle; smaller zooms in.

    Returns
    -------
    list
        ``[position, focal point, view up]``, a pyvista camera position.
    """
    P = _np(V).reshape(-1, 3)
    lo, hi = P.min(axis=0), P.max(axis=0)
    centre, radius = 0.5 * (lo + hi), 0.5 * float(np.linalg.norm(hi - lo))
    d = np.asarray(direction, float)
    d = d / np.linalg.norm(d)
    pos = centre + d * margin * radius / np.sin(np.deg2rad(15.0))
    return [tuple(pos), tuple(centre), tuple(np.asarray(up, float))]



def _add_styled_mesh(plotter, mesh, has_scalars, *, cmap="viridis", clim=None,
                     color="lightsteelblue", show_edges=False, title=None, scalar_bar=True,
                     extra_meshes=(), bar_title=None):
    """Add ``mesh`` to the plotter's current renderer the way :func:`render_mesh` draws it."""
    kwargs = {"show_edges": show_edges, "smooth_shading": False}
    if not has_scalars:
        plotter.add_mesh(mesh, color=color, **kwargs)
    else:
        bar = {"title": bar_title if bar_title is not None else (title or ""), "n_labels": 3,
               "fmt": "%.3g", "vertical": True, "position_x": 0.86, "position_y": 0.15,
               "width": 0.06, "height": 0.7, "title_font_size": 12, "label_font_size": 11}
        plotter.add_mesh(mesh, scalars="values", cmap=cmap, clim=clim,
                         show_scalar_bar=scalar_bar, scalar_bar_args=bar, **kwargs)
    for extra in extra_meshes:
        ev, ef, *ec = extra
        plotter.add_mesh(to_polydata(ev, ef), color=ec[0] if ec else "salmon", opacity=0.6)
    if title and (not has_scalars or not scalar_bar):
        plotter.add_text(title, font_size=10)

def render_mesh(
    V,
    F,
    scalars=None,
    *,
    cmap: str = "viridis",
    clim: tuple[float, float] | None = None,
    color: str = "lightsteelblue",
    show_edges: bool = False,
    camera=None,
    window_size: tuple[int, int] = (400, 400),
    title: str | None = None,
    scalar_bar: bool = True,
    extra_meshes: Sequence = (),
) -> np.ndarray:
    """Render one mesh off screen and return the image.

    Parameters
    ----------
    V : (n,3) array or tensor
    F : (m,3) int array or tensor
    scalars : (m,) or (n,) array, optional
        Coloured with ``cmap`` over ``clim`` (default: the data range); else ``color``.
    cmap, clim, color, show_edges
        Passed to ``pyvista.Plotter.add_mesh``.
    camera : str or triple, optional
        See the module docstring; default :func:`default_camera` of V.
    window_size : (width, height)
    title : str, optional
        Written at the top of the image (and used as the scalar bar title).
    scalar_bar : bool
        Show the colour bar when scalars are given.
    extra_meshes : sequence of (V, F) or (V, F, color)
        More meshes drawn in the same image (e.g. a target in wireframe colour).

    Returns
    -------
    image : (height, width, 3) uint8 ndarray
    """
    import pyvista as pv

    plotter = pv.Plotter(off_screen=True, window_size=list(window_size))
    try:
        _add_styled_mesh(plotter, to_polydata(V, F, scalars), scalars is not None, cmap=cmap,
                         clim=clim, color=color, show_edges=show_edges, title=title,
                         scalar_bar=scalar_bar, extra_meshes=extra_meshes)
        plotter.camera_position = default_camera(V) if camera is None else camera
        return plotter.screenshot(return_img=True)
    finally:
        plotter.close()


def render_meshes(meshes: Sequence, titles: Sequence[str] | None = None, **kwargs) -> list:
    """Render several meshes with the same settings.

    Parameters
    ----------
    meshes : sequence of (V, F) or (V, F, scalars)
    titles : sequence of str, optional
    **kwargs
        Passed to :func:`render_mesh` (e.g. a shared ``clim`` and ``camera``).

    Returns
    -------
    list of (height, width, 3) uint8 images
    """
    titles = list(titles) if titles is not None else [None] * len(meshes)
    images = []
    for mesh, title in zip(meshes, titles):
        V, F, *s = mesh
        images.append(render_mesh(V, F, s[0] if s else None, title=title, **kwargs))
    return images


def show_images(images: Sequence[np.ndarray], titles: Sequence[str] | None = None,
                ncols: int | None = None, width: float = 3.2, suptitle: str | None = None):
    """Show images side by side with matplotlib (no axes).

    Parameters
    ----------
    images : sequence of (h, w, 3) arrays
    titles : sequence of str, optional
    ncols : int, optional
        Images per row; default all in one row.
    width : float
        Inches per image.
    suptitle : str, optional

    Returns
    -------
    None
        The figure is shown (``plt.show()``) and closed, so nothing is displayed twice.
    """
    import matplotlib.pyplot as plt

    k = len(images)
    ncols = k if ncols is None else min(ncols, k)
    nrows = -(-k // ncols)
    h, w = images[0].shape[:2]
    fig, axes = plt.subplots(nrows, ncols, figsize=(width * ncols, width * nrows * h / w),
                             squeeze=False)
    for ax in axes.ravel():
        ax.axis("off")
    for i, img in enumerate(images):
        ax = axes.ravel()[i]
        ax.imshow(img)
        if titles is not None and titles[i]:
            ax.set_title(titles[i], fontsize=10)
    if suptitle:
        fig.suptitle(suptitle)
    fig.tight_layout()
    plt.show()
    plt.close(fig)


def side_by_side(meshes: Sequence, titles: Sequence[str] | None = None, ncols=None,
                 **kwargs):
    """Render meshes and show them in one row: :func:`render_meshes` + :func:`show_images`.

    Parameters
    ----------
    meshes : sequence of (V, F) or (V, F, scalars)
    titles : sequence of str, optional
    ncols : int, optional
    **kwargs
        Passed to :func:`render_mesh`. Titles go above each image (not into the render).

    Returns
    -------
    None
    """
    show_images(render_meshes(meshes, None, **kwargs), titles, ncols=ncols)


def image_slider(render: Callable[..., np.ndarray], width: float = 5.0, **sliders):
    """An ipywidgets slider (or several) that re-renders a static image.

    Parameters
    ----------
    render : callable
        ``render(**values) -> (h, w, 3) image``; called on every slider move.
    width : float
        Figure width in inches.
    **sliders
        Keyword -> an ipywidgets slider or an ``interact`` abbreviation such as
        ``(0.0, 1.0, 0.1)``.

    Returns
    -------
    None
        The ``ipywidgets.interactive`` widget is displayed; in a headless run it renders
        the initial values once. Start notebook cells that call it with the line
        ``# NBVAL_IGNORE_OUTPUT`` (the widget's text differs between runs).
    """
    import ipywidgets
    from IPython.display import display

    def _show(**values):
        _show_image(render(**values), width)

    display(ipywidgets.interactive(_show, **sliders))


def _show_image(img: np.ndarray, width: float) -> None:
    """Show one image with matplotlib, ``width`` inches wide, no axes."""
    import matplotlib.pyplot as plt

    h, w = img.shape[:2]
    fig, ax = plt.subplots(figsize=(width, width * h / w))
    ax.imshow(img)
    ax.axis("off")
    plt.show()
    plt.close(fig)


# ---------------------------------------------------------------------------------------
# live or static: the choice


def live_views_available() -> bool:
    """Whether the ``interactive`` extra (pyvista's trame backend) is installed.

    Returns
    -------
    bool
        True when ``trame_pyvista``, ``anywidget`` and ``ipywidgets`` can be imported.
    """
    return all(importlib.util.find_spec(name) is not None for name in _LIVE_MODULES)


def _truthy(value: str | None) -> bool:
    return (value or "").strip().lower() not in ("", "0", "false", "no", "off")


def _in_kernel() -> bool:
    try:
        from IPython import get_ipython
    except ImportError:  # pragma: no cover - IPython comes with jupyterlab
        return False
    shell = get_ipython()
    return shell is not None and getattr(shell, "kernel", None) is not None


def notebook_views(mode: str | None = None) -> str:
    """Choose live 3D views or static images for this notebook; call it once near the top.

    The choice, in order: ``mode`` if given; else the ``SMF_VIEWS`` environment variable
    (``live`` or ``static``); else ``"static"`` under CI (``CI`` set to anything but
    ``0``/``false``) or when ``PYVISTA_JUPYTER_BACKEND`` is ``static`` or ``none`` (the test
    suite sets it); else ``"live"`` when the ``interactive`` extra is installed and the code
    runs in a Jupyter kernel; else ``"static"``. It also sets pyvista's own notebook
    backend (``pyvista.global_theme.jupyter_backend``: ``"trame"`` or ``"static"``), so a
    plain ``plotter.show()`` follows the same choice.

    Parameters
    ----------
    mode : {"live", "static"}, optional
        Force a mode.

    Returns
    -------
    str
        ``"live"`` or ``"static"``, also what :func:`view_mode` returns from now on.

    Raises
    ------
    ValueError
        ``mode`` or ``SMF_VIEWS`` is neither ``live`` nor ``static``.
    ImportError
        Live views were asked for but the ``interactive`` extra is missing.
    """
    source = "mode"
    if mode is None and os.environ.get("SMF_VIEWS", "").strip():
        mode, source = os.environ["SMF_VIEWS"].strip(), "SMF_VIEWS"
    if mode is not None:
        if mode not in VIEW_MODES:
            raise ValueError(f"`{source}` should be 'live' or 'static'; got {mode!r}")
        if mode == "live" and not live_views_available():
            missing = [m for m in _LIVE_MODULES if importlib.util.find_spec(m) is None]
            raise ImportError(f"`{source}`='live' needs the interactive extra "
                              f"(pip install \"smf_lite[interactive]\"); missing: "
                              f"{', '.join(missing)}")
    elif _truthy(os.environ.get("CI")) or os.environ.get(
            "PYVISTA_JUPYTER_BACKEND", "").strip().lower() in ("static", "none"):
        mode = "static"
    else:
        mode = "live" if live_views_available() and _in_kernel() else "static"
    import pyvista as pv

    if mode == "live":
        keep_offline()
    pv.global_theme.jupyter_backend = "trame" if mode == "live" else "static"
    _state["mode"] = mode
    return mode


def keep_offline() -> None:
    """Stop trame-pyvista from loading trame-vtklocal, which goes online on first use.

    When it can import ``trame.widgets.vtklocal``, trame-pyvista registers it with every
    trame server it starts, and registering downloads VTK's WebAssembly build from the
    internet (a traceback in the notebook when offline). The live views here render with
    trame-vtk (in the kernel, or with vtk.js in the browser) and do not need it, so the
    module is marked as unavailable unless something already imported it.
    """
    import sys

    sys.modules.setdefault("trame.widgets.vtklocal", None)


def view_mode() -> str:
    """The mode chosen by the last :func:`notebook_views` call (``"static"`` before any).

    Returns
    -------
    str
        ``"live"`` or ``"static"``.
    """
    return _state["mode"] or "static"


def _main_thread_caller() -> Callable[[Callable[[], None]], None]:
    """A function ``call(fn)`` that runs ``fn`` on the thread that created it.

    Made on the kernel's main thread (while a cell runs, so its asyncio loop is running):
    a widget callback delivered on another thread is handed to that loop, so VTK always
    renders where its OpenGL context was made.
    """
    import asyncio

    try:
        loop = asyncio.get_running_loop()
    except RuntimeError:
        try:
            loop = asyncio.get_event_loop_policy().get_event_loop()
        except RuntimeError:
            loop = None
    home = threading.current_thread()

    def call(fn: Callable[[], None]) -> None:
        if threading.current_thread() is home or loop is None or loop.is_closed():
            fn()
        else:
            loop.call_soon_threadsafe(fn)

    return call


# ---------------------------------------------------------------------------------------
# views driven by widgets: one core, two modes


class _LiveScene:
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
            _add_styled_mesh(self.plotter, mesh, s is not None, title=label,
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
            mesh.points = _np(V).astype(np.float64)
            if s is not None:
                data = mesh.cell_data if "values" in mesh.cell_data else mesh.point_data
                data["values"] = _np(s)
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


def _mesh_views(compute, faces, controls: Mapping, *, titles=None, camera=None,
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
            _show_image(images[0] if k == 1 else np.hstack(images), width)

        box = ipywidgets.interactive(_show, **controls)
        if html is not None:  # the caption between the controls and the image
            box.children = (*box.children[:-1], html, box.children[-1])
        if not show:
            return box
        display(box)
        return None

    values = {name: w.value for name, w in controls.items()}
    scene = _LiveScene(compute(**values), faces, titles, camera, window_size, style)
    html = ipywidgets.HTML(caption(**values)) if caption is not None else None
    errors = ipywidgets.Output()
    call = _main_thread_caller()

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
    seqs = [_np(x) for x in (frames_vertices if several else [frames_vertices])]
    k = len(seqs)
    for i, X in enumerate(seqs):
        if X.ndim != 3 or X.shape[-1] != 3 or X.shape[0] != seqs[0].shape[0]:
            where = f"[{i}]" if several else ""
            raise ValueError(f"`frames_vertices{where}` should have shape (T,n,3) with the "
                             f"same T for every sequence, got {X.shape}")
    face_list = [_np(f) for f in _as_views(faces, k, "faces")]
    S = [None if s is None else _np(s) for s in _as_views(scalars, k, "scalars")]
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
    return _mesh_views(compute, face_list, {description: slider}, titles=titles, camera=cam,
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
    face_list = [_np(f) for f in _as_views(faces, k, "faces")]
    S = [None if s is None else _np(s) for s in _as_views(scalars, k, "scalars")]
    if camera is None:
        camera = default_camera(np.concatenate(
            [_np(v).reshape(-1, 3) for v in (first if k > 1 else [first])]))

    def compute(**values):
        out = update(**values)
        out = list(out) if isinstance(out, (list, tuple)) else [out]
        if len(out) != k:
            raise ValueError(f"`update` returned {len(out)} meshes, expected {k} as at first")
        return list(zip(out, S))

    return _mesh_views(compute, face_list, controls, titles=titles, camera=camera,
                       width=width, show=show, **render_kwargs)


# ---------------------------------------------------------------------------------------
# the instructor's switch panel (notebook 05)

_PANEL_SWITCHES = ("kinetic codes", "correction", "2D keypoints")


def _method_switches() -> dict:
    """(kinetic codes, correction, 2D) -> method name, from ``smf_lite.evaluation.ablations.SWITCHES``."""
    from smf_lite.evaluation.ablations import SWITCHES

    table = {}
    for name, sw in SWITCHES.items():
        if sw.get("state_feedback"):
            continue  # a fourth switch the panel does not show
        table[(bool(sw["use_kinetic_codes"]), bool(sw["use_correction"]),
               sw.get("keypoint_dim", 3) == 2)] = name
    return table


def switch_panel(results: Mapping, predictions: Mapping, faces, ground_truth, *,
                 metrics: Sequence[str] = ("L2-V", "L2-dV", "L2-J", "L2-N"), camera=None,
                 digits: int = 2, show: bool = True, **render_kwargs):
    """Turn kinetic codes / the correction / 2D keypoints on or off and see what changes.

    Three toggles pick the method of ``smf_lite.evaluation.ablations.SWITCHES`` with those switches
    (all on but 2D is ``smf_3d``; codes off is ``smf_no_codes``; correction off is
    ``per_frame_codes``; both off is ``njf_per_frame``; 2D on is ``smf_2d``, and without
    the correction ``per_frame_2d``). Above the views, the table of ``results`` with that
    method's row marked; below, the ground truth and the method's prediction side by side
    at the slider's frame, the prediction coloured by its per-vertex error (cm, one colour
    scale for every method and frame). A combination no method has (2D without codes), or
    one without a prediction, says so and shows the ground truth only.

    Parameters
    ----------
    results : mapping
        A results dict of :func:`smf_lite.evaluation.evaluate_methods` or
        ``load_results``: ``results["methods"][name]["mean"][metric]``.
    predictions : mapping name -> (T,n,3) array or tensor
        Each method's prediction on one sequence (``model.animate(...)``, metres).
    faces : (m,3) int array or tensor
    ground_truth : (T,n,3) array or tensor
        That sequence's true vertices.
    metrics : sequence of str
        Columns of the table.
    camera : optional
        Default :func:`default_camera` of the ground truth.
    digits : int
        Decimals in the table.
    show : bool
        False returns the widget instead of displaying it.
    **render_kwargs
        :func:`render_mesh`'s styling (e.g. ``window_size`` of each view).

    Returns
    -------
    None, or the widget when ``show=False``.
    """
    import ipywidgets

    methods = results.get("methods") if isinstance(results, Mapping) else None
    if not isinstance(methods, Mapping) or not methods:
        got = sorted(results) if isinstance(results, Mapping) else type(results).__name__
        raise ValueError("`results` should be a results dict with a non-empty 'methods' "
                         f"mapping (evaluate_methods / load_results); got {got}")
    gt = _np(ground_truth).astype(np.float64)
    if gt.ndim != 3 or gt.shape[-1] != 3:
        raise ValueError(f"`ground_truth` should have shape (T,n,3), got {gt.shape}")
    if not isinstance(predictions, Mapping) or not predictions:
        raise ValueError("`predictions` should be a non-empty mapping method name -> (T,n,3)"
                         f" vertices; got {type(predictions).__name__}")
    preds = {}
    for name, X in predictions.items():
        if name not in methods:
            raise ValueError(f"`predictions[{name!r}]`: no such method in `results` "
                             f"(it has {', '.join(methods)})")
        X = _np(X).astype(np.float64)
        if X.shape != gt.shape:
            raise ValueError(f"`predictions[{name!r}]` should have the shape of "
                             f"`ground_truth` {gt.shape}, got {X.shape}")
        preds[name] = X
    for name, m in methods.items():
        missing = [k for k in metrics if k not in m.get("mean", {})]
        if missing:
            raise ValueError(f"`results['methods'][{name!r}]['mean']` lacks {missing}")
    by_switches = _method_switches()
    error_cm = {name: CM_PER_M * np.linalg.norm(X - gt, axis=-1) for name, X in preds.items()}
    top = max(float(np.percentile(e, 99)) for e in error_cm.values())
    render_kwargs.setdefault("clim", (0.0, top if top > 0 else 1.0))
    render_kwargs.setdefault("title", "error (cm)")
    start = "smf_3d" if "smf_3d" in preds else next(iter(preds))
    on = next((key for key, n in by_switches.items() if n == start), (True, True, False))
    toggles = {label: ipywidgets.ToggleButton(value=v, description=label)
               for label, v in zip(_PANEL_SWITCHES, on)}
    frame = ipywidgets.IntSlider(value=0, min=0, max=gt.shape[0] - 1,
                                 description="frame", continuous_update=False)
    controls = {**toggles, "frame": frame}

    def chosen(values):
        name = by_switches.get(tuple(bool(values[s]) for s in _PANEL_SWITCHES))
        return name if name in preds else None, name

    def caption(**values):
        name, wanted = chosen(values)
        if wanted is None:
            note = "no method has these switches (2D keypoints come with kinetic codes)"
        elif name is None:
            note = f"<code>{wanted}</code>: no prediction given for it"
        else:
            note = f"these switches are <code>{name}</code>"
        head = "".join(f"<th>{k}</th>" for k in ("method", *metrics))
        rows = []
        for n, m in methods.items():
            mark = ' style="background:#ffe9a8;font-weight:bold"' if n == wanted else ""
            cells = "".join(f"<td>{m['mean'][k]:.{digits}f}</td>" for k in metrics)
            rows.append(f"<tr{mark}><td>{n}</td>{cells}</tr>")
        return (f"<p>{note}</p><table><tr>{head}</tr>{''.join(rows)}</table>")

    def compute(**values):
        name, _ = chosen(values)
        t = values["frame"]
        if name is None:
            return [(gt[t], None), (gt[t], np.zeros(gt.shape[1]))]
        return [(gt[t], None), (preds[name][t], error_cm[name][t])]

    F = _np(faces)
    cam = default_camera(gt) if camera is None else camera
    return _mesh_views(compute, [F, F], controls, titles=["ground truth", None], camera=cam,
                       caption=caption, show=show, width=7.0, **render_kwargs)
