"""A textured box room with bpy: lights, an optional mesh moved by per-frame vertices, and a camera
on a known path in W. Tests and benchmarks film it for ground truth on real pixels (the camera
and the detector); training/render/clip_render.py is the other renderer, of a motion clip on the
product's armature and body, for the rendered benchmark and the sample video.

The camera is the product's (watch_blender.addon.scene_build.add_camera, keyed along the path),
so both renderers and an import make the same lens from a focal length. bpy is imported inside
functions only. Rendering runs Workbench (fast; needs libegl1) or Cycles CPU. Frames are rendered
one by one to PNG and read back (render_room_frames), or written to a video with OpenCV
(render_room_clip: ``mp4v`` by default; ``MJPG`` in .avi for near-lossless test clips).
"""

from __future__ import annotations

import os
import tempfile
from collections.abc import Iterator
from dataclasses import dataclass, field

import cv2
import numpy as np

from watch_blender.core.frames import points_w_to_b

from .materials import new_image, textured_material
from .textures import flat_texture, tracking_texture

ROOM_CLIP_END = 200.0  # metres: the room is 16 m across; the depth buffer's range, kept as rendered


@dataclass
class RoomSpec:
    """A box room in W around the origin: floor at ``floor_y`` (Y down), ceiling at ``ceiling_y``,
    walls at x = +-half_x and z = +-half_z. Texture repeats every ``tile_m`` metres."""

    half_x: float = 8.0
    half_z: float = 8.0
    floor_y: float = 1.5
    ceiling_y: float = -4.0
    tile_m: float = 4.0
    texture_px: int = 1024
    seed: int = 0


@dataclass
class BodySpec:
    """A mesh animated by per-frame vertices in W: vertices (T, V, 3) or (V, 3), faces (F, 3).

    ``strip_v`` (V,) in [0, 1] indexes a vertical colour strip (0 = top: skin, shirt, trousers,
    shoes at 1) so the figure looks clothed; None gives uniform skin.
    """

    vertices: np.ndarray
    faces: np.ndarray
    strip_v: np.ndarray | None = None


@dataclass
class RenderedClip:
    """What was rendered and its ground truth (W frame, OpenCV camera convention)."""

    path: str
    fps: float
    image_size: tuple[int, int]
    focal_px: float
    R_cam: np.ndarray  # (T, 3, 3) camera-to-world
    c: np.ndarray  # (T, 3) camera centres
    extra: dict = field(default_factory=dict)

    def save_ground_truth(self, path: str) -> None:
        np.savez(
            path, R_cam=self.R_cam, c=self.c, focal_px=self.focal_px, fps=self.fps, image_size=self.image_size
        )


def _clothes_strip() -> np.ndarray:
    strip = np.zeros((64, 4, 3), np.float32)
    strip[:10] = (0.85, 0.64, 0.52)  # head and neck: skin
    strip[10:30] = (0.15, 0.35, 0.75)  # shirt
    strip[30:58] = (0.22, 0.22, 0.28)  # trousers
    strip[58:] = (0.08, 0.06, 0.05)  # shoes
    return strip


def _mesh_object(bpy, name: str, verts_w: np.ndarray, faces: np.ndarray, uv: np.ndarray | None, material):
    mesh = bpy.data.meshes.new(name)
    mesh.from_pydata(points_w_to_b(verts_w).tolist(), [], np.asarray(faces, int).tolist())
    if uv is not None:
        layer = mesh.uv_layers.new(name="UVMap")
        loop_vert = np.zeros(len(mesh.loops), np.int64)
        mesh.loops.foreach_get("vertex_index", loop_vert)
        layer.data.foreach_set("uv", np.asarray(uv, np.float32)[loop_vert].ravel())
    mesh.materials.append(material)
    mesh.update()
    obj = bpy.data.objects.new(name, mesh)
    bpy.context.scene.collection.objects.link(obj)
    return obj


