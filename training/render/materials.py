"""Blender images and materials from numpy textures, shared by the renderers (room.py, clip_render.py).

bpy is passed in (the callers import it inside their functions), so this module imports no bpy.
"""

from __future__ import annotations

import numpy as np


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
