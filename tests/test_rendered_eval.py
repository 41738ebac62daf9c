"""The rendered-benchmark harness (evaluation.rendered): perfect Results score zero, the
simulation films a given camera, and the whole chain runs on a small benchmark rendered with bpy."""

from __future__ import annotations

import json

import numpy as np
import pytest

from evaluation.evaluate import net_rate_step, score_results
from training.render.clip_truth import ClipMotion, anchored, truth_result
from training.simulation import Motion, film_motion
from training.simulation.cameras import CameraTrack, Intrinsics, look_at
from training.synthetic import procedural_motion
from watch_blender.core.frames import fov_to_focal
from watch_blender.core.result import save_result

W, H = 320, 180


def _walk(T: int, seed: int = 0, scale: float = 1.0) -> ClipMotion:
    m = procedural_motion(T, np.random.default_rng(seed), scale)
    return ClipMotion(m["local_rot"], m["pelvis_w"], scale, 30.0)


def _truth(T: int = 90, fps: float = 30.0):
    motion = _walk(T)
    c = motion.pelvis_w + np.array([3.5, 0.0, 0.5])
    c[:, 1] = -1.4
    R = look_at(c, motion.pelvis_w)
    motion, R, c = anchored(motion, R, c)
    return truth_result(motion, R, c, fov_to_focal(np.deg2rad(60.0), W), (W, H), "test"), motion


def test_a_perfect_result_scores_zero_and_a_wrong_one_does_not() -> None:
    truth, _ = _truth()
    m = score_results(truth, truth)
    for k in ("WA-MPJPE100", "W-MPJPE100", "RTE", "PA-MPJPE", "MPJPE", "Accel", "CamRot", "CamTrans"):
        assert abs(m[k]) < 1e-6, (k, m[k])
    shifted, _ = _truth()
    shifted.pelvis_w = shifted.pelvis_w + np.linspace(0, 1, truth.num_frames)[:, None] * [1.0, 0, 0]
    bad = score_results(shifted, truth)
    assert bad["W-MPJPE100"] > 50 and bad["RTE"] > 1


def test_metrics_are_taken_at_30_hz() -> None:
    assert net_rate_step(30.0) == 1 and net_rate_step(60.0) == 2 and net_rate_step(25.0) == 1


def test_film_motion_films_the_given_camera_and_motion() -> None:
    truth, motion = _truth(60)
    rest = motion.rest_joints()[:22]
    m = Motion(truth.local_rotations()[:, :22], truth.pelvis_w, rest, motion.body_scale)
    track = CameraTrack("given", truth.cam_R, truth.cam_t)
    seq = film_motion(m, track, Intrinsics(truth.focal_px, W, H), np.random.default_rng(0))
    assert np.allclose(seq["cam_R"], truth.cam_R, atol=1e-5) and np.allclose(
        seq["cam_t"], truth.cam_t, atol=1e-5
    )
    assert np.allclose(seq["pelvis_w"], truth.pelvis_w, atol=1e-5)
    # the simulated detector's keypoints sit near the truth's projection (noise is a few % of the box)
    seen = seq["valid"] & truth.valid
    err = np.linalg.norm(seq["kp2d_px"][seen] - truth.kp2d[seen, :, :2], axis=-1)
    assert np.median(err) < 1e-3  # kp2d_px is the noise-free projection
    with pytest.raises(Exception, match="frames"):
        film_motion(m, CameraTrack("given", truth.cam_R[:10], truth.cam_t[:10]), Intrinsics(truth.focal_px, W, H),
                    np.random.default_rng(0))  # fmt: skip


@pytest.fixture(scope="module")
def small_benchmark(tmp_path_factory):
    """Two rendered clips (static and panning) of a procedural walk, 1 s each, as the benchmark lays them out."""
    from training.render.clip_render import RenderSettings, render_clip, truth_path

    out = tmp_path_factory.mktemp("bench")
    clips = []
    for i, (protocol, fps) in enumerate((("static", 30), ("panning", 60))):
        motion = _walk(31, seed=i)
        c = np.repeat(motion.pelvis_w[:1] + np.array([[3.0, 0.0, 1.0]]), motion.num_frames, 0)
        c[:, 1] = -1.4
        R = look_at(
            c, motion.pelvis_w if protocol == "panning" else np.repeat(motion.pelvis_w[:1], len(c), 0)
        )
        video = str(out / f"c{i}_{protocol}.mp4")
        truth, _ = render_clip(motion, R, c, fov_to_focal(np.deg2rad(55.0), W), (W, H), video, fps=fps,
                               settings=RenderSettings(shadows=False))  # fmt: skip
        clips.append({"name": f"c{i}_{protocol}", "video": f"c{i}_{protocol}.mp4", "protocol": protocol,
                      "truth": truth_path(video).rsplit("/", 1)[-1], "width": W, "height": H, "fps": fps})  # fmt: skip
    with open(out / "index.json", "w") as f:
        json.dump({"clips": clips}, f)
    return out


