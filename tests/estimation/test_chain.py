"""Measurement chain C -> G -> BP -> W: hand-computed hops, compositions, rejections."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from alight.estimation.chain import (
    R_GC_DOWN,
    GimbalAngles,
    GimbalMount,
    R_BPG_from_angles,
    T_WC_from,
    body_planar_yaw,
    p_BP_from_gimbal,
    p_G_from_camera,
    p_W_from_body_planar,
    tag_position_W,
)
from alight.frames import is_rotation, look_at_R, make_T, rot_z, rpy_to_R, transform_points

TOL = 1e-12  # every hand case is exact up to rounding of sin/cos


def T_cam(p_CF):
    return make_T(np.eye(3), p_CF)


def test_default_mount_is_down_looking_with_image_up_forward():
    R = R_GC_DOWN
    assert is_rotation(R)
    np.testing.assert_allclose(R @ [0, 0, 1], [0, 0, -1], atol=TOL)   # optical axis down
    np.testing.assert_allclose(R @ [0, -1, 0], [1, 0, 0], atol=TOL)   # image up = body forward
    np.testing.assert_allclose(R @ [1, 0, 0], [0, -1, 0], atol=TOL)   # image right = body right
    # the same rotation from frames.look_at_R (forward = down, up hint = forward)
    np.testing.assert_allclose(look_at_R([0, 0, -1], [1, 0, 0]), R, atol=TOL)


def test_hop_camera_to_gimbal_hand_case():
    # tag 1 m forward, 2 m left, 10 m below: in C it is left (-x) and up (-y) of centre
    mount = GimbalMount(p_GC=[0.01, 0.02, -0.03])
    p_G = p_G_from_camera(T_cam([-2.0, -1.0, 10.0]), mount)
    np.testing.assert_allclose(p_G, [1.01, 2.02, -10.03], atol=TOL)


def test_hop_gimbal_to_body_planar_hand_cases():
    mount = GimbalMount(p_BPG=[0.1, 0.0, -0.05])
    p_G = np.array([0.0, 0.0, -10.0])
    # zero angles: G == BP up to the pivot offset
    np.testing.assert_allclose(p_BP_from_gimbal(p_G, GimbalAngles(), mount), [0.1, 0.0, -10.05], atol=TOL)
    # pitch +30 deg about y(left): the down view swings backwards: (-10 sin30, 0, -10 cos30)
    got = p_BP_from_gimbal(p_G, GimbalAngles(0.0, math.radians(30)), mount)
    np.testing.assert_allclose(got, [0.1 - 5.0, 0.0, -0.05 - 10 * math.sqrt(3) / 2], atol=TOL)
    # roll +30 deg about x(forward): the down view swings left: (0, 10 sin30, -10 cos30)
    got = p_BP_from_gimbal(p_G, GimbalAngles(math.radians(30), 0.0), mount)
    np.testing.assert_allclose(got, [0.1, 5.0, -0.05 - 10 * math.sqrt(3) / 2], atol=TOL)
    # roll 90 then pitch 90 (intrinsic): Rx(90) Ry(90) by hand; x_G -> +y_BP, y_G -> +z_BP, z_G -> +x_BP
    R = R_BPG_from_angles(GimbalAngles(math.pi / 2, math.pi / 2))
    np.testing.assert_allclose(R, [[0, 0, 1], [1, 0, 0], [0, 1, 0]], atol=TOL)


def test_hop_body_planar_to_world_hand_case():
    # yaw 90 deg: BP forward = W north (+y), BP left = W west (-x)
    got = p_W_from_body_planar([1.0, 2.0, -3.0], [10.0, 20.0, 30.0], math.pi / 2)
    np.testing.assert_allclose(got, [10.0 - 2.0, 20.0 + 1.0, 27.0], atol=TOL)


def test_full_chain_hand_case():
    # body at (5, 6, 12) yawed 180 deg (facing west), camera level and down, tag
    # seen 2 m "up" in the image at 12 m depth: 2 m body-forward = 2 m west.
    got = tag_position_W(T_cam([0.0, -2.0, 12.0]), GimbalMount(), GimbalAngles(), [5.0, 6.0, 12.0], math.pi)
    np.testing.assert_allclose(got, [3.0, 6.0, 0.0], atol=TOL)


def test_body_planar_yaw_drops_roll_and_pitch():
    for roll, pitch, yaw in [(0.3, -0.2, 1.0), (-0.5, 0.4, -2.9), (0.0, 0.0, 0.0)]:
        assert body_planar_yaw(rpy_to_R(roll, pitch, yaw)) == pytest.approx(yaw, abs=1e-12)


finite = st.floats(-50, 50, allow_nan=False)
angle = st.floats(-math.pi, math.pi, allow_nan=False)
tilt = st.floats(-1.2, 1.2, allow_nan=False)


@settings(max_examples=60, deadline=None)
@given(p_CF=st.tuples(finite, finite, st.floats(0.1, 50)), roll=tilt, pitch=tilt, yaw=angle,
       p_WB=st.tuples(finite, finite, finite), p_GC=st.tuples(finite, finite, finite),
       p_BPG=st.tuples(finite, finite, finite), r=st.tuples(angle, tilt, angle))
def test_chain_equals_composed_camera_pose(p_CF, roll, pitch, yaw, p_WB, p_GC, p_BPG, r):
    """Hop-by-hop result == T_WC @ p_CF with T_WC = T_WBP T_BPG T_GC, and it is rigid."""
    mount = GimbalMount(R_GC=rpy_to_R(*r), p_GC=np.array(p_GC) * 0.01, p_BPG=np.array(p_BPG) * 0.01)
    ang = GimbalAngles(roll, pitch)
    T_WC = T_WC_from(mount, ang, p_WB, yaw)
    p_W = tag_position_W(T_cam(p_CF), mount, ang, p_WB, yaw)
    np.testing.assert_allclose(p_W, transform_points(T_WC, np.array(p_CF)), atol=1e-9)
    # distance to the camera centre is preserved by every hop
    assert np.linalg.norm(p_W - T_WC[:3, 3]) == pytest.approx(np.linalg.norm(p_CF), rel=1e-12, abs=1e-9)


@settings(max_examples=40, deadline=None)
@given(yaw=angle, dyaw=angle, p_CF=st.tuples(finite, finite, st.floats(0.1, 50)))
def test_body_yaw_rotates_the_offset_about_up(yaw, dyaw, p_CF):
    mount, ang, p_WB = GimbalMount(), GimbalAngles(0.1, -0.2), np.array([1.0, 2.0, 3.0])
    a = tag_position_W(T_cam(p_CF), mount, ang, p_WB, yaw) - p_WB
    b = tag_position_W(T_cam(p_CF), mount, ang, p_WB, yaw + dyaw) - p_WB
    np.testing.assert_allclose(b, rot_z(dyaw) @ a, atol=1e-9)


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
def test_non_finite_inputs_rejected_with_reason(bad):
    T = T_cam([0.0, 0.0, 5.0])
    T_bad = T.copy()
    T_bad[1, 3] = bad
    with pytest.raises(ValueError, match=r"T_CF: non-finite value .* at index \(1, 3\)"):
        p_G_from_camera(T_bad, GimbalMount())
    with pytest.raises(ValueError, match="p_G: non-finite"):
        p_BP_from_gimbal([0.0, bad, 1.0], GimbalAngles(), GimbalMount())
    with pytest.raises(ValueError, match="GimbalAngles.pitch: non-finite"):
        GimbalAngles(0.0, bad)
    with pytest.raises(ValueError, match="yaw: non-finite"):
        p_W_from_body_planar([0.0, 0.0, 0.0], [0.0, 0.0, 0.0], bad)
    with pytest.raises(ValueError, match="p_WB: non-finite"):
        tag_position_W(T, GimbalMount(), GimbalAngles(), [0.0, bad, 0.0], 0.0)
    with pytest.raises(ValueError, match="GimbalMount.p_GC: non-finite"):
        GimbalMount(p_GC=[0.0, 0.0, bad])


def test_malformed_inputs_rejected_with_reason():
    with pytest.raises(ValueError, match=r"T_CF: expected shape \(4, 4\)"):
        p_G_from_camera(np.eye(3), GimbalMount())
    with pytest.raises(ValueError, match="not in front of the camera"):
        p_G_from_camera(T_cam([0.0, 0.0, -1.0]), GimbalMount())
    with pytest.raises(ValueError, match="last row"):
        p_G_from_camera(T_cam([0.0, 0.0, 1.0]).T, GimbalMount())
    with pytest.raises(ValueError, match="R_GC: not a rotation"):
        GimbalMount(R_GC=np.diag([1.0, 1.0, -1.0]))
    with pytest.raises(ValueError, match="R_WB: not a rotation"):
        body_planar_yaw(2 * np.eye(3))


def test_mount_arrays_are_read_only():
    m = GimbalMount()
    with pytest.raises(ValueError):
        m.p_GC[0] = 1.0
    assert R_GC_DOWN.flags.writeable is False
