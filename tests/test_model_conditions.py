"""Observations -> 30 Hz conditions -> decoded motion at the video's fps -> a Result."""

from __future__ import annotations

import numpy as np
import pytest
from model_helpers import OracleRunner, oracle_outputs

from training.synthetic import synthetic_sequence
from watch_blender.core.errors import InputFormatError
from watch_blender.core.geometry import rot_y, sixd_to_matrix
from watch_blender.core.heading import body_angular_velocity
from watch_blender.core.model.conditions import (
    decoded_to_native,
    net_times,
    observations_to_conditions,
    resample_masked,
)
from watch_blender.core.model.decoder import decode
from watch_blender.core.model.output_layout import CONDITION_NAMES
from watch_blender.core.model.predict import apply_ablation, predict


def _observations(seq: dict[str, np.ndarray], fps: float = 30.0) -> dict:
    T = len(seq["valid"])
    return {
        "fps": fps,
        "kp2d": np.concatenate([seq["kp2d_px"], seq["kp2d"][..., 2:3]], -1),
        "box": seq["box"],
        "lm3d": seq["lm3d"][:, :63].reshape(T, 21, 3),
        "lm3d_valid": seq["lm3d"][:, 63] > 0,
        "person_valid": seq["valid"],
        "focal_px": float(seq["focal_px"][0]),
        "image_size": seq["image_size"],
        "cam_dR": body_angular_velocity(seq["cam_R"].astype(np.float64)),
        "trans_dir": seq["cam_vel"][:, :3],
        "trans_valid": seq["cam_vel"][:, 3] > 0,
    }


def test_at_30_fps_the_conditions_are_the_sequences_own() -> None:
    seq = synthetic_sequence(90, np.random.default_rng(0), "follow")
    cond, valid, info = observations_to_conditions(_observations(seq), use_lm3d=True)
    assert np.array_equal(valid, seq["valid"]) and info["T"] == 90
    for n in CONDITION_NAMES:
        assert np.allclose(cond[n], seq[n], atol=2e-5), n
    # by default the detector's 3D landmarks are withheld (USE_LM3D), as a training window lacks them
    plain, _, _ = observations_to_conditions(_observations(seq))
    assert not plain["lm3d"].any() and seq["lm3d"][:, 63].any()
    for n in set(CONDITION_NAMES) - {"lm3d"}:
        assert np.array_equal(plain[n], cond[n]), n


def test_camera_rotation_is_resampled_to_30_hz() -> None:
    T, fps, w = 121, 60.0, 0.9  # rad/s about gravity
    seq = synthetic_sequence(T, np.random.default_rng(1), "static")
    obs = _observations(seq, fps)
    obs["cam_dR"] = np.broadcast_to(rot_y(w / fps), (T, 3, 3))
    cond, valid, info = observations_to_conditions(obs)
    N = len(info["times"])
    assert N == 61 and np.allclose(info["times"], np.arange(N) / 30.0)
    assert np.allclose(sixd_to_matrix(cond["cam_angvel"]), rot_y(w / 30.0), atol=1e-6)
    assert valid.shape == (N,) and all(cond[n].shape[0] == N for n in cond)


def test_missing_samples_are_never_blended_with_present_ones() -> None:
    x = np.array([[0.0], [10.0], [20.0], [30.0]])
    ok = np.array([True, False, True, True])
    t_src = np.arange(4) / 60.0
    out, ok2 = resample_masked(x, ok, t_src, np.array([0.004, 0.012, 0.04]))
    assert out[0, 0] == 0.0 and ok2[0]  # nearest: the present frame 0
    assert out[1, 0] == 10.0 and not ok2[1]  # nearest is the missing frame
    assert out[2, 0] == pytest.approx(24.0) and ok2[2]  # both neighbours present: linear


