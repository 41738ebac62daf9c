"""The product's perception stage on one video, cached as a flat .npz so that further models, rows
and post-processes cost only the network (the detector-in-the-loop training windows, the rendered
benchmark and the real-video harness). ``observe_clip``: one clip of a rendered folder, cached as
``<folder>/observations/<clip>.npz``."""

from __future__ import annotations

import os
import time

import numpy as np

from watch_blender.core.errors import NoPersonError
from watch_blender.core.import_options import ImportOptions

# 2: the camera stage's essential-model bar (core.perception.camera_motion._MIN_ESSENTIAL_TRACKS);
# caches of another format (1: none stated) were made by another front end and are made again
CACHE_FORMAT = 2


def observations_to_arrays(o) -> dict[str, np.ndarray]:
    """core.perception.frontend.Observations -> the flat arrays that core.model.predict reads."""
    return {
        "fps": np.float64(o.fps), "frame_index": o.frame_index, "image_size": np.asarray(o.image_size),
        "focal_px": np.float64(o.focal_px), "kp2d": o.kp2d, "box": o.box, "lm3d": o.lm3d,
        "lm3d_valid": o.lm3d_valid, "person_valid": o.person_valid, "cam_dR": o.camera.dR,
        "trans_dir": o.camera.trans_dir, "trans_valid": o.camera.trans_valid,
        "focal_guessed": np.bool_(o.focal_guessed), "format": np.int64(CACHE_FORMAT),
    }  # fmt: skip


def cached_observations(
    video: str, cache: str, refresh: bool = False
) -> tuple[dict[str, np.ndarray] | None, float]:
    """(flat observations, seconds the front end took) of ``video`` with the add-on's default
    options, read from ``cache`` (.npz) when it is there in this ``CACHE_FORMAT``; (None, seconds)
    when nobody is found."""
    if os.path.isfile(cache) and not refresh:
        with np.load(cache, allow_pickle=False) as z:
            obs = {k: z[k] for k in z.files}
        if int(obs.get("format", 1)) == CACHE_FORMAT:  # an older cache is made again
            return obs, float(obs.pop("seconds"))
    from watch_blender.core.pipeline import observe

    t0 = time.perf_counter()
    try:
        o = observe(video, ImportOptions())
    except NoPersonError:
        return None, time.perf_counter() - t0
    seconds = time.perf_counter() - t0
    obs = observations_to_arrays(o)
    os.makedirs(os.path.dirname(os.path.abspath(cache)), exist_ok=True)
    tmp = cache[:-4] + ".tmp.npz"
    np.savez_compressed(tmp, seconds=np.float64(seconds), **obs)
    os.replace(tmp, cache)
    return obs, seconds


def observe_clip(
    bench_dir: str, clip: dict, refresh: bool = False
) -> tuple[dict[str, np.ndarray] | None, float]:
    """The product's perception stage on one clip's video (cached) -> (flat observations, seconds taken);
    None (not cached) when the front end finds no person in the clip."""
    cache = os.path.join(bench_dir, "observations", clip["name"] + ".npz")
    return cached_observations(os.path.join(bench_dir, clip["video"]), cache, refresh)
