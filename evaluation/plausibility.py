"""A ground-truth-free plausibility harness: how believable a Result's world motion is, from the
Result alone (issue 19). It scores any Result, or a folder of videos through the product chain.

    python -m evaluation.plausibility --results out/*.npz               # any Results
    python -m evaluation.plausibility --videos ../shared/data/realvideo  # the chain on videos
        [--cache cache/realvideo] [--rows "WATCH defaults" "network trajectory"] [--json out.json]

Stance comes from the body's own motion, never from the model's contact labels, so that no
relabelling can improve the figures: per frame the lowest of the four sole points
(core.soles) is the stance candidate, and a frame is a stance frame when that point lies within
``STANCE_BAND`` of the floor track (the ``TRACK_PERCENTILE`` percentile of the lowest point's height
over a running ``TRACK_SECONDS`` window, so a hop's flight phase is not stance). Figures per clip:

- coverage: share of frames with the person;
- 2D agreement: the world body's keypoints projected through the Result's camera against the
  detected keypoints (confidence >= 0.5), median over frames of the per-frame median error, as a
  share of the detected keypoints' box height;
- floor spread: P90 - P10 of the lowest sole point's height over stance frames (cm); floor drift:
  the range of its running ``DRIFT_SECONDS`` median (cm); floor tilt: the angle between W's up and
  the normal of a plane fitted to the stance footprints (deg), where the footprints spread over at
  least ``TILT_MIN_SPREAD`` m along their main axis;
- stance-foot speed: median horizontal speed of the lowest sole point between consecutive stance
  frames where the same point stays lowest (cm/s);
- pelvis travel (m), median and 90th-percentile horizontal speed (m/s, over ``SPEED_SMOOTH_S``);
- camera: position span (m) and pitch / roll spans (deg), for telling a static camera's stillness.
"""

from __future__ import annotations

import argparse
import csv
import glob
import json
import os
import sys
from typing import Any

import numpy as np

from training.observation_cache import cached_observations
from watch_blender.core.frames import intrinsics_matrix, project_points
from watch_blender.core.heading import decompose_heading
from watch_blender.core.import_options import ImportOptions
from watch_blender.core.keypoint_layout import keypoints_3d
from watch_blender.core.model.floor import footprint_spread
from watch_blender.core.model.smoothing import gaussian_smooth
from watch_blender.core.result import Result, load_result, result_from_world
from watch_blender.core.skeleton import forward_kinematics
from watch_blender.core.soles import sole_points

STANCE_BAND = 0.05  # m above the floor track
TRACK_SECONDS = 1.0
TRACK_PERCENTILE = 10.0
DRIFT_SECONDS = 2.0
TILT_MIN_SPREAD = 0.5  # m
SPEED_SMOOTH_S = 0.25
MIN_CONF = 0.5
VIDEO_EXTENSIONS = (".mp4", ".mov", ".avi", ".mkv", ".webm", ".m4v")


def _running(x: np.ndarray, half: int, fn) -> np.ndarray:
    """fn over the finite values of x (T,) within ``half`` frames of each frame (nan when none)."""
    out = np.full(len(x), np.nan)
    for t in range(len(x)):
        w = x[max(0, t - half) : t + half + 1]
        w = w[np.isfinite(w)]
        if len(w):
            out[t] = fn(w)
    return out


