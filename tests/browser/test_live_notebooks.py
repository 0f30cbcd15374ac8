"""The live notebooks in a real browser: JupyterLab + Debian's Chromium, driven by Playwright.

The test starts JupyterLab on a loopback port with a random token, serving a temporary
folder that holds copies of the notebooks it drives (so saving them never touches the
repository) and a link to ``benchmarks/``. The kernels run with ``SMF_VIEWS=live``, so the
notebooks' sliders are trame views. For each notebook it opens a fresh workspace, waits
for the kernel to be idle, runs all cells, saves the notebook and reads it back (a
traceback in the page looks like any other output, so errors are read from the saved
file), then drags a slider and checks, by a pixel difference of two screenshots of the
3D view, that the view changed. A last test clicks on a character in the live keypoint
picker of notebook 06 (`smf_lite.viz.picker`) and checks that the click placed a keypoint
(the panel's count and the view). Screenshots go to ``ci-artifacts/browser/`` (or
``$SMF_BROWSER_ARTIFACTS``). Kernels are shut down through the REST API and the server is
stopped by its process id.

Needs the ``interactive`` extra, the ``playwright`` package and a Chromium executable
(``$SMF_CHROMIUM``, else ``/usr/bin/chromium``; Debian: ``apt-get install chromium``); no
browser is downloaded. Without them the test is skipped, unless
``SMF_BROWSER_TEST=required`` (as in ``.ci/run``), where it fails.
"""
from __future__ import annotations

import json
import os
import secrets
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
import urllib.request
from pathlib import Path

import numpy as np
import pytest

REPO = Path(__file__).resolve().parents[2]
ARTIFACTS = Path(os.environ.get("SMF_BROWSER_ARTIFACTS", REPO / "ci-artifacts" / "browser"))
CHROMIUM_ARGS = [
    "--no-sandbox", "--disable-background-networking", "--disable-component-update",
    "--disable-sync", "--no-first-run", "--use-gl=angle", "--use-angle=swiftshader",
    "--enable-unsafe-swiftshader",
]
# notebook -> (text that identifies the slider's cell, the slider's label)
NOTEBOOKS = {
    "00_data_tour.ipynb": ("frame_slider(jump", "frame"),
    "01_poisson_from_jacobians.ipynb": ("mesh_slider(", "bend"),
}
RUN_ALL_TIMEOUT_S = 300
CHANGED_FRACTION = 0.002  # a view "changed" when at least this share of its pixels did


def _missing() -> list[str]:
    from smf_lite.viz import live_views_available

    missing = []
    try:
        import playwright.sync_api  # noqa: F401
    except ImportError:
        missing.append("the playwright package (pip install playwright)")
    if not live_views_available():
        missing.append('the interactive extra (pip install ".[interactive]")')
    if _chromium() is None:
        missing.append("a Chromium executable ($SMF_CHROMIUM or /usr/bin/chromium)")
    return missing


def _chromium() -> str | None:
    path = os.environ.get("SMF_CHROMIUM") or "/usr/bin/chromium"
    return path if Path(path).is_file() and os.access(path, os.X_OK) else shutil.which("chromium")


@pytest.fixture(scope="module", autouse=True)
def _requirements():
    missing = _missing()
    if missing:
        message = "browser test needs " + "; ".join(missing)
        if os.environ.get("SMF_BROWSER_TEST") == "required":
            pytest.fail(message + " (SMF_BROWSER_TEST=required)", pytrace=False)
        pytest.skip(message)


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _get(url: str, timeout: float = 5.0):
    with urllib.request.urlopen(url, timeout=timeout) as r:
        return json.loads(r.read() or b"null")


