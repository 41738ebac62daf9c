"""Render one motion clip with bpy: the CC0 default body driven by the clip through the project's
own SMPL-X armature, on a textured ground inside textured walls, filmed by a known camera, to an
H.264 .mp4; the ground truth is saved beside it as a Result .npz (``<stem>_truth.npz``).

The scene is the one the add-on builds from a Result (watch_blender.addon.scene_build.build_scene with
the DEFAULT mesh: armature, Armature-modifier skin, keyframed camera), so the pixels and the truth
come from the same arrays. What this module adds: clothes and skin colours per body part, the
ground and backdrop, lighting, and the video output. bpy (and watch_blender.addon) are imported inside
functions only. Workbench (needs libegl1; software GL here) renders 640x360 at ~3-11 frames/s and
1280x720 at ~1-2 frames/s on the shared 2-core machine with antialiasing off; Cycles (CPU, few
samples) is the slow, more photographic option. A render cannot be cancelled half-way (Blender's
animation render is one call): the CancelToken is checked before and after it.
"""

from __future__ import annotations

import os
import time
from dataclasses import dataclass

import numpy as np

from watch_blender.core.errors import Cancelled, InputFormatError
from watch_blender.core.progress import CancelToken, ProgressFn, no_progress
from watch_blender.core.result import Result, save_result
from watch_blender.core.skeleton import JOINT_INDEX, NUM_JOINTS

from .clip_truth import ClipMotion, anchored, at_fps, truth_result
from .materials import new_image, textured_material
from .textures import flat_texture, tracking_texture

STUDIO_LIGHTS = ("Default", "basic.sl", "outdoor.sl", "paint.sl", "studio.sl")
SKIN_TONES = (
    (0.96, 0.80, 0.69), (0.89, 0.69, 0.56), (0.78, 0.57, 0.42), (0.62, 0.42, 0.29), (0.45, 0.29, 0.19),
    (0.30, 0.19, 0.13),
)  # fmt: skip
HAIR = ((0.05, 0.04, 0.03), (0.22, 0.13, 0.07), (0.45, 0.30, 0.15), (0.70, 0.58, 0.38), (0.5, 0.5, 0.5))
SHOES = ((0.05, 0.05, 0.05), (0.9, 0.9, 0.9), (0.35, 0.2, 0.1), (0.15, 0.15, 0.3))
PARTS = ("skin", "hair", "shirt", "sleeve", "trousers", "shin", "shoes")

# which body part a joint's bone covers (the bone of joint j is the segment from j to its child)
_SHIRT_JOINTS = (
    "spine1",
    "spine2",
    "spine3",
    "left_collar",
    "right_collar",
    "left_shoulder",
    "right_shoulder",
)
_TROUSER_JOINTS = ("pelvis", "left_hip", "right_hip")


def truth_path(video_path: str) -> str:
    """Where the ground truth of ``video_path`` goes: ``<stem>_truth.npz`` beside it."""
    return os.path.splitext(video_path)[0] + "_truth.npz"


@dataclass(frozen=True)
class Look:
    """Everything about a clip's appearance that is not geometry (colours are linear RGB in [0, 1])."""

    skin: tuple[float, float, float] = SKIN_TONES[1]
    hair: tuple[float, float, float] = HAIR[0]
    shirt: tuple[float, float, float] = (0.15, 0.35, 0.75)
    trousers: tuple[float, float, float] = (0.22, 0.22, 0.28)
    shoes: tuple[float, float, float] = SHOES[0]
    long_sleeves: bool = True
    shorts: bool = False
    texture_seed: int = 0
    texture_saturation: float = 0.6  # 1 = the raw tracking texture; lower looks more like a real floor
    texture_brightness: float = 1.1
    tile_m: float = 3.0  # the ground and wall textures repeat every tile_m metres
    studio_light: str = "Default"
    light_rotation: float = 0.0  # radians about the vertical
    shadows: bool = False  # Workbench shadows: the walls shade much of the floor, and frames take 2x as long
    shadow_intensity: float = 0.5
    exposure: float = 0.5  # stops; Workbench's studio lights leave the floor dim
    sky: tuple[float, float, float] = (0.55, 0.65, 0.8)