def body_points(result: Result, rest_joints: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(keypoints (T, 21, 3), sole points (T, 4, 3)) of a Result's world body in W."""
    rest = np.asarray(rest_joints, dtype=np.float64)[:22] * result.body_scale
    g, pos = forward_kinematics(result.local_rotations()[:, :22], rest, result.pelvis_w)
    return keypoints_3d(g, pos, result.body_scale), sole_points(g, pos, result.body_scale)


def stance_frames(height: np.ndarray, valid: np.ndarray, fps: float) -> tuple[np.ndarray, np.ndarray]:
    """(stance (T,) bool, floor track (T,) m) from the lowest sole point's height (T,) above W's
    origin (up positive) on frames with a person (valid (T,))."""
    h = np.where(valid, height, np.nan)
    half = max(1, int(round(TRACK_SECONDS * fps / 2)))
    track = _running(h, half, lambda w: np.percentile(w, TRACK_PERCENTILE))
    stance = valid & np.isfinite(track) & (h - track < STANCE_BAND)
    return stance, track


def plane_tilt(points: np.ndarray) -> tuple[float, float]:
    """(tilt deg, spread m) of footprints (N, 3) in W: the angle between W's up axis and the
    normal of the least-squares plane y = a x + b z + c, and the footprints' P95 - P5 extent
    along their main horizontal axis."""
    xz = points[:, [0, 2]]
    A = np.column_stack([xz, np.ones(len(points))])
    (a, b, _), *_ = np.linalg.lstsq(A, points[:, 1], rcond=None)
    return float(np.degrees(np.arctan(np.hypot(a, b)))), footprint_spread(points)


def score_result(result: Result, rest_joints: np.ndarray) -> dict[str, float]:
    """The harness's figures (module doc) for one Result; nan where a figure does not apply."""
    fps = result.fps
    valid = np.asarray(result.valid, bool)
    kp3d, soles = body_points(result, rest_joints)
    out: dict[str, float] = {"frames": float(result.num_frames), "coverage": float(valid.mean())}

    # 2D agreement
    K = intrinsics_matrix(result.focal_px, *[int(v) for v in result.image_size])
    proj = project_points(kp3d, result.cam_R, result.cam_t, K)[..., :2]
    det = np.asarray(result.kp2d, dtype=np.float64)
    ok = (det[..., 2] >= MIN_CONF) & valid[:, None]
    err = np.linalg.norm(proj - det[..., :2], axis=-1)
    agree = []
    for t in np.flatnonzero(ok.sum(1) >= 4):
        m = ok[t]
        height = np.ptp(det[t, m, 1])
        if height > 1:
            agree.append(np.median(err[t, m]) / height)
    out["agreement_pct"] = 100.0 * float(np.median(agree)) if agree else np.nan

    # floor and stance, heights up positive
    h_all = -soles[..., 1]  # (T, 4)
    low = np.argmax(soles[..., 1], axis=1)
    h = h_all[np.arange(len(low)), low]
    stance, _ = stance_frames(h, valid, fps)
    out["stance_share"] = float(stance.sum() / max(valid.sum(), 1))
    if stance.sum() >= 5:
        hs = h[stance]
        out["floor_spread_cm"] = 100.0 * float(np.percentile(hs, 90) - np.percentile(hs, 10))
        med = _running(np.where(stance, h, np.nan), max(1, int(round(DRIFT_SECONDS * fps / 2))), np.median)
        out["floor_drift_cm"] = 100.0 * float(np.nanmax(med) - np.nanmin(med))
        feet = soles[np.flatnonzero(stance), low[stance]]
        tilt, spread = plane_tilt(feet)
        out["footprint_spread_m"] = spread
        out["floor_tilt_deg"] = tilt if spread >= TILT_MIN_SPREAD else np.nan
        same = stance[:-1] & stance[1:] & (low[:-1] == low[1:])
        t = np.flatnonzero(same)
        if len(t):
            step = soles[t + 1, low[t]] - soles[t, low[t]]
            out["stance_speed_cms"] = 100.0 * fps * float(np.median(np.hypot(step[:, 0], step[:, 2])))
        else:
            out["stance_speed_cms"] = np.nan
    else:
        for k in (
            "floor_spread_cm",
            "floor_drift_cm",
            "footprint_spread_m",
            "floor_tilt_deg",
            "stance_speed_cms",
        ):
            out[k] = np.nan

    # pelvis travel and speed, over frames with the person
    idx = np.flatnonzero(valid)
    if len(idx) >= 3:
        p = gaussian_smooth(result.pelvis_w[idx][:, [0, 2]], SPEED_SMOOTH_S * fps)
        dt = np.diff(idx) / fps
        step = np.linalg.norm(np.diff(p, axis=0), axis=-1)
        speed = step / dt
        out["travel_m"] = float(step.sum())
        out["speed_median_ms"] = float(np.median(speed))
        out["speed_p90_ms"] = float(np.percentile(speed, 90))
    else:
        out["travel_m"] = out["speed_median_ms"] = out["speed_p90_ms"] = np.nan

    # camera stillness
    c = result.cam_t
    out["camera_span_m"] = float(np.linalg.norm(c - c.mean(0), axis=-1).max() * 2)
    _, R_rp = decompose_heading(result.cam_R)
    fwd = R_rp[:, :, 2]  # optical axis in the heading-free frame
    pitch = np.degrees(np.arcsin(np.clip(-fwd[:, 1], -1, 1)))
    right = R_rp[:, :, 0]
    roll = np.degrees(np.arcsin(np.clip(right[:, 1], -1, 1)))
    out["camera_pitch_span_deg"] = float(np.ptp(pitch))
    out["camera_roll_span_deg"] = float(np.ptp(roll))
    return out


COLUMNS: tuple[tuple[str, str, str], ...] = (
    ("coverage", "cover", "{:.2f}"),
    ("agreement_pct", "2D %", "{:.1f}"),
    ("floor_spread_cm", "spread cm", "{:.1f}"),
    ("floor_drift_cm", "drift cm", "{:.1f}"),
    ("floor_tilt_deg", "tilt deg", "{:.1f}"),
    ("stance_speed_cms", "stance cm/s", "{:.1f}"),
    ("travel_m", "travel m", "{:.2f}"),
    ("speed_p90_ms", "speed P90 m/s", "{:.2f}"),
    ("camera_span_m", "cam span m", "{:.2f}"),
    ("camera_pitch_span_deg", "pitch span", "{:.1f}"),
    ("camera_roll_span_deg", "roll span", "{:.1f}"),
)


def format_table(scores: dict[str, dict[str, float]], title: str = "clip") -> str:
    """A markdown table of per-clip figures, with the median over clips as the last row."""
    head = "| " + title + " | " + " | ".join(c[1] for c in COLUMNS) + " |"
    lines = [head, "|" + "---|" * (len(COLUMNS) + 1)]

    def cell(v: float, fmt: str) -> str:
        return "-" if v is None or not np.isfinite(v) else fmt.format(v)

    for name, s in scores.items():
        lines.append(f"| {name} | " + " | ".join(cell(s.get(k, np.nan), f) for k, _, f in COLUMNS) + " |")
    med = {
        k: float(np.nanmedian([s.get(k, np.nan) for s in scores.values()] or [np.nan])) for k, _, _ in COLUMNS
    }
    lines.append("| **median** | " + " | ".join(cell(med[k], f) for k, _, f in COLUMNS) + " |")
    return "\n".join(lines)


# rows of core.model.predict's post-process switches for --videos
_DEFAULTS = ImportOptions()
ROWS: dict[str, dict[str, bool]] = {  # "without grounding": the pelvis lock and camera fusion before it
    "WATCH defaults": {"foot_lock": _DEFAULTS.foot_lock, "pin_feet": _DEFAULTS.pin_feet,
                       "fuse": _DEFAULTS.camera_fusion},
    "network trajectory": {"foot_lock": False, "fuse": False},
    "without grounding": {"foot_lock": _DEFAULTS.foot_lock, "pin_feet": _DEFAULTS.pin_feet,
                          "fuse": _DEFAULTS.camera_fusion, "ground": False},
}  # fmt: skip


def result_from_observations(
    obs: dict[str, np.ndarray], runner: Any, row: dict[str, bool], name: str
) -> Result:
    """The product's model stage on cached observations with one row's switches -> Result."""
    from watch_blender.core.model.predict import predict

    return result_from_world(**predict(obs, runner, **row), source=name)


def score_videos(
    folder: str, cache: str, rows: list[str], rest_joints: np.ndarray, log=print
) -> dict[str, dict[str, dict[str, float]]]:
    """{row: {clip: figures}} for every video in ``folder`` (front end cached under ``cache``)."""
    from watch_blender.core.model.onnx_runner import WatchRunner

    runner = WatchRunner()
    videos = sorted(f for f in os.listdir(folder) if f.lower().endswith(VIDEO_EXTENSIONS))
    table: dict[str, dict[str, dict[str, float]]] = {r: {} for r in rows}
    for v in videos:
        name = os.path.splitext(v)[0]
        obs, secs = cached_observations(os.path.join(folder, v), os.path.join(cache, name + ".npz"))
        if obs is None:
            log(f"{name}: nobody found")
            continue
        for r in rows:
            table[r][name] = score_result(result_from_observations(obs, runner, ROWS[r], v), rest_joints)
        log(f"{name}: front end {secs:.1f} s")
    return table


def clip_cameras(folder: str) -> dict[str, str]:
    """{clip name: the camera column of the folder's index.csv} (empty without one)."""
    path = os.path.join(folder, "index.csv")
    if not os.path.isfile(path):
        return {}
    with open(path, newline="") as f:
        return {os.path.splitext(r["file"])[0]: r.get("camera", "") for r in csv.DictReader(f)}


def main(argv: list[str] | None = None) -> int:
    from watch_blender.core.default_body import default_rest_joints

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    src = ap.add_mutually_exclusive_group(required=True)
    src.add_argument("--results", nargs="+", help="Result .npz files or folders of them")
    src.add_argument("--videos", help="a folder of videos to run the chain on")
    ap.add_argument("--cache", default="cache/realvideo", help="where the front end's observations are kept")
    ap.add_argument("--rows", nargs="+", default=list(ROWS), choices=list(ROWS))
    ap.add_argument("--json", help="write the figures here")
    args = ap.parse_args(argv)
    rest = default_rest_joints()
    if args.results:
        paths: list[str] = []
        for p in args.results:
            paths += sorted(glob.glob(os.path.join(p, "*.npz"))) if os.path.isdir(p) else [p]
        table = {"Results": {os.path.basename(p)[:-4]: score_result(load_result(p), rest) for p in paths}}
    else:
        table = score_videos(
            args.videos, args.cache, args.rows, rest, log=lambda m: print(m, file=sys.stderr)
        )
    for row, scores in table.items():
        print(f"\n### {row}\n")
        print(format_table(scores))
    if args.json:
        with open(args.json, "w") as f:
            json.dump(table, f, indent=1, default=float)
    return 0


if __name__ == "__main__":
    sys.exit(main())
