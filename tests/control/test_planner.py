"""Landing planner: known optima, constraint satisfaction, warm re-plans, SLSQP baseline."""

import math

import numpy as np
import pytest

from alight.control import planner as planner_mod
from alight.config import ConfigError, from_dict
from alight.control.planner import (
    LandingFrame,
    Planner,
    PlannerConfig,
    PlanRequest,
    check_plan,
    cost_terms,
    horizon_for,
    plan_sample,
    rollout,
    shoot,
    shoot_jacobians,
    solve_slsqp,
)

NO_DRAG = PlannerConfig(drag_x=0.0, drag_x_quad=0.0, drag_z=0.0)
SMALL = PlannerConfig(n_steps=12)          # SLSQP comparisons: dense SLSQP is slow at N = 50


@pytest.fixture(scope="module")
def planner():
    return Planner(PlannerConfig())


@pytest.fixture(scope="module")
def planner_nodrag():
    return Planner(NO_DRAG)


@pytest.fixture(scope="module")
def planner_small():
    return Planner(SMALL)


def test_solvers_print_nothing(capfd):
    # first in the file, so it sees Ipopt's one-time banner if it were not silenced
    p = Planner(PlannerConfig(n_steps=10))
    req = PlanRequest(start=[-1.0, 0.0, 2.0, 0.0], end=[0.0, 0.0, 0.0, 0.0], horizon=2.0, v_platform=1.0)
    first = p.plan(req)
    p.replan(PlanRequest(start=first.states[1], end=req.end, horizon=1.8, v_platform=1.0, t0=0.2), first)
    p.plan(PlanRequest(start=[0.0, 0.0, 20.0, 0.0], end=[0.0, 0.0, 0.0, 0.0], horizon=2.0))   # infeasible
    out = capfd.readouterr()
    assert out.out == "" and out.err == ""


def assert_feasible(plan, req, cfg, tol=1e-6):
    X, U = plan.states, plan.inputs
    assert plan.success, plan.reason
    dt = req.horizon / cfg.n_steps
    defects = np.abs(X[1:] - shoot(X[:-1], U, dt, req.v_platform, cfg)).max()
    assert defects < tol
    np.testing.assert_allclose(X[0], req.start, atol=1e-9)
    np.testing.assert_allclose(X[-1], req.end, atol=1e-9)
    assert U[:, 0].min() >= cfg.a_z_min - tol and U[:, 0].max() <= cfg.a_z_max + tol
    assert np.abs(U[:, 1]).max() <= cfg.theta_max + tol
    assert X[1:, 3].min() >= cfg.zdot_min - tol
    assert X[1:-1, 2].min() >= min(req.start[2], req.end[2]) - tol
    assert plan.max_violation < tol
    assert check_plan(X, U, req, cfg) < tol


def test_exact_flow_matches_fine_integration_and_its_jacobians():
    cfg = PlannerConfig()
    x0, u, dt, vp = np.array([0.3, -1.0, 4.0, -0.5]), np.array([11.0, 0.3]), 0.1, 16.0
    # reference: 10 000 Euler sub-steps of the ODE (the drag linearised about vp, module doc;
    # the model's gravity g plus the drag's vertical part at vp, 5.3e-6 vp^4)
    g_eff = cfg.g + 5.3e-6 * vp ** 4                            # 0.35 m/s^2 above g at 16 m/s
    assert cfg.drag_down_x4 == 5.3e-6
    q = cfg.drag_x_quad
    c, d0 = cfg.drag_x + 2 * q * vp, (cfg.drag_x + q * vp) * vp
    x = x0.copy()
    h = dt / 10000
    for _ in range(10000):
        xd = np.array([x[1], u[0] * math.sin(u[1]) - d0 - c * x[1],
                       x[3], u[0] * math.cos(u[1]) - g_eff - cfg.drag_z * x[3]])
        x = x + h * xd
    np.testing.assert_allclose(shoot(x0, u, dt, vp, cfg), x, atol=1e-5)
    A, B = shoot_jacobians(u, dt, cfg, vp)
    eps = 1e-6
    for i in range(4):
        d = np.zeros(4); d[i] = eps
        np.testing.assert_allclose((shoot(x0 + d, u, dt, vp, cfg) - shoot(x0 - d, u, dt, vp, cfg)) / (2 * eps),
                                   A[:, i], atol=1e-8)
    for j in range(2):
        d = np.zeros(2); d[j] = eps
        np.testing.assert_allclose((shoot(x0, u + d, dt, vp, cfg) - shoot(x0, u - d, dt, vp, cfg)) / (2 * eps),
                                   B[:, j], atol=1e-8)


