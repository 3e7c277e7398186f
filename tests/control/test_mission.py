"""Mission state machine transitions, and a geometric closed-loop landing on true target states."""

import math
import time

import numpy as np
import pytest

from alight.control.landing import LandingConfig, LandingController, landing_request
from alight.control.mission import Mission, MissionConfig, MissionInput, MissionState, mission_step
from alight.control.pid import PositionController, TargetState
from alight.control.planner import Planner, PlannerConfig
from alight.scenes import plant as PL
from alight.scenes.motion import MotionConfig, PlatformState, inputs
from alight.scenes.scenario import PlatformConfig

CFG = MissionConfig()   # 1 s discovery, 5 s tracking, 1 s lost


def feed(mission, t0, t1, dt=0.05, **kw):
    """Step the mission from t0 to t1 (inclusive) with constant inputs."""
    kw.setdefault("has_detection", True)
    kw.setdefault("estimate_ok", True)
    for t in np.arange(t0, t1 + 1e-9, dt):
        mission.update(MissionInput(t=float(t), **kw))
    return mission.mode


def test_discovery_needs_one_continuous_second():
    m = Mission(CFG)
    assert feed(m, 0.0, 0.9) == "discover"
    feed(m, 0.95, 1.5, has_detection=False)            # a 0.6 s gap breaks the run
    assert feed(m, 1.55, 2.5) == "discover"            # 0.95 s into the new run
    assert feed(m, 2.55, 2.6) == "track"
    tr = m.log[-1]
    assert (tr.from_mode, tr.to_mode) == ("discover", "track") and "1.00 s" in tr.reason
    assert tr.t == pytest.approx(2.55)


def test_short_gaps_count_as_continuous_and_estimate_is_required():
    m = Mission(CFG)
    for k in range(25):                                 # a detection every 0.1 s (10 Hz)
        m.update(MissionInput(t=0.1 * k, has_detection=True, estimate_ok=k >= 15))
        m.update(MissionInput(t=0.1 * k + 0.05, has_detection=False, estimate_ok=k >= 15))
    assert m.mode == "track" and m.log[0].t == pytest.approx(1.5)   # waited for the estimate


def test_track_then_land_after_five_seconds_with_small_error():
    m = Mission(CFG)
    feed(m, 0.0, 1.0)
    assert m.mode == "track"
    assert feed(m, 1.05, 5.95, position_error=0.2) == "track"
    assert feed(m, 6.0, 8.0, position_error=0.8) == "track"          # too far off: keep tracking
    assert feed(m, 8.05, 8.05, position_error=0.3) == "land"
    assert "tracked for" in m.log[-1].reason


def test_lost_target_recovers_climbs_and_searches_again():
    m = Mission(CFG)
    feed(m, 0.0, 1.0)
    feed(m, 1.05, 3.0, position_error=0.1)
    assert feed(m, 3.05, 4.0, has_detection=False, altitude=2.0) == "track"   # 1.0 s: not yet lost
    assert feed(m, 4.05, 4.1, has_detection=False, altitude=2.0) == "recover"
    assert "target lost" in m.log[-1].reason and m.log[-1].from_mode == "track"
    assert feed(m, 4.15, 6.0, has_detection=True, altitude=4.0) == "recover"   # still climbing
    assert feed(m, 6.05, 6.05, has_detection=True, altitude=5.8) == "discover"
    assert "recovery altitude" in m.log[-1].reason
    assert feed(m, 6.1, 7.2) == "track"               # seen since 4.15: the run carries on


def test_landing_aborts_on_large_error_and_lost_target():
    m = Mission(CFG, mode="land")
    m.update(MissionInput(0.0, True, True, position_error=0.2))
    assert m.mode == "land"
    m.update(MissionInput(0.05, True, True, position_error=1.3))
    assert m.mode == "track" and "go around" in m.log[-1].reason
    s = MissionState(mode="land", mode_since=0.0, seen_since=0.0, last_seen=0.0)
    s, why = mission_step(s, MissionInput(1.2, False, True, 0.1), CFG)
    assert s.mode == "recover" and "lost" in why
    s = MissionState(mode="land", mode_since=0.0, seen_since=0.0, last_seen=0.0)
    s, why = mission_step(s, MissionInput(0.1, True, False, 0.1), CFG)
    assert s.mode == "recover" and "estimate" in why


@pytest.mark.parametrize("cls", ["MissionConfig", "LandingConfig", "PlannerConfig", "PositionControllerConfig",
                                 "PlantConfig", "WindConfig", "GimbalConfig", "TouchdownConfig"])
