"""The summary of an import, kept as custom properties so that it survives saving the .blend.

On the import's collection: ``watch_frames``, ``watch_fps``, ``watch_seconds`` (time the import
took), ``watch_person_ratio`` (share of frames with the person found), ``watch_camera_motion``
('static' / 'rotating' / 'moving'), ``watch_camera_source`` (ESTIMATE, STATIC, GYRO, SCENE_CAMERA
or RESULT), ``watch_frame_end`` (last scene frame), ``watch_warnings`` (core.import_warnings, one a line), ``watch_armature``, ``watch_camera`` and, when the Result is on disk,
``watch_result_path``. The scene's ``watch_last_import`` names the latest import's collection.

The Result itself stays in memory for the session (:func:`remember_result`), so that the export
can write it even when it was never saved; after reopening a file it is read back from
``watch_result_path`` if there is one.
"""

from __future__ import annotations

import bpy

from ..core import result as result_io

SCENE_KEY = "watch_last_import"
_KEYS = (
    "frames",
    "fps",
    "seconds",
    "person_ratio",
    "camera_motion",
    "camera_source",
    "fov_deg",
    "focal_px",
    "warnings",
)
_RESULTS: dict[int, result_io.Result] = {}  # collection session_uid -> its Result (this session only)


def store(
    collection: bpy.types.Collection,
    armature: bpy.types.Object,
    camera: bpy.types.Object,
    result: result_io.Result,
    *,
    seconds: float,
    camera_source: str = "RESULT",
    result_path: str | None = None,
    frame_end: int | None = None,
    scene: bpy.types.Scene | None = None,
) -> dict:
    """Write the summary of ``result`` on ``collection`` and mark it as the scene's latest import."""
    s = result_io.result_summary(result)
    values = {
        "frames": int(s["frames"]),
        "fps": float(s["fps"]),
        "seconds": float(seconds),
        "person_ratio": float(s["person_ratio"]),
        "camera_motion": s["camera_motion"],
        "camera_source": str(camera_source),
        "fov_deg": float(s["fov_deg"]),
        "focal_px": float(s["focal_px"]),
    }
    for k, v in values.items():
        collection["watch_" + k] = v
    collection["watch_frame_end"] = int(frame_end if frame_end is not None else values["frames"])
    collection["watch_armature"] = armature.name
    collection["watch_camera"] = camera.name
    if result_path:
        collection["watch_result_path"] = bpy.path.abspath(result_path)
    from ..core import import_warnings

    warnings = import_warnings.warnings_of(result)
    collection["watch_warnings"] = "\n".join(warnings)
    (scene or bpy.context.scene)[SCENE_KEY] = collection.name
    remember_result(collection, result)
    return values


def remember_result(collection: bpy.types.Collection, result: result_io.Result) -> None:
    _RESULTS[collection.session_uid] = result


def result_of(collection: bpy.types.Collection) -> result_io.Result | None:
    """The Result behind an import: from this session's memory, else from ``watch_result_path``."""
    res = _RESULTS.get(collection.session_uid)
    if res is None and collection.get("watch_result_path"):
        import os

        path = collection["watch_result_path"]
        if os.path.isfile(path):
            res = result_io.load_result(path)
            _RESULTS[collection.session_uid] = res
    return res


def read(collection: bpy.types.Collection) -> dict:
    """The summary stored on a collection ({} when it is not a WATCH import)."""
    if "watch_frames" not in collection:
        return {}
    return {k: collection.get("watch_" + k) for k in _KEYS}


def last_import(scene: bpy.types.Scene | None = None) -> bpy.types.Collection | None:
    """The scene's latest WATCH import that still exists, else None."""
    scene = scene or bpy.context.scene
    coll = bpy.data.collections.get(scene.get(SCENE_KEY, ""))
    return coll if coll is not None and "watch_frames" in coll else None


def armature_of(collection: bpy.types.Collection) -> bpy.types.Object | None:
    obj = bpy.data.objects.get(collection.get("watch_armature", ""))
    return obj if obj is not None and obj.type == "ARMATURE" else None


def collection_of(obj: bpy.types.Object) -> bpy.types.Collection | None:
    """The WATCH import collection that holds ``obj`` (an armature, camera or body), else None."""
    for coll in obj.users_collection:
        if "watch_frames" in coll:
            return coll
    return None


def summary_lines(s: dict) -> list[str]:
    """Short lines for the sidebar panel."""
    if not s:
        return []
    lines = [
        f"{s['frames']} frames at {s['fps']:.3g} fps ({s['frames'] / s['fps']:.1f} s of video)",
        f"Person found in {100 * s['person_ratio']:.0f}% of frames",
        f"Camera: {s['camera_motion']} ({str(s['camera_source']).lower().replace('_', ' ')})",
    ]
    if s.get("fov_deg"):  # imports saved before the lens was summarised have none
        lines.append(f"Lens: {s['fov_deg']:.0f} deg horizontal ({s['focal_px']:.0f} px)")
    lines.append(f"Import took {s['seconds']:.1f} s")
    return lines + [f"Warning: {w}" for w in str(s.get("warnings") or "").split("\n") if w]
