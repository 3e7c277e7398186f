"""Touchdown physics (scenes.contact): gear contact, limits, tipping, edges, moving decks."""

import dataclasses
import math

import numpy as np
import pytest

from alight.scenes import contact as C
from alight.scenes.motion import MotionConfig, PlatformState
from alight.scenes.plant import PlantConfig, QuadState
from alight.scenes.scenario import PlatformConfig

G = 9.81
DECK = PlatformConfig(deck_size=(1.2, 1.0), deck_height=0.5)
PLANT = PlantConfig()
CONST = PlantConfig(rotor_drag="constant")   # the rotor drag held on cut motors (the model before 2026-12-24)
TD = C.TouchdownConfig()


def touching(rpy=(0.0, 0.0, 0.0), v_W=(0.0, 0.0, -0.5), xy=(0.0, 0.0), thrust=0.0, cfg=TD, ps=None):
    """A body whose lowest foot is just touching the deck top at (x, y) in W."""
    ps = ps or PlatformState(t=0.0, x=0.0, y=0.0, theta=0.0, v=0.0, omega=0.0)
    return C.placed_on_deck(QuadState(0.0, [xy[0], xy[1], 0.0], v_W, rpy, thrust), DECK, cfg)


def still(speed=0.0):
    return MotionConfig(profile="straight", speed=speed)


def test_first_contact_is_the_lowest_foot_against_the_surface_under_it():
    ps = PlatformState(t=0.0, x=0.0, y=0.0, theta=0.0, v=0.0, omega=0.0)
    q = touching()
    assert C.first_contact(q.p_W, q.R_WB, ps, DECK, TD)
    assert not C.first_contact(q.p_W + [0.0, 0.0, 0.01], q.R_WB, ps, DECK, TD)
    # beside the deck the surface is the ground, 0.5 m lower
    assert not C.first_contact(q.p_W + [0.0, 2.0, 0.0], q.R_WB, ps, DECK, TD)
    assert C.first_contact(q.p_W + [0.0, 2.0, -0.5], q.R_WB, ps, DECK, TD)


def test_level_drop_onto_a_still_deck_settles():
    q = touching()
    td = C.settle(q, PlatformState(0.0, 0.0, 0.0, 0.0, 0.0, 0.0), still(), DECK, PLANT, TD)
    assert td.success and td.failure_mode is None and td.reasons == ()
    assert td.descent_speed == pytest.approx(0.5) and td.horizontal_speed == pytest.approx(0.0, abs=1e-12)
    # it rests where it landed, on its springs: a spring-damper impact peaks between the
    # weight and weight + m v sqrt(k_total / m) (undamped), plus the damping's share
    assert 0.0 < td.settle_time_s < 1.0
    np.testing.assert_allclose(td.rest_offset_P, [0.0, 0.0], atol=1e-6)
    m, k = PLANT.mass_kg, 4 * TD.stiffness_n_per_m
    undamped = m * G + m * 0.5 * math.sqrt(k / m)
    assert m * G < td.peak_force_n < undamped + 4 * TD.damping_ns_per_m * 0.5


def test_a_drop_faster_than_the_gear_limit_fails_as_such():
    td = C.settle(touching(v_W=(0.0, 0.0, -1.2)), PlatformState(0.0, 0.0, 0.0, 0.0, 0.0, 0.0), still(), DECK,
                  PLANT, TD)
    assert not td.success and td.failure_mode == "too hard" and "1.20 m/s > gear limit 1.00" in td.reasons[0]
    sideways = C.settle(touching(v_W=(1.3, 0.0, -0.3)), PlatformState(0.0, 0.0, 0.0, 0.0, 0.0, 0.0), still(), DECK,
                        PLANT, TD)
    assert sideways.failure_mode == "too fast sideways"


@pytest.mark.parametrize("pitch_deg, tips", [(34.0, False), (43.0, True)])
def test_the_com_outside_the_support_tips_inside_it_rights(pitch_deg, tips):
    # Motors cut: on its front feet, pitched forward. The gear's tip-over angle is
    # atan(0.16 / 0.2) = 38.7 deg: inside it the CoM is behind the front feet and the
    # vehicle falls back onto all four; past it the CoM is ahead and it goes over.
    assert math.degrees(C.tip_over_angles(TD)[1]) == pytest.approx(38.66, abs=0.01)
    q = touching(rpy=(0.0, math.radians(pitch_deg), 0.0), v_W=(0.0, 0.0, -0.2))
    td = C.settle(q, PlatformState(0.0, 0.0, 0.0, 0.0, 0.0, 0.0), still(), DECK, PLANT, TD)
    assert td.failure_mode == ("tipped over" if tips else None)
    assert td.success is (not tips)