def test_the_harness_scores_every_row_on_a_rendered_benchmark(small_benchmark) -> None:
    from evaluation import rendered
    from watch_blender.core.model.onnx_runner import WatchRunner

    table, info = rendered.evaluate_benchmark(str(small_benchmark), WatchRunner(), log=lambda *_: None)
    assert set(table) == {"static", "panning", rendered.ALL_MOVING}
    for protocol, rows in table.items():
        assert set(rows) == set(rendered.ROWS) | {rendered.SIM_ROW, "_clips"}, protocol
        for name, m in rows.items():
            if name != "_clips":
                assert np.isfinite(m["W-MPJPE100"]) and np.isfinite(m["PA-MPJPE"]), (protocol, name)
    # observations are cached: a second run reads them and gives the same numbers
    assert (small_benchmark / "observations" / "c0_static.npz").is_file()
    again, _ = rendered.evaluate_benchmark(str(small_benchmark), WatchRunner(), log=lambda *_: None)
    assert again["static"]["WATCH full"] == pytest.approx(table["static"]["WATCH full"], nan_ok=True)
    assert len(info["perception"]) == 2 and all(p["fps"] > 0 for p in info["perception"])
    text = rendered.format_rendered_table(table)
    assert "ground-truth 2D keypoints" in text and "simulated observations" in text
    res = rendered.format_residuals(info["residuals"], info["residuals_sim"])
    assert "left/right swap" in res and "nose error" in res


def test_a_folder_without_a_benchmark_says_how_to_make_one(tmp_path) -> None:
    from evaluation import rendered
    from watch_blender.core.errors import InputFormatError

    with pytest.raises(InputFormatError, match="render the benchmark first"):
        rendered.load_index(str(tmp_path))
    save_result(tmp_path / "x.npz", _truth(10)[0])  # a folder with files but no index is no benchmark
    with pytest.raises(InputFormatError, match="index.json"):
        rendered.load_index(str(tmp_path))


def test_the_noise_fit_moves_the_simulation_towards_the_measured_residuals() -> None:
    from training.simulation import SimConfig, sample_window
    from training.simulation.noise_fit import fit_noise, overrides_toml
    from training.simulation.observations import KP_NOISE_FACTOR
    from training.synthetic import synthetic_clips

    sim = [{"kp_error_over_box": [0.01] * 21, "swap_frames": 0.004, "missing_in_view": 0.03}] * 3
    real = [{"kp_error_over_box": [0.02] * 10 + [0.01] * 11, "swap_frames": 0.06, "missing_in_view": 0.0,
             "kp_autocorr5": 0.5}] * 3  # fmt: skip
    out = fit_noise(real, sim, SimConfig())
    factor = np.array(out["kp_noise_factor"])
    assert np.allclose(factor[:10], np.minimum(2 * KP_NOISE_FACTOR[:10], 6.0), atol=1e-3)
    assert np.allclose(factor[10:], KP_NOISE_FACTOR[10:], atol=1e-3)
    # 15x the swapped frames: longer spans, and p_swap so that p x mean span grows 15x (capped at 1)
    assert out["swap_len"] == [1, 30] and 0.5 < out["p_swap"] <= 1.0
    assert out["kp_dropout"] == [0.0, 0.0]
    assert out["kp_noise_frames"] == pytest.approx(-5 / np.log(0.5), abs=0.05)  # errors last ~7 frames
    cfg = SimConfig(**out)  # the overrides are a valid configuration the simulation runs with
    w = sample_window(synthetic_clips(np.random.default_rng(0), 2, 120), np.random.default_rng(1), 60, cfg)
    assert np.isfinite(w["kp2d"]).all()
    text = overrides_toml(out)
    import tomllib

    assert tomllib.loads(text)["data"]["simulation"]["swap_len"] == [1, 30]
    with pytest.raises(ValueError):
        fit_noise([], sim)


