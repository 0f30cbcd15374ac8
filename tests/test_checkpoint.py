"""Checkpoint files: atomic writes, format check, keypoint layout checks."""
import pytest
import torch

from smf_lite.checkpoint import FORMAT, load_checkpoint, save_checkpoint


def _save(path, **kw):
    model = torch.nn.Linear(2, 3)
    args = {"n_keypoints": 3, "keypoint_dim": 3, "keypoint_names": ["a", "b", "c"]}
    args.update(kw)
    return model, save_checkpoint(path, model, {"width": 2}, **args)


def test_round_trip(tmp_path):
    model, path = _save(tmp_path / "sub" / "c.pt", extra={"seconds": 1.5})
    payload = load_checkpoint(path, n_keypoints=3, keypoint_dim=3, keypoint_names="abc")
    assert payload["format"] == FORMAT and payload["model"] == "Linear"
    assert payload["config"] == {"width": 2} and payload["extra"] == {"seconds": 1.5}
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
    with pytest.raises(ValueError, match="keypoint_names has 2 names"):
        _save(tmp_path / "d.pt", keypoint_names=["a", "b"])


def test_not_a_checkpoint(tmp_path):
    with pytest.raises(FileNotFoundError, match="checkpoint not found"):
        load_checkpoint(tmp_path / "missing.pt")
    torch.save({"hello": 1}, tmp_path / "other.pt")
    with pytest.raises(ValueError, match="not an smf_lite checkpoint"):
        load_checkpoint(tmp_path / "other.pt")
    (tmp_path / "broken.pt").write_bytes(b"\x00garbage")
    with pytest.raises(ValueError, match="could not read checkpoint"):
        load_checkpoint(tmp_path / "broken.pt")
