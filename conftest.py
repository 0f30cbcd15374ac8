"""Root pytest configuration: headless rendering and quick notebooks for every run.

The notebook kernels started by nbval inherit this process's environment, so the
variables set here reach them too.
"""
import os

os.environ.setdefault("VTK_DEFAULT_OPENGL_WINDOW", "vtkEGLRenderWindow")
os.environ.setdefault("PYVISTA_JUPYTER_BACKEND", "static")
os.environ.setdefault("PYVISTA_OFF_SCREEN", "true")
os.environ.setdefault("SMF_QUICK", "1")
