"""The README's pictures, rendered with Workbench from the bundled sample's import.

    .venv/bin/python -m scripts.make_docs_images [--result out/sample_result.npz] [--out docs/images]

Writes camera_view.png (the camera's view: body over the video plate), overview.png (a high
three-quarter view of the body at a few frames, the camera's path and the pelvis track on a floor
grid) and truth_vs_estimate.png (the same view with the sample's ground truth beside the estimate).
If the Result is missing, the default one is made first with the demo import (scripts.demo).
Workbench only: EEVEE spends half a minute compiling shaders on a CPU-only machine.
"""

from __future__ import annotations

import argparse
import math
import os
import pathlib
import sys
import tempfile
import time

import numpy as np

ROOT = pathlib.Path(__file__).resolve().parents[1]
SAMPLE = ROOT / "samples" / "sample.mp4"
TRUTH = ROOT / "samples" / "sample_truth.npz"
DEFAULT_RESULT = ROOT / "out" / "sample_result.npz"
DEFAULT_OUT = ROOT / "docs" / "images"

WIDTH, HEIGHT = 640, 360
MAX_BYTES = 300_000  # a committed picture stays below this
GHOSTS = 5  # bodies shown along the clip in the overviews
CAMERA_TICK_S = 1.0  # one sphere on the camera's path per second

# Overview camera: where it stands seen from the scene's centre (Blender axes: the video camera
# starts at the origin looking along +Y, so this is behind it, to its right and well above).
OVERVIEW_DIRECTION = (1.0, -0.45, 1.0)
OVERVIEW_FOV_DEG = 40.0
FRAME_MARGIN = 0.9  # fraction of the half-frame the content may fill

# Colours (linear RGB, Workbench OBJECT colours shown with the Standard view transform).
FLOOR = (0.95, 0.95, 0.95, 1.0)
GRID = (0.60, 0.60, 0.60, 1.0)
BACKGROUND = (0.93, 0.93, 0.93)
LABEL = (0.02, 0.02, 0.02, 1.0)
ESTIMATE = {
    "label": "estimate", "body": (0.10, 0.35, 0.85), "camera": (0.90, 0.35, 0.05), "pelvis": (0.05, 0.20, 0.60),
}  # fmt: skip
TRUTH_STYLE = {
    "label": "ground truth", "body": (0.15, 0.65, 0.25), "camera": (0.55, 0.15, 0.60), "pelvis": (0.05, 0.40, 0.10),
}  # fmt: skip


def _bpy():
    import bpy

    return bpy


def fresh_file() -> None:
    """An empty scene with factory settings, so the pictures do not depend on a user's startup file."""
    _bpy().ops.wm.read_factory_settings(use_empty=True)


def ensure_result(path: pathlib.Path) -> pathlib.Path:
    """The Result to picture; the default one is made with the demo import when it is missing."""
    if path.is_file():
        return path
    if path.resolve() != DEFAULT_RESULT.resolve():
        raise SystemExit(f"[docs] Result '{path}' not found; run `make demo` or pass --result.")
    from scripts import demo

    print(f"[docs] {path} is missing: running the demo import first")
    if demo.main() != 0 or not path.is_file():
        raise SystemExit("[docs] the demo import failed; see its messages above")
    fresh_file()
    return path


def build(result_path: pathlib.Path, *, backdrop: bool, collection: str):
    """One Result's scene (default CC0 body) in the current file -> (BuiltScene, Result)."""
    from watch_blender.addon import scene_build
    from watch_blender.core import result as result_io

    res = result_io.load_result(str(result_path))
    video = scene_build.resolve_video(res, str(SAMPLE), str(result_path))
    built = scene_build.build_scene(
        res, video_path=video, mesh="DEFAULT", backdrop=backdrop and video is not None,
        parent_collection=collection,
    )  # fmt: skip
    return built, res


def ghost_frames(frame_start: int, frame_end: int, count: int = GHOSTS) -> list[int]:
    """``count`` scene frames spread evenly over the range, both ends included."""
    return [int(round(f)) for f in np.linspace(frame_start, frame_end, count)]


