"""A fitted correction from BlazePose's landmark positions to the model's 21 keypoints.

BlazePose puts its hips and knees where its training labels put them, which is higher and closer
together than the SMPL-X joints the network was trained on (core.keypoint_layout): on renders of
the CC0 body with exact truth, its hips sit ~0.07 torso lengths high and ~0.065 medial. Each
keypoint j is moved by

    delta_j = a_j * L * u + b_j * h

with u the unit vector from the shoulders' midpoint down to the hips' midpoint, L that distance
(pixels) and h the vector from the right hip to the left hip, all from the detected keypoints
themselves, so the offset follows the body's size, orientation and foreshortening. (a_j, b_j)
are least-squares fits to the truth on renders of training-subject motion
(``python -m watch_blender.core.perception.keypoint_correction --fit cache/detector_train``, which writes
``core/assets/keypoint_correction.json``); frames whose four torso keypoints are not all confident
are left as they are.
"""

from __future__ import annotations

import argparse
import glob
import json
import os
import sys
from functools import lru_cache
from pathlib import Path

import numpy as np

from ..keypoint_layout import KEYPOINT_INDEX, KEYPOINT_NAMES, NUM_KEYPOINTS

ASSET = Path(__file__).resolve().parents[1] / "assets" / "keypoint_correction.json"
_LS, _RS, _LH, _RH = (KEYPOINT_INDEX[n] for n in ("left_shoulder", "right_shoulder", "left_hip", "right_hip"))
MIN_CONF = 0.3
MIN_TORSO_PX = 8.0


def torso_axes(kp: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """kp (..., 21, 3) pixels + conf -> (L u (..., 2), h (..., 2), usable (...,) bool)."""
    sh = 0.5 * (kp[..., _LS, :2] + kp[..., _RS, :2])
    hip = 0.5 * (kp[..., _LH, :2] + kp[..., _RH, :2])
    down = hip - sh
    h = kp[..., _LH, :2] - kp[..., _RH, :2]
    conf = kp[..., [_LS, _RS, _LH, _RH], 2]
    usable = (conf >= MIN_CONF).all(-1) & (np.linalg.norm(down, axis=-1) >= MIN_TORSO_PX)
    return down, h, usable


@lru_cache(maxsize=1)
def load_coefficients(path: str = str(ASSET)) -> np.ndarray | None:
    """(21, 2) coefficients (a_j, b_j) in KEYPOINT_NAMES order, or None without the asset."""
    if not os.path.isfile(path):
        return None
    with open(path) as f:
        table = json.load(f)["coefficients"]
    return np.array([table[n] for n in KEYPOINT_NAMES], dtype=np.float64)


def correct_keypoints(kp: np.ndarray, coefficients: np.ndarray | None = None) -> np.ndarray:
    """BlazePose keypoints (..., 21, 3) pixels + conf -> corrected copy (conf and missing points kept)."""
    coef = load_coefficients() if coefficients is None else coefficients
    kp = np.array(kp, dtype=np.float64, copy=True)
    if coef is None:
        return kp
    down, h, usable = torso_axes(kp)
    delta = coef[:, 0, None] * down[..., None, :] + coef[:, 1, None] * h[..., None, :]
    apply = usable[..., None] & (kp[..., 2] > 0)
    kp[..., :2] += np.where(apply[..., None], delta, 0.0)
    return kp


def fit_coefficients(detected: np.ndarray, truth: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Least squares of (truth - detected) on (L u, h) per keypoint over frames where both are usable.

    detected, truth (T, 21, 3) pixels + conf -> (coefficients (21, 2), median |error| before/after (21, 2)).
    Trimmed least squares; a keypoint whose median error does not fall by 5 % keeps (0, 0).
    """
    down, h, usable = torso_axes(detected)
    coef = np.zeros((NUM_KEYPOINTS, 2))
    med = np.zeros((NUM_KEYPOINTS, 2))
    for j in range(NUM_KEYPOINTS):
        ok = usable & (detected[:, j, 2] > 0) & (truth[:, j, 2] > 0)
        if ok.sum() < 20:
            continue
        A = np.stack([down[ok], h[ok]], axis=-1).reshape(-1, 2)  # rows: x and y of each frame
        e = (truth[ok, j, :2] - detected[ok, j, :2]).reshape(-1)
        inl = np.ones(len(e), bool)
        for _ in range(3):  # trimmed least squares: swaps and gross misses do not pull the fit
            c = np.linalg.lstsq(A[inl], e[inl], rcond=None)[0]
            r = np.abs(e - A @ c)
            inl = r <= 2.5 * np.median(r)
        before, after = np.median(np.abs(e)), np.median(np.abs(e - A @ c))
        if after < 0.95 * before:  # keep only corrections that clearly help the typical frame
            coef[j] = c
        med[j] = [before, np.median(np.abs(e - A @ coef[j]))]
    return coef, med


def detect_raw(video: str) -> np.ndarray:
    """BlazePose's 21 keypoints (T, 21, 3) on every frame of a video, uncorrected (zeros: nobody found)."""
    from .blazepose_onnx import BlazePoseOnnxDetector
    from .video import iter_frames

    det = BlazePoseOnnxDetector()
    try:
        return np.stack([det(frame).kp2d for _, frame in iter_frames(video)])
    finally:
        det.close()


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description="Fit the BlazePose -> keypoint correction on rendered clips.")
    ap.add_argument(
        "--fit", required=True, help="a rendered folder (training.render.benchmark --split train)"
    )
    ap.add_argument("--out", default=str(ASSET))
    args = ap.parse_args(argv)
    from ..result import load_result

    det, tru = [], []
    for video in sorted(glob.glob(os.path.join(args.fit, "*.mp4"))):
        truth_file = video[:-4] + "_truth.npz"
        if not os.path.isfile(truth_file):
            continue
        truth = load_result(truth_file)
        kp = detect_raw(video)
        n = min(len(kp), truth.num_frames)
        keep = (kp[:n, :, 2].max(-1) > 0) & np.asarray(truth.valid, bool)[:n]
        det.append(kp[:n][keep])
        tru.append(np.asarray(truth.kp2d, np.float64)[:n][keep])
        print(f"{os.path.basename(video)}: {int(keep.sum())} frames with a person")
    if not det:
        print(f"no rendered clips with truth in {args.fit}")
        return 1
    detected = np.concatenate(det)
    coef, med = fit_coefficients(detected, np.concatenate(tru))
    table = {n: [round(float(a), 4), round(float(b), 4)] for n, (a, b) in zip(KEYPOINT_NAMES, coef)}
    with open(args.out, "w") as f:
        json.dump({"source": os.path.basename(os.path.abspath(args.fit)), "frames": int(len(detected)),
                   "coefficients": table}, f, indent=1)  # fmt: skip
    for n, (a, b), (m0, m1) in zip(KEYPOINT_NAMES, coef, med):
        print(f"{n:<15} a {a:+.3f} b {b:+.3f}  median |error| px {m0:.2f} -> {m1:.2f}")
    print(f"wrote {args.out} from {len(detected)} frames")
    return 0


if __name__ == "__main__":
    sys.exit(main())
