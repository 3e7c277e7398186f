"""The landing controller's level-off before contact (DART's 'level just before touchdown')."""

import dataclasses
import math

import numpy as np
import pytest

from alight.control.landing import LandingConfig, LandingController, landing_reference, landing_request
from alight.control.pid import TargetState
from alight.control.planner import Planner, PlannerConfig


def LC(**kw) -> LandingConfig:
    """The landing config with the level-off level (``level_flare_deg`` 0, the default before
    2026-12-25): the level-off's closed forms below are the level one's; the flare has its own
    test."""
    return LandingConfig(**{"level_flare_deg": 0.0, **kw})


def _plan_14(cfg: LandingConfig = LC()):
    """The landing plan from 2 m above and 1 m behind a deck at 14 m/s (0.5 m high), its end
    from ``cfg``: the plan's feed-forward leans the vehicle ~20 deg into the drag."""
    target = TargetState((0.0, 0.0, 0.5), 0.0, 14.0)
    plan = Planner(PlannerConfig()).plan(landing_request(0.0, [-1.0, 0.0, 2.5], [14.0, 0.0, 0.0], target, cfg,
                                                         PlannerConfig()))
    assert plan.success
    return plan


@pytest.fixture(scope="module")
def plan_14():
    return _plan_14()


def _command(plan, cfg, height, descent=0.5):
    ctl = LandingController(plan, cfg, gear_height=0.2)
    target = TargetState((14.0 * plan.t_end, 0.0, 0.5), 0.0, 14.0)
    p = np.array([14.0 * plan.t_end, 0.0, 0.5 + 0.2 + height])
    v = np.array([14.0, 0.0, -descent])
    cmd, _, _ = ctl.update(plan.t_end, 0.02, p, v, target)
    return ctl, cmd, p, v, target


@pytest.mark.parametrize("height, levels", [(0.2, False), (0.08, False), (0.07, True), (0.0, True), (-0.05, True)])
def test_the_vehicle_levels_when_contact_is_within_the_lead(plan_14, height, levels):
    # lead 0.15 s at 0.5 m/s of descent: level below 7.5 cm of gear height
    cfg = LC(level_lead_s=0.15)
    ctl, cmd, p, v, target = _command(plan_14, cfg, height)
    assert ctl.levelling(p, v, target) is levels
    flying = _command(plan_14, dataclasses.replace(cfg, level_lead_s=0.0), height)[1]
    assert flying.tilt > math.radians(15.0)              # the pace against the drag needs the lean
    if levels:
        assert cmd.tilt == pytest.approx(0.0, abs=1e-9)
        # the vertical part of the thrust is what the PID asked for, less the drag's downforce
        # of the lean it no longer has (position.drag_down_lean): the descent goes on
        assert cmd.thrust == pytest.approx(flying.thrust * math.cos(flying.tilt) - cfg.position.drag_down(14.0, 0.0),
                                           rel=1e-9)
        assert cfg.position.drag_down(14.0, 0.0) == pytest.approx(5.3e-6 * 14.0 ** 4)
    else:
        assert cmd.tilt == pytest.approx(flying.tilt, abs=1e-12)


def test_a_hover_just_above_the_deck_levels_too(plan_14):
    # no descent (or a climb): the rule takes 0.1 m/s, so within 1.5 cm it levels anyway
    cfg = LC(level_lead_s=0.15)
    for height, descent, levels in ((0.01, -0.2, True), (0.02, 0.0, False)):
        ctl, _, p, v, target = _command(plan_14, cfg, height, descent)
        assert ctl.levelling(p, v, target) is levels


def test_the_level_off_is_latched_for_the_attempt(plan_14):
    # begun near the deck, a height estimate that jumps up again does not restore the lean
    cfg = LC(level_lead_s=0.15)
    ctl, cmd, p, v, target = _command(plan_14, cfg, 0.05)
    assert cmd.tilt == pytest.approx(0.0, abs=1e-9)
    higher = p + np.array([0.0, 0.0, 0.3])
    assert not ctl.levelling(higher, v, target)
    cmd2, _, _ = ctl.update(plan_14.t_end + 0.02, 0.02, higher, v, target)
    assert cmd2.tilt == pytest.approx(0.0, abs=1e-9)


def test_a_partial_level_off_keeps_its_tilt_limit(plan_14):
    cfg = LC(level_lead_s=0.15, level_tilt_deg=10.0)
    _, cmd, _, _, _ = _command(plan_14, cfg, 0.05)
    assert cmd.tilt == pytest.approx(math.radians(10.0), abs=1e-9)


def test_a_flared_level_off_pitches_nose_up_holding_the_vertical_thrust_and_leads_its_deceleration(plan_14):
    # level_flare_deg 3: levelled, the command is 3 deg nose up along the heading (pitch -3
    # deg, FLU) with the level command's vertical thrust; the loss the lead gains adds the
    # flare's g tan(3 deg) = 0.514 m/s^2 to the drag's, over the same lagged level-off
    cfg = LC(level_lead_s=0.15)
    flared = dataclasses.replace(cfg, level_flare_deg=3.0)
    _, level, _, _, _ = _command(plan_14, cfg, 0.05)
    ctl, cmd, p, v, target = _command(plan_14, flared, 0.05)
    assert (cmd.roll, cmd.pitch) == pytest.approx((0.0, -math.radians(3.0)), abs=1e-12)
    assert cmd.thrust * math.cos(math.radians(3.0)) == pytest.approx(level.thrust, rel=1e-12)
    assert cmd.yaw == level.yaw
    plain = LandingController(plan_14, cfg, gear_height=0.2)
    here = np.array([0.0, 0.0, 0.9])
    target0 = TargetState((0.0, 0.0, 0.5), 0.0, 14.0)
    fresh = LandingController(plan_14, flared, gear_height=0.2)   # (no integral yet, as plain)
    extra = fresh.level_loss(here, v, target0) - plain.level_loss(here, v, target0)
    np.testing.assert_allclose(extra, [9.81 * math.tan(math.radians(3.0)) * (0.15 + 0.1 * math.expm1(-1.5)), 0.0],
                               atol=1e-9)
    # the plan's end aims behind for it too (level_carry_P, no feet, no cap: T = level_lead_s)
    from alight.control.landing import level_carry_P
    f, T, R = 9.81 * math.tan(math.radians(3.0)), 0.15, flared.level_ramp_s
    dv, dx = T + 0.1 * math.expm1(-T / 0.1), T * T / 2 - 0.1 * T - 0.1 * 0.1 * math.expm1(-T / 0.1)
    more = level_carry_P(flared, (4.0, 0.5)) - level_carry_P(cfg, (4.0, 0.5))
    np.testing.assert_allclose(more, [f * (dv * (R / 2 + T) - dx), 0.0], atol=1e-12)
    # not levelled yet: the flight's lean, no flare
    assert _command(plan_14, flared, 0.2)[1].tilt == pytest.approx(_command(plan_14, cfg, 0.2)[1].tilt, abs=1e-12)


