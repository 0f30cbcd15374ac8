"""Tests for smf_lite.evaluation: metrics per sequence, results layout, tables, drift."""
import json
import math
from dataclasses import dataclass

import numpy as np
import pytest
import torch
import trimesh

from smf_lite.evaluation import (
    drift_statistics,
    evaluate_methods,
    long_sequence_errors,
    metrics,
    plot_drift,
    quality,
    quality_metrics,
    sequence_metrics,
)
from smf_lite.evaluation.results import (
    METRICS,
    QUALITY_METRICS,
    SCHEMA,
    load_results,
    markdown_table,
    quality_table,
    save_results,
    validate_results,
)
from smf_lite.models import SMF, SMFConfig
from smf_lite.models.correction import CorrectionConfig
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
    methods = {"per_frame": _model(),
               "smf_2d": _model(correction=CorrectionConfig(), keypoint_dim=2)}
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
    assert back["methods"]["per_frame"]["mean"] == pytest.approx(  # NaN: what Seq lacks
        res["methods"]["per_frame"]["mean"], nan_ok=True)
    assert not list((tmp_path / "out").glob(".*tmp"))  # atomic write left no temp file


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
    model = _model(correction=CorrectionConfig())
    e = long_sequence_errors(model, seq)
    pred = model.animate(seq.rest_vertices, seq.faces, seq.keypoints)
    assert e.shape == (40,)
    assert e[7] == pytest.approx(metrics.l2_v(pred[7], seq.vertices[7]) * 100, rel=1e-5)
    ax = plot_drift({"smf": e}, fps=30.0)
    assert len(ax.lines) == 2 and ax.get_xlabel() == "time (s)"


@dataclass
class Annotation:
    names: tuple
    faces: tuple


@dataclass
class RichSeq(Seq):
    """A sequence with a keypoint annotation and a skinned (no dynamics) ground truth."""

    annotation: Annotation = None
    skinned_vertices: np.ndarray = None
    fps: float = 30.0


def _rich_sequence(mesh, motion, body, T=8, seed=0):
    base = _sequence(mesh, motion, body, T=T, seed=seed)
    names = ("pelvis", "spine", "toe.L", "heel.L")
    faces = tuple(np.array([i, i + 1]) for i in range(0, 8, 2))
    rng = np.random.default_rng(seed + 100)
    skinned = base.vertices - 0.004 * rng.normal(size=base.vertices.shape)
    return RichSeq(**vars(base), annotation=Annotation(names, faces), skinned_vertices=skinned)


def test_quality_metrics_of_a_scaled_copy(mesh):
    seq = _rich_sequence(mesh, "walk", "a")
    c = seq.vertices.mean(1, keepdims=True)
    pred = c + 0.9 * (seq.vertices - c)  # 10% smaller in every direction
    out = quality_metrics(pred, seq.vertices, seq.faces,
                          keypoint_faces=seq.annotation.faces,
                          keypoint_names=seq.annotation.names, skinned=seq.skinned_vertices)
    assert set(QUALITY_METRICS) <= set(out)
    assert out["Vol mean"] == pytest.approx(0.729) and out["Vol worst"] == pytest.approx(0.729)
    assert out["Bone-len"] == pytest.approx(10.0)  # one bone, pelvis-spine
    accel = quality.acceleration_error(pred, seq.vertices, scale=100)
    assert out["Accel"] == pytest.approx(accel)
    # a method without a temporal part: the error is the size of the dynamic part
    size = 100 * np.linalg.norm(seq.vertices - seq.skinned_vertices, axis=-1).mean()
    assert out["Dyn-part"] == pytest.approx(size)
    bare = quality_metrics(pred, seq.vertices, seq.faces)  # nothing more known: NaN
    assert all(math.isnan(bare[k]) for k in ("Bone-len", "Foot slide", "Dyn-part"))


def test_evaluate_methods_reports_the_quality_metrics(mesh, tmp_path):
    seqs = [_rich_sequence(mesh, "walk", "a", seed=0), _rich_sequence(mesh, "jump", "b", seed=1)]
    import copy

    smf = _model(correction=CorrectionConfig())
    with torch.no_grad():  # an untrained correction starts at zero: give it some output
        for p in smf.correction.parameters():
            p.add_(0.05 * torch.randn(p.shape, generator=torch.Generator().manual_seed(0)))
    methods = {"per_frame": _model(), "smf_3d": smf}
    res = evaluate_methods(methods, seqs, progress=False)
    assert res["quality_metrics"] == list(QUALITY_METRICS)
    for name in methods:
        m = res["methods"][name]
        rows = m["per_sequence"]
        assert m["mean"]["Vol worst"] == pytest.approx(min(r["Vol worst"] for r in rows))
        assert m["mean"]["Vol mean"] == pytest.approx(np.mean([r["Vol mean"] for r in rows]))
        assert all(r["fps"] == 30.0 for r in rows)
        assert math.isfinite(m["mean"]["Dyn-part"]) and math.isfinite(m["mean"]["Bone-len"])
    size = np.mean([100 * np.linalg.norm(s.vertices - s.skinned_vertices, axis=-1).mean()
                    for s in seqs])
    assert res["methods"]["per_frame"]["mean"]["Dyn-part"] == pytest.approx(size)
    # with a correction, its quasi-static part is the same model with the correction off
    static_model = copy.deepcopy(smf)
    static_model.correction = None
    expected = []
    for s in seqs:
        pred = smf.animate(s.rest_vertices, s.faces, s.keypoints)
        static = static_model.animate(s.rest_vertices, s.faces, s.keypoints)
        assert np.abs(pred - static).max() > 1e-6  # the correction does something
        expected.append(quality.dynamic_part_error(pred, s.vertices, s.skinned_vertices,
                                                   pred_static=static, scale=100))
    smf = res["methods"]["smf_3d"]["mean"]
    assert smf["Dyn-part"] == pytest.approx(np.mean(expected), rel=1e-5)
    assert abs(smf["Dyn-part"] - size) > 1e-9  # the quasi-static part is not the output

    back = load_results(save_results(res, tmp_path / "q.json"))
    assert back["methods"]["smf_3d"]["mean"]["Vol mean"] == pytest.approx(smf["Vol mean"])
    table = quality_table(back)
    assert table.splitlines()[0] == "| method | " + " | ".join(QUALITY_METRICS) + " |"
    assert "| per_frame |" in table and "| smf_3d |" in table
    with pytest.raises(ValueError, match="metrics must be among"):
        quality_table(back, metrics=["L2-V"])


