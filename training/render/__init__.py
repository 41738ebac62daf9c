"""bpy-based renderers of synthetic clips with known ground truth (tests, sample video, benchmarks).

Two scenes, one camera: :mod:`.room` (a textured box room and a mesh moved by per-frame vertices,
for detector and camera tests) and :mod:`.clip_render` (a motion clip on the product's own scene,
addon.scene_build, for the rendered benchmark and the sample video); both film with
watch_blender.addon.scene_build.add_camera. bpy is imported inside functions only (and passed to
:mod:`.materials`); :mod:`.textures` and :mod:`.camera_paths` are plain numpy.
"""
