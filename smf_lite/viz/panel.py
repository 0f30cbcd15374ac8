"""The instructor's switch panel (notebook 05): pick a method by its switches, see its
errors and its prediction beside the ground truth."""
from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np

from smf_lite.units import CM_PER_M
from smf_lite.viz.live import mesh_views
from smf_lite.viz.render import default_camera, to_numpy

_PANEL_SWITCHES = ("kinetic codes", "correction", "2D keypoints")


def _method_switches() -> dict:
    """(kinetic codes, correction, 2D) -> method name, from ``smf_lite.evaluation.ablations.SWITCHES``."""
    from smf_lite.evaluation.ablations import SWITCHES

    table = {}
    for name, sw in SWITCHES.items():
        if sw.get("state_feedback"):
            continue  # a fourth switch the panel does not show
        table[(bool(sw["use_kinetic_codes"]), bool(sw["correction"]),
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
        `smf_lite.viz.render.render_mesh`'s styling (e.g. ``window_size`` of each view).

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
    gt = to_numpy(ground_truth).astype(np.float64)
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
        X = to_numpy(X).astype(np.float64)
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

    F = to_numpy(faces)
    cam = default_camera(gt) if camera is None else camera
    return mesh_views(compute, [F, F], controls, titles=["ground truth", None], camera=cam,
                       caption=caption, show=show, width=7.0, **render_kwargs)