class Lab:
    """A JupyterLab server of our own: folder, port, token, process; stopped by its pid."""

    def __init__(self, root: Path):
        self.root = root
        self.port, self.token = _free_port(), secrets.token_hex(16)
        self.base = f"http://127.0.0.1:{self.port}"
        (root / "notebooks").mkdir()
        for name in NOTEBOOKS:
            _copy_without_outputs(REPO / "notebooks" / name, root / "notebooks" / name)
        (root / "benchmarks").symlink_to(REPO / "benchmarks")  # what notebooks read
        settings = root / "user-settings" / "@jupyterlab"
        (settings / "notebook-extension").mkdir(parents=True)
        (settings / "apputils-extension").mkdir(parents=True)
        # render every cell (not only those scrolled into view); no news/update prompts
        (settings / "notebook-extension" / "tracker.jupyterlab-settings").write_text(
            json.dumps({"windowingMode": "none"}))
        (settings / "apputils-extension" / "notification.jupyterlab-settings").write_text(
            json.dumps({"fetchNews": "false", "checkForUpdates": False}))
        env = {**os.environ, "SMF_VIEWS": "live", "SMF_QUICK": "1", "OMP_NUM_THREADS": "1",
               "VTK_DEFAULT_OPENGL_WINDOW": "vtkEGLRenderWindow",
               "JUPYTER_CONFIG_DIR": str(root / "config"),
               "JUPYTER_RUNTIME_DIR": str(root / "runtime")}
        env.pop("PYVISTA_JUPYTER_BACKEND", None)  # set to static by the root conftest
        cmd = [sys.executable, "-m", "jupyterlab", "--no-browser",
               "--ServerApp.ip=127.0.0.1", f"--ServerApp.port={self.port}",
               "--ServerApp.port_retries=0", f"--IdentityProvider.token={self.token}",
               f"--ServerApp.root_dir={root}", f"--LabApp.user_settings_dir={settings.parent}",
               f"--LabApp.workspaces_dir={root / 'workspaces'}",
               "--LabApp.expose_app_in_browser=True", "--LabApp.extension_manager=readonly"]
        if hasattr(os, "geteuid") and os.geteuid() == 0:
            cmd.append("--allow-root")
        self.log = root / "jupyterlab.log"
        with open(self.log, "wb") as log:
            self.process = subprocess.Popen(cmd, cwd=root, env=env, stdout=log,
                                            stderr=subprocess.STDOUT)
        self.started = time.perf_counter()
        deadline = time.monotonic() + 60
        while True:
            if self.process.poll() is not None:
                raise RuntimeError(f"JupyterLab exited with {self.process.returncode}:\n"
                                   + self.log_tail())
            try:
                _get(self.api("status"))
                break
            except OSError:
                if time.monotonic() > deadline:
                    raise RuntimeError("JupyterLab did not answer in 60 s:\n" + self.log_tail())
                time.sleep(0.2)
        self.start_seconds = time.perf_counter() - self.started

    def api(self, path: str) -> str:
        return f"{self.base}/api/{path}?token={self.token}"

    def log_tail(self, n: int = 4000) -> str:
        return self.log.read_text(errors="replace")[-n:] if self.log.exists() else ""

    def stop(self) -> None:
        try:
            for kernel in _get(self.api("kernels")):
                req = urllib.request.Request(self.api(f"kernels/{kernel['id']}"),
                                             method="DELETE")
                urllib.request.urlopen(req, timeout=10).close()
        except OSError:
            pass
        if self.process.poll() is None:
            os.kill(self.process.pid, signal.SIGTERM)
            try:
                self.process.wait(timeout=15)
            except subprocess.TimeoutExpired:
                os.kill(self.process.pid, signal.SIGKILL)
                self.process.wait(timeout=5)


@pytest.fixture(scope="module")
def lab(browser_timings):
    t = time.perf_counter()
    root = Path(tempfile.mkdtemp(prefix="smf_lab_"))
    server = Lab(root)
    try:
        yield server
    finally:
        server.stop()
        browser_timings["browser part in all (server start to stop)"] = time.perf_counter() - t
        ARTIFACTS.mkdir(parents=True, exist_ok=True)
        shutil.copy(server.log, ARTIFACTS / "jupyterlab.log")
        shutil.rmtree(root, ignore_errors=True)


@pytest.fixture(scope="module")
def browser():
    from playwright.sync_api import sync_playwright

    with sync_playwright() as p:
        b = p.chromium.launch(executable_path=_chromium(), headless=True, args=CHROMIUM_ARGS)
        try:
            yield b
        finally:
            b.close()


