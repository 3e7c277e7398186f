"""PID: closed-form steps, anti-windup, derivative filter; acceleration -> attitude; tracking."""

import dataclasses
import math

import numpy as np
import pytest

from alight.config import ConfigError, from_dict
from alight.control.pid import (
    PIDGains,
    PositionController,
    PositionControllerConfig,
    TargetState,
    attitude_from_acceleration,
    pid_init,
    pid_step,
)
from alight.frames import rpy_to_R
from alight.scenes import plant as PL
from alight.scenes import quadrotor as Q

G = 9.81


def run(gains, errors, measurements, dt=0.01, rate_ff=0.0):
    s = pid_init(1)
    out = []
    for e, y in zip(errors, measurements):
        s, u = pid_step(s, gains, e, y, dt, rate_ff=rate_ff)
        out.append(float(u[0]))
    return s, np.array(out)


def test_p_only_step_response_and_output_limit():
    _, u = run(PIDGains(kp=2.0), [1.5] * 5, [0.0] * 5)
    np.testing.assert_allclose(u, 3.0, atol=0)
    _, u = run(PIDGains(kp=2.0, out_min=-1.0, out_max=2.5), [1.5, -4.0], [0.0, 0.0])
    np.testing.assert_allclose(u, [2.5, -1.0], atol=0)


def test_integral_ramps_in_closed_form():
    kp, ki, dt, e = 0.5, 0.8, 0.01, 1.25
    _, u = run(PIDGains(kp=kp, ki=ki), [e] * 100, [0.0] * 100, dt=dt)
    k = np.arange(1, 101)
    np.testing.assert_allclose(u, kp * e + ki * k * dt * e, rtol=1e-12)


def test_integral_windup_is_clamped_at_the_limit():
    g = PIDGains(kp=0.0, ki=2.0, i_limit=0.7)
    s, u = run(g, [1.0] * 500, [0.0] * 500)
    assert u.max() == pytest.approx(0.7, abs=1e-12)
    assert u[-1] == pytest.approx(0.7, abs=1e-12)
    assert g.ki * s.integral[0] == pytest.approx(0.7, abs=1e-12)
    # 0.7 / (2 * 0.01) = 35 steps to reach it, linear before
    np.testing.assert_allclose(u[:30], 2.0 * 0.01 * np.arange(1, 31), rtol=1e-12)


def test_conditional_integration_freezes_while_saturated():
    g = PIDGains(kp=1.0, ki=1.0, out_max=2.0, out_min=-2.0)
    s, u = run(g, [5.0] * 300, [0.0] * 300)          # saturated from the first step
    assert np.all(u == 2.0)
    assert s.integral[0] == pytest.approx(0.0)        # kp e alone is past the limit: nothing integrated
    s2, u2 = pid_step(s, g, -0.5, 0.0, 0.01)
    assert u2[0] == pytest.approx(-0.5 + 1.0 * (-0.005))   # recovers at once: no wound-up integral
    # Without the clamp a naive integral would have reached 15 (3 s at e = 5).


def test_integral_separation_band():
    g = PIDGains(kp=0.0, ki=1.0, i_band=1.0)
    s, _ = run(g, [2.0] * 50, [0.0] * 50)
    assert s.integral[0] == 0.0
    s, _ = run(g, [0.5] * 50, [0.0] * 50)
    assert s.integral[0] == pytest.approx(0.25)


def test_derivative_of_filtered_measurement_step():
    kd, tau, dt = 0.4, 0.05, 0.01
    g = PIDGains(kp=0.0, kd=kd, tau_d=tau)
    y = [0.0] + [1.0] * 20                             # first call initialises the filter: no kick
    _, u = run(g, [0.0] * 21, y, dt=dt)
    alpha = 1.0 - math.exp(-dt / tau)
    k = np.arange(1, 21)
    expected = -kd * alpha * (1 - alpha) ** (k - 1) / dt
    assert u[0] == 0.0
    np.testing.assert_allclose(u[1:], expected, rtol=1e-12)


def test_derivative_of_a_ramp_settles_and_rate_feedforward_cancels_it():
    dt, r = 0.01, 2.0
    t = np.arange(200) * dt
    _, u = run(PIDGains(kp=0.0, kd=1.0, tau_d=0.05), [0.0] * 200, r * t, dt=dt)
    assert u[-1] == pytest.approx(-r, rel=1e-9)
    _, u = run(PIDGains(kp=0.0, kd=1.0, tau_d=0.05), [0.0] * 200, r * t, dt=dt, rate_ff=r)
    assert abs(u[-1]) < 1e-9
    _, u = run(PIDGains(kp=0.0, kd=1.0, tau_d=0.0), [0.0] * 5, r * t[:5], dt=dt)   # unfiltered
    np.testing.assert_allclose(u[1:], -r, rtol=1e-12)


