"""Presets and split planning (no Anny, no posing: pure bookkeeping)."""
import dataclasses

import pytest

from data_tools import presets as P
from data_tools.bodies import get_body
from data_tools.deepmimic import CLIP_NAMES
from data_tools.motions import list_motions


@pytest.mark.parametrize("name", ["tiny", "small", "full"])
def test_preset_plans_valid_disjoint_splits(name):
    preset = P.get_preset(name)
    specs = P.plan_sequences(preset)
    assert specs == P.plan_sequences(preset)  # deterministic
    assert len({s.id for s in specs}) == len(specs)
    assert set(preset.motions) <= set(list_motions())
    by = {split: [s for s in specs if s.split == split] for split in P.SEQUENCE_SPLITS}
    assert by["train"] and by["unseen_motion"] and by["unseen_shape"]
    train_cats = {s.category for s in by["train"]}
    train_bodies = {s.body.name for s in by["train"]}
    # unseen motion: whole categories never seen in training, on training bodies
    assert not train_cats & {s.category for s in by["unseen_motion"]}
    assert {s.category for s in by["unseen_motion"]} == set(preset.held_out_categories)
    assert {s.body.name for s in by["unseen_motion"]} <= train_bodies
    # unseen shape: bodies never seen in training, seen categories
    assert not train_bodies & {s.body.name for s in by["unseen_shape"]}
    assert {s.category for s in by["unseen_shape"]} <= train_cats
    assert all(s.body.split == "unseen_shape" for s in by["unseen_shape"])
    # long sequences blend training motions on training bodies
    for s in by["long"]:
        assert s.body.name in train_bodies and s.n_frames == preset.long_frames
        assert {P.motion_category(m)[0] for m in s.parts} <= train_cats
    # training bodies carry the preset's learning resolution
    assert {s.body.topology for s in by["train"]} == {preset.resolution}


def test_preset_sizes():
    tiny, small, full = P.tiny, P.small, P.full
    assert len(tiny.train_bodies) >= 3 and len(tiny.unseen_bodies) >= 1
    assert len({P.motion_category(m)[0] for m in tiny.motions}) >= 6
    assert len(small.train_bodies) >= 8
    assert {f"mocap_{c}" for c in CLIP_NAMES} <= set(small.motions)
    assert set(list_motions()) == set(small.motions) == set(full.motions)
    assert full.long_frames >= 4000 and full.long_sequences >= 1
    unseen = [get_body(b) for b in small.unseen_bodies]
    assert {"child", "elder", "heavy", "very_tall", "very_short"} <= {b.name for b in unseen}
    assert len(P.plan_sequences(tiny)) < len(P.plan_sequences(small)) < len(
        P.plan_sequences(full))


def test_seeds_vary_procedural_and_fix_mocap():
    specs = P.plan_sequences(dataclasses.replace(P.tiny, variations=3))
    proc = [s for s in specs if s.source == "procedural" and s.body.name == "f_average"
            and s.motion == "proc_jumping_jacks"]
    assert len(proc) == 3 and len({s.seed for s in proc}) == 3
    mocap = [s for s in specs if s.source == "mocap" and s.body.name == "f_average"
             and s.motion == "mocap_walk"]
    assert len(mocap) == 1 and mocap[0].seed == 0


def test_ids_change_with_the_definition():
    a = P.plan_sequences(P.tiny)[0]
    b = P.plan_sequences(dataclasses.replace(P.tiny, n_frames=91))[0]
    assert a.id != b.id and a.id.split("__")[:2] == b.id.split("__")[:2]


def test_preset_round_trip_and_errors():
    assert P.Preset.from_dict(P.small.to_dict()) == P.small
    with pytest.raises(ValueError, match="disjoint"):
        dataclasses.replace(P.tiny, unseen_bodies=("f_average",))
    with pytest.raises(ValueError, match="held_out_categories"):
        P.plan_sequences(dataclasses.replace(P.tiny, held_out_categories=("backflip",)))
    with pytest.raises(ValueError, match="every motion"):
        P.plan_sequences(dataclasses.replace(P.tiny, motions=("mocap_kick",),
                                             held_out_categories=("kick",)))
    with pytest.raises(ValueError, match="n_frames"):
        dataclasses.replace(P.tiny, n_frames=1)
    with pytest.raises(TypeError, match="motions must be a tuple"):
        dataclasses.replace(P.tiny, motions=["mocap_walk"])
    with pytest.raises(ValueError, match="held-out body"):
        dataclasses.replace(P.tiny, train_bodies=("child",), unseen_bodies=()).bodies()
    with pytest.raises(ValueError, match="unseen_shape_motions must be training motions"):
        P.plan_sequences(dataclasses.replace(P.tiny, unseen_shape_motions=("mocap_kick",)))
    with pytest.raises(TypeError, match="unseen_shape_motions"):
        dataclasses.replace(P.tiny, unseen_shape_motions=2)
    with pytest.raises(ValueError, match="preset must be one of"):
        P.get_preset("huge")
    with pytest.raises(ValueError, match="must start with"):
        P.motion_category("walk")


def test_code_fingerprint_ignores_documentation_only():
    a = b'"""Module doc."""\ndef f(x):\n    """Doc."""\n    return x + 1  # comment\n'
    b = b'"""Other doc."""\n\n\ndef f(x):\n    # another comment\n    return x + 1\n'
    c = b'"""Module doc."""\ndef f(x):\n    """Doc."""\n    return x + 2\n'
    assert P._code_fingerprint(a) == P._code_fingerprint(b) != P._code_fingerprint(c)
    assert len(P.generator_version()) == 8
