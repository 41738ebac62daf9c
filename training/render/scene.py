"""Build and render a synthetic clip with bpy: a textured room, lights, an optional body mesh, and
a camera on a known path in W. Used by tests (ground truth on real pixels), the bundled sample
video and benchmarks.

bpy is imported inside functions only. Rendering runs Workbench (fast; needs libegl1) or Cycles
CPU. Frames are rendered one by one to PNG and then written to a video with OpenCV (``mp4v`` by
default; ``MJPG`` in .avi for near-lossless test clips), so the output is readable by OpenCV.
"""

from __future__ import annotations

import os
import tempfile
from dataclasses import dataclass, field

import cv2
import numpy as np

from watch_blender.core.frames import (
    DEFAULT_SENSOR_WIDTH_MM,
    camera_w_to_blender,
    focal_to_lens,
    points_w_to_b,
)

from .textures import flat_texture, tracking_texture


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


def new_image(bpy, name: str, rgb: np.ndarray):
    """A packed Blender image from an (H, W, 3) float array (row 0 = top)."""
    h, w = rgb.shape[:2]
    img = bpy.data.images.new(name, width=w, height=h, alpha=False)
    rgba = np.concatenate([rgb[::-1], np.ones((h, w, 1), np.float32)], axis=-1)  # Blender rows go bottom-up
    img.pixels.foreach_set(rgba.astype(np.float32).ravel())
    img.pack()
    return img


def textured_material(bpy, name: str, image, closest: bool = False):
    """A material showing ``image`` (Principled base colour; the active node for Workbench)."""
    mat = bpy.data.materials.new(name)
    if bpy.app.version < (5, 0, 0):  # 5.0 materials always use nodes
        mat.use_nodes = True
    nodes = mat.node_tree.nodes
    tex = nodes.new("ShaderNodeTexImage")
    tex.image = image
    tex.interpolation = "Closest" if closest else "Linear"
    bsdf = next((n for n in nodes if n.type == "BSDF_PRINCIPLED"), None)
    if bsdf is not None:
        mat.node_tree.links.new(tex.outputs["Color"], bsdf.inputs["Base Color"])
        bsdf.inputs["Roughness"].default_value = 0.8
    nodes.active = tex  # Workbench's TEXTURE colour shows the active image node
    return mat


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


def build_scene(
    width: int,
    height: int,
    focal_px: float,
    fps: float = 30.0,
    room: RoomSpec | None = None,
    body: BodySpec | None = None,
    engine: str = "WORKBENCH",
    lighting: str = "STUDIO",
    samples: int = 8,
    antialias: str = "5",
):
    """Reset bpy to an empty scene and build the room, an optional body and the camera.

    Returns ``(scene, camera_object, body_object or None)``. ``lighting`` is Workbench's
    'STUDIO' (shaded, for bodies) or 'FLAT' (pure texture colours).
    """
    import bpy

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

    cam_data = bpy.data.cameras.new("camera")
    cam_data.sensor_fit = "HORIZONTAL"
    cam_data.sensor_width = DEFAULT_SENSOR_WIDTH_MM
    cam_data.lens = focal_to_lens(focal_px, width)
    cam_data.clip_start, cam_data.clip_end = 0.05, 200.0
    cam = bpy.data.objects.new("camera", cam_data)
    scene.collection.objects.link(cam)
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


def render_clip(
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
) -> RenderedClip:
    """Render T frames of a camera with pose ``R_cam (T,3,3)``, ``c (T,3)`` in W to a video file.

    ``fourcc`` defaults to 'MJPG' for .avi and 'mp4v' otherwise. Returns the ground truth.
    """
    import bpy
    from mathutils import Matrix

    R_cam = np.asarray(R_cam, np.float64)
    c = np.asarray(c, np.float64)
    T = len(R_cam)
    scene, cam, body_obj = build_scene(width, height, focal_px, fps, room, body, engine, lighting)
    R_obj, loc = camera_w_to_blender(R_cam, c)
    body_verts = None if body is None else np.asarray(body.vertices, np.float64)
    if fourcc is None:
        fourcc = "MJPG" if out_path.lower().endswith(".avi") else "mp4v"
    writer = cv2.VideoWriter(out_path, cv2.VideoWriter_fourcc(*fourcc), float(fps), (int(width), int(height)))
    if not writer.isOpened():
        raise RuntimeError(f"OpenCV cannot write {out_path} with codec {fourcc}")
    if fourcc == "MJPG":
        writer.set(cv2.VIDEOWRITER_PROP_QUALITY, 100)
    with tempfile.TemporaryDirectory() as tmp:
        png = os.path.join(tmp, "frame.png")
        scene.render.filepath = png
        for t in range(T):
            M = np.eye(4)
            M[:3, :3], M[:3, 3] = R_obj[t], loc[t]
            cam.matrix_world = Matrix(M.tolist())
            if body_verts is not None and body_verts.ndim == 3:
                body_obj.data.vertices.foreach_set(
                    "co", points_w_to_b(body_verts[t]).astype(np.float32).ravel()
                )
                body_obj.data.update()
            scene.frame_set(t + 1)
            bpy.ops.render.render(write_still=True)
            frame = cv2.imread(png, cv2.IMREAD_COLOR)
            writer.write(frame)
    writer.release()
    return RenderedClip(out_path, float(fps), (int(width), int(height)), float(focal_px), R_cam, c)
