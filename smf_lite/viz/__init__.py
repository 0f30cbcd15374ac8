"""Rendering helpers for the notebooks (``render``: static images; ``modes``: live or
static; ``live``: the sliders; ``panel``: the switch panel): static pyvista images, grids, and sliders that
are live 3D views in JupyterLab and static images everywhere else.

**Two modes, one helper.** Each notebook calls :func:`notebook_views` once near the top.
With the ``interactive`` extra installed (``pip install "smf_lite[interactive]"``: pyvista's
trame backend) and outside CI it returns ``"live"``: the sliders of this package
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
from .live import frame_slider, mesh_slider
from .modes import VIEW_MODES, keep_offline, live_views_available, notebook_views, view_mode
from .panel import switch_panel
from .render import (
    default_camera,
    image_slider,
    render_mesh,
    render_meshes,
    show_images,
    side_by_side,
    to_polydata,
)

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
