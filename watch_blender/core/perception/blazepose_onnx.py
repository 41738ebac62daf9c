"""MediaPipe BlazePose (full) on onnxruntime: the keypoint stage without the mediapipe package.

Blender 5.1+ runs a Python that mediapipe 0.10.21 has no wheels for; this module needs only
numpy, OpenCV and onnxruntime. It runs the same two models (pose_detection and
pose_landmark_full, converted by scripts/convert_blazepose.py into core/assets/blazepose/) and
re-implements the graph that ``mp.solutions.pose.Pose(model_complexity=1)`` runs around them, with
the constants of that graph (read from the mediapipe 0.10.21 wheel):

1. detector on the frame letterboxed to 224x224 (range -1..1, black bars), 2254 SSD anchors,
   scores sigmoid(clip(raw, +-100)) >= min_detection_confidence, weighted NMS (IoU 0.3); the
   best detection's keypoint 0 (hip centre) and 1 (a point on the body's enclosing circle) give
   a square ROI: centre at the hips, side 2 x 1.25 x their distance, rotated so the
   hips-to-circle vector points up. "Best" is mediapipe's most confident; with ``person`` set
   (the import's person option, core.perception.person_track.choose_person), the first detection
   takes the largest body (that distance), the one nearest the picture's centre or the k-th from
   the left (by hip centre), and a detection after the person was lost takes the one whose hips
   are nearest where the tracked person's were last;
2. landmark model on that ROI warped to 256x256 (range 0..1, edge pixels replicated); pose flag
   > min_tracking_confidence, else no person; 39 landmarks (x, y, z, visibility and presence
   logits), x/y refined from the 64x64 heatmaps (9x9 window, sigmoid weights), projected back
   through the ROI; 39 world landmarks (metres, hip-centred) rotated by the ROI's rotation;
3. video mode: the next frame's ROI comes from the two auxiliary landmarks (33, 34) the same way,
   so the detector runs only when tracking is lost (where it runs, ``people_seen`` says how many
   people it found and where the chosen one stands, for the front end's warning); optional one-euro smoothing as mediapipe's
   (landmarks in pixels: min_cutoff 0.05, beta 80, scaled by the body's size; world landmarks:
   0.1, 40; visibility low-pass 0.1; the auxiliary landmarks always: 0.01, 10) at mediapipe's
   simulated 30 fps timestamps.

Per frame: :class:`BlazePoseResult` with ``landmarks (33, 5)``: x and y in pixels of the frame,
z in pixels (mediapipe's z times the frame width: depth relative to the hips, at the scale of x),
visibility and presence in 0..1; ``world (33, 3)``: metres, x right, y down, z away from the
camera, origin between the hips. None when no person was found. :class:`BlazePoseOnnxDetector`
wraps it with the interface of keypoints_mediapipe.BlazePoseDetector (BGR in, PoseFrame out).
docs/BLAZEPOSE_ONNX.md says how it was checked against mediapipe.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from ..errors import InputFormatError, ModelFileError
from .person_track import choose_person, parse_person, share_left_of

MODEL_DIR = Path(__file__).resolve().parent.parent / "assets" / "blazepose"
MODEL_DIR_ENV = "WATCH_BLAZEPOSE_ONNX_DIR"
DETECTOR_FILE = "pose_detection.onnx"
LANDMARK_FILE = "pose_landmark_full.onnx"

NUM_LANDMARKS = 33
_NUM_ALL = 39  # 33 pose + 2 auxiliary (ROI) + 4 unused
_DET_SIZE = 224
_TILE_EVERY = 3  # frames: how often the tiled detection retries while nobody is found
_LM_SIZE = 256
_ROI_SCALE = 1.25
_NMS_IOU = 0.3
_HEATMAP_KERNEL = 9  # the graph says kernel_size 7; mediapipe 0.10.21 measurably sums a 9x9 window
_HEATMAP_MIN_CONF = 0.5
_FRAME_STEP_US = 33333  # mp.solutions' simulated timestamps: 30 fps whatever the video's rate


# --------------------------------------------------------------------------------------------------
# Regions of interest


@dataclass(frozen=True)
class NormRect:
    """A rotated rectangle in normalised image coordinates (mediapipe's NormalizedRect).

    x_center, y_center, width, height as fractions of the image width/height; rotation in
    radians, clockwise on screen (image y points down).
    """

    x_center: float
    y_center: float
    width: float
    height: float
    rotation: float = 0.0


def _normalize_radians(a: float) -> float:
    return a - 2.0 * math.pi * math.floor((a + math.pi) / (2.0 * math.pi))


def alignment_rect(center: np.ndarray, scale_point: np.ndarray, width: int, height: int) -> NormRect:
    """The square ROI from two normalised points (hip centre, point on the body circle).

    Side 2 x their distance in pixels, rotation that turns the centre->scale_point vector
    upright (mediapipe's AlignmentPointsRectsCalculator, target angle 90 degrees).
    """
    x0, y0 = center[0] * width, center[1] * height
    x1, y1 = scale_point[0] * width, scale_point[1] * height
    box = 2.0 * math.hypot(x1 - x0, y1 - y0)
    rotation = _normalize_radians(math.pi / 2 - math.atan2(-(y1 - y0), x1 - x0))
    return NormRect(x0 / width, y0 / height, box / width, box / height, rotation)


def expand_rect(rect: NormRect, width: int, height: int, scale: float = _ROI_SCALE) -> NormRect:
    """Square the rect on its long side (in pixels) and scale it (RectTransformationCalculator)."""
    long_side = max(rect.width * width, rect.height * height)
    return NormRect(
        rect.x_center, rect.y_center, long_side / width * scale, long_side / height * scale, rect.rotation
    )


def _pad_roi(roi: tuple[float, float, float, float, float], out_w: int, out_h: int):
    """Grow a pixel ROI to the output's aspect ratio; returns (roi, (left, top, right, bottom))."""
    cx, cy, w, h, rot = roi
    tensor_aspect = out_h / out_w
    roi_aspect = h / w
    if tensor_aspect > roi_aspect:
        pad_v = (1.0 - roi_aspect / tensor_aspect) / 2.0
        return (cx, cy, w, w * tensor_aspect, rot), (0.0, pad_v, 0.0, pad_v)
    pad_h = (1.0 - tensor_aspect / roi_aspect) / 2.0
    return (cx, cy, h / tensor_aspect, h, rot), (pad_h, 0.0, pad_h, 0.0)


def crop_roi(
    image: np.ndarray, rect: NormRect | None, out_size: int, value_range: tuple[float, float], border: int
) -> tuple[np.ndarray, tuple[float, float, float, float]]:
    """Warp a rotated ROI of a uint8 (H, W, 3) image to (1, out, out, 3) float32 (ImageToTensor).

    rect None means the whole image. The ROI keeps its aspect ratio (padding returned as
    fractions left, top, right, bottom of the output). The ROI's corners map to the output's
    pixel corners and interpolation runs on uint8 before scaling to value_range, as mediapipe's
    OpenCV converter does.
    """
    h_img, w_img = image.shape[:2]
    if rect is None:
        roi = (0.5 * w_img, 0.5 * h_img, float(w_img), float(h_img), 0.0)
    else:
        roi = (
            rect.x_center * w_img,
            rect.y_center * h_img,
            rect.width * w_img,
            rect.height * h_img,
            rect.rotation,
        )
    (cx, cy, w, h, rot), padding = _pad_roi(roi, out_size, out_size)
    src = cv2.boxPoints(((cx, cy), (w, h), math.degrees(rot))).astype(np.float32)
    dst = np.array([[0, out_size], [0, 0], [out_size, 0], [out_size, out_size]], np.float32)
    m = cv2.getPerspectiveTransform(src, dst)
    warped = cv2.warpPerspective(
        np.ascontiguousarray(image), m, (out_size, out_size), flags=cv2.INTER_LINEAR, borderMode=border
    )
    lo, hi = value_range
    tensor = warped.astype(np.float32) * np.float32((hi - lo) / 255.0) + np.float32(lo)
    return tensor[None], padding


# --------------------------------------------------------------------------------------------------
# Detector decoding


def detection_tiles(width: int, height: int) -> list[NormRect]:
    """Square tiles (image-normalised) for the detector's second look: side = the short side, then
    half of it, each level spread evenly (overlapping where the sides do not divide); unrotated."""
    short = float(min(width, height))
    tiles = []
    for side in (short, short / 2.0):
        nx = int(math.ceil(width / side - 1e-6))
        ny = int(math.ceil(height / side - 1e-6))
        xs = np.linspace(side / 2, width - side / 2, max(nx, 1))
        ys = np.linspace(side / 2, height - side / 2, max(ny, 1))
        tiles += [NormRect(x / width, y / height, side / width, side / height) for y in ys for x in xs]
    return tiles


def ssd_anchors() -> np.ndarray:
    """(2254, 2) anchor centres (x, y), normalised, of the 224x224 detector.

    mediapipe's SsdAnchorsCalculator with strides 8, 16, 32, 32, 32, two anchors per layer and
    fixed anchor size: layers of equal stride share a grid, so 28x28x2 + 14x14x2 + 7x7x6.
    """
    out = []
    for stride, per_cell in ((8, 2), (16, 2), (32, 6)):
        n = -(-_DET_SIZE // stride)
        ys, xs = np.meshgrid((np.arange(n) + 0.5) / n, (np.arange(n) + 0.5) / n, indexing="ij")
        cells = np.stack([xs.ravel(), ys.ravel()], axis=1)
        out.append(np.repeat(cells, per_cell, axis=0))
    return np.concatenate(out)


_ANCHORS = ssd_anchors()


@dataclass(frozen=True)
class Detection:
    """One person detection, normalised to the image: box (xmin, ymin, xmax, ymax), 4 keypoints."""

    box: np.ndarray  # (4,)
    keypoints: np.ndarray  # (4, 2): hip centre, full-body circle point, shoulder centre, upper-body point
    score: float


def _iou(box: np.ndarray, boxes: np.ndarray) -> np.ndarray:
    ix = np.clip(np.minimum(box[2], boxes[:, 2]) - np.maximum(box[0], boxes[:, 0]), 0, None)
    iy = np.clip(np.minimum(box[3], boxes[:, 3]) - np.maximum(box[1], boxes[:, 1]), 0, None)
    inter = ix * iy
    area = (box[2] - box[0]) * (box[3] - box[1])
    areas = (boxes[:, 2] - boxes[:, 0]) * (boxes[:, 3] - boxes[:, 1])
    union = area + areas - inter
    return np.where(union > 0, inter / np.where(union > 0, union, 1), 0.0)


def decode_people(raw_boxes: np.ndarray, raw_scores: np.ndarray, min_score: float) -> list[Detection]:
    """Every person of the detector's output, most confident first, in the letterbox's frame.

    raw_boxes (2254, 12): x, y, w, h, then 4 keypoints (x, y), in input pixels relative to the
    anchor; raw_scores (2254,) logits. Weighted NMS as mediapipe: the top remaining detection's box
    and keypoints become the score-weighted mean over every remaining detection overlapping it by
    IoU > 0.3, those are removed, and so on; each person keeps its top detection's score.
    """
    found = _candidates(raw_boxes, raw_scores, min_score)
    if found is None:
        return []
    boxes, kps, s = found
    left = np.argsort(-s, kind="stable")
    people = []
    while len(left):
        top = left[0]
        members = _iou(boxes[top], boxes[left]) > _NMS_IOU
        members[0] = True
        idx = np.sort(left[members])  # summed in the candidates' order, as before: the same bits
        w = s[idx]
        box = (boxes[idx] * w[:, None]).sum(0) / w.sum()
        kp = (kps[idx] * w[:, None, None]).sum(0) / w.sum()
        people.append(Detection(box, kp, float(s[top])))
        left = left[~members]
    return people


def decode_best_detection(
    raw_boxes: np.ndarray, raw_scores: np.ndarray, min_score: float
) -> Detection | None:
    """The most confident person of :func:`decode_people` (the one mediapipe's pose graph keeps), or None."""
    people = decode_people(raw_boxes, raw_scores, min_score)
    return people[0] if people else None


def _candidates(raw_boxes: np.ndarray, raw_scores: np.ndarray, min_score: float):
    """(boxes (N, 4), keypoints (N, 4, 2), scores (N,)) of the anchors scoring >= min_score, or None."""
    scores = 1.0 / (1.0 + np.exp(-np.clip(raw_scores.astype(np.float64), -100.0, 100.0)))
    keep = np.nonzero(scores >= min_score)[0]
    if len(keep) == 0:
        return None
    raw = raw_boxes[keep].astype(np.float64) / _DET_SIZE
    anchor = _ANCHORS[keep]
    centre = raw[:, :2] + anchor
    half = raw[:, 2:4] / 2.0
    boxes = np.concatenate([centre - half, centre + half], axis=1)
    kps = raw[:, 4:12].reshape(-1, 4, 2) + anchor[:, None, :]
    valid = (half[:, 0] >= 0) & (half[:, 1] >= 0)
    if not valid.any():
        return None
    return boxes[valid], kps[valid], scores[keep][valid]


def count_people(raw_boxes: np.ndarray, raw_scores: np.ndarray, min_score: float) -> tuple[int, float]:
    """How many people the detector's output holds, and where the most confident one stands.

    The people of :func:`decode_people` (0 when none), and the share of the others whose hip
    centre is left of the most confident one's (0: it is the leftmost, 1: the rightmost; 0.5 when
    it is alone).
    """
    people = decode_people(raw_boxes, raw_scores, min_score)
    if not people:
        return 0, 0.5
    return len(people), share_left_of([d.keypoints[0, 0] for d in people], 0)


def merge_people(people: list[Detection]) -> list[Detection]:
    """Detections of overlapping looks (tiles) in one image frame -> one per person, most confident
    first: a detection whose box overlaps a more confident one's by IoU > 0.3 is the same person."""
    people = sorted(people, key=lambda d: -d.score)
    kept: list[Detection] = []
    for d in people:
        if not kept or not (_iou(d.box, np.stack([k.box for k in kept])) > _NMS_IOU).any():
            kept.append(d)
    return kept


def body_centres_sizes(people: list[Detection], width: int, height: int) -> tuple[np.ndarray, np.ndarray]:
    """Hip centres (N, 2) and body sizes (N,) in pixels of image-normalised detections: the size is the
    hips-to-circle distance, half the side of the square the landmark model reads before its margin."""
    kp = np.array([d.keypoints[:2] for d in people], np.float64).reshape(-1, 2, 2) * [width, height]
    return kp[:, 0], np.hypot(*(kp[:, 1] - kp[:, 0]).T)


def pick_detection(
    people: list[Detection],
    width: int,
    height: int,
    person: str | int | None,
    last_centre: np.ndarray | None = None,
) -> int:
    """Which of the image-normalised detections (N >= 1, most confident first) to follow.

    person None: the most confident (mediapipe's graph). Else, with last_centre (the tracked
    person's hip centre in pixels, after they were lost) the one whose hips are nearest it, so the
    same person is taken up again; without it (the first detection) choose_person's rule on hip
    centres and body sizes (PersonIndexError when an index is beyond the people found).
    """
    if person is None:
        return 0
    centres, sizes = body_centres_sizes(people, width, height)
    if last_centre is not None:
        return int(np.argmin(np.hypot(*(centres - np.asarray(last_centre, np.float64)).T)))
    return choose_person(centres, sizes, (width, height), person)


def remove_letterbox(det: Detection, padding: tuple[float, float, float, float]) -> Detection:
    """Detection from letterbox coordinates back to the image's normalised coordinates."""
    left, top, right, bottom = padding
    sx, sy = 1.0 - left - right, 1.0 - top - bottom
    box = (det.box - np.array([left, top, left, top])) / np.array([sx, sy, sx, sy])
    kp = (det.keypoints - np.array([left, top])) / np.array([sx, sy])
    return Detection(box, kp, det.score)


# --------------------------------------------------------------------------------------------------
# Landmark decoding


def _sigmoid(x: np.ndarray) -> np.ndarray:
    return 1.0 / (1.0 + np.exp(-x))


def decode_landmarks(raw: np.ndarray, heatmap: np.ndarray) -> np.ndarray:
    """(39, 5) landmarks normalised to the 256x256 crop: x, y, z, visibility, presence.

    raw (195,): model output (pixels of the crop and logits); heatmap (64, 64, 39) logits.
    x and y are refined to the sigmoid-weighted mean of a 9x9 heatmap window around them when
    the window's peak is >= 0.5 (mediapipe's RefineLandmarksFromHeatmapCalculator, which uses
    the cell index, not its centre).
    """
    lm = raw.astype(np.float64).reshape(_NUM_ALL, 5).copy()
    lm[:, :3] /= _LM_SIZE
    lm[:, 3:] = _sigmoid(lm[:, 3:])
    hm_h, hm_w, _ = heatmap.shape
    off = (_HEATMAP_KERNEL - 1) // 2
    for k in range(_NUM_ALL):
        col, row = int(lm[k, 0] * hm_w), int(lm[k, 1] * hm_h)  # truncation toward zero, as in C++
        if col < 0 or col >= hm_w or row < 0 or row >= hm_h:
            continue
        r0, r1 = max(0, row - off), min(hm_h, row + off + 1)
        c0, c1 = max(0, col - off), min(hm_w, col + off + 1)
        conf = _sigmoid(heatmap[r0:r1, c0:c1, k].astype(np.float64))
        total = conf.sum()
        if conf.max() >= _HEATMAP_MIN_CONF and total > 0:
            lm[k, 0] = (conf.sum(0) @ np.arange(c0, c1)) / hm_w / total
            lm[k, 1] = (conf.sum(1) @ np.arange(r0, r1)) / hm_h / total
    return lm


def project_landmarks(
    lm: np.ndarray, rect: NormRect, padding: tuple[float, float, float, float]
) -> np.ndarray:
    """Crop-normalised landmarks (N, >=3) -> image-normalised (x, y; z scaled like x)."""
    left, top, right, bottom = padding
    out = lm.copy()
    x = (lm[:, 0] - left) / (1.0 - left - right) - 0.5
    y = (lm[:, 1] - top) / (1.0 - top - bottom) - 0.5
    z = lm[:, 2] / (1.0 - left - right)
    c, s = math.cos(rect.rotation), math.sin(rect.rotation)
    out[:, 0] = (c * x - s * y) * rect.width + rect.x_center
    out[:, 1] = (s * x + c * y) * rect.height + rect.y_center
    out[:, 2] = z * rect.width
    return out


def project_world(world: np.ndarray, rect: NormRect) -> np.ndarray:
    """World landmarks (N, 3) from the ROI's upright frame to the camera's: rotate about z."""
    c, s = math.cos(rect.rotation), math.sin(rect.rotation)
    out = world.astype(np.float64).copy()
    out[:, 0] = c * world[:, 0] - s * world[:, 1]
    out[:, 1] = s * world[:, 0] + c * world[:, 1]
    return out


# --------------------------------------------------------------------------------------------------
# Temporal filters (mediapipe's one-euro and low-pass, vectorised over landmarks)


class LowPass:
    """Exponential smoothing, per element; the first value passes through."""

    def __init__(self, alpha: float):
        self.alpha = alpha
        self.value: np.ndarray | None = None

    def __call__(self, x: np.ndarray) -> np.ndarray:
        self.value = x.copy() if self.value is None else self.alpha * x + (1.0 - self.alpha) * self.value
        return self.value

    def reset(self) -> None:
        self.value = None


class OneEuro:
    """One-euro filter over an array, with mediapipe's conventions.

    The derivative is taken from the previous *raw* value and multiplied by value_scale (1 /
    the body's size in pixels for image landmarks), so the cutoff rises with speed relative to
    the body; the sampling rate comes from the timestamps (30 Hz before the second sample).
    """

    def __init__(self, min_cutoff: float, beta: float, d_cutoff: float = 1.0, frequency: float = 30.0):
        self.min_cutoff, self.beta, self.d_cutoff, self.frequency0 = min_cutoff, beta, d_cutoff, frequency
        self.reset()

    def reset(self) -> None:
        self.frequency = self.frequency0
        self.last_us: int | None = None
        self.raw: np.ndarray | None = None
        self.x: np.ndarray | None = None
        self.dx: np.ndarray | None = None

    def _alpha(self, cutoff: np.ndarray | float) -> np.ndarray | float:
        te = 1.0 / self.frequency
        tau = 1.0 / (2.0 * math.pi * cutoff)
        return 1.0 / (1.0 + tau / te)

    def __call__(self, value: np.ndarray, timestamp_us: int, value_scale: float = 1.0) -> np.ndarray:
        if self.last_us is not None and timestamp_us <= self.last_us:
            return value
        if self.last_us is not None:
            self.frequency = 1e6 / (timestamp_us - self.last_us)
        self.last_us = timestamp_us
        dvalue = (
            np.zeros_like(value) if self.raw is None else (value - self.raw) * value_scale * self.frequency
        )
        a_d = self._alpha(self.d_cutoff)
        self.dx = dvalue if self.dx is None else a_d * dvalue + (1.0 - a_d) * self.dx
        cutoff = self.min_cutoff + self.beta * np.abs(self.dx)
        a = self._alpha(cutoff)
        self.x = value.copy() if self.x is None else a * value + (1.0 - a) * self.x
        self.raw = value.copy()
        return self.x


# --------------------------------------------------------------------------------------------------
# The pipeline


@dataclass
class BlazePoseResult:
    """One frame: landmarks (33, 5) x_px, y_px, z_px, visibility, presence; world (33, 3) metres.

    roi is the region the landmark model read (normalised NormRect); from_detection says whether
    the detector ran on this frame (else the ROI was tracked from the previous frame).
    """

    landmarks: np.ndarray
    world: np.ndarray
    roi: NormRect
    from_detection: bool


def model_paths(model_dir: str | os.PathLike | None = None) -> tuple[Path, Path]:
    """(detector, landmark) .onnx paths: model_dir, else $WATCH_BLAZEPOSE_ONNX_DIR, else the assets."""
    base = Path(model_dir or os.environ.get(MODEL_DIR_ENV) or MODEL_DIR)
    paths = (base / DETECTOR_FILE, base / LANDMARK_FILE)
    missing = [str(p) for p in paths if not p.is_file()]
    if missing:
        raise ModelFileError(
            f"BlazePose ONNX model(s) missing: {', '.join(missing)}. They are built from the mediapipe "
            "wheel's .tflite files: run `python -m scripts.convert_blazepose` (needs mediapipe==0.10.21 "
            "or WATCH_BLAZEPOSE_TFLITE_DIR, plus the tflite and onnx packages)."
        )
    return paths


def _session(path: Path, num_threads: int):
    from ..ort_quiet import import_onnxruntime

    ort = import_onnxruntime()

    opts = ort.SessionOptions()
    opts.intra_op_num_threads = num_threads
    # idle pool threads sleep instead of spinning: the front end runs other workers beside us
    opts.add_session_config_entry("session.intra_op.allow_spinning", "0")
    opts.inter_op_num_threads = 1
    opts.execution_mode = ort.ExecutionMode.ORT_SEQUENTIAL
    opts.graph_optimization_level = ort.GraphOptimizationLevel.ORT_ENABLE_ALL
    try:
        return ort.InferenceSession(str(path), sess_options=opts, providers=["CPUExecutionProvider"])
    except Exception as exc:  # onnxruntime raises its own exception types
        raise ModelFileError(
            f"{path} is not a usable ONNX model ({exc}); rebuild it with `python -m scripts.convert_blazepose`."
        ) from exc


class BlazePoseOnnx:
    """BlazePose full, one person, as mp.solutions.pose.Pose(model_complexity=1) computes it.

    Feed RGB uint8 frames (H, W, 3) in order to :meth:`process`. static_image_mode runs the
    detector on every frame with no smoothing; otherwise the ROI is tracked and (with
    smooth_landmarks) the landmarks are one-euro filtered. num_threads: onnxruntime's
    intra-op threads. person: which person the detector takes (:func:`pick_detection`; None:
    mediapipe's most confident).
    """

    def __init__(
        self,
        model_dir: str | os.PathLike | None = None,
        static_image_mode: bool = False,
        smooth_landmarks: bool = True,
        min_detection_confidence: float = 0.5,
        min_tracking_confidence: float = 0.5,
        num_threads: int = 1,
        tiled_detection: bool = True,
        person: str | int | None = None,
    ):
        det_path, lm_path = model_paths(model_dir)
        self._det = _session(det_path, num_threads)
        self._lm = _session(lm_path, num_threads)
        lm_outputs = {o.name for o in self._lm.get_outputs()}
        needed = {"Identity", "Identity_1", "Identity_3", "Identity_4"}
        if not needed <= lm_outputs:
            raise ModelFileError(f"{lm_path} lacks outputs {sorted(needed - lm_outputs)}; rebuild it.")
        self._lm_outputs = ["Identity", "Identity_1", "Identity_3", "Identity_4"]
        self.static_image_mode = static_image_mode
        self.smooth_landmarks = smooth_landmarks and not static_image_mode
        self.min_detection_confidence = min_detection_confidence
        self.min_tracking_confidence = min_tracking_confidence
        self.tiled_detection = tiled_detection  # False: exactly mediapipe's graph (parity tests)
        self.person = None if person is None else parse_person(person)
        self._filters = {
            "vis": LowPass(0.1),
            "lm": OneEuro(0.05, 80.0),
            "world_vis": LowPass(0.1),
            "world": OneEuro(0.1, 40.0),
            "aux_vis": LowPass(0.1),
            "aux": OneEuro(0.01, 10.0),
        }
        self.reset()

    def reset(self) -> None:
        """Forget the tracked person (the next frame runs the detector)."""
        self._roi: NormRect | None = None
        # (people, where the chosen one stands 0..1) of the detector's last run (detect);
        # set by process() on the frames where the detector ran, None on the tracked frames
        self.people_seen: tuple[int, float] | None = None
        self._last_centre: np.ndarray | None = None  # the tracked person's hips (px) on the last frame seen
        self._timestamp_us = 0
        self._misses = 0
        for f in self._filters.values():
            f.reset()

    # -- the two models ----------------------------------------------------------------------------

    def detect(self, rgb: np.ndarray) -> Detection | None:
        """The person to follow in the frame (image-normalised, :func:`pick_detection`), or None.

        The whole frame first (as mediapipe does); when that finds nobody, square tiles of the
        frame (``detection_tiles``): the detector letterboxes to 224 px, so a person a quarter of a
        16:9 frame high is only 13 % of its input, too small for a model made for people near the
        camera; a tile as high as the frame shows them at their full size, a half-height tile at twice it.
        The people of all tiles are merged (:func:`merge_people`: tiles overlap).
        """
        people = self._detect_in(rgb, None)
        if people or not self.tiled_detection:
            self._misses = 0
        else:
            self._misses += 1
            # a video without anyone: look closer on every third frame only
            if self._misses % _TILE_EVERY == 1:
                h, w = rgb.shape[:2]
                people = merge_people([d for t in detection_tiles(w, h) for d in self._detect_in(rgb, t)])
        if not people:
            self.people_seen = (0, 0.5)
            return None
        h, w = rgb.shape[:2]
        last = None if self.static_image_mode else self._last_centre
        i = pick_detection(people, w, h, self.person, last)
        self.people_seen = (len(people), share_left_of(body_centres_sizes(people, w, h)[0][:, 0], i))
        return people[i]

    def _detect_in(self, rgb: np.ndarray, rect: NormRect | None) -> list[Detection]:
        """The people in rect (None: the whole frame), image-normalised, most confident first."""
        tensor, padding = crop_roi(rgb, rect, _DET_SIZE, (-1.0, 1.0), cv2.BORDER_CONSTANT)
        raw_boxes, raw_scores = self._det.run(["Identity", "Identity_1"], {"input_1": tensor})
        people = [
            remove_letterbox(d, padding)
            for d in decode_people(raw_boxes[0], raw_scores[0, :, 0], self.min_detection_confidence)
        ]
        if rect is None:
            return people
        x0, y0 = rect.x_center - rect.width / 2, rect.y_center - rect.height / 2
        scale = np.array([rect.width, rect.height])
        origin = np.array([x0, y0])
        return [
            Detection(
                np.concatenate([origin + d.box[:2] * scale, origin + d.box[2:] * scale]),
                origin + d.keypoints * scale,
                d.score,
            )
            for d in people
        ]

    def landmarks_in_roi(self, rgb: np.ndarray, rect: NormRect):
        """(landmarks (39, 5) image-normalised, world (39, 3)) read in rect, or None if no pose."""
        tensor, padding = crop_roi(rgb, rect, _LM_SIZE, (0.0, 1.0), cv2.BORDER_REPLICATE)
        raw, flag, heatmap, world = self._lm.run(self._lm_outputs, {"input_1": tensor})
        if not float(flag.reshape(-1)[0]) > self.min_tracking_confidence:
            return None
        lm = project_landmarks(decode_landmarks(raw[0], heatmap[0]), rect, padding)
        return lm, project_world(world[0].reshape(_NUM_ALL, 3), rect)

    # -- per frame ---------------------------------------------------------------------------------

    def process(self, rgb: np.ndarray) -> BlazePoseResult | None:
        """Landmarks of the frame's person (see BlazePoseResult), or None when there is none."""
        if not (
            isinstance(rgb, np.ndarray) and rgb.ndim == 3 and rgb.shape[2] == 3 and rgb.dtype == np.uint8
        ):
            raise InputFormatError(
                f"BlazePose needs an RGB uint8 image of shape (H, W, 3); got "
                f"{getattr(rgb, 'shape', type(rgb))} {getattr(rgb, 'dtype', '')}"
            )
        self._timestamp_us += _FRAME_STEP_US
        self.people_seen = None  # set by detect() when the detector runs on this frame
        h, w = rgb.shape[:2]
        roi = None if self.static_image_mode else self._roi
        from_detection = roi is None
        if roi is None:
            det = self.detect(rgb)
            if det is not None:
                roi = expand_rect(alignment_rect(det.keypoints[0], det.keypoints[1], w, h), w, h)
        out = None if roi is None else self.landmarks_in_roi(rgb, roi)
        if out is None:
            self._lost()
            return None
        lm, world = out
        pose, aux, world = lm[:NUM_LANDMARKS], lm[NUM_LANDMARKS : NUM_LANDMARKS + 2], world[:NUM_LANDMARKS]
        size = np.array([w, h, w], np.float64)
        if self.smooth_landmarks:
            pose, world = self._smooth(pose, aux, world, size, w, h)
        if not self.static_image_mode:
            self._roi = self._next_roi(aux, size, w, h)
            self._last_centre = np.array([self._roi.x_center * w, self._roi.y_center * h])
        landmarks = np.column_stack([pose[:, :3] * size, pose[:, 3:5]])
        return BlazePoseResult(landmarks, world, roi, from_detection)

    def _lost(self) -> None:
        self._roi = None
        # mediapipe runs a calculator on a frame without landmarks only when another of its
        # inputs (the image size) has a packet: so the pixel-space filters restart after a loss,
        # while the visibility and world-landmark filters carry on from before the gap.
        self._filters["lm"].reset()
        self._filters["aux"].reset()

    def _object_scale(self, aux: np.ndarray, w: int, h: int) -> float:
        # the body's size in pixels: the (unscaled) ROI side from the raw auxiliary landmarks
        r = alignment_rect(aux[0], aux[1], w, h)
        return 0.5 * (r.width * w + r.height * h)

    def _smooth(self, pose, aux, world, size, w, h):
        f, t = self._filters, self._timestamp_us
        pose = pose.copy()
        pose[:, 3] = f["vis"](pose[:, 3])
        scale = self._object_scale(aux, w, h)
        if scale >= 1e-6:  # mediapipe passes landmarks through unfiltered for a vanishing body
            pose[:, :3] = f["lm"](pose[:, :3] * size, t, 1.0 / scale) / size
        world = f["world"](world, t, 1.0)
        return pose, world

    def _next_roi(self, aux, size, w, h) -> NormRect:
        f, t = self._filters, self._timestamp_us
        aux = aux.copy()
        aux[:, 3] = f["aux_vis"](aux[:, 3])
        scale = self._object_scale(aux, w, h)
        if scale >= 1e-6:
            aux[:, :3] = f["aux"](aux[:, :3] * size, t, 1.0 / scale) / size
        return expand_rect(alignment_rect(aux[0], aux[1], w, h), w, h)

    def close(self) -> None:
        self._det = self._lm = None

    def __enter__(self) -> BlazePoseOnnx:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


class BlazePoseOnnxDetector:
    """Drop-in for keypoints_mediapipe.BlazePoseDetector: BGR frames in, PoseFrame (21 points) out.

    Same arguments and behaviour (frames wider than max_width are downscaled first; keypoints
    come back in pixels of the original frame), on onnxruntime instead of mediapipe. person: which
    person its detector takes (BlazePoseOnnx; None: the most confident, as mediapipe).
    """

    def __init__(
        self,
        min_detection_confidence: float = 0.5,
        min_tracking_confidence: float = 0.5,
        smooth_landmarks: bool = True,
        static_image_mode: bool = False,
        max_width: int = 1280,
        model_dir: str | os.PathLike | None = None,
        num_threads: int = 1,
        person: str | int | None = None,
    ):
        self._pose = BlazePoseOnnx(
            model_dir,
            static_image_mode=static_image_mode,
            smooth_landmarks=smooth_landmarks,
            min_detection_confidence=min_detection_confidence,
            min_tracking_confidence=min_tracking_confidence,
            num_threads=num_threads,
            person=person,
        )
        self.max_width = max_width

    @property
    def people_seen(self) -> tuple[int, float] | None:
        """(people, where the tracked one stands 0..1) when the detector ran on the last frame, else None
        (BlazePose runs its detector on the first frame and after losing the person, and tracks between)."""
        return self._pose.people_seen

    def __call__(self, frame_bgr: np.ndarray):
        from .keypoints_mediapipe import empty_pose, map_blazepose

        h, w = frame_bgr.shape[:2]
        img = frame_bgr
        if w > self.max_width:
            s = self.max_width / w
            img = cv2.resize(img, (self.max_width, max(1, round(h * s))), interpolation=cv2.INTER_AREA)
        res = self._pose.process(cv2.cvtColor(img, cv2.COLOR_BGR2RGB))
        if res is None:
            return empty_pose()
        ih, iw = img.shape[:2]
        image_lm = np.column_stack(
            [res.landmarks[:, 0] / iw, res.landmarks[:, 1] / ih, res.landmarks[:, 2:4]]
        )
        image_lm[:, 2] /= iw
        return map_blazepose(image_lm, res.world, w, h)

    def close(self) -> None:
        self._pose.close()

    def __enter__(self) -> BlazePoseOnnxDetector:
        return self

    def __exit__(self, *exc) -> None:
        self.close()
