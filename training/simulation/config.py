"""Every knob of the window simulation in one frozen dataclass (ranges are uniform unless noted).

The defaults aim at what a phone or action camera and an off-the-shelf 2D keypoint detector
produce; :meth:`SimConfig.noise_free` turns every observation error off (tests, debugging).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field

Range = tuple[float, float]


def _camera_kinds() -> dict[str, float]:
    return {"static": 0.35, "panning": 0.25, "following": 0.2, "orbiting": 0.2}


def _image_sizes() -> tuple[tuple[int, int], ...]:
    # landscape, portrait and square, as phones and cameras write them
    return ((1280, 720), (1920, 1080), (720, 1280), (1080, 1920), (640, 480), (1080, 1080))


@dataclass(frozen=True)
class SimConfig:
    """Parameters of :func:`training.simulation.windows.sample_window`."""

    fps: float = 30.0
    dtype: str = "float32"
    extra_info: bool = False  # add camera_kind, shaken, speed, mirrored (0-d arrays) to each window

    # clip sampling: weight per motion kind (meta['kind']); kinds not listed weigh 1
    kind_weights: dict[str, float] = field(default_factory=dict)
    min_clip_frames: int = 2

    # augmentation
    p_mirror: float = 0.5
    p_speed: float = 0.7
    speed_range: Range = (0.8, 1.25)  # playback speed factor, sampled log-uniformly
    scale_range: Range = (0.9, 1.1)  # body scale factor on top of the clip's own
    random_heading: bool = True

    # cameras (W, Y down, floor at y = 0)
    camera_kinds: dict[str, float] = field(default_factory=_camera_kinds)
    image_sizes: tuple[tuple[int, int], ...] = field(default_factory=_image_sizes)
    fov_deg: Range = (40.0, 90.0)  # field of view across the image's longer side
    height_range: Range = (0.5, 2.0)  # camera height above the floor, metres
    distance_range: Range = (2.0, 10.0)  # camera to person (static, panning)
    max_distance: float = 15.0
    follow_distance: Range = (2.0, 5.0)
    orbit_radius: Range = (2.0, 6.0)
    orbit_speed_deg: Range = (10.0, 45.0)  # degrees per second, either direction
    pitch_jitter_deg: float = 8.0  # extra pitch away from the look-at direction (uniform +-)
    roll_std_deg: float = 3.0
    p_big_roll: float = 0.05  # a tilted shot: roll up to +-20 degrees
    p_shake: float = 0.5  # handheld shake on top of any camera kind
    shake_rot_deg: Range = (0.1, 1.2)  # std of the band-limited rotation noise
    shake_pos_m: Range = (0.0, 0.01)  # std of the band-limited position noise
    shake_sigma_frames: Range = (1.5, 5.0)  # Gaussian smoothing that band-limits the shake

    # 2D keypoints and boxes
    kp_noise: Range = (0.003, 0.015)  # pixel noise std as a fraction of the box size
    kp_noise_factor: tuple[float, ...] | None = None  # per keypoint (21); None: observations.KP_NOISE_FACTOR
    # 0: the noise is 0.6 white + 0.8 low-passed over 2 frames (correlation 0.14 at 5 frames); > 0: it
    # is correlated as exp(-lag / kp_noise_frames), as the front end's (6.7-7.3 frames on the
    # training renders: its smoothing filter and its tracking carry an error from frame to frame)
    kp_noise_frames: float = 0.0
    # None: the detector moves each keypoint as far as the body does; a tuple (21): each keypoint's
    # offset from the hips' midpoint moves that much of the true amount about its mean over the
    # window (the front end's, fitted on the training renders by noise_fit: 0.82-0.99)
    kp_shrink: tuple[float, ...] | None = None
    # None: conf = 0.95 - 3 x error / box size (+-0.04), closely tied to the error; tuples: the front
    # end's per-keypoint confidences (21 x CONF_LEVELS quantiles; BlazePose's are ~1 on the face and
    # torso, 0.7-0.85 median with a tenth under 0.15 on elbows and wrists), tied to the error by a
    # Gaussian copula of correlation conf_error_corr (21) and smooth over conf_smooth frames
    # (observations.calibrated_confidence; fitted by noise_fit.fit_confidence)
    conf_quantiles: tuple[tuple[float, ...], ...] | None = None
    conf_error_corr: tuple[float, ...] | None = None
    conf_smooth: float = 6.0
    p_outlier: float = 0.01  # per keypoint and frame: a gross error
    outlier_std: float = 0.1  # of the box size
    kp_dropout: Range = (0.0, 0.05)  # per keypoint and frame: conf 0
    occlusion_rate: float = 1.0  # mean number of occlusion spans per window (Poisson)
    occlusion_len: Range = (5, 45)  # frames
    p_swap: float = 0.2  # per window: left/right swap spans
    swap_len: Range = (1, 6)
    # None: no front/back confusion; a tuple: per 30-deg bin of the view (0 = facing the camera, 180 =
    # facing away), the share of frames on which the detector takes the body for its mirror image,
    # 2D labels and 3D landmarks together (observations.facing_flips; the front end's: 10-19 % seen
    # from the front or the back, ~1 % from the side, fitted by noise_fit)
    flip_share: tuple[float, ...] | None = None
    flip_len: float = 3.0  # mean run length of a flip, frames
    p_frame_miss: float = 0.01  # per frame: the detector misses the person (all conf 0)
    box_jitter_centre: float = 0.02  # std of the box centre error, fraction of the box size
    box_jitter_scale: float = 0.04  # std of the log box size error
    min_visible_kp: int = 4  # fewer keypoints in the image: the person is out of view
    min_depth: float = 0.5  # metres; a pelvis closer than this is not a valid frame

    # camera rotation cue (gyro / visual odometry)
    p_gyro_clean: float = 0.2
    gyro_white: Range = (0.0, 2e-3)  # rad per frame
    gyro_bias: float = 5e-4  # rad per frame, initial bias std
    gyro_walk: float = 5e-5  # rad per frame, random-walk step std

    # camera translation cue (VO direction)
    p_vo_missing: float = 0.25  # whole window without the cue
    vo_min_speed: float = 0.1  # m/s below which VO reports no direction
    vo_dir_noise: Range = (0.02, 0.2)  # std of the direction error (radians, roughly)
    vo_gap_rate: float = 0.5  # mean number of missing spans per window
    vo_gap_len: Range = (10, 60)

    # body-relative 3D keypoints (lm3d)
    p_lm3d_missing: float = 0.5
    lm3d_noise: Range = (0.01, 0.04)  # metres
    lm3d_gap_rate: float = 0.3
    lm3d_gap_len: Range = (5, 40)
    # The defaults below leave lm3d_noise white and the same on every keypoint; the front end's 3D
    # landmarks are 4-11 cm off per keypoint after a similarity fit, correlated over ~5 frames, and
    # the skeleton is turned 6 deg per window and 7 deg frame to frame (per axis) as a whole
    # (noise_fit.fit_lm3d_noise; docs/MODEL_CARD.md, stage 7).
    lm3d_kp_factor: tuple[float, ...] | None = None  # per keypoint (21) x lm3d_noise; None: all 1
    lm3d_smooth: float = 0.0  # frames; Gaussian low-pass of the per-keypoint noise
    lm3d_scale_std: float = 0.05  # log size error per window
    lm3d_rot_deg: float = 0.0  # std of a per-window rotation of the whole skeleton (per axis)
    lm3d_wander_deg: float = 0.0  # std of a slowly varying rotation on top of it (per axis)
    lm3d_wander_frames: float = 10.0  # its correlation time (Gaussian sigma, frames)
    # as kp_shrink, for the hip-centred 3D landmarks (the front end's move the legs ~0.6 as far as
    # the truth: BlazePose's 3D pose keeps close to a mean pose)
    lm3d_shrink: tuple[float, ...] | None = None

    # labels
    contact_speed: float = 0.15  # m/s, paper supp. B.4

    def replace(self, **changes: object) -> SimConfig:
        """A copy with some fields changed."""
        return dataclasses.replace(self, **changes)

    @classmethod
    def noise_free(cls, **changes: object) -> SimConfig:
        """Exact observations: no keypoint, box, gyro, VO or lm3d error, no dropouts, no shake."""
        clean = dict(
            kp_noise=(0.0, 0.0),
            p_outlier=0.0,
            kp_dropout=(0.0, 0.0),
            occlusion_rate=0.0,
            p_swap=0.0,
            p_frame_miss=0.0,
            box_jitter_centre=0.0,
            box_jitter_scale=0.0,
            p_shake=0.0,
            p_gyro_clean=1.0,
            p_vo_missing=0.0,
            vo_dir_noise=(0.0, 0.0),
            vo_gap_rate=0.0,
            p_lm3d_missing=0.0,
            lm3d_noise=(0.0, 0.0),
            lm3d_gap_rate=0.0,
            lm3d_scale_std=0.0,
            lm3d_rot_deg=0.0,
            lm3d_wander_deg=0.0,
        )
        clean.update(changes)
        return cls(**clean)