def _png(data: bytes) -> np.ndarray:
    import io

    import imageio.v3 as iio

    return np.asarray(iio.imread(io.BytesIO(data)))[..., :3].astype(np.int16)


def _changed(a: np.ndarray, b: np.ndarray) -> float:
    """Share of pixels whose colour moved by more than 24 levels in some channel."""
    if a.shape != b.shape:
        return 1.0
    return float((np.abs(a - b).max(axis=-1) > 24).mean())


def _steady_view(view, timeout: float = 60.0) -> tuple[bytes, np.ndarray]:
    """Screenshot the 3D view until two shots 0.5 s apart agree and show something."""
    deadline, last = time.monotonic() + timeout, None
    while time.monotonic() < deadline:
        data = view.screenshot()
        img = _png(data)
        if last is not None and _changed(last, img) == 0.0 and img.std() > 5:
            return data, img
        last = img
        time.sleep(0.5)
    raise AssertionError(f"the 3D view did not settle on a picture in {timeout:.0f} s")


def _copy_without_outputs(src: Path, dst: Path) -> None:
    """The notebook with its stored outputs cleared, so that what the test reads back after
    Run All and a save is the browser's run, not the outputs stored in the repository."""
    nb = json.loads(src.read_text())
    for cell in nb["cells"]:
        if cell["cell_type"] == "code":
            cell["outputs"], cell["execution_count"] = [], None
    dst.write_text(json.dumps(nb, indent=1))


def _saved_errors(path: Path) -> tuple[list[str], list[int]]:
    nb = json.loads(path.read_text())
    errors, not_run = [], []
    for i, cell in enumerate(nb["cells"]):
        if cell["cell_type"] != "code":
            continue
        first = [line for line in "".join(cell["source"]).splitlines()
                 if line.strip() and not line.startswith("#")][:1]
        for out in cell.get("outputs", []):
            where = f"cell {i} ({first[0] if first else ''!r})"
            if out.get("output_type") == "error":
                errors.append(f"{where}: {out.get('ename')}: {out.get('evalue')}")
            text = "".join(out.get("text", "")) if out.get("name") == "stderr" else ""
            if "Traceback (most recent call last)" in text:  # printed, not raised
                errors.append(f"{where}: a traceback on stderr, ending "
                              f"{text.strip().splitlines()[-1]!r}")
        if cell.get("execution_count") is None and "".join(cell["source"]).strip():
            not_run.append(i)
    return errors, not_run


def _drag(page, slider, where: float) -> None:
    """Drag the slider's handle with the mouse to ``where`` (0..1) along its track."""
    box = slider.locator(".noUi-handle").bounding_box()
    track = slider.locator(".noUi-target").bounding_box()
    y = box["y"] + box["height"] / 2
    page.mouse.move(box["x"] + box["width"] / 2, y)
    page.mouse.down()
    page.mouse.move(track["x"] + where * track["width"], y, steps=8)
    page.mouse.up()


KERNEL_IDLE_JS = """() => {
  const w = window.jupyterapp && window.jupyterapp.shell.currentWidget;
  const k = w && w.sessionContext && w.sessionContext.session
            && w.sessionContext.session.kernel;
  return !!(k && k.status === 'idle' && w.content && w.content.widgets.length > 0);
}"""

RUN_ALL_JS = """async (timeoutMs) => {
  const app = window.jupyterapp;
  const done = app.commands.execute('notebook:run-all-cells');
  const late = new Promise((_, reject) => setTimeout(
      () => reject(new Error('Run All did not finish in ' + timeoutMs / 1000 + ' s')), timeoutMs));
  return await Promise.race([done, late]);
}"""


