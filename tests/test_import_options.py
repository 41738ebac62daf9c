"""ImportOptions (core.import_options): the options shared by operator, CLI and Python API."""

import numpy as np
import pytest

from watch_blender.core.errors import InputFormatError
from watch_blender.core.import_options import ImportOptions


def test_defaults_are_valid_and_estimate_everything():
    o = ImportOptions().validate()
    assert (o.frame_start, o.frame_end, o.focal_px, o.fov_deg) == (0, None, None, None)
    assert o.camera_motion == "ESTIMATE" and o.mesh == "DEFAULT" and o.foot_lock and not o.pin_feet
    assert o.person == "largest"  # the one default: the operator and the CLI read it from here


@pytest.mark.parametrize(
    "kwargs, words",
    [
        ({"frame_start": -1}, "frame_start"),
        ({"frame_start": 10, "frame_end": 10}, "empty"),
        ({"focal_px": -5.0}, "focal_px"),
        ({"fov_deg": 180.0}, "fov_deg"),
        ({"camera_motion": "WOBBLY"}, "camera_motion 'WOBBLY'"),
        ({"camera_motion": "GYRO", "gyro_csv": "/no/such.csv"}, "gyro CSV"),
        ({"camera_motion": "SCENE_CAMERA"}, "scene camera"),
        (
            {
                "camera_motion": "SCENE_CAMERA",
                "camera_rotations_w": np.zeros((4, 3, 3)),
                "camera_positions_w": np.zeros((3, 3)),
            },
            "(T,3,3)",
        ),  # fmt: skip
        ({"mesh": "CUBE"}, "mesh 'CUBE'"),
        ({"mesh": "SMPLX", "smplx_model_path": None}, "preferences"),
        ({"person": "tallest"}, "'largest', 'central' or a whole number"),
        ({"person": -2}, "person option (--person)"),
    ],
)
def test_validate_names_the_wrong_option(kwargs, words):
    with pytest.raises(InputFormatError) as e:
        ImportOptions(**kwargs).validate()
    assert words in str(e.value)


def test_from_kwargs_names_unknown_options_and_copies():
    with pytest.raises(InputFormatError, match="colour"):
        ImportOptions.from_kwargs(colour="red")
    o = ImportOptions.from_kwargs(fov_deg=60.0)
    p = o.with_changes(frame_start=5)
    assert (o.frame_start, p.frame_start, p.fov_deg) == (0, 5, 60.0)


def test_gyro_and_scene_camera_accept_real_inputs(tmp_path):
    csv = tmp_path / "gyro.csv"
    csv.write_text("frame,wx,wy,wz\n0,0,0,0\n")  # validate() reads it now: a real gyro CSV
    assert ImportOptions(camera_motion="GYRO", gyro_csv=str(csv)).validate()
    R = np.broadcast_to(np.eye(3), (5, 3, 3))
    assert ImportOptions(
        camera_motion="SCENE_CAMERA", camera_rotations_w=R, camera_positions_w=np.zeros((5, 3))
    ).validate()
