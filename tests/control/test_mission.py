"""Mission state machine transitions (the closed loop that drives it is tested in tests/eval/test_loop.py)."""

from dataclasses import replace

import numpy as np
import pytest

from alight.control.mission import Mission, MissionConfig, MissionInput, MissionState, mission_step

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
    m = Mission(replace(CFG, recover_on_sight=False))   # the climb's own rule (on sight: below)
    feed(m, 0.0, 1.0)
    feed(m, 1.05, 3.0, position_error=0.1)
    assert feed(m, 3.05, 4.0, has_detection=False, altitude=2.0) == "track"   # 1.0 s: not yet lost
    assert feed(m, 4.05, 4.1, has_detection=False, altitude=2.0) == "recover"
    assert "target lost" in m.log[-1].reason and m.log[-1].from_mode == "track"
    assert feed(m, 4.15, 6.0, has_detection=True, altitude=4.0) == "recover"   # still climbing
    assert feed(m, 6.05, 6.05, has_detection=True, altitude=5.8) == "discover"
    assert "recovery altitude" in m.log[-1].reason
    assert feed(m, 6.1, 7.2) == "track"               # seen since 4.15: the run carries on


def test_recover_ends_on_sight_of_the_tag_with_an_estimate():
    m = Mission(CFG)
    feed(m, 0.0, 1.0)
    feed(m, 1.05, 3.0, position_error=0.1)
    assert feed(m, 3.05, 4.1, has_detection=False, altitude=2.0) == "recover"
    # seen again, but the filter has not restarted yet: still recovering (climbing)
    assert feed(m, 4.15, 4.2, has_detection=True, estimate_ok=False, altitude=2.5) == "recover"
    assert feed(m, 4.25, 4.25, has_detection=True, altitude=2.6) == "discover"   # long below 5.7 m
    assert m.log[-1].reason.startswith("target seen with an estimate while recovering")
    # discovery still asks for its second of detections (the run began at 4.15)
    assert feed(m, 4.3, 5.1, altitude=2.6) == "discover"
    assert feed(m, 5.15, 5.15, altitude=2.6) == "track"


def test_landing_aborts_on_large_error_and_lost_target():
    m = Mission(CFG, mode="land")
    m.update(MissionInput(0.0, True, True, position_error=0.2))
    assert m.mode == "land"
    m.update(MissionInput(0.05, True, True, position_error=1.3))
    assert m.mode == "go-around" and "go around" in m.log[-1].reason
    s = MissionState(mode="land", mode_since=0.0, seen_since=0.0, last_seen=0.0)
    s, why = mission_step(s, MissionInput(0.5, False, True, 0.1), CFG)
    assert s.mode == "land"                                   # unseen 0.5 s: not yet
    s, why = mission_step(s, MissionInput(0.55, False, True, 0.1), CFG)
    assert s.mode == "go-around" and "unseen for 0.55 s" in why
    s = MissionState(mode="land", mode_since=0.0, seen_since=0.0, last_seen=0.0)
    s, why = mission_step(s, MissionInput(1.2, False, True, 0.1), CFG)
    assert s.mode == "recover" and "lost" in why              # (a mission that skipped the 0.5 s check)
    s = MissionState(mode="land", mode_since=0.0, seen_since=0.0, last_seen=0.0)
    s, why = mission_step(s, MissionInput(0.1, True, False, 0.1), CFG)
    assert s.mode == "recover" and "estimate" in why


@pytest.mark.parametrize("cls", ["MissionConfig", "LandingConfig", "PlannerConfig", "PositionControllerConfig",
                                 "PlantConfig", "WindConfig", "GimbalConfig", "TouchdownConfig"])
def test_configs_round_trip_through_toml(cls):
    import alight.control as C
    import alight.scenes.contact as T
    import alight.scenes.plant as P
    from alight.config import dumps_toml, loads_toml
    klass = getattr(C, cls, None) or getattr(P, cls, None) or getattr(T, cls)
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


