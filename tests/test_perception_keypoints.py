"""Keypoints, person selection, user keypoint files and the whole front end.

Rendered ground truth: the default CC0 body, posed (arms lowered, walking swing), standing ~4.5 m
from a camera that pans slowly, 320x180, person ~95 px tall. BlazePose must find it in every
frame with the 21 keypoints' median error under 4 px (about 4 % of the person's height) and each
keypoint's median under 7 px; frames where the body has left the picture must come back as
missing (conf 0), not invented. BlazePose's world landmarks must be in camera axes C.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from watch_blender.core.errors import Cancelled, InputFormatError, NoPersonError, PersonIndexError
from watch_blender.core.frames import intrinsics_matrix, project_points
from watch_blender.core.geometry import rotation_angle
from watch_blender.core.keypoint_layout import KEYPOINT_NAMES
from watch_blender.core.perception.keypoint_files import load_keypoints, to_21
from watch_blender.core.perception.keypoints_mediapipe import BLAZEPOSE_TO_21, map_blazepose
from watch_blender.core.perception.person_track import select_person
from watch_blender.core.progress import CancelToken

W, H, F = 320, 180, 260.0
T_SEEN, T_GONE = 24, 6

BLAZEPOSE_NAMES = {
    0: "nose", 2: "left_eye", 5: "right_eye", 7: "left_ear", 8: "right_ear", 11: "left_shoulder",
    12: "right_shoulder", 13: "left_elbow", 14: "right_elbow", 15: "left_wrist", 16: "right_wrist",
    23: "left_hip", 24: "right_hip", 25: "left_knee", 26: "right_knee", 27: "left_ankle",
    28: "right_ankle", 29: "left_heel", 30: "right_heel", 31: "left_toe", 32: "right_toe",
}  # fmt: skip


def test_blazepose_mapping_follows_the_layout():
    assert [BLAZEPOSE_NAMES[i] for i in BLAZEPOSE_TO_21] == list(KEYPOINT_NAMES)
    lm = np.zeros((33, 4))
    lm[:, :2] = 0.5
    lm[:, 3] = 0.9
    lm[27, :2] = (0.5, 1.2)  # left ankle below the picture
    world = np.random.default_rng(0).normal(size=(33, 3))
    pf = map_blazepose(lm, world, 200, 100)
    assert pf.found and pf.truncated
    assert pf.kp2d[15, 2] == 0.0 and np.all(pf.kp2d[15, :2] == 0)  # not invented
    assert pf.kp2d[0].tolist() == [100.0, 50.0, 0.9]
    np.testing.assert_allclose(pf.lm3d[11] + pf.lm3d[12], 0.0, atol=1e-12)  # pelvis-centred


def _person(cx, cy, h, conf=0.9):
    kp = np.zeros((21, 3))
    kp[:, 0] = cx + np.linspace(-h / 6, h / 6, 21)
    kp[:, 1] = cy + np.linspace(-h / 2, h / 2, 21)
    kp[:, 2] = conf
    return kp


def test_select_person_keeps_the_prominent_track_through_gaps():
    frames = []
    for t in range(30):
        people = []
        if not 10 <= t < 14:  # the main person is missed for 4 frames
            people.append(_person(100 + 2 * t, 200, 300))
        if t % 3 != 0:  # a smaller bystander flickers in and out
            people.append(_person(500, 220, 120))
        frames.append(np.array(people).reshape(-1, 21, 3)[::-1])  # order must not matter
    kp, valid = select_person(frames)
    assert valid.tolist() == [not 10 <= t < 14 for t in range(30)]
    assert np.all(np.abs(kp[valid, 10, 0] - (100 + 2 * np.flatnonzero(valid))) < 1e-9)
    assert np.all(kp[~valid] == 0)


def test_select_person_keeps_the_chosen_person_through_gaps():
    frames = []
    for t in range(20):
        people = [_person(500, 200, 300)]  # large, on the right, always there
        if not 8 <= t < 11:  # small, on the left, walking; missed for 3 frames
            people.append(_person(100 + 2 * t, 200, 120))
        frames.append(np.array(people))
    seen = [not 8 <= t < 11 for t in range(20)]
    walker = 100 + 2 * np.arange(20)
    kp, valid = select_person(frames, 0)  # the leftmost on frame 0: the walker, kept after the gap
    assert valid.tolist() == seen and np.allclose(kp[valid, 10, 0], walker[valid])
    kp, valid = select_person(frames, "central", image_size=(400, 400))  # centre x 200: the walker
    assert valid.tolist() == seen and np.allclose(kp[valid, 10, 0], walker[valid])
    for person, size in ((1, (400, 400)), ("central", (1000, 400)), ("largest", None)):
        kp, valid = select_person(frames, person, image_size=size)
        assert valid.all() and np.allclose(kp[:, 10, 0], 500), person
    with pytest.raises(PersonIndexError, match="2 people were found on video frame 7"):
        select_person(frames, 2, first_frame=7)
    with pytest.raises(InputFormatError, match="image size"):
        select_person(frames, "central")


def test_keypoint_files(tmp_path):
    rng = np.random.default_rng(0)
    kp17 = np.concatenate([rng.uniform(0, 300, (5, 17, 2)), np.full((5, 17, 1), 0.8)], -1)
    np.savez(tmp_path / "k.npz", keypoints=kp17, frame_index=np.arange(10, 15))
    got = load_keypoints(tmp_path / "k.npz")
    assert sorted(got) == list(range(10, 15))
    np.testing.assert_allclose(got[12][0, :17], kp17[2])
    assert np.all(got[12][0, 17:] == 0)  # heels and toes unknown

    coco = [{"image_id": i, "keypoints": kp17[i].ravel().tolist(), "score": 0.9} for i in range(5)]
    coco.append({"image_id": 2, "keypoints": kp17[0].ravel().tolist(), "score": 0.5})
    (tmp_path / "k.json").write_text(json.dumps(coco))
    got = load_keypoints(tmp_path / "k.json")
    assert got[2].shape == (2, 21, 3) and got[4].shape == (1, 21, 3)

    with pytest.raises(InputFormatError, match="17, 3"):
        to_21(np.zeros((3, 18, 3)))
    with pytest.raises(InputFormatError, match="not found"):
        load_keypoints(tmp_path / "missing.json")
    (tmp_path / "bad.json").write_text('{"people": []}')
    with pytest.raises(InputFormatError, match="COCO results"):
        load_keypoints(tmp_path / "bad.json")


# ---------------------------------------------------------------- rendered ground truth (bpy)


@pytest.fixture(scope="module")
def body_clip(tmp_path_factory):
    pytest.importorskip("bpy")
    from training.render.bodies import walking_body
    from training.render.camera_paths import smooth_path
    from training.render.room import BodySpec, render_room_clip

    out = tmp_path_factory.mktemp("body_clip")
    T = T_SEEN + T_GONE
    body = walking_body(T, position=(0.3, 1.5, 4.5), swing_rad=0.4)
    verts = body.vertices.copy()
    verts[T_SEEN:] += np.array([0.0, 0.0, -60.0])  # the person walks off: behind the camera
    R, c = smooth_path(T, pan_deg_s=6, start_deg=(0, -8, 0), shake_deg=0.3, seed=1)
    clip = render_room_clip(
        str(out / "body.avi"), R, c, F, W, H, body=BodySpec(verts, body.faces, body.strip_v)
    )
    gt = project_points(body.keypoints, R, c, intrinsics_matrix(F, W, H))
    x_c = np.einsum("tji,tnj->tni", R, body.keypoints - c[:, None])
    return clip, gt, x_c - x_c[:, 11:13].mean(1, keepdims=True)


@pytest.fixture(scope="module")
def observations(body_clip):
    from watch_blender.core.perception.frontend import run_frontend

    clip, _, _ = body_clip
    calls = []
    obs = run_frontend(clip.path, focal_px=F, progress=lambda s, f: calls.append(f))
    assert calls[-1] == 1.0
    return obs


@pytest.mark.slow
@pytest.mark.blender
def test_keypoints_match_projected_ground_truth(body_clip, observations):
    _, gt, _ = body_clip
    obs = observations
    assert obs.kp2d.shape == (T_SEEN + T_GONE, 21, 3) and obs.image_size == (W, H)
    assert obs.person_valid[:T_SEEN].all()
    err = np.linalg.norm(obs.kp2d[:T_SEEN, :, :2] - gt[:T_SEEN, :, :2], axis=-1)
    height_px = np.ptp(gt[:T_SEEN, :, 1], axis=1).mean()
    assert 80 < height_px < 120
    assert np.median(err) < 4.0, np.median(err)
    assert np.median(err, axis=0).max() < 7.0, np.median(err, axis=0).round(1)
    assert obs.kp2d[:T_SEEN, :17, 2].mean() > 0.8
    # the box follows DESIGN.md: centre of the keypoints' extent, 1.2 x the larger extent
    kp = obs.kp2d[0, obs.kp2d[0, :, 2] > 0, :2]
    np.testing.assert_allclose(obs.box[0, 2], 1.2 * np.ptp(kp, axis=0).max())


@pytest.mark.slow
@pytest.mark.blender
def test_frames_without_the_person_are_marked_missing(observations):
    obs = observations
    # BlazePose's tracker may hold on for a frame or two after the person leaves
    assert not obs.person_valid[T_SEEN + 2 :].any()
    assert np.all(obs.kp2d[~obs.person_valid] == 0)
    assert not obs.lm3d_valid[~obs.person_valid].any()
    assert np.all(np.isfinite(obs.box)) and (obs.box[:, 2] > 0).all()  # held, not zeros


@pytest.mark.slow
@pytest.mark.blender
def test_world_landmarks_are_in_camera_axes(body_clip, observations):
    _, _, x_c = body_clip
    obs = observations
    ok = obs.lm3d_valid[:T_SEEN]
    assert ok.mean() > 0.9
    a = obs.lm3d[:T_SEEN][ok].reshape(-1, 3)
    b = x_c[:T_SEEN][ok].reshape(-1, 3)
    U, _, Vt = np.linalg.svd(b.T @ a)
    R = U @ np.diag([1, 1, np.sign(np.linalg.det(U @ Vt))]) @ Vt  # best rotation a -> b
    assert np.rad2deg(rotation_angle(R)) < 15.0  # no axis flip: already in C
    assert np.median(np.linalg.norm(a - b, axis=1)) < 0.15  # metres


@pytest.mark.slow
@pytest.mark.blender
def test_frontend_inputs_and_errors(body_clip, tmp_path):
    from watch_blender.core.perception.camera_sources import static_camera
    from watch_blender.core.perception.frontend import run_frontend

    clip, gt, _ = body_clip
    T = T_SEEN + T_GONE
    # a user's COCO-17 keypoints instead of BlazePose, a given camera, a frame range
    kp = np.concatenate([gt[:, :17, :2], np.ones((T, 17, 1))], -1)
    kp[T_SEEN:] = 0
    np.savez(tmp_path / "kp.npz", keypoints=kp)
    obs = run_frontend(
        clip.path,
        (4, 20),
        focal_px=F,
        camera_source=static_camera(16, F),
        keypoints_file=str(tmp_path / "kp.npz"),
    )
    assert obs.frame_index.tolist() == list(range(4, 20))
    np.testing.assert_allclose(obs.kp2d[:, :17], kp[4:20], atol=1e-9)
    assert obs.person_valid.all() and not obs.lm3d_valid.any() and obs.camera.is_static
    assert not obs.focal_guessed

    obs = run_frontend(clip.path, (0, 5), camera_source="static", keypoints_file=str(tmp_path / "kp.npz"))
    assert obs.focal_guessed and obs.focal_px == pytest.approx(np.hypot(W, H))

    with pytest.raises(InputFormatError, match="covers 3 frames"):
        run_frontend(
            clip.path, (0, 5), camera_source=static_camera(3, F), keypoints_file=str(tmp_path / "kp.npz")
        )
    with pytest.raises(NoPersonError):
        run_frontend(clip.path, (T_SEEN, T), camera_source="static", keypoints_file=str(tmp_path / "kp.npz"))
    token = CancelToken()

    def cancel_soon(stage, fraction):
        if fraction > 0.1:
            token.cancel()

    with pytest.raises(Cancelled):
        run_frontend(clip.path, progress=cancel_soon, cancel=token)


@pytest.mark.slow
@pytest.mark.blender
def test_camera_rotation_with_a_person_in_view(body_clip, observations):
    clip, _, _ = body_clip
    dR = np.einsum("tji,tjk->tik", clip.R_cam[:-1], clip.R_cam[1:])
    err = np.rad2deg(rotation_angle(np.einsum("tji,tjk->tik", observations.camera.dR[:-1], dR)))
    assert np.median(err) < 0.1, np.median(err)
    assert observations.camera.source == "estimate" and not observations.camera.is_static


def test_a_small_person_the_whole_frame_misses_is_found_in_a_tile() -> None:
    """BlazePose's detector letterboxes the frame to 224 px; a person a quarter of a 720p frame high
    is too small for it there, and the square tiles of core.perception.blazepose_onnx find them."""
    import cv2

    from watch_blender.core.perception.blazepose_onnx import BlazePoseOnnx

    cap = cv2.VideoCapture(str(Path(__file__).resolve().parents[1] / "samples" / "sample.mp4"))
    cap.set(cv2.CAP_PROP_POS_FRAMES, 100)
    ok, bgr = cap.read()
    cap.release()
    assert ok
    small = cv2.resize(
        cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB), None, fx=0.5, fy=0.5, interpolation=cv2.INTER_AREA
    )
    canvas = np.full((720, 1280, 3), 110, np.uint8)
    x0, y0 = 700, 300
    canvas[y0 : y0 + small.shape[0], x0 : x0 + small.shape[1]] = small
    assert BlazePoseOnnx(static_image_mode=True, tiled_detection=False).detect(canvas) is None
    det = BlazePoseOnnx(static_image_mode=True).detect(canvas)
    assert det is not None
    hx, hy = det.keypoints[0] * [1280, 720]  # the hip centre, back in the whole frame's pixels
    assert x0 <= hx <= x0 + small.shape[1] and y0 <= hy <= y0 + small.shape[0], (hx, hy)
    res = BlazePoseOnnx(static_image_mode=True).process(canvas)
    assert res is not None
    inside = (res.landmarks[:, 0] >= x0) & (res.landmarks[:, 0] <= x0 + small.shape[1])
    assert inside.mean() > 0.9
