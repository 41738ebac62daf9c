"""bpy-based renderers of synthetic clips with known ground truth (tests, sample video, benchmarks).

Only :mod:`.scene` imports bpy, and only inside its functions; :mod:`.textures` and
:mod:`.camera_paths` are plain numpy.
"""
