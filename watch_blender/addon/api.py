"""The Python API: one call per job, the same ones the CLI command and the operators use.

    from watch_blender.addon import api      # or bl_ext.user_default.watch_blender.addon.api
    info = api.import_video("clip.mp4", out="clip.blend", fov_deg=60)
    info = api.import_result("clip_result.npz", video_path="clip.mp4", out="clip.blend", render="clip.png")

Both return a dict (names of what was made, frame range, paths written, seconds per step).
Options are core.import_options.ImportOptions fields, passed as keywords.
"""

from __future__ import annotations

import os
import time

import bpy

from ..core import errors, frames, progress
from ..core import import_options as options_mod
from ..core import result as result_io
from . import blender_output, export, import_summary, job_runner, outputs, preferences, scene_build

VIDEO_EXTENSIONS = (".mp4", ".mov", ".avi", ".mkv", ".webm", ".m4v", ".mpg", ".mpeg", ".mts", ".wmv")
PREVIEW_MAX_WIDTH = 320


def _smplx_path(mesh: str, path: str | None) -> str | None:
    if mesh == "SMPLX" and not path:
        path = preferences.smplx_model_path()
        if not path:
            raise errors.ModelFileError(
                "mesh 'SMPLX' needs your SMPL-X model file (.npz): set it in the WATCH add-on preferences "
                "or pass smplx_model_path=..."
            )
    return path


def _cancellable(
    progress_fn: progress.ProgressFn, cancel: progress.CancelToken | None
) -> progress.ProgressFn:
    """Every progress report is also a cancellation point (as in job_runner.Job)."""
    if cancel is None:
        return progress_fn

    def report(stage: str, fraction: float) -> None:
        progress_fn(stage, fraction)
        cancel.check()

    return report


def _finish(built, result, t0, timings, *, out, render, plan, progress_fn, result_path=None) -> dict:
    """Render and save into the plan's temporaries; the paths reported are the final ones."""
    info = built.summary()
    info.update(frames=result.num_frames, fps=result.fps, result_path=result_path)
    if "exports" in timings:
        info["exports"] = timings.pop("exports")
    if render:
        t = time.monotonic()
        render_preview(plan.temp(render))
        info["render"] = render
        timings["render"] = time.monotonic() - t
        progress_fn("render", 1.0)  # a cancellation point
    if out:
        t = time.monotonic()
        save_blend(plan.temp(out))
        info["blend"] = out
        timings["save"] = time.monotonic() - t
        progress_fn("save", 1.0)
    timings["total"] = time.monotonic() - t0
    info["seconds"] = {k: round(v, 3) for k, v in timings.items()}
    info["warnings"] = import_warnings(result)
    return info


def import_warnings(result: result_io.Result) -> list[str]:
    """What the user should know about an import's quality (core.import_warnings)."""
    from ..core import import_warnings

    return import_warnings.warnings_of(result)


def _plan_outputs(plan: outputs.Outputs, **paths) -> dict:
    """Check and reserve the outputs given as keyword (kind=path); -> kind: final path or None."""
    kinds = {
        "out": ((".blend",), "--out (.blend)"),
        "render": ((".png",), "--render (.png)"),
        "save_result": ((".npz",), "--save-result (.npz)"),
        "export_bvh": ((".bvh",), "--export-bvh (.bvh)"),
        "export_fbx": ((".fbx",), "--export-fbx (.fbx)"),
    }
    return {k: plan.add(v, *kinds[k]) if v else None for k, v in paths.items()}