def test_the_lowest_foot_of_a_leaning_vehicle_predicts_the_contact(plan_14):
    # leaning 20 deg forward, the front feet (0.16 m ahead, 0.2 m down) are 4.3 cm lower than
    # level: at 10 cm of gear height and 0.5 m/s the level feet predict 0.20 s, the front feet 0.115 s
    from alight.scenes.contact import TouchdownConfig, feet_B
    cfg = LC(level_lead_s=0.15)
    ctl = LandingController(plan_14, cfg, gear_height=0.2, feet_B=feet_B(TouchdownConfig()))
    target = TargetState((0.0, 0.0, 0.5), 0.0, 14.0)
    p, v = np.array([0.0, 0.0, 0.5 + 0.2 + 0.1]), np.array([14.0, 0.0, -0.5])
    lean = np.array([[math.cos(0.349), 0.0, math.sin(0.349)], [0.0, 1.0, 0.0], [-math.sin(0.349), 0.0, math.cos(0.349)]])
    assert ctl.contact_in(p, v, target) == pytest.approx(0.2, abs=1e-9)
    assert ctl.contact_in(p, v, target, lean) == pytest.approx((0.1 - (0.16 * math.sin(0.349) + 0.2 * math.cos(0.349) - 0.2)) / 0.5, abs=1e-9)
    assert not ctl.levelling(p, v, target) and ctl.levelling(p, v, target, lean)


def test_the_level_off_loses_the_drag_it_was_holding(plan_14):
    # a 14 m/s deck in a 5 m/s headwind: 19 m/s of air, the compensated drag (0.087 + 0.0118 * 19)
    # * 19 = 5.91 m/s^2; level (no lifted foot), the level-off lasts level_lead_s (0.15 s) and,
    # behind a 0.1 s attitude lag, loses 5.91 * (0.15 - 0.1 (1 - e^-1.5)) = 0.43 m/s
    cfg = LC(level_lead_s=0.15, level_compensate=True)
    ctl = LandingController(plan_14, cfg, gear_height=0.2)
    target = TargetState((0.0, 0.0, 0.5), 0.0, 14.0)
    v, wind = np.array([14.0, 0.0, -0.5]), np.array([-5.0, 0.0, 0.0])
    a_d = (0.087 + 0.0118 * 19.0) * 19.0
    loss = ctl.level_loss(np.array([0.0, 0.0, 0.9]), v, target, wind_W=wind)
    np.testing.assert_allclose(loss, [a_d * (0.15 + 0.1 * math.expm1(-1.5)), 0.0], atol=1e-9)
    assert ctl.level_loss(np.array([0.0, 0.0, 0.9]), v, target)[0] == pytest.approx(
        (0.087 + 0.0118 * 14.0) * 14.0 * (0.15 + 0.1 * math.expm1(-1.5)), rel=1e-9)    # still air
    # leaning 20 deg, the front feet 4.3 cm lower: levelling lifts them, the contact comes
    # 0.043 / 0.5 s later and the level-off lasts that much longer
    from alight.scenes.contact import TouchdownConfig, feet_B
    lean = np.array([[math.cos(0.349), 0.0, math.sin(0.349)], [0.0, 1.0, 0.0], [-math.sin(0.349), 0.0, math.cos(0.349)]])
    gear = LandingController(plan_14, cfg, gear_height=0.2, feet_B=feet_B(TouchdownConfig()))
    T = 0.15 + (0.16 * math.sin(0.349) + 0.2 * math.cos(0.349) - 0.2) / 0.5
    got = gear.level_loss(np.array([0.0, 0.0, 0.9]), v, target, lean, wind)
    np.testing.assert_allclose(got, [a_d * (T + 0.1 * math.expm1(-T / 0.1)), 0.0], atol=1e-9)


def test_the_reference_leads_by_what_the_level_off_will_lose(plan_14):
    # once the level-off is within level_ramp_s, the loss is latched and gained at a constant
    # rate: the lead's position, velocity and acceleration are consistent with each other
    # (the velocity the derivative of the position, the acceleration of the velocity); the
    # contact predicted from the descent speed here (the plan's prediction: its own test)
    cfg = LC(level_lead_s=0.15, level_compensate=True, level_ramp_s=0.5, contact_prediction="descent")
    ctl = LandingController(plan_14, cfg, gear_height=0.2)
    target = TargetState((0.0, 0.0, 0.5), 0.0, 14.0)
    v, wind = np.array([14.0, 0.0, -0.5]), np.array([-5.0, 0.0, 0.0])
    far = ctl.level_lead(0.0, np.array([0.0, 0.0, 0.7 + 0.5]), v, target, wind_W=wind)   # contact in 1 s
    assert all(np.all(x == 0.0) for x in far)
    p0 = np.array([0.0, 0.0, 0.7 + 0.3])                                    # contact in 0.6 s: the ramp begins
    loss = ctl.level_loss(p0, v, target, wind_W=wind)
    dv_end = np.array([loss[0], loss[1], 0.0])
    ts = np.linspace(0.0, 0.8, 81)
    # later calls see other heights and winds: the latched lead ignores them
    leads = [ctl.level_lead(1.0 + t, p0 - [0.0, 0.0, 0.4 * t], v, target, wind_W=wind * (1 + t)) for t in ts]
    dp, dv, da = (np.array([x[i] for x in leads]) for i in range(3))
    np.testing.assert_allclose(dp[0], 0.0, atol=1e-12)
    np.testing.assert_allclose(dv[50], dv_end, atol=1e-12)                   # the loss gained after 0.5 s
    np.testing.assert_allclose(dv[80], dv_end, atol=1e-12)                   # and held
    np.testing.assert_allclose(np.gradient(dp[:, 0], ts), dv[:, 0], atol=0.02 * dv_end[0])
    np.testing.assert_allclose(np.gradient(dv[1:50, 0], ts[1:50]), da[1:50, 0], atol=1e-9)
    np.testing.assert_allclose(da[60:, 0], 0.0, atol=1e-12)
    # a level-off that never comes: held for another R, given back over a third, then 2 R dv
    late = [ctl.level_lead(1.0 + t, p0, v, target, wind_W=wind) for t in (1.25, 1.6, 2.0)]
    np.testing.assert_allclose(late[0][1], 0.5 * dv_end, atol=1e-12)
    np.testing.assert_allclose(late[0][2], -dv_end / 0.5, atol=1e-12)
    for lead in late[1:]:
        np.testing.assert_allclose(lead[0], 2 * 0.5 * dv_end, atol=1e-12)
        np.testing.assert_allclose(lead[1], 0.0, atol=1e-12)
    ss = np.linspace(0.0, 2.0, 2001)
    prof = [ctl.level_lead(1.0 + t, p0, v, target, wind_W=wind) for t in ss]
    pos, vel = np.array([x[0][0] for x in prof]), np.array([x[1][0] for x in prof])
    np.testing.assert_allclose(np.gradient(pos, ss), vel, atol=1e-3 * dv_end[0])   # consistent throughout
    # along the path: a deck heading north is led north
    north = TargetState((0.0, 0.0, 0.5), math.pi / 2, 14.0)
    ctl_n = LandingController(plan_14, cfg, gear_height=0.2)
    v_n = np.array([0.0, 14.0, -0.5])
    ctl_n.level_lead(1.0, p0, v_n, north, wind_W=np.array([0.0, -5.0, 0.0]))
    dp_n, dv_n, _ = ctl_n.level_lead(1.5, p0, v_n, north, wind_W=np.array([0.0, -5.0, 0.0]))
    np.testing.assert_allclose(dv_n, [0.0, dv_end[0], 0.0], atol=1e-9)
    # in the command: the reference moves ahead by dp (the error the controller returns)
    t = plan_14.t_end
    tgt = TargetState((14.0 * t, 0.0, 0.5), 0.0, 14.0)
    p = np.array([14.0 * t, 0.0, 1.1])        # the gear 0.4 m above the deck: contact in 0.8 s
    lead = LandingController(plan_14, cfg, gear_height=0.2)
    plain = LandingController(plan_14, dataclasses.replace(cfg, level_compensate=False), gear_height=0.2)
    for k in range(21):                       # to 0.4 s before the contact, not level yet
        tk, pk = t + 0.02 * k, p + np.array([14.0 * 0.02 * k, 0.0, -0.5 * 0.02 * k])
        tgk = TargetState((14.0 * tk, 0.0, 0.5), 0.0, 14.0)
        e_plain = plain.update(tk, 0.02, pk, v, tgk, wind_W=wind)[2]
        e_lead = lead.update(tk, 0.02, pk, v, tgk, wind_W=wind)[2]
    assert lead._lead is not None
    expect = lead.level_lead(tk, pk, v, tgk, wind_W=wind)[0]
    assert expect[0] > 0.01
    np.testing.assert_allclose(e_lead - e_plain, expect, atol=1e-12)


