"""Frame changes between the paper's world W (Y down), Blender's world B (Z up), OpenCV and
Blender cameras, and focal length <-> Blender lens (DESIGN.md, "Frames").

``p_B = M p_W`` with ``M = [[1,0,0],[0,0,1],[0,-1,0]]``. An object whose local frame is its own
(the body's S, the camera's C) keeps it: its rotation in B is ``M @ R_W``. A Blender camera looks
down its local -Z with local Y up, so its world rotation is ``M @ R_cam @ diag(1,-1,-1)``.
"""

from __future__ import annotations

import numpy as np

W_TO_B = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, -1.0, 0.0]])
B_TO_W = W_TO_B.T
CV_TO_BLENDER_CAM = np.diag([1.0, -1.0, -1.0])
DEFAULT_SENSOR_WIDTH_MM = 36.0


def points_w_to_b(p: np.ndarray) -> np.ndarray:
    """(..., 3) points or directions in W -> B."""
    return np.asarray(p, dtype=np.float64) @ W_TO_B.T


def points_b_to_w(p: np.ndarray) -> np.ndarray:
    """(..., 3) points or directions in B -> W."""
    return np.asarray(p, dtype=np.float64) @ W_TO_B


def rotation_w_to_b(R: np.ndarray) -> np.ndarray:
    """(..., 3, 3) local-to-W rotation of an object -> local-to-B (the local frame is kept)."""
    return W_TO_B @ np.asarray(R, dtype=np.float64)


def rotation_b_to_w(R: np.ndarray) -> np.ndarray:
    """(..., 3, 3) local-to-B rotation -> local-to-W."""
    return B_TO_W @ np.asarray(R, dtype=np.float64)


def camera_w_to_blender(R_cam: np.ndarray, c: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """OpenCV camera pose in W -> Blender camera object rotation and location in B.

    R_cam (..., 3, 3) camera-to-world, c (..., 3) camera centre -> (R_obj (..., 3, 3), loc (..., 3)).
    """
    return W_TO_B @ np.asarray(R_cam, dtype=np.float64) @ CV_TO_BLENDER_CAM, points_w_to_b(c)


def camera_blender_to_w(R_obj: np.ndarray, loc: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Inverse of :func:`camera_w_to_blender`: Blender camera object pose -> (R_cam, c) in W."""
    return B_TO_W @ np.asarray(R_obj, dtype=np.float64) @ CV_TO_BLENDER_CAM, points_b_to_w(loc)


def world_matrix(R: np.ndarray, t: np.ndarray) -> np.ndarray:
    """(..., 3, 3) rotation and (..., 3) translation -> (..., 4, 4) homogeneous matrix."""
    R = np.asarray(R, dtype=np.float64)
    out = np.zeros(R.shape[:-2] + (4, 4))
    out[..., :3, :3] = R
    out[..., :3, 3] = t
    out[..., 3, 3] = 1.0
    return out


def focal_to_lens(focal_px: float, width_px: int, sensor_width_mm: float = DEFAULT_SENSOR_WIDTH_MM) -> float:
    """Focal length in pixels -> Blender lens in mm, with sensor fit 'HORIZONTAL'."""
    return float(focal_px) * sensor_width_mm / float(width_px)


def lens_to_focal(lens_mm: float, width_px: int, sensor_width_mm: float = DEFAULT_SENSOR_WIDTH_MM) -> float:
    """Blender lens in mm (sensor fit 'HORIZONTAL') -> focal length in pixels."""
    return float(lens_mm) * float(width_px) / sensor_width_mm


def fov_to_focal(fov_rad: float, size_px: float) -> float:
    """Field of view (radians) spanning ``size_px`` pixels -> focal length in pixels."""
    return 0.5 * float(size_px) / np.tan(0.5 * float(fov_rad))


def focal_to_fov(focal_px: float, size_px: float) -> float:
    """Focal length in pixels -> field of view (radians) spanning ``size_px`` pixels."""
    return 2.0 * float(np.arctan(0.5 * float(size_px) / float(focal_px)))


def intrinsics_matrix(focal_px: float, width_px: int, height_px: int) -> np.ndarray:
    """Pinhole K (3, 3) with square pixels and the principal point at the image centre."""
    return np.array([[focal_px, 0.0, width_px / 2.0], [0.0, focal_px, height_px / 2.0], [0.0, 0.0, 1.0]])


def project_points(x_w: np.ndarray, R_cam: np.ndarray, c: np.ndarray, K: np.ndarray) -> np.ndarray:
    """Pinhole projection of W points: x_w (..., N, 3), R_cam (..., 3, 3), c (..., 3), K (3, 3)
    -> (..., N, 3) with pixel x, y and camera-space depth z (``x_C = R_cam^T (x_W - c)``)."""
    x_c = np.einsum("...ji,...nj->...ni", R_cam, np.asarray(x_w) - np.asarray(c)[..., None, :])
    z = x_c[..., 2:3]
    uv = (x_c[..., :2] / np.where(np.abs(z) < 1e-9, 1e-9, z)) * K[[0, 1], [0, 1]] + K[:2, 2]
    return np.concatenate([uv, z], axis=-1)