@pytest.mark.parametrize("name", list(NOTEBOOKS))
def test_live_notebook_runs_and_its_slider_moves_the_view(lab, browser, browser_timings, name):
    from playwright.sync_api import TimeoutError as PlaywrightTimeout

    marker, label = NOTEBOOKS[name]
    stem = Path(name).stem
    ARTIFACTS.mkdir(parents=True, exist_ok=True)
    cells = json.loads((lab.root / "notebooks" / name).read_text())["cells"]
    slider_cell = next(i for i, c in enumerate(cells)
                       if c["cell_type"] == "code" and marker in "".join(c["source"]))
    timings = {"server start": lab.start_seconds}

    t = time.perf_counter()
    context = browser.new_context(viewport={"width": 1400, "height": 1000})
    page = context.new_page()
    page.set_default_timeout(60_000)
    try:
        page.goto(f"{lab.base}/lab/tree/notebooks/{name}?reset&token={lab.token}")
        page.locator(".jp-Notebook .jp-CodeCell").first.wait_for()
        page.wait_for_function(KERNEL_IDLE_JS, timeout=90_000)
        page.locator("#jp-main-statusbar").get_by_text("Idle").first.wait_for()
        timings["open to idle"] = time.perf_counter() - t

        t = time.perf_counter()
        page.evaluate(RUN_ALL_JS, RUN_ALL_TIMEOUT_S * 1000)
        page.wait_for_function(KERNEL_IDLE_JS, timeout=60_000)
        timings["run all"] = time.perf_counter() - t
        page.evaluate("() => window.jupyterapp.commands.execute('docmanager:save')")
        saved = lab.root / "notebooks" / name
        for _ in range(50):  # the save is done when the file has outputs
            if json.loads(saved.read_text())["cells"][slider_cell].get("outputs"):
                break
            time.sleep(0.2)
        errors, not_run = _saved_errors(saved)
        page.screenshot(path=str(ARTIFACTS / f"{stem}_after_run_all.png"))
        assert not errors, f"{name}: cells raised errors:\n" + "\n".join(errors)
        assert not not_run, f"{name}: cells {not_run} did not run"

        cell = page.locator(".jp-Notebook .jp-Cell").nth(slider_cell)
        view = cell.locator("iframe").first
        cell.scroll_into_view_if_needed()
        try:
            view.wait_for(timeout=30_000)
        except PlaywrightTimeout:
            pytest.fail(f"{name}: cell {slider_cell} shows no live 3D view (no iframe)")
        view.scroll_into_view_if_needed()
        slider = cell.locator(".widget-slider").filter(
            has=page.locator(".widget-label", has_text=label)).first
        readout = slider.locator(".widget-readout")
        before_value = readout.inner_text()
        t = time.perf_counter()
        before_png, before = _steady_view(view)
        timings["view first picture"] = time.perf_counter() - t
        (ARTIFACTS / f"{stem}_view_before.png").write_bytes(before_png)
        assert float((before.max(axis=-1) < 16).mean()) < 0.5, f"{name}: the view is black"

        # two moves: a view that re-renders on the wrong thread goes black from the second
        for step, where in enumerate((0.75, 0.3), start=1):
            t = time.perf_counter()
            _drag(page, slider, where)
            value = readout.inner_text()
            assert value != before_value, (f"{name}: dragging the {label!r} slider did not "
                                           f"move it (still {before_value})")
            deadline = time.monotonic() + 30
            while time.monotonic() < deadline:
                if _changed(before, _png(view.screenshot())) >= CHANGED_FRACTION:
                    break
                time.sleep(0.3)
            after_png, after = _steady_view(view)
            timings[f"slider move {step} to new picture"] = time.perf_counter() - t
            (ARTIFACTS / f"{stem}_view_move{step}.png").write_bytes(after_png)
            stderr = cell.locator(".widget-output "
                                  "[data-mime-type='application/vnd.jupyter.stderr']")
            assert stderr.count() == 0, f"{name}: the slider callback failed:\n" + \
                "\n".join(stderr.all_inner_texts())
            fraction = _changed(before, after)
            assert fraction >= CHANGED_FRACTION, (
                f"{name}: moving {label!r} from {before_value} to {value} changed "
                f"{100 * fraction:.2f}% of the view's pixels (expected at least "
                f"{100 * CHANGED_FRACTION:.1f}%)")
            dark = float((after.max(axis=-1) < 16).mean())
            assert dark < 0.5, f"{name}: {100 * dark:.0f}% of the view is black after " \
                               f"slider move {step}"
            before, before_value = after, value
        page.evaluate("() => window.jupyterapp.commands.execute('docmanager:save')")
        time.sleep(1)
        errors, _ = _saved_errors(saved)
        assert not errors, f"{name}: after the slider moves:\n" + "\n".join(errors)
        page.screenshot(path=str(ARTIFACTS / f"{stem}_page.png"))
        cell.screenshot(path=str(ARTIFACTS / f"{stem}_slider_cell.png"))
    except BaseException:
        page.screenshot(path=str(ARTIFACTS / f"{stem}_failure.png"))
        raise
    finally:
        timings["total"] = sum(v for k, v in timings.items() if k != "server start")
        (ARTIFACTS / f"{stem}_timings.json").write_text(json.dumps(timings, indent=1) + "\n")
        browser_timings[name] = {k: v for k, v in timings.items() if k != "server start"}
        context.close()


