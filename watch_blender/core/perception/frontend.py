"""The perception front end: one pass over the video frames -> :class:`Observations`.

Frames are decoded once, in the calling thread, and handed through small bounded queues to two
workers that run concurrently (OpenCV and onnxruntime release the GIL): BlazePose keypoints on the
full frame, and background feature tracking on a ~480 px copy, each pair of frames solved for
the camera's motion as soon as the detector has boxed the person in both (the person masked
out). Once every frame is read the person is chosen (:mod:`.person_track`) and boxes are derived.
Memory stays bounded: no frame, and no point track, is kept after its pair is solved; what grows
with the video is the per-frame results (about 1.5 kB a frame).

One video and one set of options give one answer, whatever the threads' timing: the tracker
masks each frame with the detector's box of that very frame (it waits for it, one frame behind
the detector at most), the pairs are solved in frame order with a RANSAC generator seeded by the
pair's index (camera_motion.pair_rng), and the focal length is measured from the pairs in that
order (camera_motion.PairSolver). BlazePose runs single-threaded; OpenCV's threads (cv2.setNumThreads)
and the network's onnxruntime threads split work without changing the numbers.
"""

from __future__ import annotations

import collections
import queue
import threading
import time
from dataclasses import dataclass, field

import numpy as np

from ..cliff import box_from_keypoints
from ..errors import InputFormatError, NoPersonError, PersonIndexError
from ..progress import CancelToken, ProgressFn, no_progress, scaled
from .camera_motion import TRACK_WIDTH, CameraMotion, FeatureTracker, PairSolver
from .camera_sources import static_camera
from .focal_from_person import choose_focal, focal_guess_warning
from .intrinsics import resolve_focal_px
from .keypoint_correction import correct_keypoints
from .keypoint_files import keypoints_for_frames, load_keypoints
from .person_track import parse_person, person_index_error, select_person
from .video import VideoInfo, check_frame_range, iter_frames, probe_video

_QUEUE_FRAMES = 8
_READ_SHARE = 0.9  # of the progress bar: reading + detection + tracking; the rest is solving


@dataclass
class Observations:
    """Everything the model needs from the video, one row per video frame of the range.

    kp2d (T, 21, 3) pixels + conf (0 = missing); box (T, 3) CLIFF (cx, cy, s) pixels, held from
    the nearest seen frame where the person is not seen; lm3d (T, 21, 3) detector 3D keypoints in
    C, metres, centred on the hips' midpoint, with lm3d_valid (T,); person_valid (T,); truncated
    (T,) person seen but partly outside the picture; frame_index (T,) video frame numbers;
    image_size (W, H); times (T,) seconds, set only when the video's frames are not evenly spaced
    (variable rate).
    """

    fps: float
    frame_index: np.ndarray
    image_size: tuple[int, int]
    focal_px: float
    focal_guessed: bool
    kp2d: np.ndarray
    box: np.ndarray
    lm3d: np.ndarray
    lm3d_valid: np.ndarray
    person_valid: np.ndarray
    truncated: np.ndarray
    camera: CameraMotion
    source: str = ""
    timings: dict = field(default_factory=dict)
    times: np.ndarray | None = None  # (T,) s from the first frame, only for a variable frame rate
    warnings: list[str] = field(default_factory=list)  # core.import_warnings: what the user should know
    # how focal_px was found: focal_from_person.FOCAL_SOURCES ("given", "camera rotation", "person",
    # "image-size guess"); focal_guessed stays "the user gave none"
    focal_source: str = ""

    def __len__(self) -> int:
        return len(self.frame_index)


class _Stopped(Exception):
    """The tracker stops waiting for a box: the detector failed or the import was cancelled."""


class _Worker(threading.Thread):
    """Consumes (index, frame) items from its queue until None; keeps the first exception."""

    def __init__(self, name: str, fn, cancel: CancelToken):
        super().__init__(name=name, daemon=True)
        self.q: queue.Queue = queue.Queue(maxsize=_QUEUE_FRAMES)
        self.fn = fn
        self.cancel = cancel
        self.error: BaseException | None = None
        self.busy_s = 0.0

    def run(self) -> None:
        while True:
            item = self.q.get()
            if item is None:
                return
            if self.error is not None or self.cancel.cancelled:
                continue  # drain so the reader never blocks
            try:
                t0 = time.perf_counter()
                self.fn(*item)
                self.busy_s += time.perf_counter() - t0
            except BaseException as exc:  # re-raised in the calling thread
                self.error = exc

    def put(self, item) -> None:
        while True:
            if self.error is not None:
                raise self.error
            try:
                self.q.put(item, timeout=0.1)
                return
            except queue.Full:
                continue


