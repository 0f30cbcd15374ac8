"""Command line: train, animate, evaluate, demo (python -m smf_lite ...)."""
import re

import numpy as np
import pytest
import torch
import trimesh

from smf_lite.__main__ import main
from smf_lite.models import SMF, SMFConfig
from smf_lite.models.deformation import DeformationConfig

K = 4


@pytest.fixture()
def files(tmp_path):
    mesh = trimesh.creation.icosphere(subdivisions=2)
    mesh.vertices *= np.array([0.2, 0.3, 0.9])
    obj = tmp_path / "rest.obj"
    mesh.export(obj)
    torch.manual_seed(0)
    model = SMF(SMFConfig(n_keypoints=K, deformation=DeformationConfig(n_wks=8, n_eigen=24)))
    torch.nn.init.normal_(model.deformation.head.weight, std=0.05)
    ckpt = model.save(tmp_path / "m.pt")
    rng = np.random.default_rng(0)
    kp = (rng.normal(size=(1, K, 3)) * 0.3 + 0.01 * rng.normal(size=(7, K, 3))).astype(np.float32)
    np.save(tmp_path / "kp.npy", kp)
    return {"obj": obj, "ckpt": ckpt, "kp": tmp_path / "kp.npy", "model": model,
            "mesh": mesh, "dir": tmp_path}


def test_animate_writes_the_models_output(files, capsys):
    out = files["dir"] / "out" / "anim.npz"
    assert main(["animate", "--checkpoint", str(files["ckpt"]), "--mesh", str(files["obj"]),
                 "--keypoints", str(files["kp"]), "--out", str(out)]) == 0
    assert "7 frames" in capsys.readouterr().out
    z = np.load(out)
    V = np.asarray(files["mesh"].vertices)
    expect = files["model"].animate(V, np.asarray(files["mesh"].faces), np.load(files["kp"]))
    assert z["vertices"].shape == (7, len(V), 3)
    np.testing.assert_allclose(z["vertices"], expect, atol=1e-5)
    np.testing.assert_array_equal(z["faces"], files["mesh"].faces)


def test_animate_smooth_feeds_the_smoothed_keypoints(files, capsys):
    from smf_lite.models.smoothing import smooth_keypoints

    out = files["dir"] / "out" / "smoothed.npz"
    assert main(["animate", "--checkpoint", str(files["ckpt"]), "--mesh", str(files["obj"]),
                 "--keypoints", str(files["kp"]), "--smooth", "1", "--out", str(out)]) == 0
    V = np.asarray(files["mesh"].vertices)
    kp = np.load(files["kp"])
    expect = files["model"].animate(V, np.asarray(files["mesh"].faces),
                                    smooth_keypoints(kp, noise=0.01))
    np.testing.assert_allclose(np.load(out)["vertices"], expect, atol=1e-5)
    assert main(["animate", "--checkpoint", str(files["ckpt"]), "--mesh", str(files["obj"]),
                 "--keypoints", str(files["kp"]), "--smooth", "auto", "--out", str(out)]) == 0
    assert "keypoint noise estimated at" in capsys.readouterr().out


def test_animate_bad_inputs_are_reported(files, capsys):
    bad = files["dir"] / "bad.npy"
    np.save(bad, np.zeros((5, K + 1, 3), np.float32))
    args = ["animate", "--checkpoint", str(files["ckpt"]), "--mesh", str(files["obj"]),
            "--out", str(files["dir"] / "o.npz")]
    with pytest.raises(SystemExit):
        main(args + ["--keypoints", str(bad)])
    assert "K = 5 keypoints" in capsys.readouterr().err
    points = files["dir"] / "points.obj"
    points.write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\n")
    with pytest.raises(SystemExit):
        main(["animate", "--checkpoint", str(files["ckpt"]), "--mesh", str(points),
              "--keypoints", str(files["kp"]), "--out", str(files["dir"] / "o.npz")])
    assert "no faces" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main(args + ["--keypoints", str(files["dir"] / "missing.npy")])
    assert "no such file" in capsys.readouterr().err


