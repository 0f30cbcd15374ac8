"""The video path: MediaPipe landmarks to our 23 keypoints (mapping, sides, gaps,
smoothing), clear errors, and, with the video extra, keypoints within a few pixels of the
truth on a video the repo renders itself."""
from pathlib import Path

import numpy as np
import pytest

from smf_lite.io.meshes import InputError
from smf_lite.io.video import (
    CHEST_AT,
    NECK_AT,
    SPINE_AT,
    fill_missing,
    fix_left_right,
    landmarks_to_keypoints,
    read_video,
    smooth,
)

NAMES = ("pelvis", "spine", "chest", "neck", "head", "shoulder.L", "elbow.L", "wrist.L",
         "hand.L", "hip.L", "knee.L", "ankle.L", "toe.L", "heel.L", "shoulder.R", "elbow.R",
         "wrist.R", "hand.R", "hip.R", "knee.R", "ankle.R", "toe.R", "heel.R")


def _walking_landmarks(T=40, seed=0):
    """Landmarks of a figure whose legs swing: left and right clearly apart."""
    rng = np.random.default_rng(seed)
    base = rng.uniform(100, 400, size=(33, 2))
    t = np.arange(T)[:, None, None]
    L = np.broadcast_to(base, (T, 33, 2)).copy()
    L[:, [23, 25, 27, 29, 31], 0] = 300 + 20 * np.sin(0.2 * t[:, :, 0])  # left leg, right side
    L[:, [24, 26, 28, 30, 32], 0] = 200 - 20 * np.sin(0.2 * t[:, :, 0])  # right leg
    return L


def test_mapping_follows_the_documented_landmarks():
    L = _walking_landmarks()
    K = landmarks_to_keypoints(L, NAMES)
    i = NAMES.index
    np.testing.assert_allclose(K[:, i("knee.L")], L[:, 25])
    np.testing.assert_allclose(K[:, i("toe.R")], L[:, 32])
    np.testing.assert_allclose(K[:, i("hand.L")], 0.5 * (L[:, 19] + L[:, 17]))
    pelvis, shoulders, head = 0.5 * (L[:, 23] + L[:, 24]), 0.5 * (L[:, 11] + L[:, 12]), \
        0.5 * (L[:, 7] + L[:, 8])
    np.testing.assert_allclose(K[:, i("pelvis")], pelvis)
    neck = shoulders + NECK_AT * (head - shoulders)
    np.testing.assert_allclose(K[:, i("neck")], neck)
    np.testing.assert_allclose(K[:, i("chest")], pelvis + CHEST_AT * (neck - pelvis))
    with pytest.raises(ValueError, match="keypoint 'tail' has no MediaPipe landmark"):
        landmarks_to_keypoints(L, ["tail"])
    with pytest.raises(ValueError, match=r"landmarks should have shape \(T, 33, 2\)"):
        landmarks_to_keypoints(L[:, :20], NAMES)
    # MediaPipe's 3D world landmarks map the same way, coordinate by coordinate
    W = np.concatenate([L, L[..., :1] * 0.5], axis=-1) / 100.0
    np.testing.assert_allclose(landmarks_to_keypoints(W, NAMES)[..., :2],
                               landmarks_to_keypoints(L, NAMES) / 100.0)


def test_derived_keypoints_sit_where_the_dataset_bodies_have_them():
    from data_tools.dataset import load_dataset
    from data_tools.keypoints import KEYPOINT_NAMES, keypoints_from_faces

    i = KEYPOINT_NAMES.index
    ds = load_dataset("tiny", build_if_missing=True, progress=False)
    seen = {}
    for s in ds:
        if s.body in seen:
            continue
        K = keypoints_from_faces(np.asarray(s.rest_vertices, float)[None], s.faces,
                                 s.annotation)[0]
        pelvis, neck, head = K[i("pelvis")], K[i("neck")], K[i("head")]
        shoulders = 0.5 * (K[i("shoulder.L")] + K[i("shoulder.R")])
        d, e = neck - pelvis, head - shoulders
        seen[s.body] = ((K[i("spine")] - pelvis) @ d / (d @ d),
                        (K[i("chest")] - pelvis) @ d / (d @ d),
                        (neck - shoulders) @ e / (e @ e))
    fractions = np.array(list(seen.values()))
    assert len(fractions) >= 3
    np.testing.assert_allclose(np.median(fractions, 0), [SPINE_AT, CHEST_AT, NECK_AT], atol=0.03)


