"""Camera fusion: pelvis and camera trajectories solved with the camera-space pelvis."""

from __future__ import annotations

import numpy as np
from model_helpers import oracle_outputs

from training.synthetic import synthetic_sequence
from watch_blender.core.geometry import axis_angle_to_matrix
from watch_blender.core.model.decoder import decode
from watch_blender.core.model.predict import parallax_measured
from watch_blender.core.model.trajectory_fusion import fuse_trajectories


def _scene(T: int, seed: int) -> dict[str, np.ndarray]:
    """A person walking 1.2 m/s across a tripod camera 6 m away (W: y up, the camera looks along +Z)."""
    rng = np.random.default_rng(seed)
    t = np.arange(T) / 30.0
    pelvis = np.stack([-2.0 + 1.2 * t, np.full(T, 0.9), 6.0 + 0.3 * np.sin(t)], -1)
    R_cam = axis_angle_to_matrix(np.tile([0.0, np.pi, 0.0], (T, 1)))  # C: x right, y down, z ahead
    R_cam = R_cam @ axis_angle_to_matrix(np.array([0.0, 0.0, np.pi]))
    cam = np.zeros((T, 3))
    transl_c = np.einsum("tji,tj->ti", R_cam, pelvis - cam)
    noisy_c = transl_c + rng.normal(0, 1, (T, 3)) * np.array([0.02, 0.02, 0.25])
    return {"pelvis": pelvis, "R_cam": R_cam, "cam": cam, "transl_c": transl_c, "noisy_c": noisy_c}


def test_a_drifting_body_in_front_of_a_standing_camera_is_pulled_back_onto_the_picture() -> None:
    s = _scene(300, 0)
    T = 300
    frames = np.arange(T)[:, None]
    drift = frames * np.array([0.0, 0.0, 0.006])  # soft decoding walking off by 0.18 m/s
    cam_drift = frames * np.array([0.004, 0.0, 0.0])  # the network's camera creeping
    no_parallax = np.zeros((T, 4))  # the translation cue was measured and never found parallax
    p, c = fuse_trajectories(
        s["pelvis"] + drift, s["cam"] + cam_drift, s["R_cam"], s["noisy_c"], cue=no_parallax
    )
    before = np.linalg.norm(drift, axis=-1).mean()
    after = np.linalg.norm(p - s["pelvis"], axis=-1).mean()
    assert before > 0.8 and after < 0.2 * before
    # no parallax anywhere and a slow camera: it is held where it started
    assert np.abs(c).max() < 0.05 and np.linalg.norm(cam_drift, axis=-1).max() > 1.0
    # far smoother than hard decoding's track: the per-frame noise is not copied in whole
    hard = np.einsum("tij,tj->ti", s["R_cam"], s["noisy_c"])
    rough = lambda x: np.linalg.norm(np.diff(x, 2, axis=0), axis=-1).mean()  # noqa: E731
    assert rough(p) < 0.3 * rough(hard)
    # a translation that was not measured at all (a gyro) says nothing: the network's camera is kept
    _, c_free = fuse_trajectories(s["pelvis"] + drift, s["cam"] + cam_drift, s["R_cam"], s["noisy_c"])
    assert np.linalg.norm(c_free - cam_drift, axis=-1).max() < 0.15 * np.linalg.norm(cam_drift[-1])


def test_only_a_measured_translation_cue_can_hold_the_camera() -> None:
    from watch_blender.core.perception.camera_motion import static_motion
    from watch_blender.core.perception.camera_sources import from_camera_rotations

    T = 10
    eye = np.tile(np.eye(3), (T, 1, 1))
    assert parallax_measured({"kp2d": np.zeros((T, 21, 3))})  # the front end's cached observations
    assert parallax_measured({"camera": static_motion(T, 800.0)})
    assert not parallax_measured({"camera": from_camera_rotations(eye, 800.0, source="gyro_csv")})
    assert not parallax_measured({"camera": from_camera_rotations(eye, 800.0)})
    moving = np.cumsum(np.full((T, 3), 0.1), 0)
    assert parallax_measured({"camera": from_camera_rotations(eye, 800.0, moving)})


def test_consistent_inputs_come_back_unchanged() -> None:
    s = _scene(120, 1)
    T = 120
    cam = np.cumsum(np.tile([0.02, 0.0, 0.01], (T, 1)), 0)  # a camera on a dolly, with its cue
    transl_c = np.einsum("tji,tj->ti", s["R_cam"], s["pelvis"] - cam)
    cue = np.tile([1.0, 0.0, 0.0, 1.0], (T, 1))
    p, c = fuse_trajectories(s["pelvis"], cam, s["R_cam"], transl_c, cue=cue)
    assert np.abs(p - s["pelvis"]).max() < 1e-6 and np.abs(c - cam).max() < 1e-6


def test_planted_feet_keep_their_kinematic_pelvis_steps_and_short_input_is_kept() -> None:
    s = _scene(150, 2)
    T = 150
    locked = s["pelvis"] + np.cumsum(np.tile([0.0, 0.0, 0.004], (T, 1)), 0)
    contact = np.zeros((T, 6))
    contact[:, 0] = 1.0  # one ankle planted throughout
    free, _ = fuse_trajectories(locked, s["cam"], s["R_cam"], s["noisy_c"])
    held, _ = fuse_trajectories(locked, s["cam"], s["R_cam"], s["noisy_c"], contact=contact)
    step_change = lambda p: np.linalg.norm(np.diff(p - locked, axis=0), axis=-1).mean()  # noqa: E731
    assert step_change(held) < 0.5 * step_change(free)
    valid = np.zeros(T, bool)
    valid[5] = True  # one frame with a person says nothing about a drift
    p, c = fuse_trajectories(locked, s["cam"], s["R_cam"], s["noisy_c"], valid)
    assert np.array_equal(p, locked) and np.array_equal(c, s["cam"])


def test_decoder_fuses_soft_decoding_only() -> None:
    seq = synthetic_sequence(90, np.random.default_rng(3), "orbit")
    out = oracle_outputs(seq)
    args = (out, seq["cam_angvel"], seq["bbox"], seq["valid"])
    hard = decode(*args, hard=True)
    assert np.array_equal(decode(*args, hard=True, fuse=True).pelvis_w, hard.pelvis_w)
    soft, fused = decode(*args), decode(*args, fuse=True, cam_vel=seq["cam_vel"])
    # exact outputs already agree with the camera-space pelvis
    assert np.abs(fused.pelvis_w - soft.pelvis_w).max() < 0.01
    assert np.abs(fused.cam_t - soft.cam_t).max() < 0.01
