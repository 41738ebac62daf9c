"""Grounding: the decoded motion stood on a floor found from the body (issue 19).

1. The camera's roll and pitch made consistent with the measured rotation (core.model.floor), the
   body's world orientation and both network paths carried along (``R_hw = R_cam R_hc``, eq. 7
   re-integrated with the new orientations).
2. The paths solved with the feet and the picture (core.model.ground_solve), without a floor.
3. The floor fitted to the stance sole points (core.model.floor.fit_floor) and W changed rigidly
   so that it is y = 0 with the frame-0 camera above the origin (level_transform).
4. With the feet, the paths solved again in the levelled W, now with planted soles on y = 0.

With neither feet nor picture (the paper's plain decoding) only steps 1 and 3 run: the network's
own trajectory, stood on its floor.
"""

from __future__ import annotations

import numpy as np

from ..heading import camera_orientation, integrate_velocity, local_velocity
from .floor import FLOOR_NONE, Floor, consistent_roll_pitch, fit_floor, level_transform
from .ground_solve import floor_weights, sole_offsets, solve_ground, solve_planted, stance_weights
from .trajectory_fusion import STILL_SHARE


def _reintegrate(path: np.ndarray, R_old: np.ndarray, R_new: np.ndarray) -> np.ndarray:
    """A path (T, 3) integrated from the same local velocities (eq. 7) under new orientations."""
    return integrate_velocity(local_velocity(path, R_old), R_new, path[0])


def ground_motion(
    dec,
    rest_joints: np.ndarray,
    cam_dR: np.ndarray,
    valid: np.ndarray | None,
    cue: np.ndarray | None,
    feet: bool,
    picture: bool,
) -> Floor:
    """Ground a core.model.decoder.Decoded in place (module doc) and return the floor found.

    rest_joints (22, 3) in S at the body's size; cam_dR (T, 3, 3) the measured body-frame camera
    rotation (identity when static); valid (T,) frames with a person; cue (T, 4) the translation
    cue (None: not measured); feet: planted feet rows (the foot lock); picture: camera-space
    pelvis rows (the camera fusion).
    """
    T = len(dec)
    seen = np.ones(T, bool) if valid is None else np.asarray(valid, bool)
    travelling = cue is None or float(np.mean(np.asarray(cue)[:, 3] > 0.5)) >= STILL_SHARE
    R_cam = camera_orientation(consistent_roll_pitch(dec.R_cam, cam_dR, travelling), cam_dR)
    R_hw = R_cam @ dec.R_hc
    pelvis = _reintegrate(dec.pelvis_w, dec.R_hw, R_hw)
    cam_t = _reintegrate(dec.cam_t, dec.R_cam, R_cam)
    a = int(np.argmax(seen)) if seen.any() else 0
    pelvis += cam_t[a] + R_cam[a] @ dec.transl_c[a] - pelvis[a]
    dec.R_cam, dec.R_hw = R_cam, R_hw

    offsets = sole_offsets(dec.local_rot, rest_joints, dec.body_scale)
    stance = stance_weights(dec.contact, offsets, seen)
    p, c = pelvis, cam_t
    step = None
    if feet:
        p, c, step, pelvis = solve_planted(
            pelvis, cam_t, R_cam, dec.transl_c, offsets, stance, seen, cue, picture
        )
    elif picture:
        p, c = solve_ground(pelvis, cam_t, R_cam, dec.transl_c, offsets, None, seen, cue, picture=True)
    on = stance > 0
    floor = fit_floor((p[:, None] + offsets)[on], stance[on])
    if floor.source == FLOOR_NONE:
        dec.pelvis_w, dec.cam_t = p, c
        return floor
    Q, o = level_transform(floor, R_cam[0], c[0])

    def level(x: np.ndarray) -> np.ndarray:
        return (x - o) @ Q.T

    dec.R_cam = Q @ R_cam
    dec.R_hw = Q @ R_hw
    if feet:
        offsets = offsets @ Q.T
        on_floor = floor_weights(stance, (level(p)[:, None] + offsets)[..., 1])
        p, c = solve_ground(level(pelvis), level(cam_t), dec.R_cam, dec.transl_c, offsets, stance, seen, cue,
                            floor=True, picture=picture, step_stance=step, floor_stance=on_floor)  # fmt: skip
        dec.pelvis_w, dec.cam_t = p, c
    else:
        dec.pelvis_w, dec.cam_t = level(p), level(c)
    return floor
