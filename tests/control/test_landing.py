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
