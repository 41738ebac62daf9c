"""WATCH for Blender: video to SMPL-X motion capture with a world-space camera.

This package is the extension root (its folder's contents are the zip's root): ``core`` (no bpy),
``addon`` (the Blender side) and ``operators`` (which register everything), imported one way:
operators -> addon -> core. Nothing here imports bpy at load time, so ``watch_blender.core`` can be
used (and tested) from plain Python; Blender calls :func:`register`.
"""


def register() -> None:
    from .operators import registration

    registration.register()


def unregister() -> None:
    from .operators import registration

    registration.unregister()
