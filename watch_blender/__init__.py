"""WATCH for Blender: video to SMPL-X motion capture with a world-space camera.

The repository root is the extension root. Nothing here imports bpy at load time, so ``core``
can be used (and tested) from plain Python; Blender calls :func:`register`.
"""


def register() -> None:
    from .operators import registration

    registration.register()


def unregister() -> None:
    from .operators import registration

    registration.unregister()