@pytest.mark.parametrize("vp", [0.0, 6.0, -14.0, 14.0])
def test_planner_drag_is_the_quadratic_drag_linearised_at_the_platform_speed(vp):
    cfg = PlannerConfig()
    def drag(va):   # the plant's horizontal drag on the air speed (level flight)
        return (cfg.drag_x + cfg.drag_x_quad * abs(va)) * va
    acc = [planner_mod._accel(xd, 0.0, 0.0, 0.0, vp, cfg.drag_x, cfg.drag_x_quad, cfg.drag_z, cfg.g, math)[0]
           for xd in (0.0, 1e-4, -1e-4, 2.0)]
    assert -acc[0] == pytest.approx(drag(vp), abs=1e-12)                       # value at xdot = 0
    slope = (drag(vp + 1e-4) - drag(vp - 1e-4)) / 2e-4
    assert -(acc[1] - acc[2]) / 2e-4 == pytest.approx(slope, rel=1e-6, abs=3e-6)   # and slope (|va| kinks at 0)
    # at a 2 m/s relative speed the linearisation is within q * 2^2 of the drag
    assert abs(-acc[3] - drag(vp + 2.0)) <= cfg.drag_x_quad * 4.0 + 1e-12


def test_aligned_constant_speed_descent_has_zero_cost(planner_nodrag):
    # start and end on one vertical line, same descent speed: a_z = g, theta = 0
    # everywhere is feasible and costs exactly nothing, so it is the optimum.
    req = PlanRequest(start=[0.0, 0.0, 5.0, -1.0], end=[0.0, 0.0, 0.0, -1.0], horizon=5.0)
    plan = planner_nodrag.plan(req)
    assert_feasible(plan, req, NO_DRAG)
    assert plan.cost < 1e-10
    np.testing.assert_allclose(plan.a_z, 9.81, atol=1e-6)
    np.testing.assert_allclose(plan.theta, 0.0, atol=1e-6)
    np.testing.assert_allclose(plan.z, np.linspace(5.0, 0.0, 51), atol=1e-6)


def test_vertical_rest_to_rest_matches_the_equality_constrained_qp(planner_nodrag):
    # With theta = 0 (optimal by symmetry: any tilt costs input and path and must be
    # undone) the problem in a_z is a QP with linear equality constraints; solve its
    # KKT system directly and compare.
    cfg, N, T = NO_DRAG, NO_DRAG.n_steps, 5.0
    req = PlanRequest(start=[0.0, 0.0, 5.0, 0.0], end=[0.0, 0.0, 0.0, 0.0], horizon=T)
    dt = T / N
    w2, w3 = cfg.w_input, cfg.w_rate
    # variables u_k = a_k - g; z_N and zdot_N are linear in u (double integrator).
    H = 2 * w2 * dt * np.eye(N)
    D = np.diff(np.eye(N), axis=0)
    H += 2 * w3 / dt * D.T @ D
    k = np.arange(N)
    A = np.vstack([(N - k - 0.5) * dt * dt, np.full(N, dt)])   # z_N - z_0 and zdot_N - zdot_0
    b = np.array([-5.0, 0.0])
    K = np.block([[H, A.T], [A, np.zeros((2, 2))]])
    u = np.linalg.solve(K, np.concatenate([np.zeros(N), b]))[:N]
    X = rollout(req.start, np.column_stack([u + cfg.g, np.zeros(N)]), dt, 0.0, cfg)
    assert X[:, 3].min() > cfg.zdot_min and X[1:-1, 2].min() > 0.0   # no inequality active
    qp_cost = cost_terms(X, np.column_stack([u + cfg.g, np.zeros(N)]), req, cfg)["total"]
    plan = planner_nodrag.plan(req)
    assert_feasible(plan, req, cfg)
    np.testing.assert_allclose(plan.theta, 0.0, atol=1e-6)
    np.testing.assert_allclose(plan.a_z, u + cfg.g, atol=1e-5)
    assert plan.cost == pytest.approx(qp_cost, rel=1e-7)