def _colour(rng: np.random.Generator) -> tuple[float, float, float]:
    """A clothes colour: any hue, mid saturation and value (neither neon nor black)."""
    import colorsys

    rgb = colorsys.hsv_to_rgb(rng.random(), rng.uniform(0.15, 0.8), rng.uniform(0.2, 0.85))
    return tuple(float(v) for v in rgb)


def sample_look(rng: np.random.Generator) -> Look:
    """A random Look: skin tone, hair, clothes, floor and wall textures, studio light and shadows."""

    def pick(options):
        return tuple(float(v) for v in options[int(rng.integers(len(options)))])

    return Look(
        skin=pick(SKIN_TONES),
        hair=pick(HAIR),
        shirt=_colour(rng),
        trousers=_colour(rng),
        shoes=pick(SHOES),
        long_sleeves=bool(rng.random() < 0.6),
        shorts=bool(rng.random() < 0.25),
        texture_seed=int(rng.integers(1 << 30)),
        texture_saturation=float(rng.uniform(0.3, 0.8)),
        texture_brightness=float(rng.uniform(0.9, 1.3)),
        tile_m=float(rng.uniform(2.0, 5.0)),
        studio_light=STUDIO_LIGHTS[int(rng.integers(len(STUDIO_LIGHTS)))],
        light_rotation=float(rng.uniform(-np.pi, np.pi)),
        shadows=bool(rng.random() < 0.15),
        shadow_intensity=float(rng.uniform(0.3, 0.7)),
        exposure=float(rng.uniform(0.2, 0.9)),
        sky=tuple(float(v) for v in np.clip(np.array([0.55, 0.65, 0.8]) + rng.normal(0, 0.08, 3), 0, 1)),
    )


@dataclass(frozen=True)
class RenderSettings:
    """How to render: engine 'WORKBENCH' (fast) or 'CYCLES' (CPU, ``samples`` per pixel);
    ``antialias`` Workbench's render_aa ('OFF', 'FXAA', '5', '8', ...: on software GL 'OFF' is 3-5x
    faster); ``shadows`` Workbench shadows (None: as the Look says; they double the frame time);
    ``crf`` Blender's H.264 quality preset name."""

    engine: str = "WORKBENCH"
    samples: int = 16
    antialias: str = "OFF"
    shadows: bool | None = None
    crf: str = "MEDIUM"
    preset: str = "GOOD"
    texture_px: int = 1024


@dataclass
class RenderStats:
    """What one render cost: frames, seconds spent in the renderer (and building the scene)."""

    frames: int
    render_s: float
    build_s: float
    video_bytes: int = 0

    @property
    def fps(self) -> float:
        """Rendered frames per second of wall time, scene building excluded."""
        return self.frames / max(self.render_s, 1e-9)


def face_parts(look: Look) -> np.ndarray:
    """(F,) index into PARTS for every triangle of the default body.

    A triangle takes the body part of the joint that carries most of its skin weight; the hair is
    the head's skin above the eyes and at the back of the head.
    """
    from watch_blender.core.default_body import load_default_body

    b = load_default_body()
    F = len(b.faces)
    w = np.zeros((F, NUM_JOINTS))
    for k in range(3):
        v = b.faces[:, k]
        np.add.at(
            w,
            (np.repeat(np.arange(F), b.joint_index.shape[1]), b.joint_index[v].ravel()),
            b.joint_weight[v].ravel(),
        )
    joint = np.argmax(w, axis=1)
    part = np.zeros(F, np.int64)
    J = JOINT_INDEX

    def is_in(names):
        return np.isin(joint, [J[n] for n in names])

    part[is_in(_SHIRT_JOINTS)] = PARTS.index("shirt")
    part[is_in(("left_elbow", "right_elbow"))] = PARTS.index("sleeve" if look.long_sleeves else "skin")
    part[is_in(_TROUSER_JOINTS)] = PARTS.index("trousers")
    part[is_in(("left_knee", "right_knee"))] = PARTS.index("skin" if look.shorts else "shin")
    part[is_in(("left_ankle", "right_ankle", "left_foot", "right_foot"))] = PARTS.index("shoes")
    centre = b.vertices[b.faces].mean(axis=1)
    eye_y = b.rest_joints[[J["left_eye_smplhf"], J["right_eye_smplhf"]], 1].mean()
    head_z = b.rest_joints[J["head"], 2]
    head = is_in(("head", "jaw", "left_eye_smplhf", "right_eye_smplhf"))
    hair = head & (
        (centre[:, 1] > eye_y + 0.035) | ((centre[:, 2] < head_z - 0.02) & (centre[:, 1] > eye_y - 0.07))
    )
    part[hair] = PARTS.index("hair")
    return part


