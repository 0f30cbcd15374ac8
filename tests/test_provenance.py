"""Tests for smf_lite.evaluation.provenance and its use by benchmarks/ablation_table.py."""
from pathlib import Path

import pytest
import torch

from smf_lite.evaluation.provenance import check_one_version, code_version, recipe_id

ROOT = Path(__file__).resolve().parents[1]


def _package(folder: Path, body: str) -> Path:
    pkg = folder / "pkg"
    pkg.mkdir(exist_ok=True)
    (pkg / "a.py").write_text(body)
    return pkg


def test_code_version_ignores_docstrings_and_comments_not_code(tmp_path):
    base = code_version([_package(tmp_path, 'def f(x):\n    return x + 1\n')])
    assert len(base) == 12
    same = code_version([_package(tmp_path, '"""A module."""\n\n\ndef f(x):  # one more\n'
                                            '    """Add one."""\n    return x + 1\n')])
    assert same == base
    changed = code_version([_package(tmp_path, 'def f(x):\n    return x + 2\n')])
    assert changed != base
    (tmp_path / "pkg" / "b.py").write_text("Y = 1\n")                 # a new module counts
    assert code_version([tmp_path / "pkg"]) != changed


def test_the_package_has_a_version():
    assert code_version() == code_version()
    with pytest.raises(ValueError, match="no Python files"):
        code_version([ROOT / "docs"])


def test_recipe_id_reads_the_fields_not_their_order():
    assert recipe_id({"a": 1, "b": [2, 3]}) == recipe_id({"b": [2, 3], "a": 1})
    assert recipe_id({"a": 1}) != recipe_id({"a": 2})


def test_check_one_version_names_the_rows_of_each_version():
    assert check_one_version({"x": "v1", "y": "v1"}) == "v1"
    with pytest.raises(ValueError, match=r"2 code versions \(v1: x; v2: y, z\)"):
        check_one_version({"x": "v1", "y": "v2", "z": "v2"})
    with pytest.raises(ValueError, match="unrecorded: y"):
        check_one_version({"x": "v1", "y": None})
    with pytest.raises(ValueError, match="recorded no code version"):
        check_one_version({"x": None})


def test_a_stale_checkpoint_is_set_aside_for_retraining(tmp_path, capsys, load_benchmark):
    table = load_benchmark("ablation_table")
    path = tmp_path / "smf_3d.pt"
    torch.save({"extra": {"code_version": "v1", "recipe": "r1"}}, path)
    assert table._current(path, "v1", "r1") and path.is_file()
    assert not table._current(path, "v2", "r1")                       # the code changed
    assert not path.exists() and (tmp_path / "smf_3d.v1.pt").is_file()
    assert "retrained" in capsys.readouterr().out
    assert not table._current(path, "v2", "r1")                       # nothing there now


def test_the_ranking_refuses_rows_of_two_versions(load_benchmark):
    table = load_benchmark("ablation_table")
    row = {"per_sequence": [{"L2-V": 1.0}]}
    results = {0: {"methods": {m: {**row, "code_version": "v1"} for m in
                               ["smf_3d", *table.REFERENCES]}}}
    results[0]["methods"]["smf_3d"]["code_version"] = "v0"
    with pytest.raises(ValueError, match="code versions"):
        table.rank(results, ["smf_3d"])


def test_the_table_trains_one_process_per_trunk(tmp_path, load_benchmark):
    """--jobs: the methods of a seed that share stages 1-2 go to one process; a method whose
    checkpoint is current is left out."""
    from smf_lite.evaluation.ablations import ablation_config
    from smf_lite.models import SMFConfig

    table = load_benchmark("ablation_table")
    base = SMFConfig()
    methods = ["njf_per_frame", "per_frame_codes", "smf_no_codes", "smf_3d", "per_frame_2d"]
    recipes = {m: recipe_id({"config": ablation_config(m, base).to_dict()}) for m in methods}
    (tmp_path / "seed1").mkdir()
    torch.save({"extra": {"code_version": "v1", "recipe": recipes["smf_3d"]}},
               tmp_path / "seed1" / "smf_3d.pt")
    tasks = table.trunk_tasks(methods, [0, 1], tmp_path, base, "v1", recipes)
    assert tasks == [(0, ["njf_per_frame", "smf_no_codes"]), (0, ["per_frame_codes", "smf_3d"]),
                     (0, ["per_frame_2d"]), (1, ["njf_per_frame", "smf_no_codes"]),
                     (1, ["per_frame_codes"]), (1, ["per_frame_2d"])]


def test_the_timings_of_several_processes_are_merged(tmp_path, load_benchmark):
    table = load_benchmark("ablation_table")
    path = tmp_path / "timings.json"
    table._update_timings(path, {"seed0/smf_3d": {"correction": 1.0}})
    table._update_timings(path, {"seed1/smf_3d": {"correction": 2.0}})
    import json

    assert json.loads(path.read_text()) == {"seed0/smf_3d": {"correction": 1.0},
                                            "seed1/smf_3d": {"correction": 2.0}}