def test_the_lm3d_noise_fit_recovers_the_noise_the_simulation_was_given() -> None:
    from evaluation.rendered import lm3d_residuals, truth_landmarks
    from training.simulation import SimConfig
    from training.simulation.noise_fit import fit_lm3d_noise
    from training.simulation.observations import lm3d_cue

    truth, _ = _truth(150)
    rel = truth_landmarks(truth)
    np.testing.assert_allclose(rel[:, 11:13].mean(axis=1), 0.0, atol=1e-12)
    factor = np.ones(21)
    factor[9:11] = 3.0  # noisy wrists
    given = SimConfig(p_lm3d_missing=0.0, lm3d_gap_rate=0.0, lm3d_noise=(0.03, 0.03), lm3d_kp_factor=tuple(factor),
                      lm3d_smooth=3.0, lm3d_scale_std=0.08, lm3d_rot_deg=6.0, lm3d_wander_deg=7.0)  # fmt: skip
    T, eye = len(rel), np.broadcast_to(np.eye(3), (len(rel), 3, 3))
    rows = []
    for seed in range(40):
        lm = lm3d_cue(rel, eye, np.ones(T, bool), np.random.default_rng(seed), given)
        rows.append(lm3d_residuals(lm[:, :-1].reshape(T, 21, 3), lm[:, -1] > 0, truth))
    fit = fit_lm3d_noise(rows)
    # the similarity fit absorbs part of each frame's noise, so the fitted level reads a little low
    assert 0.022 < np.mean(fit["lm3d_noise"]) < 0.032
    assert (
        2.4 < np.mean(fit["lm3d_kp_factor"][9:11]) < 3.4 and abs(np.median(fit["lm3d_kp_factor"]) - 1) < 0.1
    )
    assert 2.0 < fit["lm3d_smooth"] < 4.0
    # a 150-frame wander does not average out of the clip's median rotation: that one reads high
    assert 4.5 < fit["lm3d_rot_deg"] < 9.5 and 5.0 < fit["lm3d_wander_deg"] < 9.0
    assert 0.05 < fit["lm3d_scale_std"] < 0.11
    # exact landmarks leave no residual
    exact = lm3d_residuals(rel, np.ones(T, bool), truth)
    assert exact["lm3d_rot_deg"] < 1e-6 and exact["lm3d_kp_rms"].max() < 1e-9
    with pytest.raises(ValueError):
        fit_lm3d_noise([lm3d_residuals(rel, np.zeros(T, bool), truth)])


def test_the_fits_recover_how_far_the_simulated_detector_moves_the_limbs() -> None:
    from evaluation.rendered import detector_residuals, simulated_detector
    from training.simulation import SimConfig
    from training.simulation.noise_fit import fit_lm3d_noise, fit_noise
    from training.simulation.observations import KP_NOISE_FACTOR

    truth, _ = _truth(240)
    kp_shrink, lm_shrink = np.full(21, 0.9), np.full(21, 0.8)
    kp_shrink[13:21], lm_shrink[13:21] = 0.6, 0.5  # legs that move less than the body's
    plain = SimConfig(p_swap=0.0)
    given = plain.replace(kp_shrink=tuple(kp_shrink), lm3d_shrink=tuple(lm_shrink))
    real = [detector_residuals(simulated_detector(truth, s, given), truth) for s in range(6)]
    sim = [detector_residuals(simulated_detector(truth, s, plain), truth) for s in range(6)]
    assert abs(np.median([r["kp_slope"][13:21] for r in sim]) - 1.0) < 0.05  # noise alone: no shrink
    fit = {**fit_noise(real, sim, plain), **fit_lm3d_noise(real)}
    np.testing.assert_allclose(fit["kp_shrink"][13:21], 0.6, atol=0.08)
    np.testing.assert_allclose(fit["lm3d_shrink"][13:21], 0.5, atol=0.1)
    assert (
        abs(np.median(fit["kp_shrink"][:5]) - 0.9) < 0.08
        and abs(np.median(fit["lm3d_shrink"][:5]) - 0.8) < 0.1
    )
    # the legs' lost motion is read as shrink, not as noise: the noise factors stay as given
    np.testing.assert_allclose(np.array(fit["kp_noise_factor"])[13:21], KP_NOISE_FACTOR[13:21], rtol=0.25)
    unfit = fit_noise([{k: v for k, v in r.items() if k != "kp_slope"} for r in real], sim, plain)
    assert "kp_shrink" not in unfit  # rows from before the slope was measured fit as they did


