"""AMASS-style SMPL-X .npz motions (``poses`` (T,165) axis-angle, ``trans`` (T,3), ``mocap_framerate``).

These already are SMPL-X rotations, so nothing is solved: joint 0 (AMASS's root orientation in
its Z-up world B) becomes R_hw = B_TO_W @ R_B, joints 1..21 are kept. The pelvis is ``trans`` +
the rest pelvis joint; without the user's SMPL-X model the default skeleton's pelvis stands in
for J0(betas), and retargeting re-fits the floor under the feet, so only the pelvis height's
origin is affected (not the motion). SMPL-H files (``poses`` (T,156)) work the same way.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from watch_blender.core.default_body import default_rest_joints
from watch_blender.core.errors import InputFormatError
from watch_blender.core.frames import B_TO_W, W_TO_B
from watch_blender.core.geometry import axis_angle_to_matrix
from watch_blender.core.skeleton import JOINT_NAMES, NUM_BODY_JOINTS, PARENTS, forward_kinematics

from .source import SourceMotion


def load_amass_npz(path: str | Path, default_rest: np.ndarray | None = None) -> SourceMotion:
    """Load one AMASS-style .npz; positions are the default skeleton's joints in B (Z up).

    ``native_local_rot`` (T,22,3,3) holds the rotations with joint 0 already in W.
    """
    path = Path(path)
    try:
        with np.load(path, allow_pickle=False) as z:
            poses = np.asarray(z["poses"], dtype=np.float64)
            trans = np.asarray(z["trans"], dtype=np.float64)
            fps = (
                float(z["mocap_framerate"]) if "mocap_framerate" in z.files else float(z["mocap_frame_rate"])
            )
    except (OSError, ValueError, KeyError) as exc:
        raise InputFormatError(
            f"{path}: not an AMASS-style .npz with poses, trans and mocap_framerate ({exc})."
        ) from exc
    T = len(poses)
    if poses.ndim != 2 or poses.shape[1] < 3 * NUM_BODY_JOINTS or trans.shape != (T, 3) or T < 2:
        raise InputFormatError(
            f"{path}: poses {poses.shape} / trans {trans.shape}; expected (T,>=66) and (T,3)."
        )
    if not fps > 0:
        raise InputFormatError(f"{path}: mocap_framerate is {fps}.")
    if default_rest is None:
        default_rest = default_rest_joints()
    rest = np.asarray(default_rest, dtype=np.float64)[:NUM_BODY_JOINTS]
    local_b = axis_angle_to_matrix(poses[:, : 3 * NUM_BODY_JOINTS].reshape(T, NUM_BODY_JOINTS, 3))
    local_w = local_b.copy()
    local_w[:, 0] = B_TO_W @ local_b[:, 0]
    pelvis_b = trans + rest[0]
    _, pos_w = forward_kinematics(local_w, rest, pelvis_b @ B_TO_W.T)
    return SourceMotion(
        positions=pos_w @ W_TO_B.T,
        names=JOINT_NAMES[:NUM_BODY_JOINTS],
        parents=PARENTS[:NUM_BODY_JOINTS].copy(),
        fps=fps,
        up="z",
        native_local_rot=local_w,
        meta={"path": str(path), "format": "amass_npz", "unit": "m", "dropped_frames": 0},
    )


def find_amass_files(folder: str | Path) -> list[Path]:
    """Every ``*.npz`` under ``folder`` that has ``poses`` (shape files and others are skipped)."""
    out = []
    for p in sorted(Path(folder).rglob("*.npz")):
        try:
            with np.load(p, allow_pickle=False) as z:
                if "poses" in z.files and "trans" in z.files:
                    out.append(p)
        except (OSError, ValueError):
            continue
    return out
