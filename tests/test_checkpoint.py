"""Checkpoint files: atomic writes, format check, keypoint layout checks."""
import pytest
import torch

from smf_lite.__main__ import main
from smf_lite.io.checkpoint import FORMAT, load_checkpoint, save_checkpoint


def _save(path, extra=None, **kw):
    model = torch.nn.Linear(2, 3)
    config = {"width": 2, "n_keypoints": 3, "keypoint_dim": 3, "keypoint_names": ["a", "b", "c"]}
    config.update(kw)
    return model, save_checkpoint(path, model, config, extra=extra)


def test_round_trip(tmp_path):
    model, path = _save(tmp_path / "sub" / "c.pt", extra={"seconds": 1.5})
    payload = load_checkpoint(path, n_keypoints=3, keypoint_dim=3, keypoint_names="abc")
    assert payload["format"] == FORMAT and payload["model"] == "Linear"
    assert payload["config"] == {"width": 2, "n_keypoints": 3, "keypoint_dim": 3,
                                 "keypoint_names": ["a", "b", "c"]}
    assert payload["extra"] == {"seconds": 1.5} and "keypoints" not in payload  # stored once
    from smf_lite import __version__

    assert payload["package_version"] == __version__
    for k, v in model.state_dict().items():
        torch.testing.assert_close(payload["state_dict"][k], v)
    assert [p.name for p in path.parent.iterdir()] == ["c.pt"]  # no temporary file left


def test_layout_mismatch_messages(tmp_path):
    _, path = _save(tmp_path / "c.pt")
    with pytest.raises(ValueError, match="K = 3 keypoints, but the data has K = 5"):
        load_checkpoint(path, n_keypoints=5)
    with pytest.raises(ValueError, match="D = 3 keypoint dimensions, but the data has D = 2"):
        load_checkpoint(path, keypoint_dim=2)
    with pytest.raises(ValueError, match="keypoint order"):
        load_checkpoint(path, keypoint_names=["a", "c", "b"])
    with pytest.raises(ValueError, match=r"keypoint_names'\] has 2 names"):
        _save(tmp_path / "d.pt", keypoint_names=["a", "b"])
    with pytest.raises(TypeError, match=r"n_keypoints'\] must be an int"):
        _save(tmp_path / "e.pt", n_keypoints=None)


def test_not_a_checkpoint(tmp_path):
    with pytest.raises(FileNotFoundError, match="checkpoint not found"):
        load_checkpoint(tmp_path / "missing.pt")
    torch.save({"hello": 1}, tmp_path / "other.pt")
    with pytest.raises(ValueError, match="not an smf_lite checkpoint"):
        load_checkpoint(tmp_path / "other.pt")
    (tmp_path / "broken.pt").write_bytes(b"\x00garbage")
    with pytest.raises(ValueError, match="could not read checkpoint"):
        load_checkpoint(tmp_path / "broken.pt")


def _format_1(path, config_edit=None):
    """A format-1 file like the ones smf_lite wrote before format 2 (the layout twice,
    copies of it in the parts' configs, canonical_rotation and chunk_frames on top)."""
    from smf_lite.models import SMF, SMFConfig

    model = SMF(SMFConfig(n_keypoints=4))
    torch.nn.init.normal_(model.deformation.head.weight, std=0.05)
    config = model.config.to_dict()
    config["kinetic"].update(n_keypoints=4, keypoint_dim=3)
    config["deformation"].update(code_size=12, keypoint_dim=3, use_kinetic_codes=True)
    config.update(canonical_rotation=True, chunk_frames=32)
    (config_edit or (lambda c: None))(config)
    torch.save({"format": "smf_lite.checkpoint/1", "package_version": "0.1.0", "model": "SMF",
                "config": config, "state_dict": model.state_dict(),
                "keypoints": {"names": None, "n_keypoints": 4, "keypoint_dim": 3},
                "extra": {"method": "m"}}, path)
    return model


def test_a_format_1_file_is_refused_with_the_fix_and_upgrades(tmp_path):
    from smf_lite.io.upgrade import upgrade_checkpoint
    from smf_lite.models import SMF

    old = _format_1(tmp_path / "old.pt")
    with pytest.raises(ValueError, match=r"format-1 checkpoint .*`python -m smf_lite upgrade .* NEW.pt`"):
        SMF.load(tmp_path / "old.pt")
    upgrade_checkpoint(tmp_path / "old.pt", tmp_path / "new.pt")
    new, extra = SMF.load(tmp_path / "new.pt", return_extra=True)
    (tmp_path / "new.pt").unlink()  # the same by the command line
    assert main(["upgrade", str(tmp_path / "old.pt"), str(tmp_path / "new.pt")]) == 0
    new, extra = SMF.load(tmp_path / "new.pt", return_extra=True)
    assert extra == {"method": "m"} and new.config.kinetic.canonical_rotation
    for k, v in old.state_dict().items():
        torch.testing.assert_close(new.state_dict()[k], v)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["new.pt", "old.pt"]


def test_a_format_1_file_older_than_a_field_is_not_guessed(tmp_path, capsys):
    from smf_lite.io.upgrade import upgrade_checkpoint

    _format_1(tmp_path / "old.pt", lambda c: c["deformation"].pop("jacobian_form"))
    with pytest.raises(ValueError, match=r"lacks the model's fields .*deformation.jacobian_form.* retrain"):
        upgrade_checkpoint(tmp_path / "old.pt", tmp_path / "new.pt")
    _format_1(tmp_path / "odd.pt", lambda c: c["deformation"].update(hidden_size=3))
    with pytest.raises(ValueError, match="cannot be upgraded .* retrain"):
        upgrade_checkpoint(tmp_path / "odd.pt", tmp_path / "new.pt")
    with pytest.raises(ValueError, match="could not read"):
        upgrade_checkpoint(tmp_path / "missing.pt", tmp_path / "new.pt")
    with pytest.raises(SystemExit):
        main(["upgrade", str(tmp_path / "missing.pt"), str(tmp_path / "new.pt")])
    assert "could not read" in capsys.readouterr().err
    assert not (tmp_path / "new.pt").exists()
