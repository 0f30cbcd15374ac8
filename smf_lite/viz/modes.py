"""Live or static: which kind of view the notebooks get (:func:`notebook_views`)."""
from __future__ import annotations

import importlib.util
import os
import threading
from collections.abc import Callable

VIEW_MODES = ("live", "static")
"""The two view modes :func:`notebook_views` chooses between."""

_LIVE_MODULES = ("trame_pyvista", "anywidget", "ipywidgets")  # what the interactive extra brings
_state = {"mode": None}  # the mode chosen by the last notebook_views() call (None: static)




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


def main_thread_caller() -> Callable[[Callable[[], None]], None]:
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