def test_missing_the_deck_and_the_edge():
    ps = PlatformState(0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
    q = touching(xy=(0.0, 1.5))
    ground = QuadState(0.0, q.p_W - [0.0, 0.0, DECK.deck_height], q.v_W, q.rpy, 0.0)
    td = C.settle(ground, ps, still(), DECK, PLANT, TD)
    assert not td.on_deck and td.failure_mode == "missed the deck"
    # centre over the deck 0.1 m from its side edge: the left feet (0.19 m out) hang over
    edge = C.settle(touching(xy=(0.0, 0.4)), ps, still(), DECK, PLANT, TD)
    assert edge.failure_mode == "off the edge"


def test_leaning_into_the_drag_on_a_fast_deck_lands():
    # 14 m/s deck: the vehicle leans ~20 deg forward to hold the pace against drag; no
    # tilt rule: the gear and the friction hold it against the 0.37 g of drag once cut.
    ps = PlatformState(0.0, 0.0, 0.0, 0.0, 14.0, 0.0)
    q = touching(rpy=(0.0, math.radians(20.0), 0.0), v_W=(14.0, 0.0, -0.3), thrust=10.6)
    td = C.settle(q, ps, still(14.0), DECK, PLANT, TD)
    assert td.success and td.tilt == pytest.approx(math.radians(20.0))
    assert np.all(np.abs(td.rest_offset_P) < [0.6 - TD.gear_half_length, 0.5 - TD.gear_half_width])
    # a slippery deck lets the drag push it off the back
    ice = C.settle(q, ps, still(14.0), DECK, PLANT, dataclasses.replace(TD, friction_mu=0.1))
    assert ice.failure_mode == "off the edge"


def test_a_turning_deck_carries_the_vehicle_round():
    # 5 m/s on a 10 m circle: the deck's 2.5 m/s^2 centripetal pull (0.25 g < mu = 0.6)
    # reaches the vehicle through its feet; it stays where it landed on the deck
    ps = PlatformState(0.0, 0.0, -10.0, 0.0, 5.0, 0.5)
    q = touching(v_W=(5.0, 0.0, -0.3), xy=(0.0, -10.0), ps=ps)
    td = C.settle(q, ps, MotionConfig(profile="circle", speed=5.0, turn_radius=10.0), DECK, PLANT, TD)
    assert td.success and td.horizontal_speed == pytest.approx(0.0, abs=1e-12)
    np.testing.assert_allclose(td.rest_offset_P, [0.0, 0.0], atol=0.03)
    # with too little friction for the turn it slides outwards off the deck
    ice = C.settle(q, ps, MotionConfig(profile="circle", speed=5.0, turn_radius=10.0), DECK, PLANT,
                   dataclasses.replace(TD, friction_mu=0.1))
    assert ice.failure_mode == "off the edge"


def test_a_deck_at_ground_level_is_still_the_deck():
    low_deck = PlatformConfig(deck_size=(1.2, 1.0), deck_height=0.0)
    ps = PlatformState(0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
    q = QuadState(0.0, [0.0, 0.0, TD.gear_height - 1e-6], [0.0, 0.0, -0.4], (0.0, 0.0, 0.0), 0.0)
    td = C.settle(q, ps, still(), low_deck, PLANT, TD)
    assert td.on_deck and td.success


def test_a_levelled_touchdown_holds_where_a_leaning_one_tips():
    # 18 m/s deck, motors cut, the rotor drag held (CONST): the drag (0.57 g) nearly
    # balances the gear's restoring moment; landing at the 20 deg lean that held the pace,
    # the front feet strike first and the swing back carries it over the rear feet;
    # levelled first (the landing controller's level_lead_s), all four feet land together
    # and it holds (sliding back under the drag until the friction stops it)
    ps = PlatformState(0.0, 0.0, 0.0, 0.0, 18.0, 0.0)
    lean = C.settle(touching(rpy=(0.0, math.radians(20.0), 0.0), v_W=(18.0, 0.0, -0.3), thrust=10.6),
                    ps, still(18.0), DECK, CONST, TD)
    assert lean.failure_mode == "tipped over"
    level = C.settle(touching(v_W=(18.0, 0.0, -0.3), thrust=10.6), ps, still(18.0), DECK, CONST, TD)
    assert level.success and -0.2 < level.rest_offset_P[0] < -0.02
    # with the rotor drag fading with the cut motors (the default) the margin is wider: at 18
    # m/s the 20 deg lean holds (28 deg, the trim's, tips: bench/bench_contact.py); at 20 m/s
    # the 20 deg lean tips over and the level contact holds
    ps = PlatformState(0.0, 0.0, 0.0, 0.0, 20.0, 0.0)
    lean = C.settle(touching(rpy=(0.0, math.radians(20.0), 0.0), v_W=(20.0, 0.0, -0.3), thrust=10.6),
                    ps, still(20.0), DECK, PLANT, TD)
    assert lean.failure_mode == "tipped over"
    level = C.settle(touching(v_W=(20.0, 0.0, -0.3), thrust=10.6), ps, still(20.0), DECK, PLANT, TD)
    assert level.success and -0.1 < level.rest_offset_P[0] < 0.0


def test_the_rotor_drag_fades_with_the_cut_motors_and_the_friction_holds_at_20_mps():
    # 20 m/s, a level contact, motors cut: with the rotor drag held (CONST) 0.68 g of drag
    # beats mu = 0.6 and the vehicle slides off the back; with the rotor drag following the
    # rotors' speed (the default) it falls to the parasite drag and the stopped rotors'
    # floor within ~0.1 s (motor_tau_s 0.05): 0.49 g < 0.6 g, and it holds near where it
    # touched (sliding back while the drag fades)
    ps = PlatformState(0.0, 0.0, 0.0, 0.0, 20.0, 0.0)
    q = touching(v_W=(20.0, 0.0, -0.3), thrust=10.6)
    assert C.settle(q, ps, still(20.0), DECK, CONST, TD).failure_mode == "off the edge"
    held = C.settle(q, ps, still(20.0), DECK, PLANT, TD)
    assert held.success and -0.2 < held.rest_offset_P[0] < 0.0
    # and the speed it takes to beat the friction with the default model: the stopped rotors'
    # drag (floor lin_xy + quad_xy v) v = mu g at ~22.2 m/s of air; the contact holds below
    # it and slides off above it
    d = PLANT.drag
    v_slip = (-d.lin_xy * d.floor + math.sqrt((d.lin_xy * d.floor) ** 2 + 4 * d.quad_xy * TD.friction_mu * G)) / (2 * d.quad_xy)
    assert 22.0 < v_slip < 22.5
    for v, holds in ((v_slip - 0.7, True), (v_slip + 0.8, False)):
        ps = PlatformState(0.0, 0.0, 0.0, 0.0, v, 0.0)
        got = C.settle(touching(v_W=(v, 0.0, -0.3), thrust=10.6), ps, still(v), DECK, PLANT, TD)
        assert got.success == holds and (holds or got.failure_mode == "off the edge"), (v, got.failure_mode)


def test_reverse_thrust_presses_the_gear_down_against_a_drag_past_the_friction():
    # 20 m/s, the rotor drag held (CONST): drag 0.68 g > mu = 0.6, so a cut vehicle slides off
    # the back of the deck; 0.3 g of reversed thrust raises the friction to 0.6 * 1.3 g =
    # 0.78 g and it holds (DART)
    ps = PlatformState(0.0, 0.0, 0.0, 0.0, 20.0, 0.0)
    q = touching(v_W=(20.0, 0.0, -0.3), thrust=10.6)
    drag = CONST.drag.lin_xy * 20.0 + CONST.drag.quad_xy * 400.0
    assert TD.friction_mu * G < drag < TD.friction_mu * 1.3 * G
    assert C.settle(q, ps, still(20.0), DECK, CONST, TD).failure_mode == "off the edge"
    held = C.settle(q, ps, still(20.0), DECK, CONST, TD, contact_thrust=-0.3 * G)
    assert held.success and abs(held.rest_offset_P[0]) < 0.1


@pytest.mark.parametrize("ramp", [0.0, 0.3])
def test_the_contact_thrust_follows_its_command_through_the_motor_lag(ramp):
    # the closed forms solve y' = (u(t) - y) / tau with u stepping or ramping from 11 to 0
    tau, y0, yc = 0.05, 11.0, 0.0
    u = (lambda t: yc) if ramp == 0.0 else (lambda t: y0 + (yc - y0) * min(t / ramp, 1.0))
    y, h = y0, 1e-5
    for k in range(int(0.6 / h)):
        y += h * (u(k * h) - y) / tau
        if k % 5000 == 4999:
            assert C.contact_thrust_at((k + 1) * h, y0, yc, ramp, tau) == pytest.approx(y, abs=2e-3)
    if ramp == 0.0:
        assert C.contact_thrust_at(0.1, y0, yc, 0.0, tau) == pytest.approx(y0 * math.exp(-2.0))


@pytest.mark.parametrize("pitch_deg, tips", [(3.0, True), (0.0, False), (-3.0, False)])
def test_at_20mps_a_contact_nose_down_and_behind_the_deck_tips_back_one_nose_up_does_not(pitch_deg, tips):
    # A deck at 20 m/s in still air, the vehicle 0.6 m/s behind it and 0.6 m/s down, motors
    # cut on contact (bench/bench_tipping.py's map; landing.level_flare_deg's reason): front
    # feet first, the normal force ahead of the CoM and the deck's friction below it both
    # pitch the nose up, and it goes over backwards; rear feet first, the normal force behind
    # the CoM pitches it down onto its front feet
    V = 20.0
    q = touching(rpy=(0.0, math.radians(pitch_deg), 0.0), v_W=(V - 0.6, 0.0, -0.6), thrust=G)
    td = C.settle(q, PlatformState(0.0, 0.0, 0.0, 0.0, V, 0.0), still(V), DECK, PLANT, TD)
    assert td.horizontal_speed == pytest.approx(0.6) and td.descent_speed == pytest.approx(0.6)
    assert (td.failure_mode == "tipped over") is tips, td.reasons
    assert td.success is (not tips)