def test_evaluate_dispatches_to_smf_lite_evaluation(capsys):
    with pytest.raises(SystemExit) as exc:
        main(["evaluate", "--help"])
    assert exc.value.code == 0
    assert "--split" in capsys.readouterr().out


@pytest.mark.slow
def test_train_on_the_tiny_preset_then_demo(tmp_path, capsys):
    ckpt = tmp_path / "tiny.pt"
    assert main(["train", "--preset", "tiny", "--out", str(ckpt), "--kinetic-steps", "3",
                 "--deformation-steps", "3", "--quiet"]) == 0
    model, extra = SMF.load(ckpt, return_extra=True)
    assert extra["wall_seconds"] > 0 and extra["train_sequences"] > 0
    assert model.config.n_keypoints == len(model.config.keypoint_names)
    assert extra["seed"] == 0
    # a 3D model's stage 2 is the paper's loss alone (no stretch term: tiny.work's log)
    history = torch.load(tmp_path / "tiny.work" / "stage2_deformation_last.pt",
                         weights_only=False)["history"]
    assert history and "stretch" not in history[-1]
    # seeded: the same command in a fresh folder gives the same weights, another seed not
    for seed, same in (("0", True), ("1", False)):
        again = tmp_path / f"seed{seed}.pt"
        assert main(["train", "--preset", "tiny", "--out", str(again), "--kinetic-steps", "3",
                     "--deformation-steps", "3", "--quiet", "--seed", seed]) == 0
        w, w2 = model.state_dict(), SMF.load(again).state_dict()
        assert all(torch.equal(w[k], w2[k]) for k in w) == same
    # training resumes: a second run with the same work folder does no new steps
    assert main(["train", "--preset", "tiny", "--out", str(ckpt), "--kinetic-steps", "3",
                 "--deformation-steps", "3", "--quiet"]) == 0
    assert main(["demo", "--checkpoint", str(ckpt), "--out", str(tmp_path / "demo"),
                 "--frames", "2"]) == 0
    out = capsys.readouterr().out
    assert "L2-V" in out
    assert (tmp_path / "demo" / "demo.png").stat().st_size > 1000
    z = np.load(tmp_path / "demo" / "demo.npz")
    assert z["vertices"].shape == z["ground_truth"].shape
    # the full model: stages 1-2 resume from the same work folder, stage 3 trains the
    # correction on top; its f_D is the per-frame model's
    full = tmp_path / "full.pt"
    assert main(["train", "--preset", "tiny", "--out", str(full), "--work", str(tmp_path / "tiny.work"),
                 "--kinetic-steps", "3", "--deformation-steps", "3", "--correction",
                 "--spring-steps", "3", "--correction-steps", "2", "--quiet"]) == 0
    model_full, extra = SMF.load(full, return_extra=True)
    assert extra["method"] == "smf_3d" and model_full.correction is not None
    assert "correction" in extra["stage_seconds"]
    for k, v in model.deformation.state_dict().items():
        assert torch.equal(v, model_full.deformation.state_dict()[k]), k
    # stage 3 alone on a trained per-frame checkpoint gives the same full model
    started = tmp_path / "started.pt"
    assert main(["train", "--preset", "tiny", "--out", str(started), "--start-from", str(ckpt),
                 "--correction", "--spring-steps", "3", "--correction-steps", "2",
                 "--quiet"]) == 0
    w, w2 = model_full.state_dict(), SMF.load(started).state_dict()
    assert w.keys() == w2.keys() and all(torch.equal(w[k], w2[k]) for k in w)
    capsys.readouterr()
    for args, message in ((["--start-from", str(ckpt)], "add --correction"),
                          (["--start-from", str(full), "--correction"], "already has a correction"),
                          (["--start-from", str(tmp_path / "none.pt"), "--correction"],
                           "--start-from .*none.pt: no such file")):
        with pytest.raises(SystemExit):
            main(["train", "--preset", "tiny", "--out", str(tmp_path / "x.pt"), "--quiet", *args])
        err = capsys.readouterr().err.strip()
        assert len(err.splitlines()) == 1 and re.search(message, err), err


