"""The project's ``core`` package as seen from the Blender side.

Inside the installed extension, ``core`` is a sibling package (``bl_ext.<repo>.watch_blender.core``);
in tests and ``python -m watch_blender.cli`` the repository root is on ``sys.path`` and ``core`` is
top-level. Every Blender-side module imports core through here, so both layouts work.
"""

from __future__ import annotations

import importlib
from types import ModuleType

try:
    from .. import core as _core_pkg  # the extension package layout
except ImportError:  # watch_blender imported as a top-level package
    import core as _core_pkg

CORE_PACKAGE = _core_pkg.__name__


def core_module(name: str) -> ModuleType:
    """Import ``core.<name>`` (e.g. 'pipeline') in whichever layout this process uses."""
    return importlib.import_module(f"{CORE_PACKAGE}.{name}")


blender_pose = core_module("blender_pose")
errors = core_module("errors")
frames = core_module("frames")
geometry = core_module("geometry")
import_options = core_module("import_options")
progress = core_module("progress")
result = core_module("result")
skeleton = core_module("skeleton")