def test_swapped_legs_are_put_back_on_their_side():
    L = _walking_landmarks()
    swapped = L.copy()
    left, right = [23, 25, 27, 29, 31], [24, 26, 28, 30, 32]
    swapped[12:18, left + right] = L[12:18, right + left]  # seen from behind for 6 frames
    np.testing.assert_allclose(fix_left_right(swapped), L)
    np.testing.assert_allclose(fix_left_right(L), L)  # nothing to fix
    # the same frames' 3D landmarks take the same swaps, decided by the image ones
    W = np.random.default_rng(1).normal(size=(len(L), 33, 3))
    W_swapped = W.copy()
    W_swapped[12:18, left + right] = W[12:18, right + left]
    fixed, fixed_W = fix_left_right(swapped, W_swapped)
    np.testing.assert_allclose(fixed, L)
    np.testing.assert_allclose(fixed_W, W)


def test_frames_without_a_person_are_filled_from_their_neighbours():
    L = _walking_landmarks(T=10)
    gaps = L.copy()
    gaps[[0, 4, 5]] = np.nan
    filled = fill_missing(gaps)
    np.testing.assert_allclose(filled[0], L[1])  # before the first: held
    np.testing.assert_allclose(filled[4], L[3] + (L[6] - L[3]) / 3)
    with pytest.raises(InputError, match="found no person in any frame"):
        fill_missing(np.full((5, 33, 2), np.nan))


def test_smoothing_keeps_a_quadratic_and_short_clips():
    t = np.arange(30.0)[:, None, None]
    K = np.broadcast_to(0.5 * t**2 - 3 * t, (30, 2, 2))
    np.testing.assert_allclose(smooth(K), K, atol=1e-9)
    np.testing.assert_allclose(smooth(K[:2]), K[:2])  # too short to filter: unchanged


def test_bad_video_files(tmp_path):
    with pytest.raises(InputError, match=r"--video .*nothing\.mp4: no such file"):
        read_video(tmp_path / "nothing.mp4")
    bad = tmp_path / "notes.mp4"
    bad.write_text("not a video")
    with pytest.raises(InputError, match=r"--video .*notes\.mp4: not a video imageio can read"):
        read_video(bad)