def random_request(rng, cfg):
    x0 = rng.uniform(-4.0, 4.0)
    z0 = rng.uniform(2.0, 8.0)
    start = [x0, rng.uniform(-1.0, 1.0), z0, rng.uniform(-0.5, 0.5)]
    end = [0.0, 0.0, rng.uniform(0.0, 0.3), 0.0]
    T = horizon_for(np.array(start), np.array(end), cfg) * rng.uniform(1.0, 1.5)
    return PlanRequest(start=start, end=end, horizon=T, v_platform=rng.uniform(0.0, 10.0))


def test_random_feasible_cases_satisfy_every_constraint(planner, rng):
    cfg = planner.cfg
    for _ in range(6):
        req = random_request(rng, cfg)
        plan = planner.plan(req)
        assert plan.solver == "ipopt"
        assert_feasible(plan, req, cfg)
        assert plan.t[0] == req.t0 and plan.t[-1] == pytest.approx(req.t0 + req.horizon)


def test_warm_replan_uses_sqp_and_continues_the_plan(planner):
    cfg = planner.cfg
    req = PlanRequest(start=[-2.0, 0.0, 5.0, 0.0], end=[0.0, 0.0, 0.0, 0.0], horizon=5.0, v_platform=5.0)
    first = planner.plan(req)
    assert_feasible(first, req, cfg)
    # 0.5 s later, slightly off the plan (a disturbance of 5 cm and 5 cm/s)
    s = plan_sample(first, 0.5)
    req2 = PlanRequest(start=[s.x + 0.05, s.xdot, s.z - 0.05, s.zdot + 0.05], end=req.end, horizon=4.5,
                       v_platform=5.0, t0=0.5)
    again = planner.replan(req2, first)
    assert again.solver == "sqpmethod" and again.reason == ""
    assert_feasible(again, req2, cfg)
    cold = planner.plan(req2)
    assert again.cost == pytest.approx(cold.cost, rel=1e-6)
    assert np.abs(again.z - cold.z).max() < 1e-5


def test_replan_falls_back_to_ipopt_when_sqp_does_not_converge():
    cfg = PlannerConfig(sqp_max_iter=1)            # one SQP iteration cannot absorb a 0.3 m jump
    p = Planner(cfg)
    req = PlanRequest(start=[-2.0, 0.0, 5.0, 0.0], end=[0.0, 0.0, 0.0, 0.0], horizon=5.0, v_platform=5.0)
    first = p.plan(req)
    req2 = PlanRequest(start=[-1.5, 0.5, 4.6, -0.5], end=req.end, horizon=4.5, v_platform=5.0, t0=0.5)
    again = p.replan(req2, first)
    assert again.success and again.solver == "ipopt"
    assert again.reason.startswith("fallback after sqp")
    assert_feasible(again, req2, cfg)


def test_infeasible_request_fails_cleanly(planner):
    # 20 m down in 3 s with zdot >= -2 m/s cannot be done
    req = PlanRequest(start=[0.0, 0.0, 20.0, 0.0], end=[0.0, 0.0, 0.0, 0.0], horizon=3.0)
    plan = planner.plan(req)
    assert not plan.success and plan.reason.startswith("no feasible plan")
    assert plan.warm is None
    again = planner.replan(req, plan)                     # a failed previous plan: cold solve
    assert not again.success


