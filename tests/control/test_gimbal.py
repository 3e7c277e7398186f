"""The flight software's gimbal command (control.gimbal.look_command)."""

import math

import pytest

from alight.control.gimbal import look_command
from alight.scenes.plant import GimbalConfig

POINT = GimbalConfig(pointing="target", pitch_limit_deg=90.0, look_max_deg=45.0)


def test_look_command_points_at_the_aim_along_the_heading():
    # 5 m above and 3 m ahead along a heading of 90 deg (+y): atan(3/5) forward
    assert look_command((1.0, 2.0, 5.5), math.pi / 2, (1.0, 5.0, 0.5), POINT) == pytest.approx(math.atan2(3, 5))
    # behind: negative; a sideways offset does not lean it (pitch only)
    assert look_command((0.0, 0.0, 5.5), 0.0, (-2.0, 4.0, 0.5), POINT) == pytest.approx(-math.atan2(2, 5))
    # far ahead: capped at look_max_deg
    assert look_command((0.0, 0.0, 5.5), 0.0, (40.0, 0.0, 0.5), POINT) == pytest.approx(math.radians(45.0))


def test_look_command_is_nadir_without_pointing_or_aim():
    assert look_command((0.0, 0.0, 5.5), 0.0, (3.0, 0.0, 0.5), GimbalConfig()) == 0.0
    assert look_command((0.0, 0.0, 5.5), 0.0, None, POINT) == 0.0
    # the aim at or above the camera's height: a 0.1 m floor on the height keeps it finite
    assert look_command((0.0, 0.0, 0.5), 0.0, (3.0, 0.0, 0.5), POINT) == pytest.approx(math.radians(45.0))