def _grid(corner: np.ndarray, e1: np.ndarray, e2: np.ndarray, n1: int, n2: int, tile: float):
    """A quad grid corner + i/n1 e1 + j/n2 e2 with UVs in metres / tile (repeating texture)."""
    i, j = np.meshgrid(np.arange(n1 + 1), np.arange(n2 + 1), indexing="ij")
    a, b = i / n1, j / n2
    verts = corner + a[..., None] * e1 + b[..., None] * e2
    uv = np.stack([a * np.linalg.norm(e1), b * np.linalg.norm(e2)], -1) / tile
    idx = np.arange((n1 + 1) * (n2 + 1)).reshape(n1 + 1, n2 + 1)
    quads = np.stack([idx[:-1, :-1], idx[1:, :-1], idx[1:, 1:], idx[:-1, 1:]], -1).reshape(-1, 4)
    return verts.reshape(-1, 3), quads, uv.reshape(-1, 2)


def _room(bpy, spec: RoomSpec) -> None:
    hx, hz, fy, cy = spec.half_x, spec.half_z, spec.floor_y, spec.ceiling_y
    h = fy - cy
    planes = {
        "floor": ((-hx, fy, -hz), (2 * hx, 0, 0), (0, 0, 2 * hz)),
        "ceiling": ((-hx, cy, -hz), (0, 0, 2 * hz), (2 * hx, 0, 0)),
        "wall_front": ((-hx, cy, hz), (2 * hx, 0, 0), (0, h, 0)),
        "wall_back": ((hx, cy, -hz), (-2 * hx, 0, 0), (0, h, 0)),
        "wall_left": ((-hx, cy, -hz), (0, 0, 2 * hz), (0, h, 0)),
        "wall_right": ((hx, cy, hz), (0, 0, -2 * hz), (0, h, 0)),
    }
    for k, (name, (corner, e1, e2)) in enumerate(planes.items()):
        img = new_image(bpy, f"tex_{name}", tracking_texture(spec.texture_px, seed=spec.seed + k))
        mat = textured_material(bpy, f"mat_{name}", img)
        v, q, uv = _grid(
            np.asarray(corner, float), np.asarray(e1, float), np.asarray(e2, float), 4, 4, spec.tile_m
        )
        _mesh_object(bpy, name, v, q, uv, mat)


def stage_room(
    R_cam: np.ndarray,
    c: np.ndarray,
    focal_px: float,
    width: int,
    height: int,
    fps: float = 30.0,
    room: RoomSpec | None = None,
    body: BodySpec | None = None,
    engine: str = "WORKBENCH",
    lighting: str = "STUDIO",
    samples: int = 8,
    antialias: str = "5",
):
    """Reset bpy to an empty scene and build the room, an optional body, and the camera keyed along
    ``R_cam (T, 3, 3)`` (camera-to-W), ``c (T, 3)`` at scene frames 1..T.

    Returns ``(scene, camera_object, body_object or None)``; the body shows its frame-0 vertices
    (render_room_frames sets the others). ``lighting`` is Workbench's 'STUDIO' (shaded, for
    bodies) or 'FLAT' (pure texture colours).
    """
    import bpy

    from watch_blender.addon.scene_build import add_camera

    R_cam = np.asarray(R_cam, np.float64)
    c = np.asarray(c, np.float64)
    bpy.ops.wm.read_factory_settings(use_empty=True)
    scene = bpy.context.scene
    scene.render.resolution_x, scene.render.resolution_y = int(width), int(height)
    scene.render.resolution_percentage = 100
    scene.render.fps = int(round(fps))
    scene.render.fps_base = scene.render.fps / float(fps)
    scene.render.image_settings.file_format = "PNG"
    scene.render.image_settings.color_mode = "RGB"
    scene.view_settings.view_transform = "Standard"
    if engine == "WORKBENCH":
        scene.render.engine = "BLENDER_WORKBENCH"
        scene.display.shading.light = lighting
        scene.display.shading.color_type = "TEXTURE"
        scene.display.render_aa = antialias  # samples per pixel; "OFF" is 4x faster but aliases
    elif engine == "CYCLES":
        scene.render.engine = "CYCLES"
        scene.cycles.device = "CPU"
        scene.cycles.samples = samples
        scene.world = bpy.data.worlds.new("world")
        scene.world.color = (0.8, 0.8, 0.8)
        sun = bpy.data.objects.new("sun", bpy.data.lights.new("sun", "SUN"))
        sun.data.energy = 3.0
        sun.rotation_euler = (0.6, 0.2, 0.4)
        scene.collection.objects.link(sun)
    else:
        raise ValueError(f"engine must be 'WORKBENCH' or 'CYCLES', got {engine!r}")

    _room(bpy, room or RoomSpec())

    frames = np.arange(1, len(R_cam) + 1, dtype=np.float64)
    cam = add_camera("camera", focal_px, width, R_cam, c, frames, scene.collection, clip_end=ROOM_CLIP_END)
    scene.camera = cam

    body_obj = None
    if body is not None:
        verts = np.asarray(body.vertices, np.float64)
        first = verts[0] if verts.ndim == 3 else verts
        if body.strip_v is None:
            img = new_image(bpy, "tex_body", flat_texture((0.85, 0.64, 0.52)))
            uv = np.full((len(first), 2), 0.5)
        else:
            img = new_image(bpy, "tex_body", _clothes_strip())
            uv = np.stack([np.full(len(first), 0.5), 1.0 - np.clip(body.strip_v, 0.0, 1.0)], -1)
        body_obj = _mesh_object(
            bpy, "body", first, body.faces, uv, textured_material(bpy, "mat_body", img, True)
        )
        body_obj.data.shade_smooth()
    return scene, cam, body_obj