@pytest.mark.slow
def test_keypoints_from_a_rendered_video_are_within_a_few_pixels(tmp_path):
    pytest.importorskip("mediapipe", reason="the video extra")
    from data_tools.camera_video import sequence_video
    from data_tools.dataset import load_dataset
    from smf_lite.io.export import write_mp4
    from smf_lite.io.video import video_keypoints

    ds = load_dataset("tiny", build_if_missing=True, progress=False)
    seq = next(s for s in ds.split("unseen_motion")
               if s.body == "f_average" and s.motion == "mocap_kick")
    frames = sequence_video(seq)
    assert frames.shape == (seq.n_frames, 512, 512, 3)
    path = write_mp4(tmp_path / "kick.mp4", frames, fps=seq.fps)
    kp = video_keypoints(path, NAMES)
    from data_tools.keypoints import KEYPOINT_NAMES

    truth = np.asarray(seq.keypoints_2d)[:, [KEYPOINT_NAMES.index(n) for n in NAMES]]
    rms = np.sqrt((np.linalg.norm(kp - truth, axis=-1) ** 2).mean())
    assert rms < 12.0, rms  # benchmarks/video.py reports the figure (9.2 px)
    # the same file through the command line, with the shipped 2D checkpoint
    from smf_lite.__main__ import main

    out = tmp_path / "kick.npz"
    main(["animate", "--mesh", str(Path(__file__).parents[1] / "smf_lite/assets/sample_body.obj"),
          "--video", str(path), "--out", str(out), "--no-preview"])
    with np.load(out) as f:
        assert f["vertices"].shape[:2] == (seq.n_frames, 1229)
        assert np.isfinite(f["vertices"]).all()
        placed_2d = f["vertices"].mean(1)
    # placed by the camera: in front of it (+y), as far as the sequence's camera is
    distance = np.linalg.norm(np.subtract(seq.camera.target, seq.camera.position))
    assert np.all(placed_2d[:, 1] > 1.0), placed_2d[:, 1].min()
    assert abs(np.median(placed_2d[:, 1]) - distance) < 0.25 * distance, (placed_2d[:, 1], distance)
    # a lens twice as long sees the same image from twice as far
    main(["animate", "--mesh", str(Path(__file__).parents[1] / "smf_lite/assets/sample_body.obj"),
          "--video", str(path), "--focal", "1600", "--out", str(out), "--no-preview"])
    with np.load(out) as f:
        ratio = np.median(f["vertices"].mean(1)[:, 1]) / np.median(placed_2d[:, 1])
    assert 1.8 < ratio < 2.2, ratio
    # and lifted to 3D with the character's bone lengths, animated by the 3D checkpoint
    lifted = tmp_path / "kick_lifted.npz"
    main(["animate", "--mesh", str(Path(__file__).parents[1] / "smf_lite/assets/sample_body.obj"),
          "--video", str(path), "--lift", "--out", str(lifted), "--no-preview"])
    with np.load(lifted) as f:
        assert f["vertices"].shape[:2] == (seq.n_frames, 1229)
        assert np.isfinite(f["vertices"]).all()
        height = np.ptp(f["vertices"][..., 2], axis=1) / np.ptp(f["rest_vertices"][:, 2])
        placed_lifted = f["vertices"].mean(1)
    # standing at the start, never folded up: the lifted limbs keep their lengths
    assert 0.85 < height[0] < 1.05 and height.min() > 0.6, (height[0], height.min())
    # the 2D road and the lifted one put the body in the same place (the same depth rule)
    assert np.median(np.linalg.norm(placed_2d - placed_lifted, axis=1)) < 0.3
    # and MediaPipe's own 3D landmarks, placed by the camera, the same way
    world = tmp_path / "kick_world.npz"
    main(["animate", "--mesh", str(Path(__file__).parents[1] / "smf_lite/assets/sample_body.obj"),
          "--video", str(path), "--world", "--out", str(world), "--no-preview"])
    with np.load(world) as f:
        assert f["vertices"].shape[:2] == (seq.n_frames, 1229)
        height = np.ptp(f["vertices"][..., 2], axis=1) / np.ptp(f["rest_vertices"][:, 2])
    assert 0.85 < height[0] < 1.05 and height.min() > 0.6, (height[0], height.min())


def test_sides_are_fixed_across_frames_without_a_person():
    L = _walking_landmarks(T=30)
    seen = L.copy()
    left, right = [23, 25, 27, 29, 31], [24, 26, 28, 30, 32]
    seen[15:, left + right] = L[15:, right + left]  # swapped from frame 15 on ...
    seen[10:15] = np.nan  # ... after five frames without a person
    fixed = fill_missing(fix_left_right(seen))
    np.testing.assert_allclose(fixed[15:], L[15:])
    assert np.abs(fixed[10:15] - L[10:15]).max() < 10  # the gap interpolated on its side


def test_resampling_keeps_the_timing():
    from smf_lite.io.video import resample

    t = np.arange(50) / 25.0  # 2 s at 25 frames/s
    K = np.stack([np.sin(t), t], -1)[:, None, :]
    out = resample(K, 25.0, 30.0)
    t30 = np.arange(len(out)) / 30.0
    assert len(out) == 59 and t30[-1] <= t[-1]
    np.testing.assert_allclose(out[:, 0, 1], t30, atol=1e-12)
    np.testing.assert_allclose(out[:, 0, 0], np.sin(t30), atol=2e-3)
    np.testing.assert_array_equal(resample(K, 30.0, 30.0), K)
    with pytest.raises(ValueError, match="fps and target_fps should be positive"):
        resample(K, 0.0)


def test_frame_size_warning():
    from smf_lite.io.video import frame_size_warning

    hd = np.zeros((2, 1080, 1920, 3), np.uint8)
    assert frame_size_warning(hd) is None  # keypoints read in body units: any size
    assert frame_size_warning(np.zeros((2, 512, 512, 3), np.uint8), image_scale=False) is None
    line = frame_size_warning(hd, image_scale=False)
    assert "1920 x 1080" in line and "512 x 512" in line