def _part_colours(look: Look) -> dict[str, tuple[float, float, float]]:
    return {
        "skin": look.skin, "hair": look.hair, "shirt": look.shirt, "sleeve": look.shirt,
        "trousers": look.trousers, "shin": look.trousers, "shoes": look.shoes,
    }  # fmt: skip


def _dress_body(bpy, body_obj, look: Look) -> None:
    colours = _part_colours(look)
    mesh = body_obj.data
    for name in PARTS:
        img = new_image(bpy, f"watch_{name}", flat_texture(colours[name], size=4))
        mesh.materials.append(textured_material(bpy, f"watch_{name}", img, closest=True))
    mesh.polygons.foreach_set("material_index", face_parts(look).astype(np.int32))
    mesh.update()


def _muted_texture(look: Look, seed: int, size: int) -> np.ndarray:
    """The tracking texture, desaturated and brightened per the Look, mirrored into a seamless tile."""
    half = tracking_texture(size // 2, seed=seed)
    tex = np.concatenate(
        [np.concatenate([half, half[:, ::-1]], 1), np.concatenate([half[::-1], half[::-1, ::-1]], 1)]
    )
    grey = tex.mean(axis=-1, keepdims=True)
    tex = grey + look.texture_saturation * (tex - grey)
    return np.clip(tex * look.texture_brightness, 0.0, 1.0).astype(np.float32)


def _plane(bpy, name: str, corners_w: np.ndarray, uv: np.ndarray, material, collection):
    from watch_blender.core.frames import points_w_to_b

    mesh = bpy.data.meshes.new(name)
    mesh.from_pydata(points_w_to_b(corners_w).tolist(), [], [(0, 1, 2, 3)])
    layer = mesh.uv_layers.new(name="UVMap")
    layer.data.foreach_set("uv", np.asarray(uv, np.float32).ravel())
    mesh.materials.append(material)
    mesh.update()
    obj = bpy.data.objects.new(name, mesh)
    collection.objects.link(obj)
    return obj


def stage_bounds(result: Result, margin: float = 6.0) -> tuple[float, float, float, float]:
    """(x0, x1, z0, z1) in W of the box that holds the pelvis and camera paths plus ``margin`` metres."""
    pts = np.concatenate([result.pelvis_w, result.cam_t])
    return (
        float(pts[:, 0].min() - margin), float(pts[:, 0].max() + margin),
        float(pts[:, 2].min() - margin), float(pts[:, 2].max() + margin),
    )  # fmt: skip


def _build_stage(bpy, result: Result, floor_y: float, look: Look, texture_px: int, collection) -> None:
    """Textured ground at y = floor_y and four textured walls around the action (W, y down); the
    walls' texture is twice as coarse (they are seen from further away)."""
    x0, x1, z0, z1 = stage_bounds(result)
    top = floor_y - 6.0  # walls 6 m high
    t = look.tile_m
    ground = np.array([[x0, floor_y, z0], [x1, floor_y, z0], [x1, floor_y, z1], [x0, floor_y, z1]])
    img = new_image(bpy, "watch_ground", _muted_texture(look, look.texture_seed, texture_px))
    uv = ground[:, [0, 2]] / t
    _plane(bpy, "watch_ground", ground, uv, textured_material(bpy, "watch_ground", img), collection)
    walls = {
        "north": ((x0, z1), (x1, z1)), "east": ((x1, z1), (x1, z0)),
        "south": ((x1, z0), (x0, z0)), "west": ((x0, z0), (x0, z1)),
    }  # fmt: skip
    for k, (name, ((ax, az), (bx, bz))) in enumerate(walls.items()):
        corners = np.array([[ax, floor_y, az], [bx, floor_y, bz], [bx, top, bz], [ax, top, az]])
        length = float(np.hypot(bx - ax, bz - az))
        uv = np.array([[0.0, 0.0], [length, 0.0], [length, floor_y - top], [0.0, floor_y - top]]) / (2.0 * t)
        tex = _muted_texture(look, look.texture_seed + 1 + k, texture_px)
        img = new_image(bpy, f"watch_wall_{name}", tex)
        _plane(
            bpy,
            f"watch_wall_{name}",
            corners,
            uv,
            textured_material(bpy, f"watch_wall_{name}", img),
            collection,
        )


def _set_engine(bpy, scene, look: Look, settings: RenderSettings) -> None:
    scene.view_settings.view_transform = "Standard"
    scene.view_settings.exposure = look.exposure
    world = bpy.data.worlds.new("watch_world")
    world.color = look.sky
    scene.world = world
    if settings.engine == "WORKBENCH":
        scene.render.engine = "BLENDER_WORKBENCH"
        sh = scene.display.shading
        sh.light = "STUDIO"
        sh.studio_light = look.studio_light
        sh.use_world_space_lighting = True
        sh.studiolight_rotate_z = look.light_rotation
        sh.color_type = "TEXTURE"
        sh.show_shadows = look.shadows if settings.shadows is None else bool(settings.shadows)
        sh.shadow_intensity = look.shadow_intensity
        sh.show_cavity = False
        sh.show_specular_highlight = True
        a = look.light_rotation
        scene.display.light_direction = (float(np.cos(a)) * 0.5, float(np.sin(a)) * 0.5, 0.7)
        scene.display.render_aa = settings.antialias
    elif settings.engine == "CYCLES":
        scene.render.engine = "CYCLES"
        scene.cycles.device = "CPU"
        scene.cycles.samples = int(settings.samples)
        scene.cycles.use_denoising = False
        world.use_nodes = True
        bg = world.node_tree.nodes.get("Background")
        if bg is not None:
            bg.inputs["Color"].default_value = (*look.sky, 1.0)
            bg.inputs["Strength"].default_value = 1.0
        sun = bpy.data.objects.new("watch_sun", bpy.data.lights.new("watch_sun", "SUN"))
        sun.data.energy = 3.0
        sun.rotation_euler = (0.7, 0.0, look.light_rotation)
        scene.collection.objects.link(sun)
    else:
        raise InputFormatError(f"engine must be 'WORKBENCH' or 'CYCLES', got {settings.engine!r}.")


def _set_video_output(scene, path: str, fps: float, settings: RenderSettings) -> None:
    r = scene.render
    im = r.image_settings
    if hasattr(im, "media_type"):  # Blender 5.0: choose video before the FFMPEG file format
        im.media_type = "VIDEO"
    im.file_format = "FFMPEG"
    r.ffmpeg.format = "MPEG4"
    r.ffmpeg.codec = "H264"
    r.ffmpeg.constant_rate_factor = settings.crf
    r.ffmpeg.ffmpeg_preset = settings.preset
    r.ffmpeg.gopsize = max(1, int(round(fps)))  # a key frame every second: cheap seeking
    r.ffmpeg.audio_codec = "NONE"
    r.use_file_extension = False
    r.filepath = path


def render_result(
    result: Result,
    out_path: str,
    floor_y: float,
    look: Look | None = None,
    settings: RenderSettings | None = None,
    show_body: bool = True,
    progress: ProgressFn = no_progress,
) -> RenderStats:
    """Render the scene of a ground-truth Result to an H.264 ``out_path`` (.mp4), one frame per row.

    The current Blender file is replaced by an empty one. ``floor_y``: the ground's height in the
    Result's W (y down). ``show_body`` False renders the empty stage (tests use it as a plate).
    """
    import bpy

    from watch_blender.addon.scene_build import build_scene

    look = look or Look()
    settings = settings or RenderSettings()
    if not out_path.lower().endswith(".mp4"):
        raise InputFormatError(f"The rendered video must be an .mp4 file, got '{out_path}'.")
    t0 = time.perf_counter()
    bpy.ops.wm.read_factory_settings(use_empty=True)
    scene = bpy.context.scene
    built = build_scene(result, mesh="DEFAULT")
    _dress_body(bpy, built.body, look)
    built.body.hide_render = not show_body
    _build_stage(bpy, result, floor_y, look, settings.texture_px, built.collection)
    _set_engine(bpy, scene, look, settings)
    _set_video_output(scene, out_path, result.fps, settings)
    build_s = time.perf_counter() - t0

    n = result.num_frames
    done = [0]

    def on_frame(*_args) -> None:
        done[0] += 1
        progress("render", done[0] / n)

    bpy.app.handlers.render_post.append(on_frame)
    t1 = time.perf_counter()
    try:
        bpy.ops.render.render(animation=True)
    finally:
        bpy.app.handlers.render_post.remove(on_frame)
    render_s = time.perf_counter() - t1
    if not os.path.isfile(out_path) or os.path.getsize(out_path) == 0:
        raise RuntimeError(f"Blender did not write the video '{out_path}' (FFMPEG output failed).")
    return RenderStats(n, render_s, build_s, os.path.getsize(out_path))


def render_clip(
    motion: ClipMotion,
    cam_R: np.ndarray,
    cam_t: np.ndarray,
    focal_px: float,
    image_size: tuple[int, int],
    out_path: str,
    fps: float | None = None,
    look: Look | None = None,
    settings: RenderSettings | None = None,
    progress: ProgressFn = no_progress,
    cancel: CancelToken | None = None,
) -> tuple[Result, RenderStats]:
    """Film ``motion`` with the camera ``cam_R (T, 3, 3), cam_t (T, 3)`` (W, at motion.fps) and write
    ``out_path`` (.mp4) plus its ground truth ``<stem>_truth.npz`` (a Result).

    fps: the video's rate (default motion.fps); motion and camera are resampled to it (slerp and
    linear). The world is re-anchored to the frame-0 camera first (clip_truth.anchored). Files are
    written under temporary names and renamed at the end, so an interrupted render leaves no
    half-written clip behind. -> (the truth Result, render statistics).
    """
    cancel = cancel or CancelToken()
    if motion.num_frames < 2:
        raise InputFormatError(f"A clip needs at least 2 frames to render, got {motion.num_frames}.")
    cam_R, cam_t = np.asarray(cam_R, np.float64), np.asarray(cam_t, np.float64)
    if fps is not None and abs(float(fps) - motion.fps) > 1e-9:
        motion, cam_R, cam_t = at_fps(motion, cam_R, cam_t, float(fps))
    motion, cam_R, cam_t = anchored(motion, cam_R, cam_t)
    W, H = (int(v) for v in image_size)
    if W % 2 or H % 2:
        raise InputFormatError(f"H.264 needs an even image size, got {W}x{H}.")
    truth = truth_result(motion, cam_R, cam_t, focal_px, (W, H), os.path.basename(out_path))
    cancel.check()
    out_dir = os.path.dirname(os.path.abspath(out_path))
    os.makedirs(out_dir, exist_ok=True)
    tmp_video = os.path.join(out_dir, f".partial-{os.getpid()}-{os.path.basename(out_path)}")
    try:
        stats = render_result(truth, tmp_video, motion.floor_y, look, settings, progress=progress)
        if cancel.cancelled:
            raise Cancelled("Rendering was cancelled.")
        save_result(truth_path(out_path), truth)
        os.replace(tmp_video, out_path)
    finally:
        if os.path.exists(tmp_video):
            os.remove(tmp_video)
    return truth, stats
