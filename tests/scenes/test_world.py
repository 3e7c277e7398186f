"""World data: motion, sun, frames, quadrotor attitude, scenario poses (no rendering)."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from alight import frames
from alight.config import ConfigError, from_dict
from alight.scenes import approach, motion, quadrotor, scenario, sun


def test_straight_motion_distance():
    cfg = motion.MotionConfig(profile="straight", speed=2.0, start_xy=(1.0, 2.0), start_heading_deg=90.0)
    s = motion.trajectory(cfg, np.array([0.0, 5.0]))[-1]
    assert s.x == pytest.approx(1.0, abs=1e-9)
    assert s.y == pytest.approx(12.0, abs=1e-9)


def test_circle_closes_after_one_lap():
    cfg = motion.MotionConfig(profile="circle", speed=5.0, turn_radius=10.0)
    lap = 2 * math.pi * 10.0 / 5.0
    quarter, full = motion.trajectory(cfg, np.array([lap / 4, lap]))
    # After a quarter lap counter-clockwise from heading East at the origin: (R, R), heading North.
    assert (quarter.x, quarter.y) == pytest.approx((10.0, 10.0), abs=1e-6)
    assert quarter.theta == pytest.approx(math.pi / 2, abs=1e-9)
    assert (full.x, full.y) == pytest.approx((0.0, 0.0), abs=1e-6)


def test_stop_and_go_speed_profile():
    cfg = motion.MotionConfig(profile="stop-and-go", speed=4.0, period=8.0)
    assert motion.inputs(cfg, 0.0)[0] == pytest.approx(4.0)
    assert motion.inputs(cfg, 4.0)[0] == pytest.approx(0.0, abs=1e-12)


def test_stop_and_go_cycle_offset_shifts_the_cycle_in_time():
    base = motion.MotionConfig(profile="stop-and-go", speed=10.0, period=8.0)
    late = motion.MotionConfig(profile="stop-and-go", speed=10.0, period=8.0, cycle_offset_s=4.0)
    assert motion.inputs(late, 0.0)[0] == pytest.approx(0.0, abs=1e-12)          # stopped at t = 0
    assert motion.acceleration(late, 2.0) == pytest.approx(10.0 * math.pi / 8.0, rel=1e-6)   # pulling away hardest
    for t in (0.5, 3.0, 6.25):
        assert motion.inputs(late, t)[0] == pytest.approx(motion.inputs(base, t + 4.0)[0], abs=1e-12)
    # the distance driven is the integral of the shifted speed: from the stop, v0 (t - T/(2 pi) sin(2 pi t/T)) / 2
    s = motion.trajectory(late, np.array([3.0]))[0]
    assert s.x == pytest.approx(5.0 * (3.0 - 8.0 / (2 * math.pi) * math.sin(2 * math.pi * 3.0 / 8.0)), abs=1e-6)


def test_solar_noon_elevation_at_summer_solstice():
    # Waterloo, ON, 2026-06-21: solar noon ~ 17:24 UTC (12:00 + 4 min/deg x 80.54 deg + 1.6 min equation of time); elevation = 90 - lat + 23.44.
    el, az = sun.solar_position("2026-06-21T17:24:00", 43.47, -80.54)
    assert el == pytest.approx(90 - 43.47 + 23.44, abs=0.5)
    assert az == pytest.approx(180.0, abs=3.0)


def test_sun_direction_convention():
    d = sun.direction_to_sun_W(0.0, 90.0)  # on the horizon, due East
    assert d == pytest.approx([1.0, 0.0, 0.0], abs=1e-12)
    d = sun.direction_to_sun_W(30.0, 180.0)
    assert d == pytest.approx([0.0, -math.cos(math.radians(30)), 0.5], abs=1e-12)


def test_sun_below_horizon_rejected_with_key():
    with pytest.raises(ConfigError, match="elevation_deg"):
        from_dict(sun.SunConfig, {"elevation_deg": -5.0}, "scenario.sun")
    with pytest.raises(ConfigError, match="below the horizon"):
        from_dict(sun.SunConfig, {"time_utc": "2026-06-21T04:00:00"}, "scenario.sun")  # night in Waterloo


def test_sun_disk_directions_within_aperture():
    d = sun.direction_to_sun_W(40.0, 10.0)
    dirs = sun.sun_disk_directions_W(d, n_rings=2)
    ang = np.degrees(np.arccos(np.clip(dirs @ d, -1, 1)))
    assert len(dirs) == 13
    assert ang.max() <= sun.SUN_APERTURE_DEG / 2 + 1e-9
    assert ang.max() > 0.1


@settings(max_examples=50, deadline=None)
@given(st.floats(-3, 3), st.floats(-1.5, 1.5), st.floats(-3, 3))
def test_rpy_round_trip(roll, pitch, yaw):
    R = frames.rpy_to_R(roll, pitch, yaw)
    assert frames.is_rotation(R)
    np.testing.assert_allclose(frames.rpy_to_R(*frames.R_to_rpy(R)), R, atol=1e-9)
    # our convention, Z-Y-X: R = Rz(yaw) Ry(pitch) Rx(roll), scipy's intrinsic "ZYX"
    np.testing.assert_allclose(R, Rotation.from_euler("ZYX", [yaw, pitch, roll]).as_matrix(), atol=1e-12)
    # |pitch| < pi/2 and |roll|, |yaw| < pi: the angles come back themselves
    np.testing.assert_allclose(frames.R_to_rpy(R), (roll, pitch, yaw), atol=1e-9)


def hamilton_R(q_xyzw):
    """Rotation of the unit Hamilton quaternion (x, y, z, w): the convention, written out."""
    x, y, z, w = np.asarray(q_xyzw) / np.linalg.norm(q_xyzw)
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                     [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                     [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])


@settings(max_examples=50, deadline=None)
@given(st.lists(st.floats(-1, 1), min_size=4, max_size=4).filter(lambda q: np.linalg.norm(q) > 0.1))
def test_quaternion_round_trip(q):
    R = frames.quat_xyzw_to_R(np.array(q))
    np.testing.assert_allclose(frames.quat_xyzw_to_R(frames.R_to_quat_xyzw(R)), R, atol=1e-9)
    # order x, y, z, w (scalar last), Hamilton, normalised on input
    np.testing.assert_allclose(R, hamilton_R(q), atol=1e-12)
    # back: the same unit quaternion up to sign, with w >= 0
    back, u = frames.R_to_quat_xyzw(R), np.array(q) / np.linalg.norm(q)
    assert back[3] >= 0.0 and np.linalg.norm(back) == pytest.approx(1.0, abs=1e-12)
    assert min(np.linalg.norm(back - u), np.linalg.norm(back + u)) < 1e-9


def test_quaternion_convention_by_hand():
    h = 0.25   # rot_z(0.5): half-angle 0.25 about +z
    np.testing.assert_allclose(frames.R_to_quat_xyzw(frames.rot_z(0.5)), [0, 0, math.sin(h), math.cos(h)], atol=1e-12)
    # 3.5 rad about +z is -2.78 rad: the w >= 0 form is the negated half-angle 1.75 quaternion
    np.testing.assert_allclose(frames.R_to_quat_xyzw(frames.rot_z(3.5)),
                               [0, 0, -math.sin(1.75), -math.cos(1.75)], atol=1e-12)


def test_T_inv(rng):
    R = frames.rpy_to_R(*rng.uniform(-1, 1, 3))
    T = frames.make_T(R, rng.normal(size=3))
    np.testing.assert_allclose(T @ frames.T_inv(T), np.eye(4), atol=1e-12)
    # (slerp moved to scipy inside estimation.history: tests/estimation/test_history.py)


def test_attitude_from_acceleration():
    R = quadrotor.attitude_from_acceleration(np.zeros(3), 0.3)
    np.testing.assert_allclose(R, frames.rot_z(0.3), atol=1e-12)
    # Accelerating forward (+x) at g tilts the body 45 deg nose-down (thrust forward).
    R = quadrotor.attitude_from_acceleration(np.array([9.81, 0.0, 0.0]), 0.0)
    assert R[:, 2] == pytest.approx([math.sqrt(0.5), 0.0, math.sqrt(0.5)])
    # A demand beyond free fall saturates instead of flipping.
    R = quadrotor.attitude_from_acceleration(np.array([0.0, 0.0, -30.0]), 0.0)
    assert R[2, 2] > 0.99


@settings(max_examples=100, deadline=None)
@given(st.floats(-40, 40), st.floats(-40, 40), st.floats(-40, 40), st.floats(-3.1, 3.1))
def test_attitude_yaw_is_the_heading_and_body_z_the_limited_thrust(ax, ay, az, yaw):
    g = 9.81
    R = quadrotor.attitude_from_acceleration(np.array([ax, ay, az]), yaw, g)
    assert frames.is_rotation(R)
    # the given heading is the Z-Y-X Euler yaw (the plant's convention)
    assert abs(frames.wrap_angle(frames.R_to_rpy(R)[2] - yaw)) < 1e-9
    # body z along the thrust a + g e_z, its vertical part at least 0.3 g, its tilt
    # at most MAX_TILT, keeping the azimuth
    t = np.array([ax, ay, max(az + g, 0.3 * g)])
    tilt = math.atan2(math.hypot(t[0], t[1]), t[2])
    z_b = R[:, 2]
    assert math.acos(min(1.0, z_b[2])) <= quadrotor.MAX_TILT + 1e-12
    if tilt <= quadrotor.MAX_TILT:
        np.testing.assert_allclose(z_b, t / np.linalg.norm(t), atol=1e-12)
    else:
        assert math.acos(z_b[2]) == pytest.approx(quadrotor.MAX_TILT, abs=1e-12)
        h = math.hypot(t[0], t[1])
        np.testing.assert_allclose(z_b[:2] / math.hypot(z_b[0], z_b[1]), t[:2] / h, atol=1e-12)


def test_camera_mount_down_and_tilted():
    T_WB = frames.make_T(frames.rpy_to_R(0.2, -0.1, 0.7), [1.0, 2.0, 5.0])
    mount = quadrotor.CameraMountConfig(mount="gimbal")
    T_WC = quadrotor.T_WC_from_body(T_WB, mount)
    # Gimbal: looking straight down whatever the body's roll and pitch; image-up = heading.
    assert T_WC[:3, 2] == pytest.approx([0.0, 0.0, -1.0], abs=1e-12)
    assert -T_WC[:3, 1] == pytest.approx([math.cos(0.7), math.sin(0.7), 0.0], abs=1e-12)
    tilted = quadrotor.T_WC_from_body(frames.make_T(), quadrotor.CameraMountConfig(pitch_deg=30.0))
    assert tilted[:3, 2] == pytest.approx([0.5, 0.0, -math.cos(math.radians(30))], abs=1e-12)


def test_hover_straight_down_sees_tag_upright():
    cfg = scenario.ScenarioConfig(approach=approach.ApproachConfig(kind="hover", start_offset=(0.0, 0.0, 3.0)))
    s = scenario.world_states(cfg, np.array([0.0, 1.0]))[1]
    T_CF = np.linalg.inv(s.T_WC) @ s.T_WF
    np.testing.assert_allclose(T_CF[:3, :3], np.eye(3), atol=1e-9)
    # Camera 0.1 m below the body, body 3 m above the tag.
    assert T_CF[:3, 3] == pytest.approx([0.0, 0.0, 2.9], abs=1e-6)


def test_glide_ends_at_end_offset():
    cfg = approach.ApproachConfig(kind="glide", start_offset=(-4.0, 1.0, 6.0), end_offset=(0.0, 0.0, 1.0))
    np.testing.assert_allclose(approach.offset_P(cfg, 0.0), [-4.0, 1.0, 6.0])
    np.testing.assert_allclose(approach.offset_P(cfg, 1.0), [0.0, 0.0, 1.0])
    with pytest.raises(ValueError, match="start_offset"):
        approach.ApproachConfig(start_offset=(0.0, 0.0, -1.0))