def test_the_plan_predicts_the_contact_through_its_flare():
    # a plan ending at rest (end_descending off, the end before 2026-12-24): its last half
    # metre takes longer than the descent speed says. From the plan's own reference, the
    # "plan" prediction finds when the gear (0.2 m under the body) reaches the deck along the
    # plan (then final_descent_speed)
    from alight.control.planner import plan_sample
    cfg = LC(contact_prediction="plan", end_descending=False, end_height=0.1, final_descent_speed=0.3)
    target = TargetState((0.0, 0.0, 0.5), 0.0, 14.0)
    plan_14 = _plan_14(cfg)   # the end pinned at rest, whatever the defaults
    assert plan_14.zdot[-1] == pytest.approx(0.0, abs=1e-9)
    ctl = LandingController(plan_14, cfg, gear_height=0.2)
    ts = np.arange(plan_14.t[0], plan_14.t_end + 2.0, 0.001)
    z = np.array([plan_sample(plan_14, t).z if t < plan_14.t_end
                  else plan_14.z[-1] - cfg.final_descent_speed * (t - plan_14.t_end) for t in ts])
    t_contact = ts[np.argmax(z <= 0.2)]
    for before in (0.6, 0.4, 0.2):
        t = t_contact - before
        s = plan_sample(plan_14, t)
        p, v = np.array([0.0, 0.0, 0.5 + s.z]), np.array([14.0, 0.0, s.zdot])
        assert ctl.contact_in(p, v, target, t=t) == pytest.approx(before, abs=0.002)   # the nodes' interpolation
        # the descent-speed rule (and a call without the time) predicts it sooner
        descent = LandingController(plan_14, dataclasses.replace(cfg, contact_prediction="descent"), gear_height=0.2)
        assert descent.contact_in(p, v, target, t=t) < before - 0.02
        assert ctl.contact_in(p, v, target) == pytest.approx((s.z - 0.2) / max(0.1, -s.zdot), rel=1e-9)


def test_a_vehicle_descending_faster_than_its_plan_is_predicted_to_touch_sooner(plan_14):
    # the vertical speed error from the reference held (contact_error "hold", the default
    # before 2026-12-24): 0.3 m/s faster than the plan brings the contact forward (a late
    # level-off touched down leaning 7-8 deg and tipped); the PID's error model ("pid")
    # brings it forward too, by less (the loop takes the error out)
    from alight.control.planner import plan_sample
    ctl = LandingController(plan_14, LC(contact_prediction="plan", contact_error="hold"), gear_height=0.2)
    target = TargetState((0.0, 0.0, 0.5), 0.0, 14.0)
    t = plan_14.t_end - 0.8
    s = plan_sample(plan_14, t)
    p = np.array([0.0, 0.0, 0.5 + s.z])
    on_plan = ctl.contact_in(p, np.array([14.0, 0.0, s.zdot]), target, t=t)
    faster = ctl.contact_in(p, np.array([14.0, 0.0, s.zdot - 0.3]), target, t=t)
    assert faster < on_plan - 0.05
    # and no later than at the faster speed held with the plan's flare added: between the two
    assert faster > (s.z - 0.2) / (0.3 - s.zdot) - 1e-9
    pid = LandingController(plan_14, LC(contact_prediction="plan", contact_error="pid"), gear_height=0.2)
    assert pid.contact_in(p, np.array([14.0, 0.0, s.zdot]), target, t=t) == pytest.approx(on_plan, abs=1e-9)
    assert faster < pid.contact_in(p, np.array([14.0, 0.0, s.zdot - 0.3]), target, t=t) < on_plan - 0.02


