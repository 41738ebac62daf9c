"""The Result: one row per video frame, saved as a .npz (DESIGN.md "Result").

AMASS-compatible keys for the world body in AMASS's own convention (``poses`` axis-angle with
joint 0 in Blender's Z-up world B, ``trans`` in B with SMPL's meaning ``pelvis = trans + J0``, J0
the rest pelvis joint in S) and, alongside, the paper's W quantities the model produced. The W
quantities are the primary ones (the Blender scene and the evaluation read them); the AMASS keys
are derived from them by :func:`result_from_world` so that AMASS tools read the file as is.
"""

from __future__ import annotations

import os
import tempfile
from dataclasses import dataclass, fields

import numpy as np

from . import frames, geometry, skeleton
from .errors import ResultFormatError

FORMAT_VERSION = 3  # 2: 'floor' (how the floor under the body was found; W's origin is on it); 3: 'warnings'
NUM_CONTACTS = 6
NUM_KP = 21
CONTACT_NAMES = ("left_ankle", "left_foot", "right_ankle", "right_foot", "left_wrist", "right_wrist")

# key: (shape with "T" for the frame count, dtype kind accepted, dtype stored)
_SPEC: dict[str, tuple[tuple, str, type]] = {
    "poses": (("T", 3 * skeleton.NUM_JOINTS), "f", np.float64),
    "trans": (("T", 3), "f", np.float64),
    "betas": ((10,), "f", np.float64),
    "body_scale": ((), "f", np.float64),
    "gender": ((), "U", str),
    "mocap_framerate": ((), "f", np.float64),
    "R_hw": (("T", 3, 3), "f", np.float64),
    "pelvis_w": (("T", 3), "f", np.float64),
    "cam_R": (("T", 3, 3), "f", np.float64),
    "cam_t": (("T", 3), "f", np.float64),
    "focal_px": ((), "f", np.float64),
    "image_size": ((2,), "iu", np.int64),
    "R_hc": (("T", 3, 3), "f", np.float64),
    "transl_c": (("T", 3), "f", np.float64),
    "contact": (("T", NUM_CONTACTS), "f", np.float32),
    "kp2d": (("T", NUM_KP, 3), "f", np.float32),
    "valid": (("T",), "b", np.bool_),
    "frame_index": (("T",), "iu", np.int64),
    "version": ((), "iu", np.int64),
    "source": ((), "U", str),
    "floor": ((), "U", str),
    "warnings": ((), "U", str),
}
KEYS: tuple[str, ...] = tuple(_SPEC)
# keys added after version 1: the version that added each, and the value an older file means
_ADDED: dict[str, tuple[int, str]] = {"floor": (2, ""), "warnings": (3, "")}


@dataclass(eq=False)
class Result:
    """One import's motion; see the module docstring and DESIGN.md for each key's meaning.

    T frames; rotations are (T, 3, 3) ``thing-to-world`` matrices; W is the paper's Y-down world.
    """

    poses: np.ndarray  # (T, 165) axis-angle, joint 0 in B, joints 1-54 S-local
    trans: np.ndarray  # (T, 3) in B: pelvis = trans + J0
    betas: np.ndarray  # (10,)
    body_scale: float
    gender: str
    mocap_framerate: float
    R_hw: np.ndarray  # (T, 3, 3) body (S) to W
    pelvis_w: np.ndarray  # (T, 3)
    cam_R: np.ndarray  # (T, 3, 3) camera (OpenCV) to W
    cam_t: np.ndarray  # (T, 3) camera centre in W
    focal_px: float
    image_size: np.ndarray  # (2,) width, height in pixels
    R_hc: np.ndarray  # (T, 3, 3) body to camera
    transl_c: np.ndarray  # (T, 3) pelvis in camera coordinates
    contact: np.ndarray  # (T, 6) P(static), CONTACT_NAMES order
    kp2d: np.ndarray  # (T, 21, 3) pixels + conf
    valid: np.ndarray  # (T,) bool, person seen
    frame_index: np.ndarray  # (T,) video frame numbers (0-based)
    version: int
    source: str
    floor: str = ""  # how the floor was found (core.model.floor); "" = not grounded (W keeps the model's)
    warnings: str = ""  # the import's warnings (core.import_warnings), one a line; "" = none

    @property
    def num_frames(self) -> int:
        return int(self.poses.shape[0])

    @property
    def fps(self) -> float:
        return float(self.mocap_framerate)

    def local_rotations(self) -> np.ndarray:
        """(T, 55, 3, 3): joint 0 = R_hw (S -> W), joints 1-54 S-local (from ``poses``)."""
        rot = geometry.axis_angle_to_matrix(self.poses.reshape(-1, skeleton.NUM_JOINTS, 3))
        rot[:, 0] = self.R_hw
        return rot

    def confidence(self) -> np.ndarray:
        """(T,) per-frame confidence: mean keypoint confidence, 0 where the person was not seen."""
        conf = self.kp2d[..., 2].astype(np.float64).mean(axis=-1)
        return np.where(self.valid, conf, 0.0)

    def validate(self) -> Result:
        """Check every key's shape, dtype and values; raise ResultFormatError naming the first bad one."""
        check_arrays({f.name: getattr(self, f.name) for f in fields(self)})
        return self


