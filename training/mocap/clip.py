"""The training clip: SMPL-X body motion in the world frame W at 30 fps."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from watch_blender.core.skeleton import forward_kinematics


@dataclass
class Clip:
    """One motion clip.

    local_rot (T, 22, 3, 3): joint 0 is R_hw (body S -> W), joints 1..21 rotate relative to their
    parent (S-local, SMPL-X convention). pelvis_w (T, 3): the pelvis joint in W (Y down, Z forward,
    X right; floor at y = 0, so the body is at negative y). rest_joints (22, 3): the default skeleton
    times ``body_scale``, in S. fps: 30. meta: name, subject, trial, description, kind, split,
    fps_source, source file, style, retarget errors ...
    """

    local_rot: np.ndarray
    pelvis_w: np.ndarray
    rest_joints: np.ndarray
    body_scale: float
    fps: float = 30.0
    meta: dict[str, Any] = field(default_factory=dict)

    @property
    def num_frames(self) -> int:
        return int(self.pelvis_w.shape[0])

    @property
    def seconds(self) -> float:
        return self.num_frames / self.fps

    def joints_w(self) -> np.ndarray:
        """(T, 22, 3) joint positions in W by forward kinematics."""
        return forward_kinematics(self.local_rot, self.rest_joints, self.pelvis_w)[1]