def test_with_the_pid_error_model_a_speed_error_is_predicted_to_decay_as_the_loop_takes_it_out(plan_14):
    # contact_error "pid": the error from the reference follows e'' + kd e' + kp e = 0 (the
    # landing z gains, kp 3, kd 3), so 0.2 m/s too fast and 3 cm low, 1.2 s before the plan's
    # end (0.8 s before the contact), touches when the reference plus that error reaches the
    # deck, integrated here step by step; held, the speed error brings it 0.12 s sooner
    from alight.control.landing import _pd_error
    from alight.control.planner import plan_sample
    cfg = LC(contact_prediction="plan", contact_error="pid")
    kp, kd = cfg.position.z.kp, cfg.position.z.kd
    assert (kp, kd) == (3.0, 3.0)
    s_ = np.linspace(0.0, 3.0, 30001)
    e = _pd_error(0.03, -0.2, s_, kp, kd)
    de, dde = np.gradient(e, s_), np.gradient(np.gradient(e, s_), s_)
    assert e[0] == 0.03 and de[0] == pytest.approx(-0.2, abs=1e-4)
    np.testing.assert_allclose(dde[5:-5] + kd * de[5:-5] + kp * e[5:-5], 0.0, atol=1e-5)
    for zeta_kd in (2.0 * math.sqrt(3.0), 5.0):                    # critically and over-damped too
        ez = _pd_error(0.03, -0.2, s_, 3.0, zeta_kd)
        dz, ddz = np.gradient(ez, s_), np.gradient(np.gradient(ez, s_), s_)
        np.testing.assert_allclose(ddz[5:-5] + zeta_kd * dz[5:-5] + 3.0 * ez[5:-5], 0.0, atol=1e-5)
    target = TargetState((0.0, 0.0, 0.5), 0.0, 14.0)
    t = plan_14.t_end - 1.2
    ref = plan_sample(plan_14, t)
    p, v = np.array([0.0, 0.0, 0.5 + ref.z - 0.03]), np.array([14.0, 0.0, ref.zdot - 0.2])
    ts = t + np.arange(0.0, 2.0, 0.001)
    z_ref = np.array([plan_sample(plan_14, x).z if x < plan_14.t_end
                      else plan_14.z[-1] - cfg.final_descent_speed * (x - plan_14.t_end) for x in ts])
    ee, de_ = -0.03, -0.2                                          # the loop's error, stepped
    foot = []
    for _ in ts:
        foot.append(ee)
        de_ += (-kp * ee - kd * de_) * 0.001
        ee += de_ * 0.001
    t_touch = ts[np.argmax(z_ref + np.array(foot) <= 0.2)] - t
    pid = LandingController(plan_14, cfg, gear_height=0.2).contact_in(p, v, target, t=t)
    held = LandingController(plan_14, LC(contact_prediction="plan", contact_error="hold"),
                             gear_height=0.2).contact_in(p, v, target, t=t)
    assert pid == pytest.approx(t_touch, abs=0.005)                # 0.81 s
    assert held < pid - 0.1                                        # 0.69 s
    # "split" (the default): held for the level-off's start, the PID's for the lead's latch
    split = LandingController(plan_14, LC(contact_prediction="plan"), gear_height=0.2)
    assert split.cfg.contact_error == "split"
    assert split.contact_in(p, v, target, t=t) == pytest.approx(held, abs=1e-12)
    assert split.contact_in(p, v, target, t=t, error=split._error("lead")) == pytest.approx(pid, abs=1e-12)


def test_the_plan_ends_behind_the_tag_by_what_the_lead_carries():
    # 15 m/s of air: a_d = (0.087 + 0.0118 * 15) * 15 = 3.96 m/s^2 against g + 5.3e-6 * 15^4
    # (the drag's vertical part, which the thrust holds too) leans the vehicle 21.5 deg;
    # levelling lifts the front feet (0.16 m ahead, 0.2 m down) by 4.5 cm, 0.09 s at the
    # assumed 0.5 m/s contact descent (contact_descent_mps; the plan ending at rest):
    # T = 0.24 s, the loss dv = a_d (T - 0.1 (1 - e^-2.4)) and the carry dv R/2 + dv T - the
    # position lost during the level-off
    from alight.control.landing import level_carry
    from alight.scenes.contact import TouchdownConfig, feet_B
    cfg = LC(level_compensate=True, level_lead_s=0.15, level_ramp_s=0.5, level_ramp_max_s=0.5)
    feet = feet_B(TouchdownConfig())
    a_d = (0.087 + 0.0118 * 15.0) * 15.0
    th = math.atan2(a_d, 9.81 + 5.3e-6 * 15.0 ** 4)
    lift = 0.16 * math.sin(th) + 0.2 * math.cos(th) - 0.2
    T = 0.15 + lift / 0.5
    e = -math.expm1(-T / 0.1)
    dv = a_d * (T - 0.1 * e)
    want = dv * 0.25 + dv * T - a_d * (0.5 * T * T - 0.1 * T + 0.01 * e)
    assert level_carry(cfg, 15.0, feet) == pytest.approx(want, rel=1e-9)
    assert 0.15 < want < 0.25
    assert level_carry(cfg, 15.0) < want                       # no feet given: no lift
    assert level_carry(cfg, 15.0, feet, held=0.5) > want       # the PID's integral is lost too
    # the closed form against the motion it describes, integrated: the speed gained at a
    # constant rate over R, then lost behind the first-order attitude over T
    R, dt = 0.5, 1e-5
    s_ = np.arange(0.0, R + T, dt)
    u = np.where(s_ < R, dv * s_ / R, dv - a_d * ((s_ - R) + 0.1 * np.expm1(-(s_ - R) / 0.1)))
    assert float(np.sum(u) * dt) == pytest.approx(want, abs=1e-4)
    # in the request: a 10 m/s deck in a 5 m/s headwind is 15 m/s of air
    target = TargetState((0.0, 0.0, 0.5), 0.0, 10.0)
    args = (0.0, [-1.0, 0.0, 2.5], [10.0, 0.0, 0.0], target)
    req = landing_request(*args, cfg, PlannerConfig(), wind_W=[-5.0, 0.0, 0.0], feet_B=feet)
    np.testing.assert_allclose(req.end, [-want, 0.0, cfg.end_height, 0.0], atol=1e-12)
    along_only = dataclasses.replace(cfg, level_across=False)     # the along-track carry alone: the same here
    req = landing_request(*args, along_only, PlannerConfig(), wind_W=[-5.0, 0.0, 0.0], feet_B=feet)
    np.testing.assert_allclose(req.end, [-want, 0.0, cfg.end_height, 0.0], atol=1e-12)
    # a turn's roll lifts a side foot too: a longer level-off carries further (uncapped); the
    # turn's 3.3 m/s^2 takes tilt, so the cap (lead_cap, over the fixed 0.5 s ramp) trims the
    # carry along; along only, the force across is not counted
    turning = TargetState((0.0, 0.0, 0.5), 0.0, 10.0, omega=1.0 / 3.0)
    free = dataclasses.replace(cfg, level_cap=False)

    def turn_end(c):
        return landing_request(0.0, [-1.0, 0.0, 2.5], [10.0, 0.0, 0.0], turning, c, PlannerConfig(),
                               wind_W=[-5.0, 0.0, 0.0], feet_B=feet).end[0]
    a_turn, capped, b_turn = turn_end(free), turn_end(cfg), turn_end(along_only)
    assert b_turn == pytest.approx(-want, abs=1e-12) and a_turn < b_turn - 0.01
    assert a_turn < capped < 0.0
    # with the ramp free to lengthen (lead_ramp) more of the lead is gained, over longer: the
    # plan's end carries more than over the fixed ramp
    assert turn_end(dataclasses.replace(cfg, level_ramp_max_s=1.0)) < capped - 0.01
    for off in (dataclasses.replace(cfg, level_compensate=False), dataclasses.replace(cfg, level_aim=False),
                dataclasses.replace(cfg, level_lead_s=0.0)):             # no level-off: nothing led
        req = landing_request(*args, off, PlannerConfig(), wind_W=[-5.0, 0.0, 0.0], feet_B=feet)
        np.testing.assert_allclose(req.end, [0.0, 0.0, cfg.end_height, 0.0], atol=1e-12)
    # ending descending (the speed preset's), the contact's descent is the final one: 0.6 m/s
    desc = dataclasses.replace(cfg, end_descending=True, end_height=0.3, final_descent_speed=0.6)
    T6 = 0.15 + lift / 0.6
    e6 = -math.expm1(-T6 / 0.1)
    dv6 = a_d * (T6 - 0.1 * e6)
    want6 = dv6 * 0.25 + dv6 * T6 - a_d * (0.5 * T6 * T6 - 0.1 * T6 + 0.01 * e6)
    assert level_carry(desc, 15.0, feet) == pytest.approx(want6, rel=1e-9) and want6 < want
    req = landing_request(*args, desc, PlannerConfig(), wind_W=[-5.0, 0.0, 0.0], feet_B=feet)
    np.testing.assert_allclose(req.end, [-want6, 0.0, 0.3, -0.6], atol=1e-12)