def test_configs_round_trip_through_toml(cls):
    import alight.control as C
    import alight.scenes.plant as P
    from alight.config import dumps_toml, loads_toml
    klass = getattr(C, cls, None) or getattr(P, cls)
    cfg = klass()
    assert loads_toml(klass, dumps_toml(cfg)) == cfg


def test_touchdown_is_terminal_and_every_transition_has_a_reason():
    m = Mission(CFG, mode="land")
    m.update(MissionInput(0.0, True, True, 0.1, touchdown=True))
    assert m.mode == "touchdown"
    feed(m, 0.05, 3.0, has_detection=False)
    assert m.mode == "touchdown" and len(m.log) == 1
    assert all(tr.reason for tr in m.log)
    s, why = mission_step(MissionState(), MissionInput(0.0, False, False), CFG)
    assert s.mode == "discover" and why == ""


# ----------------------------------------------------------------- closed loop


def fly_landing(speed, heading_deg=20.0, dt=0.01, replan_every=0.5, t_max=20.0):
    """Discover -> track -> plan -> land on a platform driving straight, with the
    true target state (no camera, no EKF). Returns (touchdown, mission, stats)."""
    h = math.radians(heading_deg)
    deck = PlatformConfig(motion=MotionConfig(speed=speed, start_heading_deg=heading_deg))
    pc, tdc, lc = PL.PlantConfig(), PL.TouchdownConfig(), LandingConfig()
    planner = Planner(PlannerConfig())
    track_off = np.array([-1.5, 0.0, 4.0])             # behind and above the tag, in P
    q = PL.QuadState.hover([-4.0 * math.cos(h) - math.sin(h), -4.0 * math.sin(h) + math.cos(h),
                            deck.deck_height + 5.0], yaw=h, v_W=[speed * math.cos(h), speed * math.sin(h), 0.0])
    mission, track = Mission(MissionConfig()), PositionController()
    land = plan = None
    err, t, last_plan = math.nan, 0.0, -1.0
    stats = {"plans": [], "land_err": 0.0}
    x, y = deck.motion.start_xy
    while t < t_max:
        v, w = inputs(deck.motion, t)
        ps = PlatformState(t, x, y, h, v, w)
        tgt = TargetState.from_platform(ps, deck.deck_height)
        td = PL.detect_touchdown(q, ps, deck, tdc)
        mode = mission.update(MissionInput(t, True, True, err, q.p_W[2] - deck.deck_height, td is not None))
        if mode == "touchdown":
            return td, mission, stats
        if mode == "land":
            if land is None:
                plan = planner.plan(landing_request(t, q.p_W, q.v_W, tgt, lc, planner.cfg))
                assert plan.success, plan.reason
                land, last_plan = LandingController(plan, lc), t
                stats["plans"].append(plan)
            elif t - last_plan >= replan_every and t < plan.t_end - replan_every:
                req = landing_request(t, q.p_W, q.v_W, tgt, lc, planner.cfg, horizon=plan.t_end - t)
                new = planner.replan(req, plan)
                if new.success:
                    plan = new
                    land.set_plan(plan)
                stats["plans"].append(new)
                last_plan = t
            cmd, ref, e = land.update(t, dt, q.p_W, q.v_W, tgt)
            err = float(np.linalg.norm(e))
            stats["land_err"] = max(stats["land_err"], err)
        else:
            p_ref = tgt.point_W(track_off)
            cmd, _ = track.update(dt, q.p_W, q.v_W, p_ref, tgt.v_W, tgt.a_W, yaw=tgt.theta)
            err = float(np.linalg.norm(p_ref - q.p_W))
        q = PL.step(q, cmd, dt, pc)
        x, y = x + v * dt * math.cos(h), y + v * dt * math.sin(h)   # straight line, exact
        t += dt
    return None, mission, stats


def test_closed_loop_landing_on_a_5mps_platform():
    t0 = time.perf_counter()
    td, mission, stats = fly_landing(5.0)
    wall = time.perf_counter() - t0
    assert wall < 10.0
    modes = [(tr.from_mode, tr.to_mode) for tr in mission.log]
    assert modes == [("discover", "track"), ("track", "land"), ("land", "touchdown")]
    assert td is not None and td.on_deck and td.success, td
    assert np.linalg.norm(td.offset_P) < 0.15          # within 15 cm of the tag centre
    assert td.descent_speed < 0.9 and td.horizontal_speed < 0.3
    assert stats["land_err"] < 0.3                     # never near the 1 m abort bound
    replans = stats["plans"][1:]
    assert replans and all(p.success and p.solver == "sqpmethod" for p in replans)
    # touchdown before the plan ended: the gear meets the deck while still descending
    assert mission.log[-1].t <= stats["plans"][-1].t_end + 0.5