def middle_frame(frame_start: int, frame_end: int) -> int:
    return ghost_frames(frame_start, frame_end)[GHOSTS // 2]


def save_picture(rendered_png: str, out_path: pathlib.Path) -> pathlib.Path:
    """Re-encode a render as a small PNG (best compression); JPEG (same stem) if that is still too big."""
    import cv2

    img = cv2.imread(rendered_png, cv2.IMREAD_COLOR)  # drops alpha: the pictures are opaque
    out_path.parent.mkdir(parents=True, exist_ok=True)
    cv2.imwrite(str(out_path), img, [cv2.IMWRITE_PNG_COMPRESSION, 9])
    if out_path.stat().st_size <= MAX_BYTES:
        return out_path
    out_path.unlink()
    jpg = out_path.with_suffix(".jpg")
    print(f"[docs] {out_path.name} would be over {MAX_BYTES // 1000} KB as PNG: writing {jpg.name} instead")
    for quality in (92, 88, 84, 80, 75, 70):
        cv2.imwrite(str(jpg), img, [cv2.IMWRITE_JPEG_QUALITY, quality])
        if jpg.stat().st_size <= MAX_BYTES:
            break
    return jpg


def _standard_colours(scene) -> None:
    # AgX (the default) desaturates; the plate and the object colours should look as they are
    scene.view_settings.view_transform = "Standard"
    scene.view_settings.look = "None"


def render_camera_view(result_path: pathlib.Path, out_path: pathlib.Path, tmp: str) -> pathlib.Path:
    """The camera's view at the middle frame: the body over the video plate (api.render_preview)."""
    from watch_blender.addon import api

    fresh_file()
    built, _ = build(result_path, backdrop=True, collection="WATCH")
    scene = _bpy().context.scene
    _standard_colours(scene)
    frame = middle_frame(built.frame_start, built.frame_end)
    png = api.render_preview(os.path.join(tmp, "camera_view.png"), frame=frame, max_width=WIDTH)
    return save_picture(png, out_path)


# --- the overview's props -------------------------------------------------------------------------


class Props:
    """Every data-block the overview adds, in its own collection, removed again by ``remove``."""

    def __init__(self, scene, name: str = "Docs Overview"):
        bpy = _bpy()
        self.collection = bpy.data.collections.new(name)
        scene.collection.children.link(self.collection)
        self.ids = [self.collection]

    def add(self, name: str, data, colour, matrix=None):
        obj = _bpy().data.objects.new(name, data)
        self.collection.objects.link(obj)
        obj.color = (*colour[:3], colour[3] if len(colour) > 3 else 1.0)
        if matrix is not None:
            obj.matrix_world = matrix
        self.ids += [data, obj]
        return obj

    def remove(self) -> None:
        _bpy().data.batch_remove(self.ids)
        self.ids = []


def _mix(colour, t: float, towards=(1.0, 1.0, 1.0)):
    return tuple((1.0 - t) * c + t * w for c, w in zip(colour, towards))


def add_ghosts(props: Props, body, frames: list[int], colour) -> list[np.ndarray]:
    """Frozen copies of the evaluated body at ``frames``, earlier frames paler and see-through
    -> each copy's vertices (V,3) in B."""
    bpy = _bpy()
    scene = bpy.context.scene
    points = []
    for k, f in enumerate(frames):
        scene.frame_set(f)
        evaluated = body.evaluated_get(bpy.context.evaluated_depsgraph_get())
        mesh = bpy.data.meshes.new_from_object(evaluated)
        t = k / max(1, len(frames) - 1)
        fade = 0.5 * (1.0 - t)
        props.add(
            f"{body.name} frame {f}", mesh, (*_mix(colour, fade), 0.4 + 0.6 * t), body.matrix_world.copy()
        )
        co = np.empty(3 * len(mesh.vertices), dtype=np.float64)
        mesh.vertices.foreach_get("co", co)
        m = np.array(body.matrix_world)
        points.append(co.reshape(-1, 3) @ m[:3, :3].T + m[:3, 3])
    return points


def _tube(props: Props, name: str, points: np.ndarray, radius: float, colour):
    curve = _bpy().data.curves.new(name, "CURVE")
    curve.dimensions = "3D"
    curve.bevel_depth = radius
    curve.bevel_resolution = 2
    curve.use_fill_caps = True
    spline = curve.splines.new("POLY")
    spline.points.add(len(points) - 1)
    spline.points.foreach_set("co", np.c_[points, np.ones(len(points))].astype(np.float32).ravel())
    return props.add(name, curve, colour)


def _sphere_mesh(name: str, radius: float):
    import bmesh

    bm = bmesh.new()
    bmesh.ops.create_uvsphere(bm, u_segments=16, v_segments=8, radius=radius)
    mesh = _bpy().data.meshes.new(name)
    bm.to_mesh(mesh)
    bm.free()
    for p in mesh.polygons:
        p.use_smooth = True
    return mesh


def add_camera_path(props: Props, camera, res, frame: int, colour, size: float) -> np.ndarray:
    """The camera's positions over the clip as a tube with a sphere each second, and a wire frustum
    where the camera is at ``frame`` -> the points drawn (N,3) in B."""
    from watch_blender.core import frames as frames_mod

    _, loc = frames_mod.camera_w_to_blender(res.cam_R, res.cam_t)
    _tube(props, f"{camera.name} path", loc, 0.012 * size, colour)
    step = max(1, int(round(CAMERA_TICK_S * res.fps)))
    ball = _sphere_mesh(f"{camera.name} tick", 0.035 * size)
    props.ids.append(ball)
    for k in range(0, len(loc), step):
        obj = _bpy().data.objects.new(f"{camera.name} tick {k}", ball)
        props.collection.objects.link(obj)
        obj.location = loc[k].tolist()
        obj.color = (*colour, 1.0)
        props.ids.append(obj)

    scene = _bpy().context.scene
    scene.frame_set(frame)
    depth = 0.7 * size
    corners = [np.array(v) for v in camera.data.view_frame(scene=scene)]
    corners = [c * (depth / -c[2]) for c in corners]  # view_frame is at the lens distance; rescale
    mesh = _bpy().data.meshes.new(f"{camera.name} frustum")
    mesh.from_pydata(
        [(0.0, 0.0, 0.0), *map(tuple, corners)], [], [(0, 1, 2), (0, 2, 3), (0, 3, 4), (0, 4, 1)]
    )
    obj = props.add(mesh.name, mesh, colour, camera.matrix_world.copy())
    wire = obj.modifiers.new("wire", "WIREFRAME")
    wire.thickness = 0.02 * size
    wire.use_even_offset = True
    m = np.array(camera.matrix_world)
    return np.concatenate([loc, np.array(corners) @ m[:3, :3].T + m[:3, 3]])


def add_pelvis_track(props: Props, res, floor_z: float, colour, size: float) -> np.ndarray:
    """The pelvis path dropped onto the floor -> its points (T,3) in B."""
    from watch_blender.core import frames as frames_mod

    track = frames_mod.points_w_to_b(res.pelvis_w)
    track[:, 2] = floor_z + 0.01 * size
    _tube(props, "pelvis track", track, 0.012 * size, colour)
    return track


def add_label(
    props: Props, text: str, body_points: np.ndarray, rotation: np.ndarray, size: float
) -> np.ndarray:
    """``text`` above the body whose vertices are ``body_points`` (V,3), facing the overview camera
    (``rotation``, its camera-to-world axes) -> the label's corners (4,3) in B, for the framing."""
    from mathutils import Matrix

    height = 0.22 * size
    font = _bpy().data.curves.new(f"label {text}", "FONT")
    font.body = text
    font.size = height
    font.align_x = "CENTER"
    anchor = np.array([*body_points[:, :2].mean(axis=0), body_points[:, 2].max() + 0.25 * size])
    m = np.eye(4)
    m[:3, :3], m[:3, 3] = rotation, anchor
    props.add(font.name, font, LABEL, Matrix(m.tolist()))
    half = 0.3 * height * len(text)  # about half the text's width in this font
    u, v = rotation[:, 0], rotation[:, 1]
    return np.array(
        [anchor - half * u, anchor + half * u, anchor - half * u + height * v, anchor + half * u + height * v]
    )


def add_floor(props: Props, points: np.ndarray, floor_z: float, margin: float = 1.0) -> None:
    """A grey floor with 1 m grid lines under ``points`` (N,3), its edges on whole metres."""
    import bmesh

    lo = np.floor(points[:, :2].min(axis=0) - margin)
    hi = np.ceil(points[:, :2].max(axis=0) + margin)
    centre, extent = (lo + hi) / 2.0, hi - lo
    bpy = _bpy()
    plane = bpy.data.meshes.new("floor")
    sx, sy = extent / 2.0
    plane.from_pydata([(-sx, -sy, 0.0), (sx, -sy, 0.0), (sx, sy, 0.0), (-sx, sy, 0.0)], [], [(0, 1, 2, 3)])
    obj = props.add("floor", plane, FLOOR)
    obj.location = (*centre, floor_z - 0.004)

    bm = bmesh.new()
    bmesh.ops.create_grid(bm, x_segments=int(extent[0]), y_segments=int(extent[1]), size=0.5)
    bmesh.ops.scale(bm, vec=(extent[0], extent[1], 1.0), verts=bm.verts)
    grid = bpy.data.meshes.new("floor grid")
    bm.to_mesh(grid)
    bm.free()
    obj = props.add("floor grid", grid, GRID)
    obj.location = (*centre, floor_z)
    wire = obj.modifiers.new("wire", "WIREFRAME")
    wire.thickness = 0.012
    wire.use_even_offset = True


# --- framing and rendering ------------------------------------------------------------------------


def view_rotation(direction) -> np.ndarray:
    """Camera-to-world axes (3,3) of a camera seen from ``direction`` (towards the camera), Z up:
    Blender camera axes, X right, Y up, looking down -Z."""
    w = np.asarray(direction, dtype=np.float64)
    w = w / np.linalg.norm(w)
    u = np.cross((0.0, 0.0, 1.0), w)
    u /= np.linalg.norm(u)
    return np.column_stack([u, np.cross(w, u), w])


def look_at_fit(
    points: np.ndarray, direction, fov_h: float, aspect: float, margin: float = FRAME_MARGIN
) -> tuple[np.ndarray, np.ndarray]:
    """A perspective camera looking from ``direction`` that frames all ``points`` (N,3).

    -> (rotation (3,3) as view_rotation, location (3,)). The distance is the least that keeps every
    point inside ``margin`` of the half-frame, and the aim is moved until the content is centred.
    """
    rotation = view_rotation(direction)
    u, v, w = rotation.T
    tan_h = math.tan(fov_h / 2.0) * margin
    tan_v = tan_h / aspect
    target = (points.min(axis=0) + points.max(axis=0)) / 2.0
    for _ in range(4):
        rel = points - target
        pu, pv, pw = rel @ u, rel @ v, rel @ w
        dist = max(np.max(pw + np.abs(pu) / tan_h), np.max(pw + np.abs(pv) / tan_v))
        x, y = pu / (dist - pw), pv / (dist - pw)
        target = target + dist * ((x.max() + x.min()) / 2.0 * u + (y.max() + y.min()) / 2.0 * v)
    rel = points - target
    pu, pv, pw = rel @ u, rel @ v, rel @ w
    dist = max(np.max(pw + np.abs(pu) / tan_h), np.max(pw + np.abs(pv) / tan_v))
    return rotation, target + dist * w


def render_overview_image(points: np.ndarray, png: str) -> str:
    """Render the scene from a temporary camera framing ``points`` (N,3), with object colours."""
    bpy = _bpy()
    from mathutils import Matrix

    scene = bpy.context.scene
    r, shading = scene.render, scene.display.shading
    r.engine = "BLENDER_WORKBENCH"
    r.resolution_x, r.resolution_y, r.resolution_percentage = WIDTH, HEIGHT, 100
    r.image_settings.file_format = "PNG"
    r.image_settings.color_mode = "RGB"
    shading.light = "STUDIO"
    shading.studio_light = "paint.sl"  # 'Default' lights a floor seen from above only dimly
    shading.color_type = "OBJECT"
    shading.show_shadows = False  # the raised camera's long shadow reads as a second camera
    shading.show_cavity = False
    shading.show_object_outline = True
    _standard_colours(scene)
    world = bpy.data.worlds.new("Docs background")
    world.color = BACKGROUND
    saved_world, scene.world = scene.world, world

    cam_data = bpy.data.cameras.new("Docs overview")
    cam_data.sensor_fit = "HORIZONTAL"
    cam_data.angle = math.radians(OVERVIEW_FOV_DEG)
    cam_data.clip_start, cam_data.clip_end = 0.05, 500.0
    cam = bpy.data.objects.new("Docs overview", cam_data)
    scene.collection.objects.link(cam)
    rot, loc = look_at_fit(points, OVERVIEW_DIRECTION, cam_data.angle, WIDTH / HEIGHT)
    m = np.eye(4)
    m[:3, :3], m[:3, 3] = rot, loc
    cam.matrix_world = Matrix(m.tolist())
    saved_camera, scene.camera = scene.camera, cam
    try:
        r.filepath = png
        bpy.ops.render.render(write_still=True)
    finally:
        scene.camera, scene.world = saved_camera, saved_world
        bpy.data.batch_remove([cam, cam_data, world])
    return png


def render_overview(
    results: list[tuple[pathlib.Path, dict]], out_path: pathlib.Path, tmp: str
) -> pathlib.Path:
    """Each Result (with its style: colours, label) as its body at a few frames, its camera path and
    pelvis track, seen from high above; labelled when there are several."""
    bpy = _bpy()
    fresh_file()
    scenes = [
        (*build(p, backdrop=False, collection=f"WATCH {k}"), style) for k, (p, style) in enumerate(results)
    ]
    scene = bpy.context.scene
    props = Props(scene)
    bodies = []
    for built, _, style in scenes:
        built.body.hide_render = True  # the frozen copies stand in for it
        frames = ghost_frames(built.frame_start, built.frame_end)
        bodies.append(add_ghosts(props, built.body, frames, style["body"]))
    everything = np.concatenate([v for ghosts in bodies for v in ghosts])
    floor_z = float(everything[:, 2].min())
    size = max(1.0, float(np.ptp(everything[:, :2], axis=0).max()) / 2.0)  # props grow with the scene
    drawn = [everything]
    for (built, res, style), ghosts in zip(scenes, bodies):
        mid = middle_frame(built.frame_start, built.frame_end)
        drawn.append(add_camera_path(props, built.camera, res, mid, style["camera"], size))
        drawn.append(add_pelvis_track(props, res, floor_z, style["pelvis"], size))
        if len(scenes) > 1:
            rotation = view_rotation(OVERVIEW_DIRECTION)
            drawn.append(add_label(props, style["label"], ghosts[GHOSTS // 2], rotation, size))
    drawn = np.concatenate(drawn)
    add_floor(props, drawn, floor_z)
    try:
        png = render_overview_image(drawn, os.path.join(tmp, out_path.name))
    finally:
        props.remove()
    return save_picture(png, out_path)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--result", type=pathlib.Path, default=DEFAULT_RESULT, help="the Result .npz to picture")
    p.add_argument("--truth", type=pathlib.Path, default=TRUTH, help="ground truth for truth_vs_estimate")
    p.add_argument("--out", type=pathlib.Path, default=DEFAULT_OUT, help="folder for the pictures")
    args = p.parse_args(argv)
    sys.path.insert(0, str(ROOT))

    t0 = time.perf_counter()
    result = ensure_result(args.result)
    written = []
    with tempfile.TemporaryDirectory() as tmp:
        written.append(render_camera_view(result, args.out / "camera_view.png", tmp))
        written.append(render_overview([(result, ESTIMATE)], args.out / "overview.png", tmp))
        if args.truth.is_file():
            pair = [(args.truth, TRUTH_STYLE), (result, ESTIMATE)]
            written.append(render_overview(pair, args.out / "truth_vs_estimate.png", tmp))
    for path in written:
        print(f"[docs] {path} ({path.stat().st_size / 1000:.0f} KB)")
    print(f"[docs] done in {time.perf_counter() - t0:.1f} s")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