def _carry_per(T: float, R: float = 0.5, tau: float = 0.1) -> float:
    """[s^2] the carry per unit of held force over a level-off of T after a ramp of R
    (test_the_plan_ends_behind_the_tag_by_what_the_lead_carries's formula)."""
    e = -math.expm1(-T / tau)
    return (T - tau * e) * (0.5 * R + T) - (0.5 * T * T - tau * T + tau * tau * e)


@pytest.mark.parametrize("v_air, dv_max", [(14.0, 1.15), (18.0, 0.60), (20.0, 0.31)])
def test_the_lead_is_capped_by_the_tilt_the_airframe_has_left(v_air, dv_max):
    # at the 35 deg limit the thrust, holding the height against g and the drag's vertical part
    # n = 5.3e-6 v^4, leaves (g + n) tan 35 - a_d of forward acceleration; gaining dv
    # over R = 0.5 s and holding it takes dv / R + k' dv (k' = 0.087 + 2 * 0.0118 v, the drag's
    # slope): the lead is scaled to 0.8 of that margin (level_authority), level_cap off leaves it
    from alight.control.landing import lead_cap
    cfg = LC(level_ramp_s=0.5, level_ramp_max_s=0.5)   # the ramp never lengthened (lead_ramp)
    a_d = (0.087 + 0.0118 * v_air) * v_air
    want = 0.8 * ((9.81 + 5.3e-6 * v_air ** 4) * math.tan(math.radians(35.0)) - a_d) / (2.0 + 0.087 + 0.0236 * v_air)
    assert want == pytest.approx(dv_max, abs=0.005)
    assert lead_cap(cfg, (a_d, 0.0), (v_air, 0.0), (0.5 * want, 0.0)) == 1.0          # within it: untouched
    assert lead_cap(cfg, (a_d, 0.0), (v_air, 0.0), (2.0 * want, 0.0)) == pytest.approx(0.5, rel=1e-12)
    # the norm counts: a force held across (a turn) leaves less, and the lead's own direction
    assert lead_cap(cfg, (0.0, a_d), (0.0, v_air), (0.0, 2.0 * want)) == pytest.approx(0.5, rel=1e-12)
    assert lead_cap(dataclasses.replace(cfg, level_cap=False), (a_d, 0.0), (v_air, 0.0), (9.0, 0.0)) == 1.0
    assert lead_cap(cfg, (9.0, 0.0), (v_air, 0.0), (0.1, 0.0)) == 0.0                   # no margin: no lead


def test_a_capped_lead_is_what_the_lead_gains_and_the_plan_end_carries():
    # 20 m/s of still air: the level-off loses ~1 m/s, the M100 can gain 0.31 of it; the latched
    # lead is the capped loss, and the plan's end carries that lead (less the position the
    # level-off loses either way); uncapped, the carry is the whole lead's
    from alight.control.landing import lead_cap, level_carry, level_carry_P
    from alight.scenes.contact import TouchdownConfig, feet_B
    feet = feet_B(TouchdownConfig())
    cfg = LC(level_compensate=True, level_lead_s=0.15, level_ramp_s=0.5, level_ramp_max_s=0.5,
                        contact_prediction="descent")
    free = dataclasses.replace(cfg, level_cap=False)
    a_d = (0.087 + 0.0118 * 20.0) * 20.0
    th = math.atan2(a_d, 9.81 + 5.3e-6 * 20.0 ** 4)   # the thrust holds the drag's vertical part too
    T = 0.15 + (0.16 * math.sin(th) + 0.2 * math.cos(th) - 0.2) / 0.5
    e = -math.expm1(-T / 0.1)
    dv, dx = a_d * (T - 0.1 * e), a_d * (0.5 * T * T - 0.1 * T + 0.01 * e)
    c = lead_cap(cfg, (a_d, 0.0), (20.0, 0.0), (dv, 0.0))
    assert 0.25 < c < 0.4 and 0.9 < dv < 1.1
    assert level_carry(free, 20.0, feet) == pytest.approx(dv * (0.25 + T) - dx, rel=1e-9)
    assert level_carry(cfg, 20.0, feet) == pytest.approx(c * dv * (0.25 + T) - dx, rel=1e-9)
    np.testing.assert_allclose(level_carry_P(cfg, (a_d, 0.0), feet, (20.0, 0.0)), [c * dv * (0.25 + T) - dx, 0.0],
                               rtol=1e-9)
    # the controller's latched lead: the capped loss (a target at 20 m/s, the vehicle with it;
    # no attitude given, so no lift: T = 0.15 s, a loss of 0.47 m/s capped to 0.31)
    plan = _plan_14()
    target = TargetState((0.0, 0.0, 0.5), 0.0, 20.0)
    v, p0 = np.array([20.0, 0.0, -0.5]), np.array([0.0, 0.0, 0.7 + 0.3])
    for conf, factor in ((cfg, None), (free, 1.0)):
        ctl = LandingController(plan, conf, gear_height=0.2)
        loss = ctl.level_loss(p0, v, target)
        if factor is None:
            factor = lead_cap(conf, (a_d, 0.0), (20.0, 0.0), loss)
            assert 0.6 < factor < 0.8 and factor * loss[0] == pytest.approx(0.31, abs=0.005)
        ctl.level_lead(1.0, p0, v, target)
        _, dv_led, _ = ctl.level_lead(1.5, p0, v, target)
        np.testing.assert_allclose(dv_led[:2], factor * loss, rtol=1e-9)