def import_result(
    result: str | os.PathLike | result_io.Result,
    *,
    video_path: str | None = None,
    out: str | None = None,
    render: str | None = None,
    mesh: str = options_mod.ImportOptions.mesh,
    smplx_model_path: str | None = None,
    collection_name: str | None = None,
    progress_fn: progress.ProgressFn = progress.no_progress,
    cancel: progress.CancelToken | None = None,
    legacy_actions: bool | None = None,
    export_bvh: str | None = None,
    export_fbx: str | None = None,
    camera_source: str = "RESULT",
    seconds_before: float = 0.0,
    saved_as: str | None = None,
    empty_scene: bool = False,
    bvh_up: str = "Z",
    video_info=None,
    _outputs: outputs.Outputs | None = None,
) -> dict:
    """Build the scene of a Result (a .npz path or a Result) in the current Blender file.

    empty_scene: first replace the open file by an empty one (for a new .blend that should hold
    the import only); done after the Result has loaded, so a bad Result changes nothing.

    video_path: the source video for the camera background (default: the Result's ``source`` or a
    file of that name beside the .npz). out: save the .blend there. render: write a low-resolution
    Workbench preview PNG there (adds the default body mesh if ``mesh`` is 'NONE', since armatures
    do not render). export_bvh / export_fbx: also write the armature's motion there
    (addon.export; bvh_up 'Y' for the usual Y-up BVH axes). camera_source and seconds_before (time already spent, e.g. in the
    pipeline) go into the import's summary (addon.import_summary), and so does saved_as,
    the .npz that holds ``result`` when it is given as a Result. video_info: video_path's
    core.perception.video.probe_local_video when the caller has it (import_video: not probed again).

    Every output path is checked before anything else (addon.outputs): a folder, a wrong
    extension or an unwritable place fails at once; the files are written to temporaries and moved
    into place only when all of them were written, so a failure or a cancel writes nothing.
    ``info['warnings']`` lists what the user should know about the import's quality.
    """
    if _outputs is None:  # a job of its own: its outputs are checked now and committed at the end
        with outputs.Outputs() as plan:
            info = import_result(
                result, video_path=video_path, mesh=mesh, smplx_model_path=smplx_model_path,
                collection_name=collection_name, progress_fn=progress_fn, cancel=cancel,
                legacy_actions=legacy_actions, camera_source=camera_source, seconds_before=seconds_before,
                saved_as=saved_as, empty_scene=empty_scene, bvh_up=bvh_up, video_info=video_info,
                _outputs=plan,
                **_plan_outputs(plan, out=out, render=render, export_bvh=export_bvh, export_fbx=export_fbx),
            )  # fmt: skip
            plan.commit(cancel)
        return info
    plan = _outputs
    t0 = time.monotonic()
    progress_fn = _cancellable(progress_fn, cancel)
    exports = {k: v for k, v in (("bvh", export_bvh), ("fbx", export_fbx)) if v}
    result_path = None
    if not isinstance(result, result_io.Result):
        result_path = os.fspath(result)
        progress_fn("load result", 0.0)
        result = result_io.load_result(result_path)
    # VideoError for a bad video_path
    video = scene_build.resolve_video(result, video_path, result_path, info=video_info)
    if render and mesh == "NONE":
        mesh = "DEFAULT"
    if render and video is None:
        raise errors.VideoError(
            "--render needs the source video behind the body; pass its path (video_path / --video)."
        )
    t = time.monotonic()
    timings: dict = {}

    def summarise_and_export(built: scene_build.BuiltScene) -> None:
        import_summary.store(
            built.collection, built.armature, built.camera, result,
            seconds=seconds_before + time.monotonic() - t0, camera_source=camera_source,
            result_path=result_path or saved_as, frame_end=built.frame_end,
        )  # fmt: skip
        if exports:
            t_export = time.monotonic()
            export.export_motion(
                built.armature, bvh_up=bvh_up, **{k: plan.temp(v) for k, v in exports.items()}
            )
            timings["exports"] = dict(exports)
            timings["export"] = time.monotonic() - t_export
            progress_fn("export", 1.0)  # a cancellation point

    if empty_scene:
        bpy.ops.wm.read_homefile(use_empty=True)
    built = scene_build.build_scene(
        result,
        video_path=video,
        mesh=mesh,
        smplx_model_path=_smplx_path(mesh, smplx_model_path),
        parent_collection=collection_name,
        backdrop=bool(render),
        legacy_actions=legacy_actions,
        progress_fn=progress_fn,
        cancel=cancel,
        after_build=summarise_and_export,
    )
    timings["scene"] = time.monotonic() - t - timings.get("export", 0.0)
    return _finish(
        built, result, t0, timings, out=out, render=render, plan=plan, progress_fn=progress_fn,
        result_path=result_path,
    )  # fmt: skip


def analyse_video(
    path: str,
    options: options_mod.ImportOptions,
    progress_fn: progress.ProgressFn = progress.no_progress,
    cancel: progress.CancelToken | None = None,
    info=None,
) -> result_io.Result:
    """Video -> Result with the pipeline (no bpy involved; safe in a worker thread).

    info: the video's core.perception.video.probe_local_video when the caller has it (an import that
    also builds the scene probes the file once and passes it here and to import_result); else the
    file is checked and probed here, once, and the pipeline takes that probe.
    """
    from ..core.perception import video

    info = info if info is not None else video.probe_local_video(path, "video file")
    cancel = cancel or progress.CancelToken()
    return job_runner.run_pipeline(path, options.validate(), progress_fn, cancel, info=info)


