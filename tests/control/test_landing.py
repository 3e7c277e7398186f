"""The landing controller's level-off before contact (DART's 'level just before touchdown')."""

import dataclasses
import math

import numpy as np
import pytest

from alight.control.landing import LandingConfig, LandingController, landing_request
from alight.control.pid import TargetState
from alight.control.planner import Planner, PlannerConfig


@pytest.fixture(scope="module")
def plan_14():
    # a platform at 14 m/s: the plan's feed-forward leans the vehicle ~20 deg into the drag
    target = TargetState((0.0, 0.0, 0.5), 0.0, 14.0)
    req = landing_request(0.0, [-1.0, 0.0, 2.5], [14.0, 0.0, 0.0], target, LandingConfig(), PlannerConfig())
    plan = Planner(PlannerConfig()).plan(req)
    assert plan.success
    return plan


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
    cfg = LandingConfig(level_lead_s=0.15)
    ctl, cmd, p, v, target = _command(plan_14, cfg, height)
    assert ctl.levelling(p, v, target) is levels
    flying = _command(plan_14, dataclasses.replace(cfg, level_lead_s=0.0), height)[1]
    assert flying.tilt > math.radians(15.0)              # the pace against the drag needs the lean
    if levels:
        assert cmd.tilt == pytest.approx(0.0, abs=1e-9)
        # the vertical part of the thrust is what the PID asked for: the descent goes on
        assert cmd.thrust == pytest.approx(flying.thrust * math.cos(flying.tilt), rel=1e-9)
    else:
        assert cmd.tilt == pytest.approx(flying.tilt, abs=1e-12)


def test_a_hover_just_above_the_deck_levels_too(plan_14):
    # no descent (or a climb): the rule takes 0.1 m/s, so within 1.5 cm it levels anyway
    cfg = LandingConfig(level_lead_s=0.15)
    for height, descent, levels in ((0.01, -0.2, True), (0.02, 0.0, False)):
        ctl, _, p, v, target = _command(plan_14, cfg, height, descent)
        assert ctl.levelling(p, v, target) is levels


def test_the_level_off_is_latched_for_the_attempt(plan_14):
    # begun near the deck, a height estimate that jumps up again does not restore the lean
    cfg = LandingConfig(level_lead_s=0.15)
    ctl, cmd, p, v, target = _command(plan_14, cfg, 0.05)
    assert cmd.tilt == pytest.approx(0.0, abs=1e-9)
    higher = p + np.array([0.0, 0.0, 0.3])
    assert not ctl.levelling(higher, v, target)
    cmd2, _, _ = ctl.update(plan_14.t_end + 0.02, 0.02, higher, v, target)
    assert cmd2.tilt == pytest.approx(0.0, abs=1e-9)


def test_a_partial_level_off_keeps_its_tilt_limit(plan_14):
    cfg = LandingConfig(level_lead_s=0.15, level_tilt_deg=10.0)
    _, cmd, _, _, _ = _command(plan_14, cfg, 0.05)
    assert cmd.tilt == pytest.approx(math.radians(10.0), abs=1e-9)


def test_the_lowest_foot_of_a_leaning_vehicle_predicts_the_contact(plan_14):
    # leaning 20 deg forward, the front feet (0.16 m ahead, 0.2 m down) are 4.3 cm lower than
    # level: at 10 cm of gear height and 0.5 m/s the level feet predict 0.20 s, the front feet 0.115 s
    from alight.scenes.contact import TouchdownConfig, feet_B
    cfg = LandingConfig(level_lead_s=0.15)
    ctl = LandingController(plan_14, cfg, gear_height=0.2, feet_B=feet_B(TouchdownConfig()))
    target = TargetState((0.0, 0.0, 0.5), 0.0, 14.0)
    p, v = np.array([0.0, 0.0, 0.5 + 0.2 + 0.1]), np.array([14.0, 0.0, -0.5])
    lean = np.array([[math.cos(0.349), 0.0, math.sin(0.349)], [0.0, 1.0, 0.0], [-math.sin(0.349), 0.0, math.cos(0.349)]])
    assert ctl.contact_in(p, v, target) == pytest.approx(0.2, abs=1e-9)
    assert ctl.contact_in(p, v, target, lean) == pytest.approx((0.1 - (0.16 * math.sin(0.349) + 0.2 * math.cos(0.349) - 0.2)) / 0.5, abs=1e-9)
    assert not ctl.levelling(p, v, target) and ctl.levelling(p, v, target, lean)


def test_the_reference_leads_by_what_the_level_off_will_lose(plan_14):
    # a 14 m/s deck in a 5 m/s headwind: 19 m/s of air, the compensated drag (0.13 + 0.0086 * 19)
    # * 19 = 5.58 m/s^2; over a 0.15 s level-off with a 0.1 s attitude lag the vehicle loses
    # 5.58 * 0.0723 = 0.40 m/s and 5.58 * 0.0040 = 2.2 cm: the reference leads by both once
    # the level-off is within its ramp, not before
    cfg = LandingConfig(level_lead_s=0.15, level_compensate=True, level_ramp_s=0.5)
    ctl = LandingController(plan_14, cfg, gear_height=0.2)
    target = TargetState((0.0, 0.0, 0.5), 0.0, 14.0)
    v, wind = np.array([14.0, 0.0, -0.5]), np.array([-5.0, 0.0, 0.0])
    a_d = (0.13 + 0.0086 * 19.0) * 19.0
    e = -math.expm1(-1.5)
    for height, share in ((0.5, 0.0), (0.2, 1.0 - (0.4 - 0.15) / 0.5), (0.1, 0.9), (0.07, 1.0)):
        dp, dv = ctl.level_lead(np.array([0.0, 0.0, 0.7 + height]), v, target, wind_W=wind)
        np.testing.assert_allclose(dv, [share * a_d * (0.15 - 0.1 * e), 0.0, 0.0], atol=1e-9)
        np.testing.assert_allclose(dp, [share * a_d * (0.5 * 0.15 ** 2 - 0.015 + 0.01 * e), 0.0, 0.0], atol=1e-9)
    # still air: the lead of the drag at 14 m/s only
    dv_still = ctl.level_lead(np.array([0.0, 0.0, 0.77]), v, target)[1]
    assert dv_still[0] == pytest.approx((0.13 + 0.0086 * 14.0) * 14.0 * (0.15 - 0.1 * e), rel=1e-9)
    # in the command: the reference moves ahead by dp (the error the controller returns)
    t = plan_14.t_end
    tgt = TargetState((14.0 * t, 0.0, 0.5), 0.0, 14.0)
    p = np.array([14.0 * t, 0.0, 0.8])
    plain = LandingController(plan_14, dataclasses.replace(cfg, level_compensate=False), gear_height=0.2)
    e_plain = plain.update(t, 0.02, p, v, tgt, wind_W=wind)[2]
    e_lead = ctl.update(t, 0.02, p, v, tgt, wind_W=wind)[2]
    np.testing.assert_allclose(e_lead - e_plain, ctl.level_lead(p, v, tgt, wind_W=wind)[0], atol=1e-12)