@pytest.mark.parametrize("v_air", [14.0, 18.0, 20.0])
def test_where_the_margin_is_short_the_ramp_lengthens_to_gain_the_lead(v_air):
    # the lead dv gained over R and held needs dv / R + k' dv of the 0.8 share of the tilt
    # margin m: with R = 0.5 s that covers a loss of 0.8 m/s at 14 m/s of air, not at 18 (R
    # lengthens to 1 / (0.8 m / dv - k') = 0.74 s, the whole lead gained) nor at 20 (that R
    # is past level_ramp_max_s, 1 s: the ramp is that, the lead capped to what 1 s gains)
    from alight.control.landing import lead_cap, lead_ramp
    cfg = LC(level_ramp_s=0.5, level_ramp_max_s=1.0)
    a_d = (0.087 + 0.0118 * v_air) * v_air
    m = (9.81 + 5.3e-6 * v_air ** 4) * math.tan(math.radians(35.0)) - a_d
    k = 0.087 + 0.0236 * v_air
    dv = 0.8                                                   # ~the level-off's loss at 18 m/s
    R = lead_ramp(cfg, (a_d, 0.0), (v_air, 0.0), (dv, 0.0))
    inv = 0.8 * m / dv - k                                     # 1 / R that gains exactly dv
    want = 0.5 if inv >= 2.0 else (1.0 if inv <= 1.0 else 1.0 / inv)
    assert R == pytest.approx(want, rel=1e-12)
    assert R == pytest.approx({14.0: 0.5, 18.0: 0.74, 20.0: 1.0}[v_air], abs=0.005)
    c = lead_cap(cfg, (a_d, 0.0), (v_air, 0.0), (dv, 0.0))
    assert c == pytest.approx(min(1.0, 0.8 * m / (1.0 / R + k) / dv), rel=1e-12)
    assert (c == pytest.approx(1.0, abs=1e-12)) == (v_air < 20.0)   # 14 and 18: the whole lead
    fixed = lead_cap(dataclasses.replace(cfg, level_ramp_max_s=0.5), (a_d, 0.0), (v_air, 0.0), (dv, 0.0))
    assert c >= fixed and (c > fixed + 0.1) == (v_air > 14.0)   # the longer ramp gains more
    # the controller latches that ramp with the lead, and gains the lead over it: the contact
    # 0.9 s out, the level-off 0.75 s out (no attitude given: no lift); the loss level (0.15 s
    # of the held force) is ~0.47 m/s at 20 m/s (R lengthens to ~0.86 s: latched now), less at
    # 14 and 18 m/s (R stays 0.5 s: not yet)
    ctl = LandingController(_plan_14(), LC(level_compensate=True, level_lead_s=0.15, level_ramp_s=0.5,
                                                      level_ramp_max_s=1.0, contact_prediction="descent"),
                            gear_height=0.2)
    target = TargetState((0.0, 0.0, 0.5), 0.0, v_air)
    v, p0 = np.array([v_air, 0.0, -0.5]), np.array([0.0, 0.0, 0.7 + 0.45])   # contact in 0.9 s
    a_now, u_now = ctl._held_now(v, target)
    loss = ctl.level_loss(p0, v, target)
    R_c = lead_ramp(ctl.cfg, a_now, u_now, loss)
    assert (R_c > 0.75) == (v_air == 20.0) and (R_c == 0.5) == (v_air < 20.0)
    got = ctl.lead_P(1.0, p0, v, target)
    assert (ctl._lead is not None) == (v_air == 20.0)           # latched once the level-off is within R
    if ctl._lead is None:
        assert np.all(got[1] == 0.0)
        return
    assert ctl._lead[3] == R_c
    dv = lead_cap(ctl.cfg, a_now, u_now, loss) * loss
    assert 0.5 < R_c < 1.0                                      # long enough: the whole lead, over it
    np.testing.assert_allclose(dv, loss, rtol=1e-9)
    dp, dvel, acc = ctl.lead_P(1.0 + R_c, p0, v, target)        # the ramp's end: dv R / 2 and dv
    np.testing.assert_allclose(dp[:2], dv * R_c / 2.0, rtol=1e-9)
    np.testing.assert_allclose(dvel[:2], dv, rtol=1e-9)
    np.testing.assert_allclose(ctl.lead_P(1.0 + 0.5 * R_c, p0, v, target)[1][:2], 0.5 * dv, rtol=1e-9)


def test_without_level_across_only_the_loss_along_is_capped_and_led():
    # 20 m/s in a 5 m/s crosswind, level_across off: the across loss is the PID's, so the cap
    # scales the along loss by its own size (the tilt margin from the whole force held), not
    # by the norm with the across part (which would cap it harder than the plan's end carries)
    from alight.control.landing import lead_cap
    cfg = LC(level_compensate=True, level_lead_s=0.15, level_ramp_s=0.5, level_ramp_max_s=0.5,
                        contact_prediction="descent", level_across=False)
    plan = _plan_14()
    target = TargetState((0.0, 0.0, 0.5), 0.0, 20.0)
    wind = np.array([0.0, -5.0, 0.0])
    v, p0 = np.array([20.0, 0.0, -0.5]), np.array([0.0, 0.0, 0.7 + 0.3])
    ctl = LandingController(plan, cfg, gear_height=0.2)
    loss = ctl.level_loss(p0, v, target, wind_W=wind)
    assert loss[1] > 0.1 * loss[0] > 0.0                       # a loss across as well
    a_d, u = ctl._held_now(v, target, wind)
    along = lead_cap(cfg, a_d, u, (loss[0], 0.0)) * loss[0]
    assert along > lead_cap(cfg, a_d, u, loss) * loss[0] + 0.005   # capped on its own size: more of it led
    ctl.lead_P(1.0, p0, v, target, wind_W=wind)
    np.testing.assert_allclose(ctl.lead_P(1.5, p0, v, target, wind_W=wind)[1], [along, 0.0, 0.0], atol=1e-12)