def import_video(
    path: str | os.PathLike,
    *,
    out: str | None = None,
    render: str | None = None,
    save_result: str | None = None,
    result: str | None = None,
    export_bvh: str | None = None,
    export_fbx: str | None = None,
    progress_fn: progress.ProgressFn = progress.no_progress,
    cancel: progress.CancelToken | None = None,
    empty_scene: bool = False,
    bvh_up: str = "Z",
    **options,
) -> dict:
    """Video -> Result -> scene in the current Blender file.

    options: ImportOptions fields (frame_start, frame_end, focal_px, fov_deg, camera_motion,
    gyro_csv, mesh, smplx_model_path, foot_lock, pin_feet, camera_fusion, collection_name, person ...).
    save_result: also write the Result .npz there. result: use this Result .npz instead of running
    the pipeline (the video is then only the background). out / render / export_bvh / export_fbx /
    empty_scene: as in :func:`import_result`.
    ``threads`` defaults to the add-on preferences' CPU threads.
    """
    path = os.fspath(path)
    options.setdefault("threads", preferences.threads())
    opts = options_mod.ImportOptions.from_kwargs(**options)
    opts.smplx_model_path = _smplx_path(opts.mesh, opts.smplx_model_path)
    with outputs.Outputs() as plan:  # a bad output path fails now, not after the long analysis
        paths = _plan_outputs(
            plan,
            out=out,
            render=render,
            save_result=save_result,
            export_bvh=export_bvh,
            export_fbx=export_fbx,
        )
        if result is None:
            opts.validate()
        progress_fn = _cancellable(progress_fn, cancel)
        t0 = time.monotonic()
        video_info = None  # the video is probed once: here, when the pipeline reads it
        if result is not None:
            res = result_io.load_result(result)
        else:
            from ..core.perception import video

            video_info = video.probe_local_video(path, "video file")
            res = analyse_video(path, opts, progress_fn, cancel, info=video_info)
        timings = {"pipeline": time.monotonic() - t0}
        save_result = paths["save_result"]
        if save_result:
            result_io.save_result(plan.temp(save_result), res)
        info = import_result(
            res,
            video_path=path,
            out=paths["out"],
            render=paths["render"],
            mesh=opts.mesh,
            smplx_model_path=opts.smplx_model_path,
            collection_name=opts.collection_name,
            progress_fn=progress_fn,
            cancel=cancel,
            export_bvh=paths["export_bvh"],
            export_fbx=paths["export_fbx"],
            camera_source="RESULT" if result is not None else opts.camera_motion,
            seconds_before=timings["pipeline"],
            saved_as=save_result or result,
            empty_scene=empty_scene,
            bvh_up=bvh_up,
            video_info=video_info,
            _outputs=plan,
        )
        plan.commit(cancel)
    info["seconds"] = {**{k: round(v, 3) for k, v in timings.items()}, **info["seconds"]}
    info["seconds"]["total"] = round(time.monotonic() - t0, 3)
    info["result_path"] = save_result or result
    return info


def list_videos(folder: str) -> list[str]:
    """Video files directly inside ``folder``, sorted by name."""
    if not os.path.isdir(folder):
        raise errors.VideoError(f"'{folder}' is not a folder.")
    names = sorted(n for n in os.listdir(folder) if n.lower().endswith(VIDEO_EXTENSIONS))
    return [os.path.join(folder, n) for n in names]


