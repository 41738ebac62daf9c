"""The numpy decoder inverts the targets of consistent sequences (synthetic and simulated)."""

from __future__ import annotations

import numpy as np
import pytest
from model_helpers import oracle_outputs

from training.synthetic import PROTOCOLS, synthetic_sequence
from watch_blender.core.geometry import rotation_angle
from watch_blender.core.model.decoder import decode, transl_from_bbox_feature
from watch_blender.core.model.output_layout import OUTPUT_SIZE, split_outputs


def _deg(A: np.ndarray, B: np.ndarray) -> np.ndarray:
    return np.degrees(rotation_angle(np.swapaxes(A, -1, -2) @ B))


@pytest.mark.parametrize("protocol", PROTOCOLS)
def test_decoding_targets_recovers_ground_truth(protocol: str) -> None:
    seq = synthetic_sequence(240, np.random.default_rng(3), protocol)
    v = seq["valid"]
    dec = decode(oracle_outputs(seq), seq["cam_angvel"], seq["bbox"], v)
    assert _deg(dec.R_cam, seq["cam_R"]).max() < 1e-3
    assert _deg(dec.R_hw, seq["R_hw"]).max() < 1e-3
    assert np.abs(dec.cam_t - seq["cam_t"]).max() < 1e-4
    assert np.abs(dec.pelvis_w - seq["pelvis_w"]).max() < 1e-4
    assert np.abs(dec.transl_c - seq["transl_c"])[v].max() < 1e-4
    assert dec.body_scale == pytest.approx(float(seq["body_scale"][0, 0]), abs=1e-6)
    assert dec.local_rot.shape == (240, 22, 3, 3)
    # hard decoding puts the pelvis through the camera: exact with true translations too
    hard = decode(oracle_outputs(seq), seq["cam_angvel"], seq["bbox"], v, hard=True)
    assert np.abs(hard.pelvis_w - seq["pelvis_w"])[v].max() < 1e-4


def test_decoder_agrees_with_the_training_simulation() -> None:
    sim = pytest.importorskip("training.simulation")
    from training.synthetic import synthetic_clips

    clips = synthetic_clips(np.random.default_rng(0), count=3, num_frames=200)
    for i in range(3):
        w = sim.sample_window(clips, np.random.default_rng(i), 120, sim.SimConfig.noise_free())
        dec = decode(oracle_outputs(w), w["cam_angvel"], w["bbox"], w["valid"])
        assert np.abs(dec.pelvis_w - w["pelvis_w"]).max() < 1e-4
        assert np.abs(dec.cam_t - w["cam_t"]).max() < 1e-4
        assert _deg(dec.R_hw, w["R_hw"]).max() < 1e-3


def test_heading_is_integrated_from_the_angular_velocity_not_predicted() -> None:
    seq = synthetic_sequence(150, np.random.default_rng(5), "orbit")
    out = oracle_outputs(seq)
    static = np.tile([1.0, 0, 0, 0, 1.0, 0], (150, 1))
    dec = decode(out, static, seq["bbox"], seq["valid"])
    # an orbiting camera turns; assuming it static loses the heading, not the roll-pitch
    assert _deg(dec.R_cam, seq["cam_R"]).max() > 10.0
    tilt = lambda R: np.degrees(np.arccos(np.clip(R[:, 1, 1], -1, 1)))  # noqa: E731
    assert np.abs(tilt(dec.R_cam) - tilt(seq["cam_R"].astype(np.float64))).max() < 1e-3


def test_translation_from_box_feature_matches_pixels() -> None:
    from watch_blender.core.cliff import bbox_feature, weak_cam_to_translation

    rng = np.random.default_rng(0)
    wc = np.c_[rng.uniform(0.5, 1.5, 20), rng.normal(0, 0.2, (20, 2))]
    box = np.c_[rng.uniform(100, 1100, (20, 2)), rng.uniform(80, 600, 20)]
    f, size = 900.0, np.array([1280.0, 720.0])
    ref = weak_cam_to_translation(wc, box, f, size)
    assert np.allclose(transl_from_bbox_feature(wc, bbox_feature(box, f, size)), ref, atol=1e-9)