def test_gains_validate_through_config():
    assert from_dict(PIDGains, {"kp": 2.0, "out_min": -1, "out_max": 1}).kp == 2.0
    with pytest.raises(ConfigError, match="kd"):
        from_dict(PIDGains, {"kd": -1.0})
    with pytest.raises(ConfigError):
        from_dict(PIDGains, {"out_min": 1.0, "out_max": 0.0})
    with pytest.raises(ConfigError, match="xy.kp"):
        from_dict(PositionControllerConfig, {"xy": {"kp": -1.0}})
    partial = from_dict(PositionControllerConfig, {"xy": {"kp": 2.0}})
    assert partial.xy.kp == 2.0 and partial.xy.kd == PositionControllerConfig().xy.kd == 3.0   # siblings kept
    from alight.config import dumps_toml, loads_toml
    cfg = PositionControllerConfig()
    assert loads_toml(PositionControllerConfig, dumps_toml(cfg)) == cfg


# ----------------------------------------------------------------- attitude conversion

NODRAG = PositionControllerConfig(drag_xy=0.0, drag_z=0.0, drag_quad_xy=0.0, drag_quad_z=0.0)


def test_hover_and_signs_of_roll_and_pitch():
    c = attitude_from_acceleration([0, 0, 0], 0.3, cfg=NODRAG)
    assert (c.roll, c.pitch, c.thrust, c.yaw) == pytest.approx((0.0, 0.0, G, 0.3))
    fwd = attitude_from_acceleration([1.0, 0, 0], 0.0, cfg=NODRAG)
    assert fwd.pitch == pytest.approx(math.atan(1.0 / G)) and fwd.roll == pytest.approx(0.0)
    left = attitude_from_acceleration([0, 1.0, 0], 0.0, cfg=NODRAG)
    assert left.roll == pytest.approx(-math.atan(1.0 / G)) and left.pitch == pytest.approx(0.0)
    # facing +y (yaw 90 deg) the same +y acceleration is forward: pitch
    fy = attitude_from_acceleration([0, 1.0, 0], math.pi / 2, cfg=NODRAG)
    assert fy.pitch == pytest.approx(math.atan(1.0 / G)) and fy.roll == pytest.approx(0.0, abs=1e-12)


@pytest.mark.parametrize("a, yaw, v", [([1.0, -2.0, 0.5], 0.7, [0, 0, 0]), ([-3.0, 1.0, -1.0], -2.5, [4.0, -1.0, 0.5])])
def test_thrust_vector_round_trip_and_quadrotor_convention(a, yaw, v):
    cfg = PositionControllerConfig()
    c = attitude_from_acceleration(a, yaw, v, cfg)
    thrust_W = c.thrust * rpy_to_R(c.roll, c.pitch, c.yaw)[:, 2]
    v = np.asarray(v, dtype=float)
    kxy = cfg.drag_xy + cfg.drag_quad_xy * math.hypot(v[0], v[1])
    drag = np.array([kxy, kxy, cfg.drag_z + cfg.drag_quad_z * abs(v[2])]) * v
    down = cfg.drag_down_xy4 * (v[0] ** 2 + v[1] ** 2) ** 2   # the drag's vertical part in forward flight
    np.testing.assert_allclose(thrust_W, np.asarray(a) + [0, 0, G + down] + drag, atol=1e-12)
    # The attitude of scenes.quadrotor's construction (no drag there; within both
    # tilt limits here): one geometry, ``yaw`` the Z-Y-X Euler yaw (what the plant's
    # rpy holds) for the controller and the datasets' approach attitudes alike.
    c0 = attitude_from_acceleration(a, yaw, cfg=NODRAG)
    R0 = rpy_to_R(c0.roll, c0.pitch, c0.yaw)
    R = Q.attitude_from_acceleration(np.asarray(a), yaw)
    np.testing.assert_allclose(R0[:, 2], R[:, 2], atol=1e-12)
    assert (R.T @ R0)[2, 2] == pytest.approx(1.0, abs=1e-12)
    assert math.atan2(R0[1, 0], R0[0, 0]) == pytest.approx(yaw, abs=1e-12)
    np.testing.assert_allclose(R0, R, atol=1e-12)


