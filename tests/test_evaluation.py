"""Tests for smf_lite.evaluation: metrics per sequence, results layout, tables, drift."""
import json
import math
from dataclasses import dataclass

import numpy as np
import pytest
import torch
import trimesh

from smf_lite import metrics
from smf_lite.evaluation import (
    METRICS,
    SCHEMA,
    drift_statistics,
    evaluate_methods,
    load_results,
    long_sequence_errors,
    markdown_table,
    plot_drift,
    save_results,
    sequence_metrics,
    validate_results,
)
from smf_lite.models import SMF, SMFConfig
from smf_lite.models.deformation import DeformationConfig

K = 4


@dataclass
class Seq:
    """A sequence in the duck-typed layout evaluation reads (the data_tools fields)."""

    vertices: np.ndarray
    faces: np.ndarray
    rest_vertices: np.ndarray
    keypoints: np.ndarray
    keypoints_2d: np.ndarray
    motion: str
    body: str


@pytest.fixture(scope="module")
def mesh():
    m = trimesh.creation.icosphere(subdivisions=1)
    return np.asarray(m.vertices) * np.array([0.2, 0.3, 0.9]), np.asarray(m.faces)


def _sequence(mesh, motion, body, T=8, seed=0):
    V, F = mesh
    rng = np.random.default_rng(seed)
    X = V[None] + np.linspace(0, 0.2, T)[:, None, None] * np.array([1.0, 0, 0])
    X = X + 0.003 * rng.normal(size=X.shape)
    kp = X[:, rng.choice(len(V), K, replace=False)].astype(np.float32)
    return Seq(X, F, V, kp, kp[..., :2].copy(), motion, body)


def _model(**kw):
    torch.manual_seed(0)
    return SMF(SMFConfig(n_keypoints=K, deformation=DeformationConfig(n_wks=4, n_eigen=12,
                                                                      hidden=16), **kw)).eval()


def test_sequence_metrics_of_a_translated_copy(mesh):
    seq = _sequence(mesh, "walk", "a")
    shift = np.array([0.03, -0.04, 0.0])  # 5 cm
    out = sequence_metrics(seq.vertices + shift, seq.vertices, seq.faces, seq.rest_vertices,
                           per_frame=True)
    assert out["L2-V"] == pytest.approx(5.0, rel=1e-9)  # centimetres
    assert out["L2-dV"] == pytest.approx(0.0, abs=1e-9)
    assert out["L2-J"] == pytest.approx(0.0, abs=1e-9)
    assert out["L2-N"] == pytest.approx(0.0, abs=1e-5)
    assert out["frames"] == 8 and np.allclose(out["L2-V per frame"], 5.0)


def test_sequence_metrics_match_the_metric_functions(mesh):
    a, b = _sequence(mesh, "walk", "a", seed=1), _sequence(mesh, "walk", "a", seed=2)
    out = sequence_metrics(a.vertices, b.vertices, a.faces, a.rest_vertices)
    assert out["L2-V"] == pytest.approx(metrics.l2_v(a.vertices, b.vertices) * 100)
    assert out["L2-dV"] == pytest.approx(metrics.l2_dv(a.vertices, b.vertices) * 100)
    assert out["L2-N"] == pytest.approx(metrics.l2_n(a.vertices, b.vertices, a.faces))
    assert out["L2-J"] > 0
    with pytest.raises(ValueError, match="ground_truth must have the shape"):
        sequence_metrics(a.vertices, b.vertices[:3], a.faces, a.rest_vertices)


def test_evaluate_methods_schema_and_grouping(mesh, tmp_path):
    seqs = [_sequence(mesh, "walk", "a", seed=0), _sequence(mesh, "walk", "b", seed=1),
            _sequence(mesh, "jump", "a", T=5, seed=2)]
    methods = {"per_frame": _model(use_correction=False),
               "smf_2d": _model(use_correction=True, keypoint_dim=2)}
    res = evaluate_methods(methods, seqs, progress=False)
    validate_results(res)
    assert res["schema"] == SCHEMA and res["metrics"] == list(METRICS)
    for name in methods:
        m = res["methods"][name]
        assert sorted(m["per_motion"]) == ["jump", "walk"]
        assert len(m["per_sequence"]) == 3
        walk = [r for r in m["per_sequence"] if r["motion"] == "walk"]
        assert m["per_motion"]["walk"]["L2-V"] == pytest.approx(np.mean([r["L2-V"] for r in walk]))
        w = np.array([r["frames"] for r in m["per_sequence"]], dtype=float)  # frame weighted
        v = np.array([r["L2-V"] for r in m["per_sequence"]])
        assert m["mean"]["L2-V"] == pytest.approx(float((w * v).sum() / w.sum()))

    path = save_results({**res, "split": "unseen-motion"}, tmp_path / "out" / "res.json")
    raw = json.loads(path.read_text())  # strict JSON
    assert raw["split"] == "unseen-motion"
    back = load_results(path)
    assert back["methods"]["per_frame"]["mean"] == pytest.approx(res["methods"]["per_frame"]["mean"])
    assert not list((tmp_path / "out").glob(".*tmp"))  # atomic write left no temp file