def test_results_without_quality_metrics_still_load(mesh, tmp_path):
    """Files written before the quality metrics existed load, and their table says n/a."""
    res = evaluate_methods({"m": _model()}, [_sequence(mesh, "walk", "a")], progress=False,
                           quality=False)
    assert "quality_metrics" not in res and "Vol mean" not in res["methods"]["m"]["mean"]
    back = load_results(save_results(res, tmp_path / "old.json"))
    assert "| m | n/a | n/a | n/a | n/a | n/a | n/a |" in quality_table(back)
    assert markdown_table(back).startswith("| method |")
    bad = json.loads(json.dumps(_clean_copy(back)))
    bad["quality_metrics"] = ["Volume"]
    with pytest.raises(ValueError, match="unknown 'Volume'"):
        validate_results(bad, allow_null=True)


def _clean_copy(results):
    from smf_lite.evaluation.results import _clean

    return _clean(results)


def test_evaluate_command_line(tmp_path, capsys):
    """python -m smf_lite evaluate on the tiny dataset writes a valid JSON and the table."""
    from data_tools.dataset import load_dataset
    from smf_lite.__main__ import main

    dataset = load_dataset("tiny", build_if_missing=True, progress=False)
    seq = next(iter(dataset.split("unseen_motion")))
    model = SMF(SMFConfig(n_keypoints=seq.keypoints.shape[1], correction=CorrectionConfig(),
                          deformation=DeformationConfig(n_wks=4, n_eigen=12, hidden=16)))
    model.kinetic.fit_scale([seq.keypoints])
    ckpt = model.save(tmp_path / "m.pt", extra={"method": "untrained_smf"})
    out = tmp_path / "res.json"
    assert main(["evaluate", "--checkpoint", str(ckpt), "--baseline", "keypoint_rig",
                 "--preset", "tiny", "--split",
                 "unseen-motion", "--max-sequences", "2", "--json", str(out),
                 "--markdown", str(tmp_path / "res.md")]) == 0
    res = load_results(out)
    assert res["split"] == "unseen-motion"
    assert list(res["methods"]) == ["untrained_smf", "keypoint_rig"]
    assert len(res["methods"]["untrained_smf"]["per_sequence"]) == 2
    rig = res["methods"]["keypoint_rig"]["mean"]
    assert rig["L2-V"] < 2.0 and math.isfinite(rig["Bone-len"]) and 0.5 < rig["Vol mean"] < 1.5
    printed = capsys.readouterr().out
    assert "| untrained_smf |" in printed and (tmp_path / "res.md").read_text().startswith("| method")
    assert "| method | Placement | Shape | Vol mean |" in printed
    assert "Vol mean" in (tmp_path / "res.md").read_text()
    with pytest.raises(SystemExit):
        main(["evaluate", "--checkpoint", str(tmp_path / "missing.pt"), "--preset", "tiny"])
    capsys.readouterr()
    with pytest.raises(SystemExit):
        main(["evaluate", "--preset", "tiny"])
    assert "give at least one --checkpoint CKPT or --baseline NAME" in capsys.readouterr().err


def test_the_error_split_into_placement_and_shape():
    """A prediction that is the ground truth moved by 3 cm has all its error in the
    placement; one scaled about its centroid has all of it in the shape."""
    import trimesh

    from smf_lite.evaluation import quality_metrics

    m = trimesh.creation.icosphere(subdivisions=2)
    G = np.repeat(np.asarray(m.vertices)[None], 4, 0) + np.linspace(0, 1, 4)[:, None, None]
    moved = quality_metrics(G + np.array([0.03, 0.0, 0.0]), G, m.faces)
    assert moved["Placement"] == pytest.approx(3.0) and moved["Shape"] == pytest.approx(0.0)
    c = G.mean(1, keepdims=True)
    scaled = quality_metrics(c + 1.1 * (G - c), G, m.faces)
    assert scaled["Placement"] == pytest.approx(0.0, abs=1e-9)
    assert scaled["Shape"] == pytest.approx(10.0, rel=1e-6)   # unit sphere, 10% larger: 0.1 m


def test_sequence_metrics_names_a_vertex_count_mismatch(mesh):
    V, F = mesh
    X = np.zeros((2, len(V) + 2, 3))
    with pytest.raises(ValueError, match=f"predicted has {len(V) + 2} vertices per frame, "
                                         f"but the rest mesh has {len(V)}"):
        sequence_metrics(X, X, F, V)