def import_folder(
    folder: str,
    out_dir: str,
    *,
    output: str = "blend",
    render: bool = False,
    progress_fn: progress.ProgressFn = progress.no_progress,
    cancel: progress.CancelToken | None = None,
    **options,
) -> list[dict]:
    """Batch: every video in ``folder`` -> ``out_dir/<name>.blend`` (output='blend', each in a fresh
    empty file, with ``<name>.png`` previews if ``render``) or ``out_dir/<name>.npz`` (output='npz',
    Results only, Blender's file untouched). A failing video is reported in its entry
    (``error``) and the batch goes on."""
    if output not in ("blend", "npz"):
        raise errors.InputFormatError(f"output must be 'blend' or 'npz', got '{output}'.")
    if output == "blend" and not bpy.app.background:
        raise errors.InputFormatError(
            "A batch to .blend files replaces the open file for each video: run it headless "
            "(blender -b --command watch import FOLDER --out OUT), or choose output='npz'."
        )
    videos = list_videos(folder)
    if not videos:
        raise errors.VideoError(f"No video files ({', '.join(VIDEO_EXTENSIONS)}) in '{folder}'.")
    os.makedirs(out_dir, exist_ok=True)
    report = []
    for k, video in enumerate(videos):
        stem = os.path.splitext(os.path.basename(video))[0]
        sub = progress.scaled(progress_fn, k / len(videos), (k + 1) / len(videos))
        entry: dict = {"video": video}
        try:
            if output == "npz":
                opts = options_mod.ImportOptions.from_kwargs(**options)
                res = analyse_video(video, opts, sub, cancel)
                entry["result_path"] = result_io.save_result(os.path.join(out_dir, stem + ".npz"), res)
                entry["warnings"] = import_warnings(res)
            else:
                png = os.path.join(out_dir, stem + ".png") if render else None
                entry.update(
                    import_video(
                        video,
                        out=os.path.join(out_dir, stem + ".blend"),
                        render=png,
                        progress_fn=sub,
                        cancel=cancel,
                        empty_scene=True,
                        **options,
                    )  # fmt: skip
                )
        except errors.Cancelled:
            raise
        except errors.WatchError as e:
            entry["error"] = str(e)
        report.append(entry)
    return report


def save_blend(path: str) -> str:
    """Save the current file as a copy at ``path`` (the open file keeps its own path)."""
    path = os.path.abspath(path)
    os.makedirs(os.path.dirname(path), exist_ok=True)
    prefs = bpy.context.preferences.filepaths
    versions = prefs.save_version
    try:
        prefs.save_version = 0  # no 'x.blend1' backup beside an overwritten file
        with blender_output.filtered(stdout=blender_output.FILE_SAVED):  # the temporary's name
            bpy.ops.wm.save_as_mainfile(filepath=path, copy=True, check_existing=False)
    finally:
        prefs.save_version = versions
    return path


def render_preview(path: str, frame: int | None = None, max_width: int = PREVIEW_MAX_WIDTH) -> str:
    """Render one frame (default: the middle of the range) with Workbench at low resolution to a PNG.

    The render settings are restored afterwards, so a .blend saved later keeps the user's settings.
    """
    scene = bpy.context.scene
    if scene.camera is None:
        raise errors.InputFormatError("The scene has no camera to render a preview from.")
    r, shading, view = scene.render, scene.display.shading, scene.view_settings
    saved = (r.engine, r.resolution_percentage, r.filepath, r.image_settings.file_format, shading.color_type,
             shading.light, view.view_transform, scene.frame_current)  # fmt: skip
    try:
        r.engine = "BLENDER_WORKBENCH"
        r.resolution_percentage = max(1, min(100, int(100 * max_width / max(1, r.resolution_x))))
        r.image_settings.file_format = "PNG"
        shading.color_type = "TEXTURE"
        shading.light = "STUDIO"
        view.view_transform = "Standard"  # AgX would wash out the video plate
        scene.frame_set(frame if frame is not None else (scene.frame_start + scene.frame_end) // 2)
        path = os.path.abspath(path)
        os.makedirs(os.path.dirname(path), exist_ok=True)
        r.filepath = path
        with blender_output.filtered(
            stdout=blender_output.RENDER_SAVED, stderr=(blender_output.EGL_PROBING,)
        ):
            bpy.ops.render.render(write_still=True)
    finally:
        (r.engine, r.resolution_percentage, r.filepath, r.image_settings.file_format, shading.color_type,
         shading.light, view.view_transform, frame_current) = saved  # fmt: skip
        scene.frame_set(frame_current)
    return path


def scene_camera_track(camera_obj, frame_count: int, first_scene_frame: int = 1):
    """An existing camera's animation as W poses, one per imported frame (for camera_motion='SCENE_CAMERA').

    -> (R_cam (T,3,3) camera-to-W, c (T,3) in W), sampled at scene frames first_scene_frame.. .
    """
    import numpy as np

    scene = bpy.context.scene
    keep = scene.frame_current
    R, c = [], []
    try:
        for f in range(first_scene_frame, first_scene_frame + frame_count):
            scene.frame_set(f)
            m = np.array(camera_obj.matrix_world)
            rot = m[:3, :3] / np.linalg.norm(m[:3, :3], axis=0)
            R.append(rot)
            c.append(m[:3, 3])
    finally:
        scene.frame_set(keep)
    return frames.camera_blender_to_w(np.array(R), np.array(c))


__all__ = [
    "import_video", "import_result", "import_folder", "analyse_video", "render_preview", "save_blend",
    "scene_camera_track", "list_videos",
]  # fmt: skip
