"""Building a micro preset: manifest, atomic files, resuming an interrupted build."""
import dataclasses
import json
import os

import numpy as np
import pytest

from data_tools import build as Bd
from data_tools.__main__ import main
from data_tools.dataset import load_dataset
from data_tools.presets import FORMAT_VERSION, Preset, plan_sequences

MICRO = Preset(
    name="micro",
    train_bodies=("f_average",),
    unseen_bodies=("heavy_coarse",),
    motions=("mocap_walk", "proc_jumping_jacks"),
    held_out_categories=("jumping_jacks",),
    n_frames=12,
)


@pytest.fixture(scope="module")
def built(tmp_path_factory):
    out = tmp_path_factory.mktemp("micro")
    report = Bd.build(MICRO, out=out, progress=False)
    return out, report


def test_build_writes_every_planned_sequence(built):
    out, report = built
    specs = plan_sequences(MICRO)
    assert report.complete and len(report.built) == len(specs) == 3 and not report.skipped
    for spec in specs:
        assert Bd.npz_is_complete(out / spec.file, Bd.SEQUENCE_KEYS)
    assert not list(out.rglob("*.tmp")), "no temporary files may remain"
    assert Bd.disk_size(out) > 0


def test_manifest_round_trip(built):
    out, _ = built
    manifest = json.loads((out / Bd.MANIFEST).read_text())
    assert manifest["format"] == "smf_lite.dataset" and manifest["version"] == FORMAT_VERSION
    assert manifest["status"] == "complete"
    assert Preset.from_dict(manifest["preset"]) == MICRO
    specs = plan_sequences(MICRO)
    assert manifest["sequences"] == [Bd.sequence_entry(s) for s in specs]
    for entry in manifest["sequences"]:
        assert set(entry) >= {"body", "motion", "category", "source", "split", "frames", "fps",
                              "file"}
    ds = load_dataset(out)
    assert [(s.id, s.body, s.motion, s.category, s.source, s.split, s.n_frames, s.fps)
            for s in ds] == [(s.id, s.body.name, s.motion, s.category, s.source, s.split,
                              s.n_frames, s.fps) for s in specs]
    assert set(manifest["bodies"]) == {"f_average", "heavy_coarse"}
    assert set(manifest["meshes"]) == {"collapse10pc", "collapse5pc"}


