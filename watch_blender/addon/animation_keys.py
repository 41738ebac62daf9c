"""Writing whole F-curves at once: ``keyframe_points.add(n)`` + ``foreach_set``.

One code path for both action APIs, picked by capability: slotted actions (Blender 4.4+ and 5.0:
action -> layer -> keyframe strip -> channelbag for the ID's slot) and, where an action has no
slots (4.2, 4.3), the legacy ``action.fcurves``.
"""

from __future__ import annotations

import bpy
import numpy as np


def _interp_value(name: str) -> int:
    items = bpy.types.Keyframe.bl_rna.properties["interpolation"].enum_items
    return items[name].value


def supports_slots(action: bpy.types.Action) -> bool:
    return hasattr(action, "slots") and hasattr(action, "layers")


def _ensure_channelbag(action: bpy.types.Action, slot):
    # bpy_extras.anim_utils.action_ensure_channelbag_for_slot does this in 5.0; 4.4/4.5 lack it.
    layer = action.layers[0] if len(action.layers) else action.layers.new("Layer")
    strip = layer.strips[0] if len(layer.strips) else layer.strips.new(type="KEYFRAME")
    return strip.channelbag(slot, ensure=True)


class ActionWriter:
    """Creates an action for one ID (object or data block), assigns it, and writes F-curves.

    ``legacy=None`` picks the API by capability; True/False force one (tests use this to run the
    legacy path where Blender still has it).
    """

    def __init__(self, id_data: bpy.types.ID, name: str, legacy: bool | None = None) -> None:
        self.action = bpy.data.actions.new(name)
        self.id_data = id_data
        anim = id_data.animation_data or id_data.animation_data_create()
        use_slots = supports_slots(self.action) if legacy is None else not legacy
        if use_slots:
            slot = self.action.slots.new(id_type=id_data.id_type, name=id_data.name)
            anim.action = self.action
            anim.action_slot = slot
            bag = _ensure_channelbag(self.action, slot)
            self._fcurves, self._groups = bag.fcurves, bag.groups
        else:
            anim.action = self.action
            self._fcurves, self._groups = self.action.fcurves, self.action.groups
        self._group_cache: dict[str, bpy.types.ActionGroup] = {}

    def _group(self, name: str):
        g = self._group_cache.get(name)
        if g is None:
            g = self._groups.get(name) or self._groups.new(name)
            self._group_cache[name] = g
        return g

    def write(
        self,
        data_path: str,
        index: int,
        frames: np.ndarray,
        values: np.ndarray,
        group: str | None = None,
        interpolation: str = "LINEAR",
    ) -> bpy.types.FCurve:
        """One F-curve with a key per frame; a constant channel gets a single key (same evaluation)."""
        frames = np.asarray(frames, dtype=np.float64)
        values = np.asarray(values, dtype=np.float64)
        if values.size and np.all(values == values[0]):
            frames, values = frames[:1], values[:1]
        fc = self._fcurves.new(data_path, index=index)
        anim = self.id_data.animation_data
        if getattr(anim, "action_slot", False) is None and len(self.action.slots):
            # 4.4/4.5 through the legacy API: the first F-curve made a slot, which is not yet assigned
            anim.action_slot = self.action.slots[0]
        if group:
            fc.group = self._group(group)
        n = len(frames)
        fc.keyframe_points.add(n)
        co = np.empty(2 * n, dtype=np.float32)
        co[0::2], co[1::2] = frames, values
        fc.keyframe_points.foreach_set("co", co)
        fc.keyframe_points.foreach_set(
            "interpolation", np.full(n, _interp_value(interpolation), dtype=np.int32)
        )
        fc.update()
        return fc

    def write_array(
        self, data_path: str, frames: np.ndarray, values: np.ndarray, group: str | None = None
    ) -> list[bpy.types.FCurve]:
        """One F-curve per component: values (T, K) -> K curves with indices 0..K-1."""
        values = np.asarray(values)
        return [self.write(data_path, k, frames, values[:, k], group) for k in range(values.shape[1])]