def test_outputs_go_back_to_the_native_frame_count() -> None:
    seq = synthetic_sequence(51, np.random.default_rng(2), "orbit")
    dec = decode(oracle_outputs(seq), seq["cam_angvel"], seq["bbox"], seq["valid"])
    nat = decoded_to_native(dec, 25.0, 43)  # 50 frames at 30 Hz span 42 frames at 25 fps
    assert len(nat) == 43 and nat.body_pose.shape == (43, 21, 3, 3)
    assert np.allclose(nat.pelvis_w[0], dec.pelvis_w[0]) and np.allclose(
        nat.pelvis_w[-1], dec.pelvis_w[-1], atol=1e-3
    )
    assert np.allclose(np.linalg.det(nat.R_hw), 1.0)
    assert decoded_to_native(dec, 30.0, 51) is dec
    assert len(net_times(43, 25.0)) == 51


def test_predict_feeds_result_from_world() -> None:
    result_mod = pytest.importorskip("watch_blender.core.result")
    seq = synthetic_sequence(60, np.random.default_rng(3), "handheld")
    runner = OracleRunner(oracle_outputs(seq))
    # without the camera fusion: smoothing a shaking camera's exact outputs moves its track by
    # 0.15 m here, and the fusion would carry that into the pelvis (the camera is what it trusts)
    kw = predict(_observations(seq), runner, foot_lock=True, fuse=False)  # type: ignore[arg-type]
    res = result_mod.result_from_world(**kw, source="synthetic.mp4")
    assert res.R_hw.shape == (60, 3, 3)
    assert np.abs(res.pelvis_w - seq["pelvis_w"]).max() < 0.05  # foot lock moves the pelvis a little
    kw2 = predict(_observations(seq), runner, smooth=False, ground=False)  # type: ignore[arg-type]
    assert np.abs(kw2["pelvis_w"] - seq["pelvis_w"]).max() < 1e-4  # exact outputs, fused: exact
    # grounded, the pelvis's acceleration prior rounds the synthetic walk's kinked bounce (|sin|)
    kw2g = predict(_observations(seq), runner, smooth=False)  # type: ignore[arg-type]
    assert 1e-4 < np.abs(kw2g["pelvis_w"] - seq["pelvis_w"]).max() < 0.005
    # pinning changes only the legs (hips, knees, ankles), never the pelvis lock's trajectory
    kw3 = predict(_observations(seq), runner, foot_lock=True, pin_feet=True, fuse=False)  # type: ignore[arg-type]
    assert np.allclose(kw3["pelvis_w"], kw["pelvis_w"])
    legs = [1, 2, 4, 5, 7, 8]
    others = [j for j in range(22) if j not in legs]
    assert np.allclose(kw3["local_rot"][:, others], kw["local_rot"][:, others])
    assert not np.allclose(kw3["local_rot"][:, legs], kw["local_rot"][:, legs])


def test_ablations_and_bad_observations() -> None:
    seq = synthetic_sequence(30, np.random.default_rng(4), "orbit")
    cond = {n: seq[n] for n in CONDITION_NAMES}
    st = apply_ablation(cond, "static_camera")
    assert np.allclose(st["cam_angvel"], [1, 0, 0, 0, 1, 0]) and not st["cam_vel"].any()
    assert np.array_equal(apply_ablation(cond, "no_cam_vel")["cam_angvel"], cond["cam_angvel"])
    with pytest.raises(ValueError):
        apply_ablation(cond, "nope")
    obs = _observations(seq)
    with pytest.raises(InputFormatError, match="kp2d"):
        observations_to_conditions({**obs, "kp2d": obs["kp2d"][:, :17]})
    with pytest.raises(InputFormatError, match="focal_px"):
        observations_to_conditions({k: v for k, v in obs.items() if k != "focal_px"})
    # no camera motion measured at all: static camera, no translation cue
    bare = {
        k: v for k, v in obs.items() if k not in ("cam_dR", "trans_dir", "trans_valid", "lm3d", "lm3d_valid")
    }
    c, _, _ = observations_to_conditions(bare)
    assert (
        np.allclose(c["cam_angvel"], [1, 0, 0, 0, 1, 0], atol=1e-7)
        and not c["cam_vel"].any()
        and not c["lm3d"].any()
    )


