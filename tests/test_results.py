"""Tests of smf_lite.evaluation.results: the results layout, its JSON file and its markdown table."""
import json
import math

import pytest

from smf_lite.evaluation.results import (
    METRICS,
    SCHEMA,
    load_results,
    markdown_table,
    save_results,
    validate_results,
)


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