def test_decoder_rejects_bad_shapes_and_handles_one_frame() -> None:
    with pytest.raises(ValueError, match="outputs"):
        decode(np.zeros((5, 10)), np.zeros((5, 6)), np.zeros((5, 3)))
    with pytest.raises(ValueError, match="cam_angvel"):
        decode(np.zeros((5, OUTPUT_SIZE)), np.zeros((4, 6)), np.zeros((5, 3)))
    seq = synthetic_sequence(1, np.random.default_rng(0), "static")
    dec = decode(oracle_outputs(seq), seq["cam_angvel"], seq["bbox"], seq["valid"])
    assert np.allclose(dec.cam_t, 0) and len(dec) == 1
    # degenerate (all-zero) raw outputs still decode to rotations, never NaN
    z = decode(np.zeros((3, OUTPUT_SIZE)), np.zeros((3, 6)), np.zeros((3, 3)))
    assert np.all(np.isfinite(z.R_hw)) and np.allclose(np.linalg.det(z.R_hw), 1.0)
    assert split_outputs(np.zeros((2, OUTPUT_SIZE)))["body_pose"].shape == (2, 21, 6)


def test_frames_without_a_person_hold_translation_and_anchor_the_trajectory() -> None:
    seq = synthetic_sequence(90, np.random.default_rng(7), "follow")
    out = oracle_outputs(seq)
    valid = seq["valid"].copy()
    valid[:10] = False  # the person enters at frame 10
    valid[40:50] = False
    bbox = np.where(valid[:, None], seq["bbox"], 0.0)  # no box where no person
    dec = decode(out, seq["cam_angvel"], bbox, valid)
    assert np.all(np.isfinite(dec.transl_c)) and np.abs(dec.transl_c).max() < 100
    assert np.allclose(dec.transl_c[:10], dec.transl_c[10]) and np.allclose(
        dec.transl_c[40:45], dec.transl_c[39]
    )
    assert np.allclose(dec.transl_c[45:50], dec.transl_c[50])
    # the trajectory is anchored at frame 10 and still matches the truth everywhere
    assert np.abs(dec.pelvis_w - seq["pelvis_w"]).max() < 1e-4


def test_smoothing_removes_frame_noise_and_keeps_slow_motion() -> None:
    from watch_blender.core.model.smoothing import smooth_outputs

    t = np.arange(300)[:, None]
    slow = np.sin(2 * np.pi * t / 90.0) * np.ones((1, 4))  # a 3 s movement
    noise = np.random.default_rng(3).normal(0, 0.05, slow.shape)
    out = smooth_outputs(slow + noise)
    assert out.shape == slow.shape
    assert np.abs(out - slow)[10:-10].std() < 0.4 * noise.std()
    # the Gaussian damps a 3 s movement by 1 - exp(-(2 pi sigma / 90)^2 / 2): 3.8 % at sigma 4;
    # the Hampel filter takes a few more percent off the crest at most
    assert np.abs(smooth_outputs(slow, median=0) - slow)[5:-5].max() < 0.04
    assert np.abs(smooth_outputs(slow) - slow)[5:-5].max() < 0.06
    assert np.array_equal(smooth_outputs(slow[:2]), slow[:2])


def test_the_hampel_filter_removes_a_short_flip_and_keeps_a_step() -> None:
    from watch_blender.core.model.smoothing import MEDIAN_FRAMES, smooth_outputs

    x = np.zeros((120, 2))
    x[60:] = 1.0  # a real change (a turn) stays a change
    x[20:25, 0] = -1.0  # five frames of a flipped heading
    out = smooth_outputs(x)
    assert np.abs(out[15:30, 0]).max() < 1e-9  # the flip is gone, not smeared
    assert out[:45].max() < 1e-9 and np.all(np.abs(out[75:] - 1.0) < 1e-9)  # Gaussian reach: 3 sigma
    assert 0.0 < out[60, 1] < 1.0  # the step is only softened by the Gaussian at its edge
    gauss_only = smooth_outputs(x, median=0)
    assert np.abs(gauss_only[18:27, 0]).max() > 0.2 and MEDIAN_FRAMES > 5
    # values that are not outliers pass the Hampel filter untouched (a running median would not)
    from watch_blender.core.model.smoothing import hampel

    noise = np.random.default_rng(0).normal(0, 1, (200, 3))
    kept = hampel(noise) == noise
    assert 0.5 < kept.mean() < 1.0