def test_tilt_and_thrust_are_limited():
    cfg = PositionControllerConfig(max_tilt_deg=30.0, thrust_max=12.0, drag_xy=0.0, drag_z=0.0, drag_quad_xy=0.0,
                                   drag_quad_z=0.0)
    c = attitude_from_acceleration([20.0, 0.0, 5.0], 0.0, cfg=cfg)
    assert c.tilt == pytest.approx(math.radians(30.0))
    assert c.thrust == 12.0                 # |t| = 14.81 / cos 30 deg = 17.1, clamped
    down = attitude_from_acceleration([0.0, 0.0, -30.0], 0.0, cfg=cfg)
    assert down.thrust == cfg.thrust_min and down.tilt == pytest.approx(0.0)


# ----------------------------------------------------------------- closed loop


def test_position_controller_tracks_a_5mps_target_in_the_plant():
    pc, dt, h = PL.PlantConfig(), 0.01, math.radians(30.0)
    target = lambda t: TargetState((5.0 * t * math.cos(h), 5.0 * t * math.sin(h), 0.5), h, 5.0)
    off = np.array([0.0, 0.0, 3.0])
    q = PL.QuadState.hover(target(0).point_W(off) + [-1.0, 0.5, 0.5], yaw=h, v_W=target(0).v_W)
    ctrl = PositionController()
    errs = []
    for k in range(1000):
        tg = target(k * dt)
        cmd, _ = ctrl.update(dt, q.p_W, q.v_W, tg.point_W(off), tg.v_W, tg.a_W, yaw=tg.theta)
        q = PL.step(q, cmd, dt, pc)
        errs.append(np.linalg.norm(target((k + 1) * dt).point_W(off) - q.p_W))
    assert max(errs[-200:]) < 0.05          # within 5 cm after 8 s
    assert max(errs) < 1.6                  # no large overshoot on the way (start error 1.2 m)


@pytest.mark.parametrize("speed", [2.0, 6.0, 10.0, 14.0, 20.0, 22.0])
def test_identified_drag_holds_the_plants_steady_level_flight_tilt(speed):
    # The flight software's world-frame drag (a fit) against the plant's body-frame
    # drag (its rotor part at the thrust it flies with): the tilt and the thrust each needs
    # to hold ``speed`` level in still air, within 0.5 deg (fitted: 0.40) and 1.5 % (fitted:
    # 1.2). The thrust counts: at 20 m/s the plant's body-z drag at 31 deg pushes down, the
    # height needs 1.27 g; a fit of the tilt alone (0.117 + 0.009 |v|) asked for 1.17 g, and
    # the wind estimate read the missing horizontal force as a 1.1 m/s headwind.
    from alight.scenes.plant import PlantConfig, trim
    q = trim([0.0, 0.0, 10.0], (speed, 0.0, 0.0), 0.0, PlantConfig())
    c = attitude_from_acceleration([0.0, 0.0, 0.0], 0.0, [speed, 0.0, 0.0])
    assert math.degrees(abs(c.pitch - q.tilt)) < 0.5
    assert c.thrust == pytest.approx(q.thrust, rel=0.015)


def test_target_prediction_is_the_two_wheel_arc():
    from alight.control import TargetState

    tg = TargetState((30.0, 0.0, 0.5), math.pi / 2, 10.0, 10.0 / 30.0)   # on a 30 m circle round the origin
    for dt in (0.5, 3.0, 9.0):
        p = tg.predict(dt)
        ang = 10.0 / 30.0 * dt
        np.testing.assert_allclose(p.p_W, [30.0 * math.cos(ang), 30.0 * math.sin(ang), 0.5], atol=1e-9)
        assert p.theta == pytest.approx(math.atan2(math.sin(math.pi / 2 + ang), math.cos(math.pi / 2 + ang)))
    straight = TargetState((1.0, 2.0, 0.5), 0.0, 5.0).predict(2.0)
    np.testing.assert_allclose(straight.p_W, [11.0, 2.0, 0.5], atol=1e-12)