def variable_frame_times(times: np.ndarray, fps: float, tolerance: float = 0.05) -> np.ndarray | None:
    """Frame times (T,) s from the first, when the video's frames are unevenly spaced, else None.

    A frame interval more than ``tolerance`` off the nominal 1/fps marks a variable frame rate;
    timestamps that do not increase (a container without them) count as a constant rate.
    """
    if len(times) < 3 or not fps > 0:
        return None
    dt = np.diff(times)
    if not np.all(dt > 0):
        return None
    if np.max(np.abs(dt * fps - 1.0)) <= tolerance:
        return None
    return times - times[0]


OFF_IMAGE_MARGIN = 0.5  # of the image's sides: keypoints farther outside the picture are dropped


def _inside(kp: np.ndarray, W: int, H: int, margin: float = OFF_IMAGE_MARGIN) -> np.ndarray:
    mx, my = margin * W, margin * H
    x, y = kp[..., 0], kp[..., 1]
    return (x >= -mx) & (x < W + mx) & (y >= -my) & (y < H + my)


def drop_off_image(kp: np.ndarray, W: int, H: int) -> np.ndarray:
    """Keypoints (..., 21, 3) with points far outside the picture (more than OFF_IMAGE_MARGIN of a
    side) set missing (conf 0): they cannot be this video's person and would make its box absurd."""
    kp = np.array(kp, dtype=np.float64, copy=True)
    kp[~_inside(kp, W, H)] = 0.0
    return kp


def _where(pos: float) -> str:
    """Where a person stands among others: pos is the share of the others left of them."""
    return "on the left" if pos < 0.34 else ("on the right" if pos > 0.66 else "in the middle")


# how to pick someone else, said by both crowd warnings: the option's names in the CLI and the UI
PICK_ANOTHER = (
    "To track someone else, set the Person option (--person largest, central or N: the N-th from the "
    "left, counting from 0, on the first frame with anyone in view), trim the frame range, or give a "
    "keypoint file with that person only."
)


def _chosen_by(person: str | int, detector: bool) -> str:
    """What the person rule took, for the warnings (person as parse_person returns it)."""
    if person == "largest":
        return (
            "the largest the person detector found"
            if detector
            else "the largest, most clearly seen, present longest"
        )
    if person == "central":
        return "the one nearest the picture's centre on the first frame with anyone in view"
    return f"person {person} from the left, counting from 0, on the first frame with anyone in view"


def detector_crowd_warning(seen: list[tuple[int, float]], person: str | int = "largest") -> str:
    """The warning for several people seen by BlazePose's person detector.

    seen: (people, where the tracked one stands 0..1) for each frame the detector ran on
    (BlazePoseOnnx.people_seen). It runs on the first frame and on each frame after the person
    was lost; between those the landmark model follows one person and counts nobody else.
    person: the rule that chose (parse_person's value), named in the warning.
    """
    several = [(n, pos) for n, pos in seen if n >= 2]
    if not several:
        return ""
    where = _where(float(np.median([pos for _, pos in several])))
    return (
        f"Several people are in view on {len(several)} of the {len(seen)} frames where the person detector "
        f"ran (up to {max(n for n, _ in several)}; it runs on the first frame and where the person was "
        f"lost, and one person is followed in between); the one {where} ({_chosen_by(person, True)}) "
        f"was tracked. {PICK_ANOTHER}"
    )