def test_slsqp_agrees_where_it_converges(planner_small):
    cfg = SMALL
    req = PlanRequest(start=[-1.0, 0.0, 3.0, 0.0], end=[0.0, 0.0, 0.0, 0.0], horizon=3.0, v_platform=2.0)
    ours = planner_small.plan(req)
    base = solve_slsqp(req, cfg, jac="analytic")
    assert base.success, base.reason
    assert_feasible(ours, req, cfg)
    assert_feasible(base, req, cfg, tol=1e-6)
    assert ours.cost == pytest.approx(base.cost, rel=1e-5)
    np.testing.assert_allclose(ours.z, base.z, atol=1e-3)
    np.testing.assert_allclose(ours.theta, base.theta, atol=1e-3)
    fd = solve_slsqp(req, cfg, jac="2-point")             # the authors' finite differences
    assert fd.success and fd.cost == pytest.approx(base.cost, rel=1e-4)


def test_casadi_is_no_worse_than_slsqp_on_random_cases(planner_small, rng):
    for _ in range(3):
        req = random_request(rng, SMALL)
        ours = planner_small.plan(req)
        base = solve_slsqp(req, SMALL, jac="analytic")
        assert ours.success, ours.reason
        if base.success:
            assert ours.cost <= base.cost * (1 + 1e-6) + 1e-9


def test_plan_sample_is_the_continuous_trajectory(planner):
    req = PlanRequest(start=[-2.0, 0.5, 4.0, 0.0], end=[0.0, 0.0, 0.0, 0.0], horizon=4.0, v_platform=3.0, t0=10.0)
    plan = planner.plan(req)
    for k in (0, 7, 25, 49):
        s = plan_sample(plan, plan.t[k])
        np.testing.assert_allclose([s.x, s.xdot, s.z, s.zdot], plan.states[k], atol=1e-12)
        assert (s.a_z, s.theta) == (plan.a_z[k], plan.theta[k])
    # mid-interval: continuous with the next node under the held input
    k = 12
    before = plan_sample(plan, plan.t[k + 1] - 1e-9)
    np.testing.assert_allclose([before.x, before.z], [plan.x[k + 1], plan.z[k + 1]], atol=1e-7)
    end = plan_sample(plan, plan.t[-1] + 1.0)
    assert (end.xddot, end.zddot, end.xdot, end.zdot) == pytest.approx((0.0, 0.0, 0.0, 0.0), abs=1e-9)


def test_landing_frame_round_trip():
    fr = LandingFrame(t0=2.0, p_W0=(10.0, 5.0, 0.5), heading=math.radians(30.0), v_platform=4.0)
    p = fr.p_W(3.0, -1.5, 2.0)
    v = fr.v_W(0.5, -1.0)
    np.testing.assert_allclose(fr.state_from_W(3.0, p, v), [-1.5, 0.5, 2.0, -1.0], atol=1e-12)
    np.testing.assert_allclose(fr.origin_W(3.0), [10.0 + 4 * math.cos(math.radians(30)),
                                                  5.0 + 4 * math.sin(math.radians(30)), 0.5], atol=1e-12)


def test_config_and_request_validation():
    assert from_dict(PlannerConfig, {"n_steps": 20}).n_steps == 20
    with pytest.raises(ConfigError, match="theta_max_deg"):
        from_dict(PlannerConfig, {"theta_max_deg": 95.0})
    with pytest.raises(ConfigError):
        from_dict(PlannerConfig, {"a_z_min": 30.0})
    with pytest.raises(ValueError, match="horizon"):
        PlanRequest(start=[0, 0, 1, 0], end=[0, 0, 0, 0], horizon=0.0)
    with pytest.raises(ValueError, match="start"):
        PlanRequest(start=[0, 0, 1], end=[0, 0, 0, 0], horizon=1.0)