def test_interrupted_build_resumes_doing_only_what_is_missing(tmp_path):
    first = Bd.build(MICRO, out=tmp_path, stop_after=1, progress=False)
    assert len(first.built) == 1 and first.remaining == 2 and not first.complete
    assert json.loads((tmp_path / Bd.MANIFEST).read_text())["status"] == "building"
    kept = tmp_path / plan_sequences(MICRO)[0].file
    stamp = os.stat(kept).st_mtime_ns
    with pytest.raises(Exception, match="missing"):  # the unfinished dataset says what is missing
        [s.vertices for s in load_dataset(tmp_path)]

    second = Bd.build(MICRO, out=tmp_path, progress=False)
    assert second.skipped == first.built and len(second.built) == 2 and second.complete
    assert os.stat(kept).st_mtime_ns == stamp, "a finished file must not be rewritten"

    # delete one sequence: the next build writes exactly that one, identical to before
    victim = tmp_path / plan_sequences(MICRO)[1].file
    before = dict(np.load(victim))
    victim.unlink()
    third = Bd.build(MICRO, out=tmp_path, progress=False)
    assert third.built == [plan_sequences(MICRO)[1].id] and len(third.skipped) == 2
    after = np.load(victim)
    for key in Bd.SEQUENCE_KEYS:
        assert np.array_equal(before[key], after[key]), key

    # a corrupted file (truncated) is not trusted: it is rebuilt
    data = victim.read_bytes()
    victim.write_bytes(data[: len(data) // 2])
    fourth = Bd.build(MICRO, out=tmp_path, progress=False)
    assert fourth.built == [plan_sequences(MICRO)[1].id]
    assert not list(tmp_path.rglob("*.tmp"))


def test_nothing_to_do_on_a_complete_dataset(built, tmp_path):
    out, _ = built
    again = Bd.build(MICRO, out=out, progress=False)
    assert again.built == [] and len(again.skipped) == 3


def test_atomic_write_leaves_old_file_on_failure(tmp_path):
    path = tmp_path / "x.npz"
    Bd.write_npz_atomic(path, {"a": np.arange(3)})

    class Boom(Exception):
        pass

    class Bad:
        def __array__(self, *args, **kwargs):
            raise Boom()

    with pytest.raises(Boom):
        Bd.write_npz_atomic(path, {"a": Bad()})
    assert np.array_equal(np.load(path)["a"], np.arange(3))
    assert [p.name for p in tmp_path.iterdir()] == ["x.npz"]


def test_data_dir_env_var(monkeypatch, tmp_path):
    monkeypatch.setenv("SMF_DATA_DIR", str(tmp_path))
    assert Bd.default_data_dir("tiny") == tmp_path / "tiny"
    monkeypatch.delenv("SMF_DATA_DIR")
    assert Bd.default_data_dir("small").parts[-4:] == (".cache", "smf_lite", "data", "small")


def test_build_argument_errors(capsys):
    with pytest.raises(ValueError, match="stop_after"):
        Bd.build(MICRO, out="/nonexistent", stop_after=-1)
    with pytest.raises(SystemExit):
        main(["build", "--preset", "huge"])
    assert "invalid choice" in capsys.readouterr().err


def test_cli_info(built, capsys):
    out, _ = built
    assert main(["info", str(out)]) == 0
    text = capsys.readouterr().out
    assert "unseen_motion" in text and "jumping_jacks" in text and "heavy_coarse" in text


def test_complete_build_drops_old_stale_files(built):
    out, _ = built
    old, new = out / "sequences" / "old_code.npz", out / "sequences" / "recent_code.npz"
    for p in (old, new):
        Bd.write_npz_atomic(p, {"a": np.zeros(1)})
    os.utime(old, (1e9, 1e9))  # 2001
    Bd.build(MICRO, out=out, progress=False)
    assert not old.exists() and new.exists()
    new.unlink()


def test_an_old_format_dataset_is_rebuilt_once_with_a_message(tmp_path, capsys):
    Bd.write_json_atomic(tmp_path / Bd.MANIFEST, {"format": "smf_lite.dataset", "version": 1})
    Bd.build(MICRO, out=tmp_path, stop_after=0, progress=False)
    err = capsys.readouterr().err
    assert "format version 1" in err and "rebuilding it once" in err and "'soft'" in err
    with pytest.raises(Exception, match="missing"):  # nothing was written yet
        [s.vertices for s in load_dataset(tmp_path)]


def test_cli_dynamics_option(tmp_path, capsys):
    with pytest.raises(SystemExit):
        main(["build", "--preset", "tiny", "--dynamics", "wobbly", "--out", str(tmp_path)])
    assert "invalid choice" in capsys.readouterr().err


def test_cached_long_sequence_is_posed_once_and_read_back(tmp_path, capsys):
    data = tmp_path / "tiny"
    first = Bd.cached_long_sequence("tiny", 40, data=data)
    assert "posing a 40-frame long sequence" in capsys.readouterr().out
    cached = list((tmp_path / "long").glob("*.npz"))
    assert len(cached) == 1 and not list((tmp_path / "long").glob("*.tmp*"))
    again = Bd.cached_long_sequence("tiny", 40, data=data)
    assert capsys.readouterr().out == ""  # read from the cache
    assert first.vertices.shape[0] == 40 and first.keypoints.shape[:2] == (40, 23)
    np.testing.assert_array_equal(first.vertices, again.vertices)
    assert again.motion == first.motion and again.body == first.body


def test_a_folder_shared_by_two_plans_always_lists_the_files_it_has(tmp_path):
    """Two code versions building into one folder (a shared cache): each build's
    manifest lists its own plan, even when all its files were already there, and the
    other plan's files, once an hour old, are deleted only after that manifest is written."""
    other = dataclasses.replace(MICRO, n_frames=10)
    assert {s.id for s in plan_sequences(other)}.isdisjoint(s.id for s in plan_sequences(MICRO))
    Bd.build(MICRO, out=tmp_path, progress=False)
    Bd.build(other, out=tmp_path, progress=False)
    hours_ago = os.stat(tmp_path / Bd.MANIFEST).st_mtime - 7200
    for path in (tmp_path / "sequences").glob("*.npz"):
        os.utime(path, (hours_ago, hours_ago))
    again = Bd.build(MICRO, out=tmp_path, progress=False)
    assert again.built == []  # its files were all there
    manifest = json.loads((tmp_path / Bd.MANIFEST).read_text())
    assert manifest["sequences"] == [Bd.sequence_entry(s) for s in plan_sequences(MICRO)]
    for s in load_dataset(tmp_path):
        assert s.vertices.shape[0] == s.n_frames
    kept = {p.name for p in (tmp_path / "sequences").glob("*.npz")}
    assert kept == {os.path.basename(s.file) for s in plan_sequences(MICRO)}