def crowd_warning(
    people: list[np.ndarray], kept: np.ndarray, valid: np.ndarray, person: str | int = "largest"
) -> str:
    """A warning when several people are in view on some frames, saying which one was kept.

    people: T arrays (P_t, K, 3); kept (T, K, 3) and valid (T,) as select_person returns them;
    person: the rule that chose (parse_person's value), named in the warning.
    """
    counts = np.array([int(((p[..., 2] > 0).any(-1)).sum()) for p in people])
    several = counts >= 2
    if not several.any():
        return ""
    # where the kept person stands among the others, on the frames with several people
    sides = []
    for t in np.flatnonzero(several & valid):
        xs = [float(np.mean(p[p[:, 2] > 0, 0])) for p in people[t] if (p[:, 2] > 0).any()]
        mine = float(np.mean(kept[t][kept[t][:, 2] > 0, 0]))
        sides.append(sum(x < mine - 1e-6 for x in xs) / max(len(xs) - 1, 1))
    where = _where(float(np.median(sides)) if sides else 0.5)
    return (
        f"Several people are in view on {int(several.sum())} of {len(people)} frames (up to {counts.max()}); "
        f"the one {where} ({_chosen_by(person, False)}) was tracked. {PICK_ANOTHER}"
    )


def _hold_boxes(box: np.ndarray, ok: np.ndarray) -> np.ndarray:
    """Fill boxes of frames without a person from the nearest frame with one."""
    if not ok.any() or ok.all():
        return box
    idx = np.flatnonzero(ok)
    t = np.arange(len(box))
    pos = np.clip(np.searchsorted(idx, t), 1, len(idx) - 1) if len(idx) > 1 else np.zeros(len(t), int)
    if len(idx) > 1:
        left, right = idx[pos - 1], idx[pos]
        nearest = np.where(np.abs(t - left) <= np.abs(right - t), left, right)
    else:
        nearest = np.full(len(t), idx[0])
    out = box.copy()
    out[~ok] = box[nearest[~ok]]
    return out