def test_the_thrust_input_cost_is_the_thrust_vectors_distance_from_the_trim():
    # input_cost "thrust" (the default): w_input dt sum |a_z [sin th, cos th] - [d0, g]|^2,
    # d0 the drag at the air speed (the planner's linearised model at xdot = 0).
    cfg = PlannerConfig()
    assert cfg.input_cost == "thrust"
    rng = np.random.default_rng(3)
    N, T, vp = cfg.n_steps, 3.0, 12.0
    req = PlanRequest(start=[-1.0, 0.2, 3.0, -0.5], end=[0.0, 0.0, 0.1, 0.0], horizon=T, v_platform=vp)
    U = np.column_stack([rng.uniform(7.0, 13.0, N), rng.uniform(-0.3, 0.6, N)])
    X = rollout(req.start, U, T / N, vp, cfg)
    d0 = (cfg.drag_x + cfg.drag_x_quad * vp) * vp
    f = U[:, :1] * np.column_stack([np.sin(U[:, 1]), np.cos(U[:, 1])]) - [d0, cfg.g + cfg.drag_down_x4 * vp ** 4]
    assert cost_terms(X, U, req, cfg)["input"] == pytest.approx(cfg.w_input * T / N * float(np.sum(f * f)), rel=1e-12)
    hover = PlannerConfig(input_cost="hover")   # |[a_z - g, theta]|^2, the default before
    g = U - [cfg.g, 0.0]
    assert cost_terms(X, U, req, hover)["input"] == pytest.approx(cfg.w_input * T / N * float(np.sum(g * g)),
                                                                  rel=1e-12)


def test_a_descent_on_a_fast_platform_neither_tilts_to_descend_nor_surges_and_reverses():
    # A landing plan recorded in the loop (10 m/s platform, still air: 0.34 m to gain along
    # the track while descending 2.85 m in 2.85 s). With the hover input cost (the default
    # before 2026-12-24) a lower thrust costs but a tilt does not, so the plan descended by
    # tilting 35 deg on its first step, made 83 % of its along-track way in the first second
    # and then went back 3 cm (each re-plan in the loop reversed the last). The thrust-vector
    # cost plans a steady approach from behind: once its start's backward drift is taken
    # out, x rises monotonically to the end, the tilt within 12 deg of the trim's.
    start = [-0.44347728, -0.17726648, 2.95090745, 0.18717977]
    end = [-0.10664413, 0.0, 0.1, 0.0]
    req = PlanRequest(start=start, end=end, horizon=2.8509074534570464, v_platform=10.337792216183024)
    thrust = Planner(PlannerConfig()).plan(req)
    hover = Planner(PlannerConfig(input_cost="hover")).plan(req)
    assert thrust.success and hover.success
    cfg = PlannerConfig()
    trim = math.atan2((cfg.drag_x + cfg.drag_x_quad * req.v_platform) * req.v_platform,
                      cfg.g + cfg.drag_down_x4 * req.v_platform ** 4)
    # the start drifts back at 0.18 m/s: the first 6 nodes (0.34 s) take it out
    assert np.all(np.diff(thrust.x[:5]) < 0.0) and np.all(np.diff(thrust.x[6:]) > 0.0), thrust.x
    assert np.max(np.abs(thrust.theta - trim)) < math.radians(12.0), np.degrees(thrust.theta)
    assert math.degrees(hover.theta[0]) > 34.0, np.degrees(hover.theta[:3])
    went_back = float(np.max(np.maximum.accumulate(hover.x) - hover.x))   # the largest step back along x
    assert went_back > 0.02, hover.x


def test_the_planner_and_the_controllers_share_one_identified_drag():
    # the planner's model and the position controller's compensation are the same fit of the
    # plant's steady thrust vector (control.pid.PositionControllerConfig.drag_xy's doc): a
    # refit of one without the other plans a lean the controller does not fly
    from alight.control.pid import PositionControllerConfig
    pc, cfg = PositionControllerConfig(), PlannerConfig()
    assert (cfg.drag_x, cfg.drag_x_quad, cfg.drag_down_x4) == (pc.drag_xy, pc.drag_quad_xy, pc.drag_down_xy4)
    assert planner_mod.g_model(cfg, 20.0) == pytest.approx(cfg.g + pc.drag_down(20.0, 0.0), rel=1e-12)