def test_train_2d_sees_each_clip_from_several_sides(tmp_path, capsys):
    ckpt = tmp_path / "tiny2d.pt"
    assert main(["train", "--preset", "tiny", "--out", str(ckpt), "--keypoint-dim", "2",
                 "--views", "2", "--kinetic-steps", "2", "--deformation-steps", "2",
                 "--quiet"]) == 0
    model, extra = SMF.load(ckpt, return_extra=True)
    assert model.config.keypoint_dim == 2 and extra["method"] == "per_frame_2d"
    assert extra["training_preset"]["views_2d"] == 2
    assert extra["pose_training_sequences"] == 2 * extra["train_sequences"]
    # its stage 2 adds the preset's stretch loss (a 3D model's does not: the test above)
    assert extra["training_preset"]["stretch_weight_2d"] > 0
    history = torch.load(tmp_path / "tiny2d.work" / "stage2_deformation_last.pt",
                         weights_only=False)["history"]
    assert history and history[-1]["stretch"] > 0
    capsys.readouterr()
    with pytest.raises(SystemExit):
        main(["train", "--preset", "tiny", "--out", str(tmp_path / "x.pt"), "--keypoint-dim",
              "2", "--views", "0", "--quiet"])
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "--views: expected a positive number" in err, err


def test_stretch_volume_and_velocity_weights_are_recorded_and_checked(tmp_path, capsys):
    ckpt = tmp_path / "st.pt"
    assert main(["train", "--preset", "tiny", "--out", str(ckpt), "--stretch-weight", "0.5",
                 "--volume-weight", "2", "--velocity-weight", "3", "--kinetic-steps", "2",
                 "--deformation-steps", "2", "--quiet"]) == 0
    _, extra = SMF.load(ckpt, return_extra=True)
    assert extra["training_preset"]["stretch_weight_3d"] == 0.5
    assert extra["training_preset"]["volume_weight"] == 2.0
    assert extra["training_preset"]["velocity_weight"] == 3.0
    history = torch.load(tmp_path / "st.work" / "stage2_deformation_last.pt",
                         weights_only=False)["history"]
    assert history and history[-1]["stretch"] > 0 and history[-1]["volume"] >= 0
    assert history[-1]["velocity"] > 0
    capsys.readouterr()
    for flag in ("--stretch-weight", "--volume-weight", "--velocity-weight"):
        for bad in ("-1", "nan"):
            with pytest.raises(SystemExit):
                main(["train", "--preset", "tiny", "--out", str(tmp_path / "x.pt"), flag, bad,
                      "--quiet"])
            err = capsys.readouterr().err.strip()
            assert len(err.splitlines()) == 1 and f"{flag}: expected a weight >= 0" in err
    assert not (tmp_path / "x.pt").exists()


def test_rig_weights_need_the_rig(tmp_path, capsys):
    with pytest.raises(SystemExit):
        main(["train", "--preset", "tiny", "--out", str(tmp_path / "x.pt"), "--rig-weights",
              "heat", "--quiet"])
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "--rig-weights heat: " in err and "add --rig" in err
    assert not (tmp_path / "x.pt").exists()


def test_rig_screen_needs_the_rig_and_a_length(tmp_path, capsys):
    for args, says in ((["--rig-screen", "0.3"], "--rig-screen 0.3: screens the solve"),
                       (["--rig", "--rig-screen", "0"], "--rig-screen: expected a length > 0"),
                       (["--rig", "--rig-screen", "nan"], "--rig-screen: expected a length > 0")):
        with pytest.raises(SystemExit):
            main(["train", "--preset", "tiny", "--out", str(tmp_path / "x.pt"), *args, "--quiet"])
        err = capsys.readouterr().err.strip()
        assert len(err.splitlines()) == 1 and says in err, err
    assert not (tmp_path / "x.pt").exists()