def test_the_carry_along_and_across_comes_from_the_force_held_and_the_lean_it_takes():
    from alight.control.landing import held_force_P, level_carry, level_carry_P
    from alight.scenes.contact import TouchdownConfig, feet_B
    cfg = LC(level_compensate=True, level_lead_s=0.15, level_ramp_s=0.5)
    feet = feet_B(TouchdownConfig())
    # along only it is level_carry's (15 m/s of air: 3.96 m/s^2, pitched 21.5 deg against g and the
    # drag's vertical part; without the air speed the lean is against g alone: 22.0 deg, more lift)
    a_d = (0.087 + 0.0118 * 15.0) * 15.0
    got = level_carry_P(cfg, (a_d, 0.0), feet, (15.0, 0.0))
    assert got[0] == pytest.approx(level_carry(cfg, 15.0, feet), rel=1e-12) and got[1] == 0.0
    assert level_carry_P(cfg, (a_d, 0.0), feet)[0] > got[0]
    # across only: a 30 m circle at 10 m/s, v omega = 3.33 m/s^2, rolls the vehicle 18.8 deg
    # towards the centre; levelling lifts the inner feet (0.19 m aside, 0.2 m down)
    a_c = 10.0 * 10.0 / 30.0
    phi = math.atan2(a_c, 9.81)
    T = 0.15 + (0.19 * math.sin(phi) + 0.2 * math.cos(phi) - 0.2) / 0.5
    got = level_carry_P(cfg, (0.0, a_c), feet)
    assert got[0] == 0.0 and got[1] == pytest.approx(a_c * _carry_per(T), rel=1e-9)
    assert 0.12 < got[1] < 0.22
    # both: one lean into the sum, which lifts a corner foot more than either alone
    both = level_carry_P(cfg, (a_d, a_c), feet)
    assert both[0] > level_carry_P(cfg, (a_d, 0.0), feet)[0] and both[1] > got[1]
    # the force held: on a 30 m circle at 10 m/s, in still air, the drag along and the
    # deck's centripetal acceleration across; a 5 m/s crosswind from the right adds its
    # drag across (air speed (10, -5) m/s), the PID's integral its own part
    circle = TargetState((0.0, 0.0, 0.5), 0.0, 10.0, omega=1.0 / 3.0)
    np.testing.assert_allclose(held_force_P(cfg, circle), [(0.087 + 0.0118 * 10.0) * 10.0, a_c], rtol=1e-12)
    k = 0.087 + 0.0118 * math.hypot(10.0, 5.0)
    got = held_force_P(cfg, circle, wind_W=[0.0, 5.0, 0.0], integral_W=[0.2, -0.1, 0.0])
    np.testing.assert_allclose(got, [k * 10.0 + 0.2, -k * 5.0 + a_c - 0.1], rtol=1e-12)
    north = TargetState((0.0, 0.0, 0.5), math.pi / 2, 10.0, omega=1.0 / 3.0)   # in the path's axes
    np.testing.assert_allclose(held_force_P(cfg, north, wind_W=[-5.0, 0.0, 0.0], integral_W=[0.1, 0.2, 0.0]),
                               [k * 10.0 + 0.2, -k * 5.0 + a_c - 0.1], rtol=1e-12)


def test_across_a_turning_deck_the_lead_includes_its_turn_and_the_reference_aims_outside(plan_14):
    # a 30 m circle at 10 m/s in still air, the gear a single foot below (no lift): the
    # level-off lasts level_lead_s and loses the drag along and v omega across
    cfg = LC(level_lead_s=0.15, level_compensate=True, level_ramp_s=0.5, contact_prediction="descent",
                        level_across=True)
    w = 1.0 / 3.0
    target = TargetState((0.0, 0.0, 0.5), 0.0, 10.0, omega=w)
    v = np.array([10.0, 0.0, -0.5])
    per = 0.15 + 0.1 * math.expm1(-1.5)
    along = (0.087 + 0.0118 * 10.0) * 10.0
    ctl = LandingController(plan_14, cfg, gear_height=0.2)
    np.testing.assert_allclose(ctl.level_loss(np.array([0.0, 0.0, 0.9]), v, target), [along * per, 10.0 * w * per],
                               rtol=1e-9)
    off = LandingController(plan_14, dataclasses.replace(cfg, level_across=False), gear_height=0.2)
    np.testing.assert_allclose(off.level_loss(np.array([0.0, 0.0, 0.9]), v, target), [along * per, 0.0], atol=1e-12)
    # latched in the path's axes: after the ramp (0.5 s) the lead's velocity is the loss,
    # along and across; without level_across the across part is left to the PID
    p0 = np.array([0.0, 0.0, 0.7 + 0.3])                 # contact in 0.6 s: the ramp begins
    ctl.lead_P(1.0, p0, v, target)
    np.testing.assert_allclose(ctl.lead_P(1.5, p0, v, target)[1], [along * per, 10.0 * w * per, 0.0], rtol=1e-9)
    off.lead_P(1.0, p0, v, target)
    np.testing.assert_allclose(off.lead_P(1.5, p0, v, target)[1], [along * per, 0.0, 0.0], atol=1e-12)
    # the reference carries a lead in P with the turn's terms: a point moving across at u
    # has the Coriolis acceleration 2 omega x u, one held outside the centripetal -omega^2 r
    u, r = np.array([0.0, 0.4, 0.0]), np.array([0.0, -0.2, 0.0])
    plain = landing_reference(plan_14, 1.0, target, cfg)
    led = landing_reference(plan_14, 1.0, target, cfg, lead_P=(r, u, np.zeros(3)))
    np.testing.assert_allclose(led.p_W - plain.p_W, r, atol=1e-12)
    np.testing.assert_allclose(led.v_W - plain.v_W, u + w * np.array([-r[1], r[0], 0.0]), atol=1e-12)
    np.testing.assert_allclose(led.a_ff_W - plain.a_ff_W, -w * w * r + 2.0 * w * np.array([-u[1], u[0], 0.0]),
                               atol=1e-12)


def test_the_reference_aims_outside_the_turn_by_what_the_lead_carries_inwards(plan_14):
    # from the first update the reference moves outwards by the across carry, blended in
    # over level_ramp_s by a smoothstep (its velocity continuous: no kick to the PID's D term);
    # it follows the estimate until the lead latches, then holds
    from alight.control.landing import air_P, held_force_P, level_carry_P
    from alight.scenes.contact import TouchdownConfig, feet_B
    cfg = LC(level_lead_s=0.15, level_compensate=True, level_ramp_s=0.5, contact_prediction="descent",
                        level_across=True)
    feet = feet_B(TouchdownConfig())
    ctl = LandingController(plan_14, cfg, gear_height=0.2, feet_B=feet)
    plain = LandingController(plan_14, dataclasses.replace(cfg, level_compensate=False), gear_height=0.2,
                              feet_B=feet)
    v = np.array([10.0, 0.0, -0.5])

    def at(k, omega, height):
        t = 0.02 * k
        tgt = TargetState((10.0 * t, 0.0, 0.5), 0.0, 10.0, omega=omega)
        p = np.array([10.0 * t, 0.0, 0.5 + 0.2 + height])
        held = ctl.integral_accel()          # the PID's integral the aim sees (it integrates the error)
        c = float(level_carry_P(cfg, held_force_P(cfg, tgt, None, held), feet, air_P(tgt))[1])
        d = ctl.update(t, 0.02, p, v, tgt)[1].p_W - plain.update(t, 0.02, p, v, tgt)[1].p_W
        return d[1], c

    d, c = at(0, 1.0 / 3.0, 2.0)
    assert d == pytest.approx(0.0, abs=1e-12) and 0.2 < c < 0.4    # blended from nothing
    d, c = at(10, 1.0 / 3.0, 2.0)
    assert d == pytest.approx(-0.352 * c, rel=1e-9)               # 0.2 s of the 0.5 s smoothstep: 3u^2 - 2u^3
    d, c = at(30, 1.0 / 3.0, 2.0)
    assert d == pytest.approx(-c, rel=1e-9)                       # all of it, 2 m above the deck
    d, c2 = at(31, 0.2, 2.0)
    assert d == pytest.approx(-c2, rel=1e-9) and c2 < 0.7 * c     # follows the estimate
    blend = LandingController(plan_14, cfg, gear_height=0.2, feet_B=feet)
    tgt = TargetState((0.0, 0.0, 0.5), 0.0, 10.0, omega=1.0 / 3.0)
    aims = [blend.aim_across(s, tgt) for s in (0.0, 0.25, 0.5, 0.6)]
    c_b = -aims[3][0][1]
    assert [a[1][1] for a in aims] == pytest.approx([0.0, -3.0 * c_b, 0.0, 0.0], abs=1e-12)
    assert [a[0][1] for a in aims] == pytest.approx([0.0, -0.5 * c_b, -c_b, -c_b], abs=1e-12)
    _, c_latch = at(32, 0.2, 0.3)                                 # contact within 0.5 + 0.15 s: latched
    assert ctl._lead is not None
    d, c3 = at(33, 0.4, 0.29)
    lead_y = ctl.lead_P(0.02 * 33, None, v, None)[0][1]
    assert lead_y > 0.0 and c3 > 1.5 * c_latch
    assert d == pytest.approx(-c_latch + lead_y, abs=1e-12)       # the aim held, the lead on top


