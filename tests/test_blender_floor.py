"""The grounded body stands on Blender's grid: a walk grounded by core.model.grounding, imported
with the CC0 body, has its lowest mesh vertex at z = 0 (within 2 cm) on the planted frames, as
Blender's depsgraph evaluates the deformed mesh."""

import numpy as np
import pytest
from test_grounding import REST, as_network, walk

from watch_blender.core.default_body import default_rest_joints
from watch_blender.core.model.grounding import ground_motion
from watch_blender.core.result import result_from_world

bpy = pytest.importorskip("bpy")
from blender_helpers import evaluated_vertices, fresh_file  # noqa: E402

from watch_blender.addon import scene_build  # noqa: E402

pytestmark = pytest.mark.blender


def test_soles_of_a_grounded_walk_are_on_the_grid() -> None:
    fresh_file()
    truth = walk()
    dec, _ = as_network(truth, 3.0, 1.3)
    T = len(dec)
    ground_motion(dec, REST, np.broadcast_to(np.eye(3), (T, 3, 3)), None, np.zeros((T, 4)), True, True)
    kp = np.zeros((T, 21, 3), np.float32)
    res = result_from_world(dec.local_rot, dec.pelvis_w, dec.R_cam, dec.cam_t, 500.0, (640, 360),
                            default_rest_joints(), dec.contact, kp, np.ones(T, bool), np.arange(T), 30.0,
                            "walk.mp4", floor="test")  # fmt: skip
    built = scene_build.build_scene(res, mesh="DEFAULT")
    planted = np.flatnonzero(truth["contact"][:, :4].max(1) > 0.5)
    lows = [evaluated_vertices(built.body, int(t) + 1)[:, 2].min() for t in planted[::6]]
    assert len(lows) >= 8
    assert np.percentile(np.abs(lows), 90) < 0.02, lows
    # the camera stands at its height above the floor
    bpy.context.scene.frame_set(1)
    assert built.camera.matrix_world.translation.z > 1.0