def _fail(msg: str) -> None:
    raise ResultFormatError(
        f"{msg} Re-create the Result with WATCH (File > Import > Video Motion) or fix the file."
    )


def check_arrays(data: dict) -> dict[str, np.ndarray]:
    """Validate raw key -> value data against the format; return the values as arrays of the stored dtypes."""
    version = np.asarray(data.get("version", FORMAT_VERSION))
    if version.shape == () and version.dtype.kind in "iu":
        data = dict(data)
        for key, (added, default) in _ADDED.items():
            if key not in data and int(version) < added:
                data[key] = np.str_(default)
    missing = [k for k in KEYS if k not in data]
    if missing:
        _fail(f"The Result is missing key(s): {', '.join(missing)}.")
    if "version" in data:
        v = np.asarray(data["version"])
        if v.dtype.kind not in "iu" or v.shape != ():
            _fail(f"'version' must be an integer scalar, got dtype {v.dtype} shape {v.shape}.")
        if int(v) > FORMAT_VERSION:
            raise ResultFormatError(
                f"The Result has format version {int(v)}, newer than this add-on reads ({FORMAT_VERSION}). "
                "Update the WATCH add-on."
            )
        if int(v) < 1:
            _fail(f"The Result's format version {int(v)} is not valid (expected 1..{FORMAT_VERSION}).")
    T = np.asarray(data["poses"]).shape[0] if np.asarray(data["poses"]).ndim == 2 else None
    if T is None or T < 1:
        _fail(f"'poses' must be (T, 165) with T >= 1 frames, got shape {np.asarray(data['poses']).shape}.")
    out: dict[str, np.ndarray] = {}
    for key, (shape, kinds, dtype) in _SPEC.items():
        a = np.asarray(data[key])
        want = tuple(T if s == "T" else s for s in shape)
        if a.dtype.kind not in kinds:
            _fail(
                f"'{key}' has dtype {a.dtype}; expected {'a string' if kinds == 'U' else np.dtype(dtype).name}."
            )
        if a.shape != want:
            _fail(f"'{key}' has shape {a.shape}; expected {want} (T = {T} frames, from 'poses').")
        if kinds == "f" and not np.all(np.isfinite(a)):
            _fail(f"'{key}' contains NaN or infinite values.")
        out[key] = a.astype(dtype, copy=False) if kinds != "U" else a
    for key in ("R_hw", "cam_R", "R_hc"):
        err = np.abs(out[key] @ np.swapaxes(out[key], -1, -2) - np.eye(3)).max()
        if err > 1e-4 or np.any(np.linalg.det(out[key]) < 0):
            _fail(f"'{key}' holds matrices that are not rotations (orthonormality error {err:.2g}).")
    root_b = geometry.axis_angle_to_matrix(out["poses"][:, :3])
    gap = geometry.rotation_angle(np.swapaxes(root_b, -1, -2) @ frames.rotation_w_to_b(out["R_hw"])).max()
    if gap > 1e-3:
        _fail(f"'poses' joint 0 and 'R_hw' disagree by up to {gap:.3g} rad (joint 0 must be W_TO_B @ R_hw).")
    if float(out["focal_px"]) <= 0 or float(out["mocap_framerate"]) <= 0 or np.any(out["image_size"] <= 0):
        _fail("'focal_px', 'mocap_framerate' and 'image_size' must be positive.")
    if float(out["body_scale"]) <= 0:
        _fail(f"'body_scale' must be positive, got {float(out['body_scale'])}.")
    if np.any(np.diff(out["frame_index"]) <= 0):
        _fail("'frame_index' must be strictly increasing video frame numbers.")
    _check_ranges(out)
    return out


