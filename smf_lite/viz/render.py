"""Static renders: a mesh off screen to an image array, grids of them, an image slider."""
from __future__ import annotations

from collections.abc import Callable, Sequence

import numpy as np


def to_numpy(x) -> np.ndarray:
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

    V, F = to_numpy(V).astype(np.float64), to_numpy(F).astype(np.int64)
    mesh = pv.PolyData.from_regular_faces(V, F)
    if scalars is not None:
        s = to_numpy(scalars)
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
    P = to_numpy(V).reshape(-1, 3)
    lo, hi = P.min(axis=0), P.max(axis=0)
    centre, radius = 0.5 * (lo + hi), 0.5 * float(np.linalg.norm(hi - lo))
    d = np.asarray(direction, float)
    d = d / np.linalg.norm(d)
    pos = centre + d * margin * radius / np.sin(np.deg2rad(15.0))
    return [tuple(pos), tuple(centre), tuple(np.asarray(up, float))]



def add_styled_mesh(plotter, mesh, has_scalars, *, cmap="viridis", clim=None,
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
        add_styled_mesh(plotter, to_polydata(V, F, scalars), scalars is not None, cmap=cmap,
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
        show_image(render(**values), width)

    display(ipywidgets.interactive(_show, **sliders))


def show_image(img: np.ndarray, width: float) -> None:
    """Show one image with matplotlib, ``width`` inches wide, no axes."""
    import matplotlib.pyplot as plt

    h, w = img.shape[:2]
    fig, ax = plt.subplots(figsize=(width, width * h / w))
    ax.imshow(img)
    ax.axis("off")
    plt.show()
    plt.close(fig)