def test_nan_round_trips_as_null(tmp_path):
    res = {"schema": SCHEMA, "metrics": list(METRICS), "units": {},
           "methods": {"a": {"per_motion": {"m": {k: 1.0 for k in METRICS}},
                             "mean": {**{k: 1.0 for k in METRICS}, "L2-dV": float("nan")},
                             "per_sequence": []}}}
    path = save_results(res, tmp_path / "r.json")
    assert json.loads(path.read_text())["methods"]["a"]["mean"]["L2-dV"] is None
    assert math.isnan(load_results(path)["methods"]["a"]["mean"]["L2-dV"])


def test_validate_results_names_what_is_wrong():
    good = {"schema": SCHEMA, "metrics": list(METRICS), "units": {},
            "methods": {"a": {"per_motion": {"m": {k: 1.0 for k in METRICS}},
                              "mean": {k: 1.0 for k in METRICS}, "per_sequence": []}}}
    validate_results(good)
    with pytest.raises(ValueError, match="schema"):
        validate_results({**good, "schema": "other"})
    bad = json.loads(json.dumps(good))
    del bad["methods"]["a"]["per_motion"]["m"]["L2-N"]
    with pytest.raises(ValueError, match=r"\['m'\] lacks 'L2-N'"):
        validate_results(bad)
    bad = json.loads(json.dumps(good))
    bad["methods"]["a"]["mean"]["L2-V"] = "low"
    with pytest.raises(TypeError, match="must be a number"):
        validate_results(bad)
    with pytest.raises(TypeError, match="must be a dict"):
        validate_results([])


def test_markdown_table_layout_and_bold_best():
    def method(v):
        return {"per_motion": {"walk": {k: v for k in METRICS}, "jump": {k: v + 1 for k in METRICS}},
                "mean": {k: v + 0.5 for k in METRICS}, "per_sequence": []}

    res = {"schema": SCHEMA, "metrics": list(METRICS), "units": {"L2-V": "cm"},
           "methods": {"worse": method(2.0), "better": method(1.0)}}
    table = markdown_table(res, digits=2)
    lines = table.splitlines()
    header = [c.strip() for c in lines[0].strip("|").split("|")]
    assert header[0] == "method" and len(header) == 1 + 3 * 4
    assert header[1:5] == [f"jump {k}" for k in METRICS] and header[-1] == "mean L2-N"
    assert lines[1].count("---") == len(header)
    worse, better = lines[2], lines[3]
    assert worse.startswith("| worse | 3.00 |") and "**" not in worse
    assert better.startswith("| better | **2.00** |") and better.count("**") == 2 * 12
    assert "L2-V in cm" in table


def test_drift_statistics_on_a_known_line():
    k = np.arange(4000)
    stats = drift_statistics(2.0 + 0.0005 * k)
    assert stats["slope"] == pytest.approx(0.5)
    assert stats["intercept"] == pytest.approx(2.0)
    assert stats["mean"] == pytest.approx(2.0 + 0.0005 * 3999 / 2)
    assert stats["relative_slope"] == pytest.approx(0.5 / stats["mean"])
    flat = drift_statistics(3.0 + 0.1 * np.random.default_rng(0).normal(size=4000))
    assert abs(flat["relative_slope"]) < 0.01
    with pytest.raises(ValueError, match="T >= 2"):
        drift_statistics([1.0])
    with pytest.raises(ValueError, match="NaN"):
        drift_statistics([1.0, float("nan")])


def test_long_sequence_errors_and_plot(mesh, tmp_path):
    import matplotlib

    matplotlib.use("Agg")
    seq = _sequence(mesh, "long", "a", T=40)
    model = _model(use_correction=True)
    e = long_sequence_errors(model, seq)
    pred = model.animate(seq.rest_vertices, seq.faces, seq.keypoints)
    assert e.shape == (40,)
    assert e[7] == pytest.approx(metrics.l2_v(pred[7], seq.vertices[7]) * 100, rel=1e-5)
    ax = plot_drift({"smf": e}, fps=30.0)
    assert len(ax.lines) == 2 and ax.get_xlabel() == "time (s)"


@pytest.mark.slow
def test_evaluate_command_line(tmp_path, capsys):
    """python -m smf_lite evaluate on the tiny dataset writes a valid JSON and the table."""
    from data_tools.dataset import load_dataset
    from smf_lite.__main__ import main

    dataset = load_dataset("tiny", build_if_missing=True, progress=False)
    seq = next(iter(dataset.split("unseen_motion")))
    model = SMF(SMFConfig(n_keypoints=seq.keypoints.shape[1], use_correction=True,
                          deformation=DeformationConfig(n_wks=4, n_eigen=12, hidden=16)))
    model.kinetic.fit_scale([seq.keypoints])
    ckpt = model.save(tmp_path / "m.pt", extra={"method": "untrained_smf"})
    out = tmp_path / "res.json"
    assert main(["evaluate", "--checkpoint", str(ckpt), "--preset", "tiny", "--split",
                 "unseen-motion", "--max-sequences", "2", "--json", str(out),
                 "--markdown", str(tmp_path / "res.md")]) == 0
    res = load_results(out)
    assert res["split"] == "unseen-motion" and list(res["methods"]) == ["untrained_smf"]
    assert len(res["methods"]["untrained_smf"]["per_sequence"]) == 2
    printed = capsys.readouterr().out
    assert "| untrained_smf |" in printed and (tmp_path / "res.md").read_text().startswith("| method")
    with pytest.raises(SystemExit):
        main(["evaluate", "--checkpoint", str(tmp_path / "missing.pt"), "--preset", "tiny"])