@pytest.mark.parametrize("across", [False, True])
def test_a_re_plan_starts_from_the_state_less_the_lead(plan_14, across):
    cfg = LC(level_compensate=True, level_lead_s=0.15, level_ramp_s=0.5, level_across=across)
    ctl = LandingController(plan_14, cfg, gear_height=0.2)
    t = plan_14.t_end
    v = np.array([14.0, 0.0, -0.5])
    for k in range(21):                       # as in the lead's test: 0.4 s before the contact
        tk = t + 0.02 * k
        pk = np.array([14.0 * tk, 0.0, 1.1 - 0.5 * 0.02 * k])
        ctl.update(tk, 0.02, pk, v, TargetState((14.0 * tk, 0.0, 0.5), 0.0, 14.0))
    dp, dv, _ = ctl.level_lead(tk, pk, v, TargetState((14.0 * tk, 0.0, 0.5), 0.0, 14.0))
    p0, v0 = ctl.unled(pk, v)
    np.testing.assert_allclose(p0, pk - dp, atol=1e-12)
    np.testing.assert_allclose(v0, v - dv, atol=1e-12)
    assert dv[0] > 0.1
    plain = LandingController(plan_14, dataclasses.replace(cfg, level_compensate=False), gear_height=0.2)
    np.testing.assert_allclose(plain.unled(pk, v)[0], pk, atol=0.0)


def test_on_a_turning_deck_the_re_plan_starts_from_the_state_less_the_lead_and_the_aim(plan_14):
    # level_across on a 30 m circle at 10 m/s: what unled() takes off is what update() added
    # to the reference, the aim across and the turning frame's omega x r in the velocity too
    cfg = LC(level_compensate=True, level_lead_s=0.15, level_ramp_s=0.5, contact_prediction="descent")
    ctl = LandingController(plan_14, cfg, gear_height=0.2)
    plain = LandingController(plan_14, dataclasses.replace(cfg, level_compensate=False), gear_height=0.2)
    w, v = 1.0 / 3.0, np.array([10.0, 0.0, -0.5])
    for k in range(40):                       # the aim blended in, then the lead latched (contact in 0.6 s)
        tk = 0.02 * k
        tgt = TargetState((0.0, 0.0, 0.5), 0.0, 10.0, omega=w)
        pk = np.array([0.0, 0.0, 0.7 + (2.0 if k < 39 else 0.3)])
        led = ctl.update(tk, 0.02, pk, v, tgt)[1]
        ref = plain.update(tk, 0.02, pk, v, tgt)[1]
    assert ctl._lead is not None
    p0, v0 = ctl.unled(pk, v)
    np.testing.assert_allclose(pk - p0, led.p_W - ref.p_W, atol=1e-12)
    np.testing.assert_allclose(v - v0, led.v_W - ref.v_W, atol=1e-12)
    dp_P = ctl.lead_P(tk, pk, v, tgt)[0] + ctl.aim_across(tk, tgt)[0]
    assert dp_P[1] < -0.05                    # the aim outside the turn (the lead's first step is ~0)
    np.testing.assert_allclose((led.v_W - ref.v_W)[0], -w * dp_P[1], atol=1e-12)   # omega x r along the track


def test_the_plan_ends_descending_into_the_steady_final_descent():
    # end_descending (the speed preset's): the plan ends end_height (0.3 m) above the deck
    # falling at final_descent_speed (0.6 m/s), and the reference goes on at that speed:
    # velocity and position continuous across the plan's end, the contact (body at the 0.2 m
    # gear height) 1/6 s after it; the plan's model reaches that end exactly.
    from alight.control.landing import landing_reference
    cfg = LC(end_descending=True, end_height=0.3, final_descent_speed=0.6)
    target = TargetState((0.0, 0.0, 0.5), 0.0, 14.0)
    plan_14 = _plan_14(cfg)
    assert plan_14.z[-1] == pytest.approx(0.3, abs=1e-6) and plan_14.zdot[-1] == pytest.approx(-0.6, abs=1e-6)
    assert plan_14.xdot[-1] == pytest.approx(0.0, abs=1e-6)
    before = landing_reference(plan_14, plan_14.t_end - 1e-4, target, cfg)
    after = landing_reference(plan_14, plan_14.t_end + 1e-4, target, cfg)
    np.testing.assert_allclose(after.v_W, before.v_W, atol=2e-3)
    np.testing.assert_allclose(after.p_W, before.p_W, atol=1e-3)
    assert (before.phase, after.phase) == ("plan", "final")
    later = landing_reference(plan_14, plan_14.t_end + 1.0 / 6.0, target, cfg)
    assert later.p_W[2] - 0.5 == pytest.approx(0.2, abs=1e-6) and later.v_W[2] == pytest.approx(-0.6, abs=1e-9)
    # a level vehicle on the reference at the plan's end is predicted to touch 1/6 s later
    ctl = LandingController(plan_14, cfg, gear_height=0.2)
    assert ctl.contact_in(before.p_W, before.v_W, target, np.eye(3), t=plan_14.t_end) == pytest.approx(1 / 6, abs=0.002)
    rest = landing_request(0.0, [-1.0, 0.0, 2.5], [14.0, 0.0, 0.0], target, LC(), PlannerConfig())
    assert rest.end[3] == 0.0 and rest.end[2] == 0.1    # the default end: at rest 0.1 m up
