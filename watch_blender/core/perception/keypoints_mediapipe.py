"""2D keypoints (and 3D world landmarks) from MediaPipe BlazePose, mapped to the 21-point layout.

Uses ``mediapipe.solutions.pose`` from the mediapipe 0.10.21 wheel with ``model_complexity=1``
(its bundled pose_detection + pose_landmark_full models; nothing is downloaded). In video mode
BlazePose detects a person once and then follows that person's region from frame to frame,
re-detecting only when the track is lost; which person a re-detection picks is settled later by
:mod:`.person_track`.

Output per frame (:class:`PoseFrame`): ``kp2d (21, 3)`` pixels of the frame and confidence
(BlazePose's per-landmark visibility; 0 where the person was not found or the point lies outside
the picture -- truncated, never invented), and ``lm3d (21, 3)``: BlazePose's world landmarks in
metres mapped to the same 21 points, re-centred on the mid-hip point (the pelvis). BlazePose's
world axes are x right, y down, z away from the camera, i.e. already camera frame C (checked
against rendered ground truth in tests/test_perception_keypoints.py).
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from ..errors import ModelFileError

# BlazePose landmark index for each of the 21 keypoints (COCO-17, heels, toes; DESIGN.md order).
BLAZEPOSE_TO_21: np.ndarray = np.array(
    [0, 2, 5, 7, 8, 11, 12, 13, 14, 15, 16, 23, 24, 25, 26, 27, 28, 29, 30, 31, 32], dtype=np.int64
)
_LEFT_HIP, _RIGHT_HIP = 23, 24


@dataclass
class PoseFrame:
    """One frame's detection. found is False when no person was detected (all zeros then)."""

    kp2d: np.ndarray  # (21, 3)
    lm3d: np.ndarray  # (21, 3)
    found: bool
    truncated: bool  # some of the 21 points fall outside the picture


def empty_pose() -> PoseFrame:
    return PoseFrame(np.zeros((21, 3)), np.zeros((21, 3)), False, False)


def _landmark_array(landmarks, fields: tuple[str, ...]) -> np.ndarray:
    return np.array([[getattr(lm, f) for f in fields] for lm in landmarks.landmark], dtype=np.float64)


def map_blazepose(image_lm: np.ndarray, world_lm: np.ndarray | None, width: int, height: int) -> PoseFrame:
    """Map BlazePose's 33 landmarks to the 21-point layout.

    image_lm (33, 4): normalised x, y, z and visibility; world_lm (33, 3) metres or None.
    """
    kp = image_lm[BLAZEPOSE_TO_21]
    xy = kp[:, :2] * np.array([width, height], np.float64)
    inside = (xy[:, 0] >= 0) & (xy[:, 0] < width) & (xy[:, 1] >= 0) & (xy[:, 1] < height)
    conf = np.where(inside, np.clip(kp[:, 3], 0.0, 1.0), 0.0)
    kp2d = np.column_stack([np.where(inside[:, None], xy, 0.0), conf])
    if world_lm is None:
        lm3d = np.zeros((21, 3))
    else:
        pelvis = 0.5 * (world_lm[_LEFT_HIP] + world_lm[_RIGHT_HIP])
        lm3d = world_lm[BLAZEPOSE_TO_21] - pelvis
    return PoseFrame(kp2d, lm3d, True, bool((~inside).any()))


class BlazePoseDetector:
    """Stateful (video-mode) BlazePose. Call with BGR frames in order; ``close()`` when done.

    Frames wider than ``max_width`` are downscaled before detection (BlazePose itself works on a
    256 px crop, so this only saves colour conversion and copying); keypoints come back in
    pixels of the original frame.
    """

    def __init__(
        self,
        min_detection_confidence: float = 0.5,
        min_tracking_confidence: float = 0.5,
        smooth_landmarks: bool = True,
        static_image_mode: bool = False,
        max_width: int = 1280,
    ):
        try:
            from mediapipe.python.solutions import pose as mp_pose
        except ImportError as exc:  # pragma: no cover - depends on the install
            raise ModelFileError(
                f"MediaPipe is not installed or broken ({exc}). Install mediapipe==0.10.21 "
                "(pip install --no-deps mediapipe==0.10.21) with protobuf 4.25."
            ) from exc
        self._pose = mp_pose.Pose(
            static_image_mode=static_image_mode,
            model_complexity=1,
            smooth_landmarks=smooth_landmarks,
            enable_segmentation=False,
            min_detection_confidence=min_detection_confidence,
            min_tracking_confidence=min_tracking_confidence,
        )
        self.max_width = max_width

    def __call__(self, frame_bgr: np.ndarray) -> PoseFrame:
        h, w = frame_bgr.shape[:2]
        img = frame_bgr
        if w > self.max_width:
            s = self.max_width / w
            img = cv2.resize(img, (self.max_width, max(1, round(h * s))), interpolation=cv2.INTER_AREA)
        rgb = cv2.cvtColor(img, cv2.COLOR_BGR2RGB)
        rgb.flags.writeable = False
        res = self._pose.process(rgb)
        if res.pose_landmarks is None:
            return empty_pose()
        image_lm = _landmark_array(res.pose_landmarks, ("x", "y", "z", "visibility"))
        world_lm = None
        if res.pose_world_landmarks is not None:
            world_lm = _landmark_array(res.pose_world_landmarks, ("x", "y", "z"))
        return map_blazepose(image_lm, world_lm, w, h)

    def close(self) -> None:
        self._pose.close()

    def __enter__(self) -> BlazePoseDetector:
        return self

    def __exit__(self, *exc) -> None:
        self.close()
