"""The default body: a licence-free (CC0 MakeHuman) T-posed mesh and skeleton with the SMPL-X joints.

Used wherever no SMPL-X model file is given: training, rendering synthetic videos, the Blender
armature's rest pose. Frame S (Y up, Z forward, X to the body's left), metres, T-pose (arms along
+-X, palms down), soles on y = 0, pelvis at x = z = 0, 1.70 m from the soles to the top of the head.
Built by scripts/build_default_body.py; docs/DEFAULT_BODY.md says how.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .errors import ModelFileError
from .skeleton import NUM_BODY_JOINTS, NUM_JOINTS

ASSET_PATH = Path(__file__).resolve().parent / "assets" / "default_body.npz"


@dataclass(frozen=True)
class DefaultBody:
    """The default body at rest.

    vertices (V,3) float64, faces (F,3) int64 triangles, joint_index (V,4) int64 SMPL-X joints,
    joint_weight (V,4) float64 summing to 1 per vertex, rest_joints (55,3) float64,
    uvs (T,2) and face_uvs (F,3): texture coordinates per face corner.
    """

    vertices: np.ndarray
    faces: np.ndarray
    joint_index: np.ndarray
    joint_weight: np.ndarray
    rest_joints: np.ndarray
    uvs: np.ndarray
    face_uvs: np.ndarray
    keypoint_offset: np.ndarray
    height: float


@functools.lru_cache(maxsize=1)
def _load(path: str) -> DefaultBody:
    try:
        with np.load(path, allow_pickle=False) as z:
            a = {k: z[k] for k in z.files}
    except (OSError, ValueError) as exc:
        raise ModelFileError(
            f"The default body asset {path} is missing or unreadable ({exc}); "
            "regenerate it with scripts/build_default_body.py."
        ) from exc
    w = a["joint_weight"].astype(np.float64)
    body = DefaultBody(
        vertices=a["vertices"].astype(np.float64),
        faces=a["faces"].astype(np.int64),
        joint_index=a["joint_index"].astype(np.int64),
        joint_weight=w / w.sum(axis=1, keepdims=True),  # float16 storage: renormalise exactly
        rest_joints=a["rest_joints"].astype(np.float64),
        uvs=a["uvs"].astype(np.float64),
        face_uvs=a["face_uvs"].astype(np.int64),
        keypoint_offset=a["keypoint_offset"].astype(np.float64),
        height=float(a["height"]),
    )
    if body.rest_joints.shape != (NUM_JOINTS, 3):
        raise ModelFileError(f"{path}: rest_joints has shape {body.rest_joints.shape}, expected (55, 3).")
    for arr in (body.vertices, body.faces, body.joint_index, body.joint_weight, body.rest_joints):
        arr.flags.writeable = False
    return body


def load_default_body() -> DefaultBody:
    """The default body (cached; its arrays are read-only, copy before changing them)."""
    return _load(str(ASSET_PATH))


def default_rest_joints(scale: float = 1.0, body_only: bool = False) -> np.ndarray:
    """(55, 3) float64 rest joint positions of the default skeleton in S, metres, times ``scale``
    (a fresh array). body_only: the first NUM_BODY_JOINTS only, (22, 3): the joints the network
    animates (the training's and the harnesses' skeleton)."""
    rest = load_default_body().rest_joints
    return (rest[:NUM_BODY_JOINTS] if body_only else rest) * float(scale)


def default_height() -> float:
    """Height of the default body in metres, soles (y = 0) to the top of the head."""
    return load_default_body().height