def test_animate_places_the_keypoints_automatically(tmp_path, capsys):
    """--annotation auto on the sample body, whose keypoints are the reference: the walk
    (of the same body) fits them at scale 1 and no turn."""
    from smf_lite.io.checkpoint import ASSETS

    out = tmp_path / "walk.npz"
    assert main(["animate", "--mesh", str(ASSETS / "sample_body.obj"), "--keypoints",
                 str(ASSETS / "sample_walk.npy"), "--annotation", "auto", "--out", str(out),
                 "--no-preview"]) == 0
    text = capsys.readouterr().out
    found = re.search(r"placed from the sample body's: scale ([0-9.]+), turned (-?[0-9.]+) deg",
                      text)
    assert found, text
    assert abs(float(found.group(1)) - 1.0) < 0.05 and abs(float(found.group(2))) < 5
    assert np.load(out)["vertices"].shape == (90, 1229, 3)


def test_a_large_mesh_is_animated_coarse_to_fine_in_its_own_vertex_order(tmp_path, capsys):
    """Above the learning resolution f_D runs on a decimated copy and the Poisson solve on
    the user's mesh; --every-face runs f_D on every face. Both give the file's vertices."""
    from smf_lite.io.checkpoint import ASSETS

    mesh = trimesh.load(ASSETS / "sample_body.obj", process=False, maintain_order=True)
    big = mesh.subdivide()                                           # 4,910 vertices
    order = np.random.default_rng(0).permutation(len(big.vertices))  # not trimesh's order
    inverse = np.argsort(order)
    shuffled = trimesh.Trimesh(big.vertices[order], inverse[big.faces], process=False)
    shuffled.export(tmp_path / "big.obj")
    np.save(tmp_path / "walk.npy", np.load(ASSETS / "sample_walk.npy")[:10])
    outs = {}
    for name, extra in (("coarse", []), ("every", ["--every-face"])):
        out = tmp_path / f"{name}.npz"
        assert main(["animate", "--mesh", str(tmp_path / "big.obj"), "--keypoints",
                     str(tmp_path / "walk.npy"), "--out", str(out), "--no-preview",
                     *extra]) == 0
        text = capsys.readouterr().out
        assert ("coarse-to-fine: f_D on 2500 of 9816 faces" in text) == (name == "coarse"), text
        outs[name] = np.load(out)["vertices"]
        assert outs[name].shape == (10, len(big.vertices), 3)
    gap = np.linalg.norm(outs["coarse"] - outs["every"], axis=-1)
    assert gap.mean() < 0.02 and np.percentile(gap, 99) < 0.06, (gap.mean(), gap.max())
    # the file's order: vertex i of the output moves like the rest vertex i of the file
    rest_gap = np.linalg.norm(outs["coarse"][0] - shuffled.vertices, axis=-1)
    assert np.median(rest_gap) < 0.1



def test_a_model_on_the_rig_places_rest_keypoints_on_a_character_without_annotation(tmp_path,
                                                                                    capsys):
    """A model on the keypoint rig binds it to the character: without --annotation the rest
    keypoints are placed from the sample body's, and a line says so; on the sample body
    itself its own annotation is used, silently."""
    import shutil

    from smf_lite.io.checkpoint import ASSETS, shipped_checkpoint

    names = SMF.load(shipped_checkpoint("smf_small")).config.keypoint_names
    torch.manual_seed(0)
    model = SMF(SMFConfig(n_keypoints=23, keypoint_names=names, correction=None,
                          deformation=DeformationConfig(n_wks=8, n_eigen=24, rig_prior=True)))
    model.kinetic.fit_scale([np.load(ASSETS / "sample_walk.npy")])
    ckpt = model.save(tmp_path / "rig.pt")
    mine = tmp_path / "me.obj"
    shutil.copy(ASSETS / "sample_body.obj", mine)
    walk = str(ASSETS / "sample_walk.npy")
    for mesh, told in ((mine, True), (ASSETS / "sample_body.obj", False)):
        out = tmp_path / f"{mesh.stem}.npz"
        assert main(["animate", "--checkpoint", str(ckpt), "--mesh", str(mesh), "--keypoints",
                     walk, "--out", str(out), "--no-preview"]) == 0
        err = capsys.readouterr().err
        assert ("placed the rig's rest keypoints" in err) == told, err
        assert np.load(out)["vertices"].shape == (90, 1229, 3)