# --- plausible value ranges (finite values that Blender would clamp or that no video produces) ---
FOV_DEG_RANGE = (5.0, 170.0)  # horizontal field of view that focal_px may imply
FPS_RANGE = (1.0, 1000.0)
IMAGE_SIDE_RANGE = (16, 16384)
MAX_POSITION_M = 10_000.0  # trans, pelvis_w, cam_t, transl_c: within 10 km of the origin
MAX_FRAME_INDEX = 2**31 - 1
BODY_SCALE_RANGE = (0.2, 5.0)
MAX_ROTATION_RAD = 100.0  # axis-angle lengths in 'poses'
MAX_BETA = 100.0
MAX_TEXT = 4096
MAX_WARNINGS_TEXT = 16000  # the .npz member limit is 16 k characters (core.npz_limits)


def focal_range_px(width: float) -> tuple[float, float]:
    """(lo, hi) focal lengths in pixels whose horizontal field of view lies in FOV_DEG_RANGE."""
    lo_deg, hi_deg = FOV_DEG_RANGE
    return (width / 2 / np.tan(np.radians(hi_deg) / 2), width / 2 / np.tan(np.radians(lo_deg) / 2))


def _check_ranges(out: dict[str, np.ndarray]) -> None:
    """Every key's values within what a video import can produce (names the key and the range)."""
    w, h = (int(x) for x in out["image_size"])
    lo, hi = IMAGE_SIDE_RANGE
    if not (lo <= w <= hi and lo <= h <= hi):
        _fail(f"'image_size' is {w} x {h} pixels; each side must be {lo}..{hi}.")
    f_lo, f_hi = focal_range_px(w)
    f = float(out["focal_px"])
    if not (f_lo <= f <= f_hi):
        _fail(
            f"'focal_px' {f:.6g} gives a field of view outside {FOV_DEG_RANGE[0]:g}..{FOV_DEG_RANGE[1]:g} "
            f"degrees for a {w} px wide image (allowed: {f_lo:.4g}..{f_hi:.4g} px)."
        )
    fps = float(out["mocap_framerate"])
    if not (FPS_RANGE[0] <= fps <= FPS_RANGE[1]):
        _fail(f"'mocap_framerate' is {fps:.6g}; it must be {FPS_RANGE[0]:g}..{FPS_RANGE[1]:g} fps.")
    for key in ("trans", "pelvis_w", "cam_t", "transl_c"):
        m = float(np.abs(out[key]).max())
        if m > MAX_POSITION_M:
            _fail(
                f"'{key}' has positions {m:.3g} m from the origin; at most {MAX_POSITION_M:g} m is plausible."
            )
    fi = out["frame_index"]
    if fi.min() < 0 or fi.max() > MAX_FRAME_INDEX:
        _fail(
            f"'frame_index' must be video frame numbers in 0..{MAX_FRAME_INDEX}, got {fi.min()}..{fi.max()}."
        )
    s = float(out["body_scale"])
    if not (BODY_SCALE_RANGE[0] <= s <= BODY_SCALE_RANGE[1]):
        _fail(f"'body_scale' is {s:.6g}; it must be {BODY_SCALE_RANGE[0]:g}..{BODY_SCALE_RANGE[1]:g}.")
    if float(np.abs(out["poses"]).max()) > MAX_ROTATION_RAD:
        _fail(f"'poses' holds axis-angle values above {MAX_ROTATION_RAD:g} rad.")
    if float(np.abs(out["betas"]).max()) > MAX_BETA:
        _fail(f"'betas' holds values above {MAX_BETA:g}.")
    for key in ("contact",):
        if out[key].min() < 0 or out[key].max() > 1:
            _fail(f"'{key}' holds probabilities outside 0..1.")
    conf = out["kp2d"][..., 2]
    if conf.min() < 0 or conf.max() > 1:
        _fail("'kp2d' confidences must be in 0..1.")
    side = 10.0 * max(w, h)
    if float(np.abs(out["kp2d"][..., :2]).max()) > side:
        _fail(f"'kp2d' holds keypoints more than {side:g} px (10 image sides) from the picture.")
    for key, most in (
        ("gender", MAX_TEXT),
        ("source", MAX_TEXT),
        ("floor", MAX_TEXT),
        ("warnings", MAX_WARNINGS_TEXT),
    ):
        if len(str(out[key])) > most:
            _fail(f"'{key}' is longer than {most} characters.")