def test_a_braking_target_predicted_with_its_acceleration_stops_and_does_not_reverse():
    """TargetState.accelerated / predict(accelerate=True): 6 m/s braking at 3 m/s^2 covers
    6 m in the 2 s to its stop and then stands (not the 4.5 m of 3 s of constant
    deceleration); speeding up gives v + a t and a t^2 / 2 extra; the plain prediction
    carries no acceleration."""
    from alight.control.pid import TargetState

    tg = TargetState((1.0, 2.0, 0.5), 0.5, 6.0, 0.0, 0.0, -3.0)
    p3 = tg.predict(3.0, accelerate=True)
    np.testing.assert_allclose(p3.p_W, [1.0 + 6.0 * np.cos(0.5), 2.0 + 6.0 * np.sin(0.5), 0.5], atol=1e-9)
    assert p3.v == 0.0 and p3.a == 0.0
    p1 = tg.predict(1.0, accelerate=True)
    assert p1.v == pytest.approx(3.0) and np.linalg.norm(p1.p_W - tg.p_W) == pytest.approx(4.5)
    up = TargetState((0.0, 0.0, 0.0), 0.0, 2.0, 0.0, 0.0, 1.0).accelerated(2.0)
    assert up.v == pytest.approx(4.0) and up.p_W[0] == pytest.approx(2.0)   # the extra a t^2 / 2 only
    plain = tg.predict(1.0)
    assert plain.a == 0.0 and plain.v == 6.0
    # stopped with a lagging deceleration: stands; a speed's noise below 0 does not reverse a pull-away
    stood = TargetState((0.0, 0.0, 0.0), 0.0, 0.0, 0.0, 0.0, -2.4).accelerated(2.0)
    assert stood.v == 0.0 and stood.p_W[0] == 0.0
    away = TargetState((0.0, 0.0, 0.0), 0.0, -0.05, 0.0, 0.0, 2.4).accelerated(1.0)
    assert away.v == pytest.approx(2.4) and away.p_W[0] == pytest.approx(1.2 + 0.05)
    # held at most hold_s, then on at the speed reached
    held = TargetState((0.0, 0.0, 0.0), 0.0, 2.0, 0.0, 0.0, 1.0).accelerated(3.0, hold_s=1.0)
    assert held.v == pytest.approx(3.0) and held.p_W[0] == pytest.approx(0.5 + 1.0 * 2.0)
    np.testing.assert_allclose(tg.a_W, [-3.0 * np.cos(0.5), -3.0 * np.sin(0.5), 0.0])


def test_the_integral_hands_over_between_controllers():
    """PositionController.preload / integral_accel: a controller that held off a steady
    1.5 m/s^2 disturbance hands it to a fresh one, which then commands the same
    acceleration at zero error (no bump); the i_limit still applies."""
    from alight.control.pid import PositionController, PositionControllerConfig

    a = PositionController(PositionControllerConfig())
    for _ in range(2000):                       # a constant 0.3 m error for 20 s: the integral winds up
        a.update(0.01, [0.0, 0.0, 0.0], [0.0, 0.0, 0.0], [0.3, 0.0, 0.0], [0.0, 0.0, 0.0])
    held = a.integral_accel()
    assert held[0] == pytest.approx(3.0)        # 0.3 m x 20 s x ki 1.0 = 6, limited to i_limit 3
    b = PositionController(PositionControllerConfig())
    b.preload([1.5, -0.5, 0.2])
    np.testing.assert_allclose(b.integral_accel(), [1.5, -0.5, 0.2])
    _, acc = b.update(0.01, [0.0, 0.0, 0.0], [0.0, 0.0, 0.0], [0.0, 0.0, 0.0], [0.0, 0.0, 0.0])
    np.testing.assert_allclose(acc, [1.5, -0.5, 0.2], atol=1e-12)
    b.preload([9.0, 0.0, 0.0])
    assert b.integral_accel()[0] == pytest.approx(3.0)


@pytest.mark.parametrize("frame, bound", [("path", (0.0, 0.01)), ("world", (0.05, 0.2))])
def test_a_disturbance_fixed_in_the_turning_path_is_held_by_a_path_frame_integral(frame, bound):
    """A point mass on a 30 m circle at 10 m/s with 0.35 m/s^2 of unmodelled drag along -e_x of
    the path (what the identified drag misses on a banked turn): an integral held in the
    path's frame settles to zero error; one held in W chases a disturbance that turns at
    omega and leaves |e| = d / |s^2 + kd s + kp + ki / s| at s = j omega (0.10 m here). The D
    term's measurement filter is off: its lag on the 10 m/s velocity would add a disturbance
    of its own (kd v omega tau_d = 0.5 m/s^2, also fixed in the path, also held by "path")."""
    from alight.control.pid import HorizontalGains, PositionController, PositionControllerConfig

    R, v, d, dt = 30.0, 10.0, 0.35, 0.002
    w = v / R
    pc = PositionController(PositionControllerConfig(xy=HorizontalGains(tau_d=0.0), integral_frame=frame))
    p, vel = np.array([R, 0.0, 0.0]), np.array([0.0, v, 0.0])
    for k in range(15000):
        t = k * dt
        th = w * t + math.pi / 2                    # heading of the path
        ref = np.array([R * math.cos(w * t), R * math.sin(w * t), 0.0])
        vref = v * np.array([math.cos(th), math.sin(th), 0.0])
        aff = -v * w * np.array([math.cos(w * t), math.sin(w * t), 0.0])
        err = float(np.linalg.norm(ref - p))
        _, a = pc.update(dt, p, vel, ref, vref, aff, yaw=th)
        a = a - d * np.array([math.cos(th), math.sin(th), 0.0])
        a[2] = 0.0
        vel = vel + dt * a
        p = p + dt * vel
    assert bound[0] <= err <= bound[1]
    if frame == "world":
        s = 1j * w
        assert err == pytest.approx(d / abs(s * s + 3.0 * s + 3.0 + 1.0 / s), rel=0.15)