def test_the_fit_recovers_how_often_the_simulated_detector_flips_the_body_front_to_back() -> None:
    from evaluation.rendered import detector_residuals, simulated_detector
    from training.simulation import SimConfig
    from training.simulation.noise_fit import fit_facing_flips, fit_noise

    motion = _walk(240)
    fits = {}
    for side, off in (("front", [0.3, 0.0, 4.0]), ("back", [0.3, 0.0, -4.0])):
        c = motion.pelvis_w + np.array(off)
        c[:, 1] = -1.4
        m, R, c = anchored(motion, look_at(c, motion.pelvis_w), c)
        truth = truth_result(m, R, c, fov_to_focal(np.deg2rad(60.0), W), (W, H), "test")
        plain = SimConfig(p_swap=0.0)
        given = plain.replace(flip_share=(0.3, 0.3, 0.0, 0.0, 0.15, 0.15), flip_len=5.0)
        real = [detector_residuals(simulated_detector(truth, s, given), truth) for s in range(8)]
        none = [detector_residuals(simulated_detector(truth, s, plain), truth) for s in range(8)]
        fits[side] = (fit_facing_flips(real), fit_facing_flips(none))
        assert "flip_share" in fit_noise(real, none, plain)  # --fit-noise writes it
    (front, front0), (back, back0) = fits["front"], fits["back"]
    # these cameras see the walk from 10-40 deg (the first two bins) or from 150-180 (the last)
    np.testing.assert_allclose(front["flip_share"][:2], 0.3, atol=0.08)
    assert abs(back["flip_share"][5] - 0.15) < 0.05 and back["flip_share"][4] == 0.0
    assert max(front0["flip_share"] + back0["flip_share"]) < 0.02  # noise alone is not read as a flip
    assert 3.0 < front["flip_len"] < 6.5


def test_the_fit_recovers_the_simulated_detectors_confidences() -> None:
    from evaluation.rendered import detector_residuals, simulated_detector
    from training.simulation import SimConfig
    from training.simulation.noise_fit import fit_confidence, fit_noise

    truth, _ = _truth(240)
    q = np.tile(np.linspace(0.6, 1.0, 11), (21, 1))
    q[7:11] = np.linspace(0.1, 0.95, 11)  # elbows and wrists: often unsure
    rho = np.full(21, 0.1)
    rho[7:11] = 0.5
    plain = SimConfig(p_swap=0.0, occlusion_rate=0.0, p_frame_miss=0.0)
    given = plain.replace(conf_quantiles=tuple(map(tuple, q)), conf_error_corr=tuple(rho), conf_smooth=4.0)
    real = [detector_residuals(simulated_detector(truth, s, given), truth) for s in range(8)]
    old = [detector_residuals(simulated_detector(truth, s, plain), truth) for s in range(8)]
    fit = fit_confidence(real)
    np.testing.assert_allclose(np.array(fit["conf_quantiles"])[:, 1:-1], q[:, 1:-1], atol=0.08)
    assert abs(np.median(fit["conf_error_corr"][7:11]) - 0.5) < 0.15
    assert np.median(fit["conf_error_corr"][11:]) < 0.25
    # the old model ties the confidence closely to the error
    assert np.median(fit_confidence(old)["conf_error_corr"]) > 0.35
    assert "conf_quantiles" in fit_noise(real, old, plain)  # --fit-noise writes them