def _as_result(arrays: dict[str, np.ndarray]) -> Result:
    scalars = {"body_scale": float, "mocap_framerate": float, "focal_px": float, "version": int}
    kw = {}
    for key in KEYS:
        a = arrays[key]
        if key in scalars:
            kw[key] = scalars[key](a)
        elif key in ("gender", "source", "floor", "warnings"):
            kw[key] = str(a)
        else:
            kw[key] = a
    return Result(**kw)


def save_result(path: str | os.PathLike, result: Result) -> str:
    """Write ``result`` to ``path`` (.npz, compressed) atomically: a temp file beside it, then a rename.

    The Result is validated first, so a file on disk is always loadable. The file gets the mode a
    plain ``open(path, "w")`` would give it (0666 less the user's umask), not the temp file's 0600.
    Returns the path.
    """
    arrays = check_arrays({f.name: getattr(result, f.name) for f in fields(result)})
    path = os.fspath(path)
    folder = os.path.dirname(os.path.abspath(path))
    os.makedirs(folder, exist_ok=True)
    try:  # the umask without changing it (Linux); elsewhere set and put back at once
        with open("/proc/self/status") as status:
            umask = int(next(line.split()[1] for line in status if line.startswith("Umask:")), 8)
    except (OSError, StopIteration, ValueError, IndexError):
        umask = os.umask(0o022)
        os.umask(umask)
    fd, tmp = tempfile.mkstemp(prefix=".watch-result-", suffix=".npz.tmp", dir=folder)
    try:
        with os.fdopen(fd, "wb") as f:
            np.savez_compressed(f, **{k: np.asarray(v) for k, v in arrays.items()})
            f.flush()
            os.fsync(f.fileno())
        os.chmod(tmp, 0o666 & ~umask)
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.remove(tmp)
        raise
    return path


def check_result_members(path: str) -> None:
    """Refuse a Result .npz whose members declare more than the format allows (core.npz_limits):
    a key with the wrong rank or sides, more than npz_limits.MAX_FRAMES frames, frame counts that
    differ between keys, or an unknown member above 1 MiB. Reads only the zip's headers."""
    from . import npz_limits

    npz_limits.check_npz(path, npz_limits.result_specs(_SPEC), ResultFormatError, what="Result")