PICKER_NOTEBOOK = {
    "cells": [{"cell_type": "code", "execution_count": None, "id": "picker", "metadata": {},
               "outputs": [], "source": [
                   "from data_tools.characters import CHIBI, build_figure\n",
                   "from data_tools.keypoints import KEYPOINT_NAMES\n",
                   "from smf_lite.viz.picker import KeypointPicker\n",
                   "from smf_lite.viz import notebook_views\n",
                   "\n",
                   "notebook_views()\n",
                   "chibi = build_figure(CHIBI)\n",
                   "picker = KeypointPicker(chibi.vertices, chibi.faces, KEYPOINT_NAMES)\n",
                   "picker.view()\n"]}],
    "metadata": {"kernelspec": {"display_name": "Python 3", "language": "python",
                                "name": "python3"}},
    "nbformat": 4, "nbformat_minor": 5,
}


def test_a_click_in_the_live_picker_places_a_keypoint(lab, browser, browser_timings):
    """Notebook 06's keypoint picker: a left click on the character in the live view goes
    through trame to VTK's point picking and back to Python, which places the keypoint:
    the panel's count goes from 0 to 1 and a marker appears in the view."""
    name = "picker_click.ipynb"
    (lab.root / "notebooks" / name).write_text(json.dumps(PICKER_NOTEBOOK))
    context = browser.new_context(viewport={"width": 1400, "height": 1000})
    page = context.new_page()
    page.set_default_timeout(60_000)
    t = time.perf_counter()
    try:
        page.goto(f"{lab.base}/lab/tree/notebooks/{name}?reset&token={lab.token}")
        page.locator(".jp-Notebook .jp-CodeCell").first.wait_for()
        page.wait_for_function(KERNEL_IDLE_JS, timeout=90_000)
        page.evaluate(RUN_ALL_JS, RUN_ALL_TIMEOUT_S * 1000)
        page.wait_for_function(KERNEL_IDLE_JS, timeout=60_000)
        cell = page.locator(".jp-Notebook .jp-Cell").first
        view = cell.locator("iframe").first
        view.wait_for(timeout=30_000)
        status = cell.locator(".widget-html").first
        assert status.inner_text().startswith("0 of 23 placed"), status.inner_text()
        _, before = _steady_view(view)
        box = view.bounding_box()
        page.mouse.click(box["x"] + box["width"] / 2, box["y"] + box["height"] / 2)
        deadline = time.monotonic() + 30
        while time.monotonic() < deadline and not status.inner_text().startswith("1 of 23"):
            time.sleep(0.3)
        ARTIFACTS.mkdir(parents=True, exist_ok=True)
        cell.screenshot(path=str(ARTIFACTS / "picker_after_click.png"))
        assert status.inner_text().startswith("1 of 23 placed"), (
            f"a click on the character did not place a keypoint: {status.inner_text()!r}")
        after_png, after = _steady_view(view)
        (ARTIFACTS / "picker_view_after_click.png").write_bytes(after_png)
        assert _changed(before, after) > 0, "the placed keypoint is not drawn"
    except BaseException:
        ARTIFACTS.mkdir(parents=True, exist_ok=True)
        page.screenshot(path=str(ARTIFACTS / "picker_failure.png"))
        raise
    finally:
        browser_timings["picker click"] = time.perf_counter() - t
        context.close()