def run_frontend(
    video_path: str,
    frame_range: tuple[int, int] | None = None,
    focal_px: float | None = None,
    camera_source: str | CameraMotion = "estimate",
    keypoints_file: str | None = None,
    progress: ProgressFn = no_progress,
    cancel: CancelToken | None = None,
    track_width: int = TRACK_WIDTH,
    info: VideoInfo | None = None,
    person: str | int = "largest",
    focal: tuple[float, bool] | None = None,
) -> Observations:
    """Read the video once and measure the person and the camera.

    frame_range: a resolved (start, stop), stop exclusive, as core.pipeline.observe decides it from
    the user's options (perception.video.resolve_frame_range); None for the whole video.
    camera_source: 'estimate' (from the video), 'static' (tripod), or a CameraMotion from
    core.perception.camera_sources (gyro CSV, an existing camera) covering exactly the range.
    keypoints_file: a COCO-17 .npz/.json (core.perception.keypoint_files) instead of BlazePose.
    info: the video's probe_video, when the caller has it already (the file is then probed once).
    focal: (focal length px, whether it is the image-size guess) when the caller has resolved it
    already (core.pipeline.observe, from the user's options); else resolved here from focal_px.
    person: who is tracked when several people are in view: 'largest', 'central' or the k-th from
    the left on the first frame with anyone (person_track; with BlazePose its detector makes the
    choice, blazepose_onnx.pick_detection).
    Raises VideoError for a bad video, InputFormatError for bad inputs (PersonIndexError for an
    index beyond the people found), NoPersonError if no person is seen in any frame, Cancelled
    when ``cancel`` is set.
    """
    cancel = cancel or CancelToken()
    person = parse_person(person)  # a bad value fails before the video is opened
    t_start = time.perf_counter()
    info = info if info is not None else probe_video(video_path)
    start, stop = check_frame_range(info.frame_count, frame_range)
    W, H = info.width, info.height
    f, guessed = focal if focal is not None else resolve_focal_px(focal_px, W, H)
    if not (isinstance(camera_source, CameraMotion) or camera_source in ("estimate", "static")):
        raise InputFormatError(
            f"camera_source must be 'estimate', 'static' or a CameraMotion, got {camera_source!r}."
        )
    user_kp = load_keypoints(keypoints_file) if keypoints_file is not None else None

    poses: list = []
    seen_by_detector: list[tuple[int, float]] = []  # (people, where the tracked one is) per detector run
    workers: list[_Worker] = []
    frame_box: dict[int, np.ndarray | None] = {}  # video frame -> the person's box (None: none seen)
    if user_kp is None:
        # BlazePose's own models converted to ONNX (scripts/convert_blazepose.py): the same
        # landmarks as mediapipe, faster, and no mediapipe wheel needed at run time.
        from .blazepose_onnx import BlazePoseOnnxDetector

        detected = threading.Condition()  # notified as each frame's box is in frame_box
        state: dict = {}

        def detect(index: int, frame: np.ndarray) -> None:
            if "det" not in state:
                state["det"] = BlazePoseOnnxDetector(person=person)
            try:
                pf = state["det"](frame)
            except PersonIndexError as exc:  # the detector does not know the video's frame numbers
                raise person_index_error(exc.index, exc.found, index) from None
            poses.append(pf)
            seen = getattr(state["det"], "people_seen", None)
            if seen is not None:  # the detector ran on this frame (the first, or after a loss)
                seen_by_detector.append(seen)
            b, ok = box_from_keypoints(pf.kp2d) if pf.found else (None, False)
            with detected:
                frame_box[index] = b if ok else None
                state["last"] = index
                detected.notify_all()

        workers.append(_Worker("keypoints", detect, cancel))

        def box_of(index: int) -> np.ndarray | None:
            """The detector's box of frame ``index``, once the detector has seen it (frames come in
            order): the tracker's mask must not depend on how far the detector has got."""
            det_worker, t0 = workers[0], time.perf_counter()
            with detected:
                while state.get("last", -1) < index:
                    if det_worker.error is not None or cancel.cancelled:
                        raise _Stopped()
                    detected.wait(0.1)
                box = frame_box.get(index)
            state["wait_s"] = state.get("wait_s", 0.0) + time.perf_counter() - t0
            return box
    else:  # the person's boxes are known before reading: the camera's pairs are solved at once
        people = [drop_off_image(k, W, H) for k in keypoints_for_frames(user_kp, np.arange(start, stop))]
        kp_all, ok_all = select_person(people, person, (W, H), first_frame=start)
        crowd = crowd_warning(people, kp_all, ok_all, person)
        # frames are read in order from start: row i = frame start + i
        b_all, b_ok = box_from_keypoints(kp_all)
        frame_box.update(
            {start + i: (b_all[i] if ok_all[i] and b_ok[i] else None) for i in range(stop - start)}
        )
    solver: PairSolver | None = None
    if camera_source == "estimate":
        tracker = FeatureTracker(W, H, track_width)
        # with no focal length from the user, the rotating frame pairs measure it (focal_estimate)
        solver = PairSolver(f, W, H, tracker.scale, focal_known=not guessed, estimate_focal=guessed)
        # pairs (video frames a, b) wait here until the detector has boxed both frames, then are
        # solved with those boxes masked out: only a few frames of point tracks are ever held
        waiting: collections.deque = collections.deque()
        last_index: list = [None]

        def solve_waiting(final: bool = False) -> None:
            while waiting and (final or (waiting[0][0] in frame_box and waiting[0][1] in frame_box)):
                a, b, pair = waiting.popleft()
                box_a = frame_box.pop(a, None)
                solver.add(pair, box_a, frame_box.get(b))

        def track(index: int, frame: np.ndarray) -> None:
            try:
                hint = box_of(index) if user_kp is None else frame_box.get(index)
            except _Stopped:  # the detector failed or the import was cancelled: its error is raised
                return
            pair = tracker.push(frame, hint)
            if pair is not None:
                waiting.append((last_index[0], index, pair))
            last_index[0] = index
            solve_waiting()

        workers.append(_Worker("camera", track, cancel))

    frame_index: list[int] = []
    times_ms: list[float] = []
    read_progress = scaled(progress, 0.0, _READ_SHARE)
    for w in workers:
        w.start()
    try:
        for index, frame in iter_frames(
            info.path, (start, stop), read_progress, cancel, info=info, times_ms=times_ms
        ):
            frame_index.append(index)
            for w in workers:
                w.put((index, frame))
    finally:
        for w in workers:
            w.q.put(None)
        for w in workers:
            w.join()
        if user_kp is None and "det" in state:
            state["det"].close()
    for w in workers:
        if w.error is not None:
            raise w.error
    cancel.check()
    t_read = time.perf_counter()

    fi = np.asarray(frame_index, dtype=np.int64)
    T = len(fi)
    warnings: list[str] = []
    if T < stop - start:
        warnings.append(
            f"Only {T} of the {stop - start} frames that '{info.path}' states could be decoded (frames "
            f"{start + T}..{stop - 1} are missing: the file is cut short or damaged); the import covers "
            f"frames {start}..{start + T - 1}. Re-encode or re-copy the video to import all of it."
        )
    if user_kp is None:
        crowd = detector_crowd_warning(seen_by_detector, person)
    if crowd:
        warnings.append(crowd)
    times = variable_frame_times(np.asarray(times_ms, dtype=np.float64) / 1000.0, info.fps)
    if user_kp is None:
        # the detector chose whom to follow (person); for 'central' or an index, keep that person:
        # the only one of the first frame with anyone, index 0; 'largest' scores the tracklets
        kp2d, person_valid = select_person(
            [p.kp2d[None] if p.found else np.zeros((0, 21, 3)) for p in poses],
            "largest" if person == "largest" else 0,
        )
        kp2d = correct_keypoints(kp2d)  # BlazePose's hips and knees -> the SMPL-X joints the model reads
    else:  # chosen before reading; the video may have ended early
        kp2d, person_valid = kp_all[:T].copy(), ok_all[:T].copy()
    off = ((kp2d[..., 2] > 0) & ~_inside(kp2d, W, H, margin=0.0)).any(axis=-1) & person_valid
    kp2d = drop_off_image(kp2d, W, H)
    if off.any():
        warnings.append(
            f"Keypoints fall outside the {W} x {H} picture on {int(off.sum())} of {T} frames (the person is "
            "partly out of view, or the keypoints do not match this video); points far outside were ignored."
        )
    box, box_ok = box_from_keypoints(kp2d)
    person_valid &= box_ok
    kp2d[~person_valid] = 0.0
    if not person_valid.any():
        what = "the keypoint file" if user_kp is not None else "any frame"
        raise NoPersonError(
            f"No person was found in {what} of '{info.path}' (frames {start}..{start + T - 1}). "
            "Check that one person is fully visible in the frame range, or give a keypoint file."
        )
    box = _hold_boxes(box, person_valid)
    if user_kp is None:
        lm3d = np.stack([p.lm3d for p in poses])
        truncated = np.array([p.truncated for p in poses]) & person_valid
    else:
        lm3d = np.zeros((T, 21, 3))
        truncated = np.zeros(T, bool)
    lm3d_valid = person_valid & (np.abs(lm3d).sum(axis=(1, 2)) > 0)
    lm3d[~lm3d_valid] = 0.0

    if isinstance(camera_source, CameraMotion):
        camera = camera_source.check(T)
    elif camera_source == "static":
        camera = static_camera(T, f)
    else:
        progress("Camera motion", 0.0)  # the pairs were solved while reading; the rest is quick
        solve_waiting(final=True)
        camera = solver.finish(T)
        f = camera.focal_px
        progress("Camera motion", 1.0)
        cancel.check()
    # no focal length given and the frame pairs had no answer: the person on the floor may tell
    f, focal_source = choose_focal(f, guessed, camera, kp2d, person_valid, (W, H), info.fps)
    if focal_source == "image-size guess":
        warnings.append(focal_guess_warning(W, H))
    progress("Perception", 1.0)
    t_end = time.perf_counter()
    timings = {
        "total_s": t_end - t_start,
        "read_and_workers_s": t_read - t_start,
        "solve_s": t_end - t_read,
        "frames": T,
    }
    for w in workers:
        timings[f"{w.name}_busy_s"] = w.busy_s
    if user_kp is None and camera_source == "estimate":  # the tracker's wait for the detector's boxes
        timings["camera_wait_s"] = state.get("wait_s", 0.0)
        timings["camera_busy_s"] -= timings["camera_wait_s"]
    return Observations(
        fps=info.fps,
        frame_index=fi,
        image_size=(W, H),
        focal_px=f,
        focal_guessed=guessed,
        kp2d=kp2d,
        box=box,
        lm3d=lm3d,
        lm3d_valid=lm3d_valid,
        person_valid=person_valid,
        truncated=truncated,
        camera=camera,
        source=info.path,
        timings=timings,
        times=times,
        warnings=warnings,
        focal_source=focal_source,
    )