def load_result(path: str | os.PathLike) -> Result:
    """Read and validate a Result .npz; a wrong key, shape, dtype or version raises ResultFormatError."""
    path = os.fspath(path)
    if not os.path.isfile(path):
        raise ResultFormatError(f"Result file not found: '{path}'. Check the path.")
    check_result_members(path)  # every member's declared size and shape, before any is decompressed
    try:
        with np.load(path, allow_pickle=False) as z:
            data = {k: z[k] for k in z.files if k in _SPEC}
    except ValueError as e:  # pickled objects, or not an .npz at all
        raise ResultFormatError(f"'{path}' is not a readable Result .npz ({e}).") from e
    except (OSError, EOFError) as e:
        raise ResultFormatError(f"'{path}' is not a Result .npz file (or it is damaged): {e}.") from e
    try:
        return _as_result(check_arrays(data))
    except ResultFormatError as e:
        raise ResultFormatError(f"'{os.path.basename(path)}': {e}") from None


def _check_local(local_rot: np.ndarray) -> np.ndarray:
    local_rot = np.asarray(local_rot, dtype=np.float64)
    if (
        local_rot.ndim != 4
        or local_rot.shape[1] not in (skeleton.NUM_BODY_JOINTS, skeleton.NUM_JOINTS)
        or (local_rot.shape[2:] != (3, 3))
    ):
        raise ValueError(f"local_rot must be (T, 22 or 55, 3, 3), got {local_rot.shape}")
    return local_rot


def join_warnings(warnings: str | list[str]) -> str:
    """Warnings as the Result stores them: one a line, no repeats or empty ones, within
    MAX_WARNINGS_TEXT characters (whole warnings left off past it, with a note saying how many)."""
    lines = warnings.splitlines() if isinstance(warnings, str) else [str(w) for w in warnings]
    out: list[str] = []
    for line in (" ".join(w.split()) for w in lines):
        if line and line not in out:
            out.append(line)
    text, n = "\n".join(out), len(out)
    while len(text) > MAX_WARNINGS_TEXT and out:
        out.pop()
        text = "\n".join(out + [f"({n - len(out)} more warnings left off)"])
    return text


def split_warnings(text: str) -> list[str]:
    """The stored warnings string as a list (one per line)."""
    return [w for w in str(text).splitlines() if w.strip()]


def result_from_world(
    local_rot: np.ndarray,
    pelvis_w: np.ndarray,
    cam_R: np.ndarray,
    cam_t: np.ndarray,
    focal_px: float,
    image_size: tuple[int, int],
    rest_joints: np.ndarray,
    contact: np.ndarray,
    kp2d: np.ndarray,
    valid: np.ndarray,
    frame_index: np.ndarray,
    fps: float,
    source: str,
    R_hc: np.ndarray | None = None,
    transl_c: np.ndarray | None = None,
    body_scale: float = 1.0,
    betas: np.ndarray | None = None,
    floor: str = "",
    warnings: str | list[str] = "",
) -> Result:
    """The one constructor: a Result from the W quantities the model produces.

    local_rot (T, 22 or 55, 3, 3): joint 0 = R_hw (S -> W), others S-local (missing joints: rest).
    pelvis_w (T, 3), cam_R (T, 3, 3) camera-to-W, cam_t (T, 3) in W. rest_joints (55, 3) in S: the
    skeleton the motion was made for (J0 = rest_joints[0] gives ``trans``). contact (T, 6),
    kp2d (T, 21, 3), valid (T,), frame_index (T,). R_hc and transl_c default to the values implied
    by the world poses: ``R_hc = cam_R^T R_hw``, ``transl_c = cam_R^T (pelvis_w - cam_t)``.
    warnings: the import's warnings, one a line (a list is joined; see :func:`join_warnings`).
    """
    local = _check_local(local_rot)
    T, J = local.shape[:2]
    R_hw = local[:, 0]
    pelvis_w = np.asarray(pelvis_w, dtype=np.float64).reshape(T, 3)
    cam_R = np.asarray(cam_R, dtype=np.float64).reshape(T, 3, 3)
    cam_t = np.asarray(cam_t, dtype=np.float64).reshape(T, 3)
    rest_joints = np.asarray(rest_joints, dtype=np.float64)
    # joints not given keep rest (zero axis-angle); converting only the given ones keeps a long
    # Result's peak memory at a few kB per frame
    aa = np.zeros((T, skeleton.NUM_JOINTS, 3))
    aa[:, 1:J] = geometry.matrix_to_axis_angle(local[:, 1:J])
    aa[:, 0] = geometry.matrix_to_axis_angle(frames.rotation_w_to_b(R_hw))
    if R_hc is None:
        R_hc = np.swapaxes(cam_R, -1, -2) @ R_hw
    if transl_c is None:
        transl_c = np.einsum("tji,tj->ti", cam_R, pelvis_w - cam_t)
    result = Result(
        poses=aa.reshape(T, -1),
        trans=frames.points_w_to_b(pelvis_w) - rest_joints[0],
        betas=np.zeros(10) if betas is None else np.asarray(betas, dtype=np.float64),
        body_scale=float(body_scale),
        gender="neutral",
        mocap_framerate=float(fps),
        R_hw=R_hw,
        pelvis_w=pelvis_w,
        cam_R=cam_R,
        cam_t=cam_t,
        focal_px=float(focal_px),
        image_size=np.asarray(image_size, dtype=np.int64).reshape(2),
        R_hc=np.asarray(R_hc, dtype=np.float64),
        transl_c=np.asarray(transl_c, dtype=np.float64),
        contact=np.asarray(contact, dtype=np.float32),
        kp2d=np.asarray(kp2d, dtype=np.float32),
        valid=np.asarray(valid, dtype=bool),
        frame_index=np.asarray(frame_index, dtype=np.int64),
        version=FORMAT_VERSION,
        source=str(source),
        floor=str(floor),
        warnings=join_warnings(warnings),
    )
    return result.validate()