def render_room_frames(
    R_cam: np.ndarray,
    c: np.ndarray,
    focal_px: float,
    width: int,
    height: int,
    fps: float = 30.0,
    room: RoomSpec | None = None,
    body: BodySpec | None = None,
    engine: str = "WORKBENCH",
    lighting: str = "STUDIO",
    antialias: str = "5",
) -> Iterator[np.ndarray]:
    """Yield the T frames (BGR (height, width, 3) uint8) of the room (stage_room) filmed along
    ``R_cam (T, 3, 3)``, ``c (T, 3)`` in W, the body at its vertices of each frame."""
    import bpy

    scene, _cam, body_obj = stage_room(
        R_cam, c, focal_px, width, height, fps, room, body, engine, lighting, antialias=antialias
    )
    body_verts = None if body is None else np.asarray(body.vertices, np.float64)
    with tempfile.TemporaryDirectory() as tmp:
        png = os.path.join(tmp, "frame.png")
        scene.render.filepath = png
        for t in range(len(R_cam)):
            if body_verts is not None and body_verts.ndim == 3:
                body_obj.data.vertices.foreach_set(
                    "co", points_w_to_b(body_verts[t]).astype(np.float32).ravel()
                )
                body_obj.data.update()
            scene.frame_set(t + 1)  # the camera's keys
            bpy.ops.render.render(write_still=True)
            yield cv2.imread(png, cv2.IMREAD_COLOR)


def render_room_clip(
    out_path: str,
    R_cam: np.ndarray,
    c: np.ndarray,
    focal_px: float,
    width: int,
    height: int,
    fps: float = 30.0,
    room: RoomSpec | None = None,
    body: BodySpec | None = None,
    engine: str = "WORKBENCH",
    lighting: str = "STUDIO",
    fourcc: str | None = None,
    antialias: str = "5",
) -> RenderedClip:
    """Write render_room_frames (T frames of a camera with pose ``R_cam (T,3,3)``, ``c (T,3)`` in W)
    to a video file with OpenCV.

    ``fourcc`` defaults to 'MJPG' for .avi and 'mp4v' otherwise. Returns the ground truth.
    """
    R_cam = np.asarray(R_cam, np.float64)
    c = np.asarray(c, np.float64)
    if fourcc is None:
        fourcc = "MJPG" if out_path.lower().endswith(".avi") else "mp4v"
    writer = cv2.VideoWriter(out_path, cv2.VideoWriter_fourcc(*fourcc), float(fps), (int(width), int(height)))
    if not writer.isOpened():
        raise RuntimeError(f"OpenCV cannot write {out_path} with codec {fourcc}")
    if fourcc == "MJPG":
        writer.set(cv2.VIDEOWRITER_PROP_QUALITY, 100)
    try:
        for frame in render_room_frames(
            R_cam, c, focal_px, width, height, fps, room, body, engine, lighting, antialias
        ):
            writer.write(frame)
    finally:
        writer.release()
    return RenderedClip(out_path, float(fps), (int(width), int(height)), float(focal_px), R_cam, c)