def test_the_front_ends_observations_carry_the_camera_cues_to_the_network() -> None:
    """Regression: core.perception's Observations hold the camera on ``.camera``; the conditions
    once read identity rotation and no translation cue from it (every import ran as if static)."""
    from watch_blender.core.perception.camera_motion import CameraMotion
    from watch_blender.core.perception.frontend import Observations

    seq = synthetic_sequence(60, np.random.default_rng(3), "follow")
    flat = _observations(seq)
    T = len(seq["valid"])
    flat["cam_dR"] = np.broadcast_to(rot_y(0.02), (T, 3, 3)).copy()  # a pan of 0.6 rad/s
    camera = CameraMotion(
        dR=flat["cam_dR"], trans_dir=flat["trans_dir"], trans_valid=flat["trans_valid"],
        confidence=np.ones(T), is_static=False, focal_px=flat["focal_px"], source="estimate",
    )  # fmt: skip
    obs = Observations(
        fps=30.0, frame_index=np.arange(T), image_size=tuple(int(v) for v in flat["image_size"]),
        focal_px=flat["focal_px"], focal_guessed=False, kp2d=flat["kp2d"], box=flat["box"],
        lm3d=flat["lm3d"], lm3d_valid=flat["lm3d_valid"], person_valid=flat["person_valid"],
        truncated=np.zeros(T, bool), camera=camera,
    )  # fmt: skip
    cond, _, _ = observations_to_conditions(obs)
    ref, _, _ = observations_to_conditions(flat)
    assert np.abs(ref["cam_angvel"] - np.array([1, 0, 0, 0, 1, 0])).max() > 1e-3  # the camera turns
    assert ref["cam_vel"][:, 3].any()  # and moves
    for n in ("cam_angvel", "cam_vel"):
        assert np.allclose(cond[n], ref[n]), n


def test_a_variable_frame_rate_is_resampled_on_the_frames_own_times() -> None:
    """10 frames 1/30 s apart, 10 at 1/15 s, 10 at 1/30 s: the network sees the true 30 Hz time
    line (40 frames over 1.3 s), and the motion comes back at each frame's own time."""
    from watch_blender.core.model.decoder import Decoded

    seq = synthetic_sequence(30, np.random.default_rng(5), "static")
    obs = _observations(seq, fps=22.5)
    dt = np.array([1 / 30] * 10 + [1 / 15] * 10 + [1 / 30] * 9)
    times = np.concatenate([[0.0], np.cumsum(dt)])
    obs["times"] = times + 5.0  # times are taken from the range's first frame
    cond, valid, info = observations_to_conditions(obs)
    assert len(info["times"]) == 40 and np.allclose(info["frame_times"], times)
    # frame 20 (t = 1.0 s) is the 30th net frame: its keypoints, not a blend of frames 20 and 21
    assert np.allclose(
        cond["kp2d"][30], observations_to_conditions(_observations(seq))[0]["kp2d"][20], atol=1e-5
    )
    N = 40
    eye = np.broadcast_to(np.eye(3), (N, 3, 3))
    v = np.array([0.3, 0.0, 1.2])  # m/s
    pel = np.arange(N)[:, None] / 30.0 * v
    dec = Decoded(
        np.broadcast_to(np.eye(3), (N, 21, 3, 3)), eye, pel, eye, eye, pel, pel, np.zeros((N, 6)), 1.0
    )
    nat = decoded_to_native(dec, 22.5, 30, info["frame_times"])
    assert len(nat) == 30 and np.allclose(nat.pelvis_w, times[:, None] * v, atol=1e-9)
    with pytest.raises(InputFormatError, match="increasing"):
        observations_to_conditions({**obs, "times": times[::-1]})