def result_joints_world(result: Result, rest_joints: np.ndarray) -> np.ndarray:
    """(T, 55, 3) joint positions in W by forward kinematics of the Result on ``rest_joints`` (55, 3) in S."""
    _, pos = skeleton.forward_kinematics(result.local_rotations(), rest_joints, result.pelvis_w)
    return pos


CAMERA_STILL_DEG = 0.5  # below this rotation span and CAMERA_STILL_M of travel a camera counts as static
CAMERA_STILL_M = 0.01


def camera_motion_kind(cam_R: np.ndarray, cam_t: np.ndarray) -> tuple[str, float, float]:
    """How a camera track moved: ('static' | 'rotating' | 'moving', rotation span deg, travel m).

    cam_R (T,3,3) camera-to-W, cam_t (T,3). The span is the largest angle from the first frame's
    orientation; travel is the path length. 'rotating' turns in place (a pan/tilt on a tripod).
    """
    cam_R = np.asarray(cam_R, np.float64)
    cam_t = np.asarray(cam_t, np.float64)
    span = float(np.rad2deg(geometry.rotation_angle(np.swapaxes(cam_R[:1], -1, -2) @ cam_R).max()))
    travel = float(np.linalg.norm(np.diff(cam_t, axis=0), axis=-1).sum()) if len(cam_t) > 1 else 0.0
    if travel >= CAMERA_STILL_M:
        kind = "moving"
    elif span >= CAMERA_STILL_DEG:
        kind = "rotating"
    else:
        kind = "static"
    return kind, span, travel


def result_summary(result: Result) -> dict:
    """What a user wants to know of an import: frames, fps, seconds of video, the share of frames
    in which the person was found, how the camera moved (see :func:`camera_motion_kind`) and its
    lens (focal length in pixels and the horizontal field of view it makes)."""
    kind, span, travel = camera_motion_kind(result.cam_R, result.cam_t)
    T = result.num_frames
    return {
        "frames": T,
        "fps": result.fps,
        "video_seconds": T / result.fps,
        "person_ratio": float(np.mean(result.valid)) if T else 0.0,
        "camera_motion": kind,
        "camera_rotation_deg": span,
        "camera_travel_m": travel,
        "focal_px": float(result.focal_px),
        "fov_deg": float(np.degrees(frames.focal_to_fov(result.focal_px, result.image_size[0]))),
    }
