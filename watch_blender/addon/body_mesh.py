"""The optional body mesh, skinned to the armature with an Armature modifier.

Two sources, both giving arrays in S that are mapped to B by the armature's rest mapping A:
the bundled CC0 default body (scaled by the Result's body_scale), or the user's SMPL-X model file
with the Result's betas. Vertex groups are named after the bones, so Blender's armature
deformation is core.skinning's LBS.
"""

from __future__ import annotations

from dataclasses import dataclass

import bpy
import numpy as np

from ..core import blender_pose, skeleton


@dataclass
class BodyArrays:
    """A rest body in S: vertices (V,3), triangles (F,3), per-vertex joints and weights (V,K),
    rest joints (55,3), optional uvs (U,2) with face_uvs (F,3)."""

    vertices: np.ndarray
    faces: np.ndarray
    joint_index: np.ndarray
    joint_weight: np.ndarray
    rest_joints: np.ndarray
    uvs: np.ndarray | None = None
    face_uvs: np.ndarray | None = None


def default_body_arrays(body_scale: float) -> BodyArrays:
    """The bundled default body, scaled about the origin (soles stay on y = 0)."""
    from ..core import default_body

    b = default_body.load_default_body()
    s = float(body_scale)
    return BodyArrays(
        vertices=b.vertices * s,
        faces=np.asarray(b.faces),
        joint_index=np.asarray(b.joint_index),
        joint_weight=np.asarray(b.joint_weight),
        rest_joints=b.rest_joints * s,
        uvs=np.asarray(b.uvs),
        face_uvs=np.asarray(b.face_uvs),
    )


def smplx_body_arrays(model_path: str, betas: np.ndarray, max_influences: int = 4) -> BodyArrays:
    """An SMPL-X body with shape ``betas`` from the user's model file, lifted so its soles are on y = 0
    (the default skeleton's convention). Raises core.errors.ModelFileError for a bad file."""
    from ..core import body_model

    model = body_model.load_smplx_model(model_path)
    verts = model.shaped_vertices(betas)
    joints = model.rest_joints(betas)
    lift = np.array([0.0, -verts[:, 1].min(), 0.0])
    w = np.asarray(model.weights, dtype=np.float64)
    k = min(max_influences, w.shape[1])
    idx = np.argsort(-w, axis=1)[:, :k]
    wk = np.take_along_axis(w, idx, axis=1)
    wk /= np.maximum(wk.sum(axis=1, keepdims=True), 1e-12)
    return BodyArrays(verts + lift, np.asarray(model.faces), idx, wk, joints + lift)


def add_body_mesh(
    name: str, body: BodyArrays, armature_obj: bpy.types.Object, collection: bpy.types.Collection, track
) -> bpy.types.Object:
    """A mesh object from ``body`` (in S), parented to the armature with an Armature modifier.

    ``track(id)`` records every new data-block so a failed import can remove it.
    """
    verts_b = np.asarray(body.vertices, dtype=np.float64) @ blender_pose.REST_TO_B.T
    faces = np.asarray(body.faces, dtype=np.int64)
    mesh = track(bpy.data.meshes.new(name))
    mesh.vertices.add(len(verts_b))
    mesh.vertices.foreach_set("co", verts_b.astype(np.float32).ravel())
    mesh.loops.add(faces.size)
    mesh.loops.foreach_set("vertex_index", faces.astype(np.int32).ravel())
    mesh.polygons.add(len(faces))
    mesh.polygons.foreach_set("loop_start", np.arange(0, faces.size, 3, dtype=np.int32))
    if body.uvs is not None and body.face_uvs is not None:
        uv = mesh.uv_layers.new(name="UVMap")
        uv.data.foreach_set("uv", np.asarray(body.uvs, dtype=np.float32)[body.face_uvs.ravel()].ravel())
    mesh.update()
    mesh.validate()
    if hasattr(mesh, "shade_smooth"):  # 4.1+
        mesh.shade_smooth()

    obj = track(bpy.data.objects.new(name, mesh))
    collection.objects.link(obj)
    obj.parent = armature_obj
    groups = [obj.vertex_groups.new(name=n) for n in skeleton.JOINT_NAMES]
    # One add() call per (joint, weight) value: weights come quantised (float16 storage), so there
    # are far fewer distinct pairs than vertex influences.
    idx = np.asarray(body.joint_index).ravel()
    w = np.round(np.asarray(body.joint_weight, dtype=np.float64).ravel(), 4)
    vert = np.repeat(np.arange(len(verts_b)), np.asarray(body.joint_index).shape[1])
    keep = w > 0
    idx, w, vert = idx[keep], w[keep], vert[keep]
    order = np.lexsort((w, idx))
    idx, w, vert = idx[order], w[order], vert[order]
    cuts = np.flatnonzero((np.diff(idx) != 0) | (np.diff(w) != 0)) + 1
    for lo, hi in zip(np.r_[0, cuts], np.r_[cuts, len(idx)]):
        groups[int(idx[lo])].add(vert[lo:hi].tolist(), float(w[lo]), "REPLACE")
    mod = obj.modifiers.new("Armature", "ARMATURE")
    mod.object = armature_obj
    mod.use_vertex_groups = True
    return obj