def test_detector_windows_carry_the_front_ends_conditions_and_the_truths_targets(small_benchmark) -> None:
    from training.detector_windows import detector_window, load_detector_clips
    from training.simulation import SimConfig, sample_window
    from training.synthetic import synthetic_clips
    from training.train import make_sampler
    from watch_blender.core.cliff import weak_cam_to_translation
    from watch_blender.core.heading import yaw_angle
    from watch_blender.core.model.conditions import observations_to_conditions
    from watch_blender.core.result import load_result

    clips = load_detector_clips([str(small_benchmark)], log=lambda *_: None)
    assert [c.name for c in clips] == ["c0_static", "c1_panning"]
    # 1 s of motion each: 31 frames at 30 Hz, the 60 fps video taken on every second frame
    assert clips[0].num_frames == 31 and clips[1].num_frames == 31
    sim = sample_window(
        synthetic_clips(np.random.default_rng(0), 2, 120), np.random.default_rng(0), 40, SimConfig()
    )
    with np.load(small_benchmark / "observations" / "c0_static.npz") as z:
        obs = {k: z[k] for k in z.files}
    cond, valid, info = observations_to_conditions(obs)
    truth = load_result(small_benchmark / "c0_static_truth.npz")

    w = detector_window(clips[0], np.random.default_rng(0), 40)  # the whole clip, padded to 40
    assert {k: (v.shape, v.dtype) for k, v in w.items()} == {k: (v.shape, v.dtype) for k, v in sim.items()}
    n, v = 31, w["valid"][:31]
    assert not w["valid"][n:].any() and not w["body_pose_mask"][n:].any()  # padding
    # the conditions are the add-on's own: detected keypoints and boxes, the guessed focal length
    for k in cond:
        assert np.allclose(w[k][:n], cond[k]), k
    assert w["focal_px"][0] == pytest.approx(info["focal_px"]) and np.array_equal(v, valid)
    # weak_cam decodes to the true camera-space pelvis through the box the network sees
    t = weak_cam_to_translation(w["weak_cam"][:n][v], info["box"][v], info["focal_px"], info["image_size"])
    assert np.allclose(t, w["transl_c"][:n][v], atol=1e-4)
    assert np.allclose(w["transl_c"][:n], truth.transl_c, atol=1e-4)
    # the 2D target is the truth's projection through the renderer's lens
    assert np.allclose(w["kp2d_px"][:n], truth.kp2d[:, :, :2], atol=1e-2)

    for seed in range(3):  # a shorter window starts anywhere, with W re-anchored to its first camera
        w = detector_window(clips[0], np.random.default_rng(seed), 12)
        assert np.allclose(w["cam_t"][0], 0.0, atol=1e-5) and abs(yaw_angle(w["cam_R"][:1])[0]) < 1e-5
        assert w["valid"].all()

    data = {"source": "simulation_synthetic", "window": 40,
            "detector": {"dirs": [str(small_benchmark)], "fraction": 1.0}}  # fmt: skip
    guessed = clips[0].focal_px  # both clips are 320x180: the same guess
    assert make_sampler(data, "train")(np.random.default_rng(0))["focal_px"][0] == pytest.approx(guessed)
    # validation never draws detector windows (the held-out benchmark is the real-data test)
    assert make_sampler(data, "val")(np.random.default_rng(0))["focal_px"][0] != pytest.approx(guessed)
    with pytest.raises(ValueError, match="fraction"):
        make_sampler({**data, "detector": {"dirs": [str(small_benchmark)], "fraction": 2.0}}, "train")


def test_camera_fusion_holds_a_tripod_camera_and_keeps_the_body_on_the_picture(small_benchmark) -> None:
    from evaluation import rendered
    from watch_blender.core.model.onnx_runner import WatchRunner

    clip = rendered.load_index(str(small_benchmark))[0]
    assert clip["protocol"] == "static"
    obs, _ = rendered.observe_clip(str(small_benchmark), clip)
    runner = WatchRunner()
    fused = rendered.predicted_result(obs, runner, rendered.ROWS["WATCH full"])
    soft = rendered.predicted_result(obs, runner, rendered.ROWS["WATCH full, no camera fusion"])

    def drift(r) -> float:
        return float(np.linalg.norm(r.cam_t - r.cam_t[:1], axis=-1).max())

    def off_picture(r) -> float:  # the pelvis in C against the camera-space pelvis, across the ray
        in_c = np.einsum("tji,tj->ti", r.cam_R, r.pelvis_w - r.cam_t)
        return float(np.linalg.norm((in_c - r.transl_c)[:, :2], axis=-1).mean())

    assert drift(fused) < 0.01 < drift(soft)  # the network's camera creeps; the fused one stands
    assert off_picture(fused) < 0.5 * off_picture(soft)  # 9 cm against 33 cm on this clip