def test_carried_point_moves_with_the_turning_target_as_finite_differences_say():
    """A point 5 m behind and 1 m left of the tag, moving in the target's axes, on a 30 m
    circle at 10 m/s: carried_W's velocity and acceleration against central differences
    of its position along the exact arc (TargetState.predict), within 1e-4."""
    tg0 = TargetState((3.0, -2.0, 0.5), 0.4, 10.0, omega=10.0 / 30.0, v_z=0.1)
    r0, vr, ar = np.array([-5.0, 1.0, 3.0]), np.array([1.5, -0.3, -1.0]), np.array([0.4, 0.2, 0.1])

    def p_at(t):
        return tg0.predict(t).carried_W(r0 + vr * t + 0.5 * ar * t * t)[0]

    h = 1e-3
    p, v, a = tg0.carried_W(r0, vr, ar)
    np.testing.assert_allclose(p, p_at(0.0), atol=1e-12)
    np.testing.assert_allclose(v, (p_at(h) - p_at(-h)) / (2 * h), atol=1e-4)
    np.testing.assert_allclose(a, (p_at(h) - 2 * p + p_at(-h)) / (h * h), atol=1e-4)
    # On a straight road (omega 0) it is the plain offset: point_W, v_T + v_rel, a_T + a_rel.
    st = TargetState((0.0, 0.0, 0.0), 0.0, 14.0, a=-1.0)
    p, v, a = st.carried_W(r0, vr, ar)
    np.testing.assert_allclose(p, st.point_W(r0))
    np.testing.assert_allclose(v, st.v_W + vr)
    np.testing.assert_allclose(a, st.a_W + ar)


def test_with_drag_down_lean_a_level_off_at_speed_asks_the_plant_for_no_downforce():
    # (control.pid.PositionControllerConfig.drag_down_lean, off by default: measured worse at
    # 20 m/s, its doc) 20 m/s of still air, the level-off's tilt limit 0: the plant's level airframe meets
    # the air in its rotor plane (body-z air speed 0), its drag is horizontal, the height is
    # held on g alone (scenes.plant.body_drag); at the lean that holds 20 m/s it needs the
    # steady fit's g + 0.85 m/s^2 (the fit's own test: test_planner's shared drag)
    plant = PL.PlantConfig()
    dg = PL.calibrate_drag(plant)
    v = [20.0, 0.0, 0.0]
    cfg = PositionControllerConfig(drag_down_lean=True)
    level = attitude_from_acceleration([0.0, 0.0, 0.0], 0.0, v, cfg, max_tilt=0.0)
    assert level.tilt == pytest.approx(0.0)
    bx, by, bz = PL.body_drag(20.0, 0.0, 0.0, dg, level.thrust)
    assert bz == 0.0 and level.thrust - plant.g - bz == pytest.approx(0.0, abs=1e-9)   # held: no climb
    old = attitude_from_acceleration([0.0, 0.0, 0.0], 0.0, v, dataclasses.replace(cfg, drag_down_lean=False),
                                     max_tilt=0.0)
    assert old.thrust - plant.g == pytest.approx(cfg.drag_down(20.0, 0.0)) and old.thrust - plant.g > 0.8
    lean = attitude_from_acceleration([0.0, 0.0, 0.0], 0.0, v, cfg)   # the 35 deg limit allows the 31 deg lean
    assert lean.thrust * math.cos(lean.tilt) == pytest.approx(plant.g + cfg.drag_down(20.0, 0.0), rel=1e-12)
    # half the lean's tangent: half the downforce
    t_lean = math.tan(lean.tilt)
    half = cfg.drag_down_limited(20.0, 0.0, math.atan(0.5 * t_lean))
    assert half == pytest.approx(0.5 * cfg.drag_down(20.0, 0.0), rel=1e-9)