def test_go_around_climbs_reacquires_and_counts_attempts():
    cfg = MissionConfig(max_landing_attempts=2)
    s = MissionState(mode="go-around", mode_since=10.0, seen_since=None, last_seen=9.0, attempts=1)
    # neither a dropped estimate nor 1 s unseen ends it; too low or unseen: keep climbing
    s, why = mission_step(s, MissionInput(11.0, False, False, altitude=1.5), cfg)
    assert s.mode == "go-around" and why == ""
    s, why = mission_step(s, MissionInput(11.5, True, True, altitude=2.0), cfg)
    assert s.mode == "go-around"
    s, why = mission_step(s, MissionInput(12.0, True, True, altitude=2.8), cfg)
    assert s.mode == "track" and "re-acquired" in why and "1 of 2" in why
    # the second attempt is the last: after it the mission tracks and lands no more
    s, why = mission_step(replace(s, mode_since=0.0, seen_since=11.5), MissionInput(12.05, True, True, 0.1), cfg)
    assert s.mode == "land" and s.attempts == 2 and "attempt 2 of 2" in why
    s, _ = mission_step(replace(s, mode="track", mode_since=0.0), MissionInput(12.1, True, True, 0.1), cfg)
    assert s.mode == "track"
    # a go-around that never sees the tag again recovers after its timeout
    g = MissionState(mode="go-around", mode_since=0.0, last_seen=0.0)
    g, why = mission_step(g, MissionInput(5.05, False, False, altitude=3.0), cfg)
    assert g.mode == "recover" and "not re-acquired within 5.0 s" in why


def test_below_the_commit_altitude_an_unseen_tag_does_not_go_around():
    s = MissionState(mode="land", mode_since=0.0, seen_since=0.0, last_seen=0.0, attempts=1)
    high, why = mission_step(s, MissionInput(0.6, False, True, 0.1, altitude=1.5), CFG)
    assert high.mode == "go-around" and "unseen" in why
    low, why = mission_step(s, MissionInput(0.6, False, True, 0.1, altitude=0.8), CFG)
    assert low.mode == "land" and why == ""                # committed: the last metre is blind
    err, why = mission_step(s, MissionInput(0.1, True, True, 1.5, altitude=0.8), CFG)
    assert err.mode == "go-around" and "error" in why     # a large error still aborts


def test_a_committed_landing_goes_on_blind_for_a_while():
    s = MissionState(mode="land", mode_since=0.0, seen_since=0.0, last_seen=0.0, attempts=1)
    # below 1 m: neither 1.5 s unseen nor a dropped estimate ends it
    low, _ = mission_step(s, MissionInput(1.5, False, False, 0.1, altitude=0.5), CFG)
    assert low.mode == "land"
    # ... for commit_blind_s (2 s); higher up the lost rules apply as before
    late, why = mission_step(s, MissionInput(2.1, False, False, 0.1, altitude=0.5), CFG)
    assert late.mode == "recover" and "lost" in why
    high, why = mission_step(s, MissionInput(1.5, False, False, 0.1, altitude=1.5), CFG)
    assert high.mode == "recover"


def test_mission_timers_must_be_ordered():
    with pytest.raises(ValueError, match="go_around_unseen_s"):
        MissionConfig(commit_blind_s=0.8)
    with pytest.raises(ValueError, match="lost_timeout_s"):
        MissionConfig(go_around_unseen_s=1.5)


def test_a_landing_starts_only_with_the_tag_in_view():
    """Tracked long enough and close enough, but the tag unseen for 0.3-0.9 s (past the
    0.25 s detection gap, inside the 1 s lost timeout): keep tracking; the first detection
    again starts the landing."""
    m = Mission(CFG)
    feed(m, 0.0, 1.0)
    assert feed(m, 1.05, 5.5, position_error=0.2) == "track"
    assert feed(m, 5.55, 6.45, position_error=0.2, has_detection=False) == "track"
    assert feed(m, 6.5, 6.5, position_error=0.2) == "land"
    assert m.log[-1].t == pytest.approx(6.5)
