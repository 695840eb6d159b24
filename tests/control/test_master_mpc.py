"""Master MPC (eq. 4.48-4.59): model, prediction, DARE, QP, outer loop, fallback, closed loop."""

import dataclasses
import math

import numpy as np
import pandas as pd
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.linalg import solve_discrete_are

from nrmm.control.forecast.base import KnownCycleForecaster, PersistenceForecaster
from nrmm.control.mpc.master import (
    MasterContext,
    MasterMeasurement,
    MasterMpc,
    MasterMpcParameters,
    build_master_qp,
    master_step,
    solve_master_qp,
)
from nrmm.control.mpc.master_model import (
    MasterLinearization,
    battery_table,
    free_response,
    linearize,
    master_prediction_matrices,
    master_terminal_weight,
    prediction_steps,
)
from nrmm.control.mpc.qp import QpSolver, make_qp_solver
from nrmm.control.strategies.cascaded_mpc import HybridMpcStrategy, split_demands
from nrmm.powertrain import ParallelHybridPlant, PowertrainConfig
from nrmm.powertrain.pack import PackState
from nrmm.simulation import Strategy, simulate
from tests.conftest import ecm_plant

from .timing_checks import assert_master_times_consistent


@pytest.fixture(scope="module")
def plant():
    return ecm_plant()  # controller algebra against the closed-form pack


@pytest.fixture(scope="module")
def ctx(plant):
    return MasterContext.build(MasterMpcParameters(cost="tracking"), plant)  # eq. 4.50


def _meas(soc=0.45, load_W=80e3, torque_ice=400.0, speed=140.0):
    return MasterMeasurement(
        soc, 630.0, 25.0, speed, torque_ice, load_W, 104.7, speed, 0.0, 630.0, 0.0
    )


def test_prediction_steps_cover_the_horizon():
    t = prediction_steps(0.25, 100, 250.0)
    assert t.shape == (100,)
    assert t.sum() == pytest.approx(250.0)
    assert t[0] == pytest.approx(0.25, rel=1e-6)
    assert np.all(np.diff(t) > 0)
    np.testing.assert_allclose(prediction_steps(0.25, 10, 2.0), 0.25)


def _random_lin(rng, n):
    return MasterLinearization(
        speed_rad_s=rng.uniform(110, 200, n),
        torque_isg_Nm=rng.uniform(-300, 300, n),
        current_A=rng.uniform(-100, 100, n),
        voltage_V=rng.uniform(600, 660, n),
        soc=np.zeros(n),
        k_I=rng.uniform(-0.35, -0.15, n),
        k_batt=rng.uniform(5e-6, 3e-5, n),
        iterations=1,
        converged=True,
        max_delta_V=0.0,
    )


@pytest.mark.parametrize("n_p,n_c", [(12, 12), (30, 7)])
def test_prediction_matrices_equal_direct_time_varying_simulation(n_p, n_c):
    rng = np.random.default_rng(n_p)
    lin = _random_lin(rng, n_p)
    soc0, u_prev, z_prev = 0.5, 350.0, 500.0
    du = np.concatenate([rng.normal(0, 40, n_c), np.zeros(n_p - n_c)])
    z = z_prev + np.cumsum(rng.normal(0, 30, n_p))
    u = u_prev + np.cumsum(du)
    # direct recursion of eq. 4.21 with the affine linearised current
    soc, expected = soc0, []
    for t in range(n_p):
        current = lin.current_A[t] + lin.k_I[t] * ((z[t] - u[t]) - lin.torque_isg_Nm[t])
        soc = soc + lin.k_batt[t] * current
        expected.append(soc)
    Phi_u, Phi_z = master_prediction_matrices(lin.k_I * lin.k_batt, n_c)
    dz = np.diff(z, prepend=z_prev)
    got = free_response(soc0, lin, z_prev, u_prev) + Phi_u @ du[:n_c] + Phi_z @ dz
    np.testing.assert_allclose(got, expected, rtol=0, atol=1e-12)


def test_inner_loop_reaches_the_pack_fixed_point(plant, ctx):
    table = battery_table(plant.pack, 25.0)
    n = 40
    w = np.full(n, 150.0)
    t_isg = np.linspace(-600.0, 600.0, n)
    steps = prediction_steps(0.25, n, 60.0)
    lin = linearize(ctx.fit, table, 8.8, (0.99, 1.0), 0.5, 600.0, w, t_isg, steps)
    assert lin.converged and lin.max_delta_V < 0.1
    soc_start = np.concatenate([[0.5], lin.soc[:-1]])
    for i in range(n):  # V = V_0 + R I of the real pack at the predicted SoC (eq. 4.17)
        v_pack = plant.pack.voltage_V(PackState(soc_start[i], 25.0), lin.current_A[i])
        assert lin.voltage_V[i] == pytest.approx(v_pack, abs=0.5)
    i_isg = plant.isg.battery_current_A(w, t_isg, lin.voltage_V)  # the ISG model itself
    assert np.max(np.abs(lin.current_A - i_isg)) < 5.0  # fit error of eq. 4.14


@pytest.mark.slow
def test_dare_terminal_weight_solves_eq_4_51_and_matches_value_iteration():
    b, q, r = -2.0e-6 * 100.0, 10.0, 0.01
    P, K, A, B = master_terminal_weight(b / 100.0, q, r)
    C = np.array([[0.0, 1.0]])
    Q = q * C.T @ C
    P_vi = Q.copy()
    for _ in range(4000):  # value iteration of eq. 4.51
        K_vi = np.linalg.solve(r + B.T @ P_vi @ B, B.T @ P_vi @ A)
        P_vi = A.T @ P_vi @ A - K_vi.T @ (r + B.T @ P_vi @ B) @ K_vi + Q
    np.testing.assert_allclose(P, P_vi, rtol=1e-6)
    np.testing.assert_allclose(P, solve_discrete_are(A, B, Q, np.array([[r]])), rtol=1e-8)
    assert np.all(np.abs(np.linalg.eigvals(A - B @ K)) < 1.0)


def _problem(ctx, plant, soc=0.45, load_W=80e3):
    p = ctx.params
    table = battery_table(plant.pack, 25.0)
    load = np.full(p.n_p, load_W)
    w = np.interp(load, ctx.line.power_W, ctx.line.speed_rad_s)
    z = load / w
    lin = linearize(ctx.fit, table, 8.8, (0.99, 1.0), soc, 630.0, w, z - load / w, ctx.steps_s)
    qp = build_master_qp(ctx, lin, table, soc, z, load_W / 140.0, 400.0)
    return p, lin, table, z, qp


def test_unconstrained_optimum_equals_least_squares_of_eq_4_50(ctx, plant):
    p, lin, _table, z, qp = _problem(ctx, plant)
    n = p.n_c
    x = np.linalg.solve(qp.H[:n, :n], -qp.q[:n])
    # independent: residuals of eq. 4.50 from a direct simulation, Jacobian by unit moves
    P_m = solve_discrete_are(
        np.array([[1.0, 0.0], [1.0, 1.0]]),
        -100.0 * lin.k_I[-1] * lin.k_batt[-1] * p.dt_s / ctx.steps_s[-1] * np.ones((2, 1)),
        np.diag([0.0, p.q_m]),
        np.array([[p.r_m]]),
    )
    L = np.linalg.cholesky(P_m)

    def residual(du):
        u = 400.0 + np.cumsum(du)
        soc, s = 0.45, []
        for t in range(p.n_p):
            i = lin.current_A[t] + lin.k_I[t] * ((z[t] - u[t]) - lin.torque_isg_Nm[t])
            soc += lin.k_batt[t] * i
            s.append(soc)
        s = np.asarray(s)
        w = ctx.steps_s[:-1] / p.dt_s
        stage = 100.0 * np.sqrt(p.q_m * w) * (s[:-1] - p.soc_target)
        x_n = 100.0 * np.array([(s[-1] - s[-2]) * p.dt_s / ctx.steps_s[-1], s[-1] - 0.5])
        return np.concatenate([stage, L.T @ x_n, math.sqrt(p.r_m) * du])

    r0 = residual(np.zeros(n))
    J = np.column_stack([residual(np.eye(n)[j]) - r0 for j in range(n)])
    expected, *_ = np.linalg.lstsq(J, -r0, rcond=None)
    np.testing.assert_allclose(x, expected, rtol=1e-5, atol=1e-5 * np.abs(expected).max())


def test_qp_solution_respects_every_constraint(ctx, plant):
    p, lin, _table, z, qp = _problem(ctx, plant, soc=0.25, load_W=150e3)
    solver = make_qp_solver("daqp")
    solver.setup(qp.H, qp.q, qp.lb, qp.ub, qp.A, qp.l, qp.u)
    res = solver.solve()
    assert res.ok
    du = res.x[: p.n_c]
    assert np.all(du <= p.ice_rate_max_Nm_s * ctx.steps_s + 1e-6)  # eq. 4.34 rate
    assert np.all(du >= p.ice_rate_min_Nm_s * ctx.steps_s - 1e-6)
    u = 400.0 + np.cumsum(du)
    t_max = plant.engine.max_torque_Nm(lin.speed_rad_s)
    reach = 400.0 + np.cumsum(p.ice_rate_max_Nm_s * ctx.steps_s)
    assert np.all(u <= np.maximum(t_max, 400.0) + 1e-6)
    assert np.all(u >= np.minimum(0.0, reach) - 1e-6)  # P_ice,min = 0 (eq. 4.59)
    soc = qp.f + qp.Phi_u @ du
    slack = res.x[-1] / 100.0
    assert np.all(soc >= plant.config.battery.soc_min - slack - 1e-9)
    # the linearised current stays inside ±200 A (eq. 4.29)
    current = lin.current_A + lin.k_I * ((z - u) - lin.torque_isg_Nm)
    assert np.all(np.abs(current) <= 200.0 + 1.0)


@pytest.mark.parametrize(
    ("soc", "load_W", "stage"),
    [
        (0.45, 80e3, "bounds"),  # nothing but the rate bounds binds
        (0.6, 80e3, "windows"),  # the ICE windows bind, the SoC limits do not
        (0.21, 260e3, "all"),  # near SoC_min with more load than the engine has
        (0.79, -60e3, "all"),  # near SoC_max with a load that drives the shaft
    ],
)
def test_staged_solve_equals_the_full_qp(ctx, plant, soc, load_W, stage):
    """Solving first with fewer rows changes nothing: the same optimum, whichever stage
    decides (the rows of the last set-up tell)."""
    p, _lin, _table, _z, qp = _problem(ctx, plant, soc=soc, load_W=load_W)
    full = make_qp_solver("daqp")
    full.setup(qp.H, qp.q, qp.lb, qp.ub, qp.A, qp.l, qp.u)
    expected = full.solve()
    solver = make_qp_solver("daqp")
    got = solve_master_qp(solver, qp, p.n_c)
    assert expected.ok and got.ok
    assert solver.m_ == {"bounds": 0, "windows": p.n_c, "all": qp.A.shape[0]}[stage]
    assert (expected.x[-1] > 1.0) == (stage == "all")  # the slack of the soft SoC limits
    np.testing.assert_allclose(got.x, expected.x, rtol=1e-7, atol=1e-7 * np.abs(expected.x).max())


def test_warm_started_terminal_weight_equals_the_general_dare():
    q, r = 10.0, 0.01
    _, K, _, _ = master_terminal_weight(-3.0e-7, q, r)
    for b in (-3.1e-7, -6.0e-7, -1.0e-7):  # the next master steps' b, near and far
        P, K_b, A, B = master_terminal_weight(b, q, r, start_gain=K)
        Q = q * np.array([[0.0, 0.0], [0.0, 1.0]])
        np.testing.assert_allclose(P, solve_discrete_are(A, B, Q, np.array([[r]])), rtol=1e-10)
        _, K_ref, _, _ = master_terminal_weight(b, q, r)
        np.testing.assert_allclose(K_b, K_ref, rtol=1e-10)
    # a start gain that does not stabilise (b of the other sign): the general solver answers
    P, _, A, B = master_terminal_weight(2.0e-7, q, r, start_gain=K)
    np.testing.assert_allclose(P, solve_discrete_are(A, B, Q, np.array([[r]])), rtol=1e-10)


def test_outer_loop_converges_and_reports(ctx):
    solver = make_qp_solver("daqp")
    load = np.full(ctx.params.n_p, 80e3)
    plan, status = master_step(ctx, solver, None, _meas(), load, 0.0)
    assert status.status == "solved" and not status.fallback
    assert 1 <= status.outer_iterations <= ctx.params.outer_iterations
    assert status.inner_converged and status.inner_iterations >= status.outer_iterations
    after = _meas(  # the plant did what the plan said for one master step
        soc=float(plan.soc[0]),
        torque_ice=float(plan.torque_ice_Nm[0]),
        speed=float(plan.speed_rad_s[0]),
    )
    _plan2, status2 = master_step(ctx, solver, plan, after, load, 0.0)
    assert status2.outer_converged  # warm-started from the shifted plan
    # SoC below SoC_dmd: the engine charges, first move at the phlegmatisation rate
    u_prev = 400.0 * 140.0 / plan.speed_rad_s[0]  # T_ice(k) at the demanded speed
    assert plan.torque_ice_Nm[0] == pytest.approx(u_prev + 500.0 * 0.25)
    assert plan.power_ice_W[5] > 80e3
    assert np.all(plan.power_ice_W <= plant_max_power() + 1e-6)


def plant_max_power():
    return PowertrainConfig().engine.max_power_W


class _InfeasibleSolver(QpSolver):
    """DAQP with a contradicting first-move row: a genuinely infeasible QP."""

    def setup(self, H, q, lb, ub, A, l, u):  # noqa: E741
        row = np.zeros((1, A.shape[1]))
        row[0, 0] = 1.0  # Δu(k) >= 1e6 N·m, while the rate bound says <= 125 N·m
        super().setup(H, q, lb, ub, np.vstack([A, row]), np.append(l, 1e6), np.append(u, 2e6))


def test_infeasible_problem_gives_fallback_and_status(ctx):
    solver = _InfeasibleSolver("daqp")
    load = np.full(ctx.params.n_p, 80e3)
    plan, status = master_step(ctx, solver, None, _meas(), load, 0.0)
    assert status.fallback and "infeasible" in status.status
    np.testing.assert_allclose(plan.power_ice_W, 80e3)  # forecast on the operating line
    good, _ = master_step(ctx, make_qp_solver("daqp"), None, _meas(), load, 0.0)
    shifted, status = master_step(ctx, solver, good, _meas(), load, 0.0)
    assert status.fallback
    expected = np.interp(ctx.offsets_s + 0.25, good.offsets_s, good.power_ice_W)
    np.testing.assert_allclose(shifted.power_ice_W, expected)


def test_nan_measurement_gives_fallback_not_exception(ctx):
    m = _meas()._replace(soc=math.nan)
    plan, status = master_step(
        ctx, make_qp_solver("daqp"), None, m, np.full(ctx.params.n_p, 5e4), 0.0
    )
    assert status.fallback and np.all(np.isfinite(plan.speed_rad_s))


def test_split_demands_eq_4_13():
    from nrmm.control.mpc.constraints import SlaveLimits

    lim = SlaveLimits(104.7, 209.4, 0.0, 1500.0, -300.0, 300.0, "map")
    w, t_ice, t_isg = split_demands(150.0, 400.0, 90e3, lim)
    assert (w, t_ice + t_isg) == (150.0, pytest.approx(600.0))
    w, t_ice, t_isg = split_demands(150.0, 100.0, 90e3, lim)  # ISG saturates, engine takes rest
    assert t_isg == 300.0 and t_ice == pytest.approx(300.0)


def _constant_cycle(seconds, load_W):
    t = np.arange(0.0, seconds, 0.01)
    return pd.DataFrame({"time_s": t, "load_power_W": np.full(t.size, load_W)})


@pytest.mark.slow
def test_closed_loop_regulates_soc_to_demand_on_constant_load():
    cfg = PowertrainConfig()
    cfg = dataclasses.replace(cfg, battery=dataclasses.replace(cfg.battery, initial_soc=0.45))
    plant = ParallelHybridPlant(cfg)
    strategy = HybridMpcStrategy(master=MasterMpcParameters(cost="tracking"))  # eq. 4.50
    assert isinstance(strategy, Strategy)
    result = simulate(_constant_cycle(30.0, 80e3), strategy, plant)
    soc = result.table["soc"].to_numpy()
    assert abs(soc[-1] - 0.5) < 0.003 and abs(soc[0] - 0.45) < 1e-9
    assert soc.max() < 0.51  # a small overshoot, then settled
    assert np.all(np.abs(result.table["current_A"]) <= 200.0 + 1e-6)
    s = result.summary
    assert not s["stalled"] and s["master_fallback_count"] == 0 and s["fallback_count"] == 0
    assert s["master_steps"] == 120
    assert_master_times_consistent(s)


def test_known_cycle_forecast_prepares_for_a_coming_load_step(plant):
    t = np.arange(0.0, 60.0, 0.01)
    load = np.where(t < 30.0, 30e3, 170e3)
    cycle = pd.DataFrame({"time_s": t, "load_power_W": load})
    m_known = MasterMpc(MasterMpcParameters(q_m=0.1, cost="tracking"), plant)
    m_pers = MasterMpc(MasterMpcParameters(q_m=0.1, cost="tracking"), plant)
    known, pers = KnownCycleForecaster(cycle), PersistenceForecaster()
    for f in (known, pers):
        f.update(10.0, 30e3)
    meas = _meas(soc=0.5, load_W=30e3, torque_ice=200.0, speed=150.0)
    p_known = m_known.step(meas, known)
    p_pers = m_pers.step(meas, pers)
    # a coming 170 kW phase: the known-cycle master plans more ICE power before it (charges)
    early = p_known.offsets_s < 20.0
    assert np.mean(p_known.power_ice_W[early]) > np.mean(p_pers.power_ice_W[early]) + 5e3
    assert m_known.statuses_[-1].status == "solved"


@pytest.mark.slow
def test_closed_loop_on_a_reference_cycle_keeps_battery_limits():
    from nrmm.cycles import reference_cycle

    cycle = reference_cycle(1).iloc[:2000].reset_index(drop=True)  # the first 20 s
    strategy = HybridMpcStrategy(forecaster=KnownCycleForecaster(cycle, periodic=True))
    result = simulate(cycle, strategy, ParallelHybridPlant())
    t, b = result.table, PowertrainConfig().battery
    assert np.all(np.abs(t["current_A"]) <= 200.0 + 1e-6)  # eq. 4.29
    assert t["voltage_V"].between(b.voltage_min_V, b.voltage_max_V).all()  # eq. 4.30
    assert t["soc"].between(b.soc_min, b.soc_max).all()
    assert not result.summary["stalled"] and result.summary["master_fallback_count"] == 0


@pytest.mark.slow
def test_master_failures_in_closed_loop_are_counted_not_raised():
    strategy = HybridMpcStrategy(master_solver=_InfeasibleSolver("daqp"))
    result = simulate(_constant_cycle(5.0, 60e3), strategy, ParallelHybridPlant())
    s = result.summary
    assert s["master_fallback_count"] == s["master_steps"] == 20
    assert not s["stalled"]
    assert all("infeasible" in st.status for st in strategy.master_.statuses_)


class _BrokenForecaster(PersistenceForecaster):
    def forecast(self, offsets_s):
        raise ValueError("no forecast")


def test_broken_forecaster_gives_fallback(plant):
    master = MasterMpc(MasterMpcParameters(), plant)
    plan = master.step(_meas(), _BrokenForecaster())
    assert master.statuses_[-1].fallback and master.fallback_count_ == 1
    assert np.all(np.isfinite(plan.speed_rad_s)) and np.all(np.isfinite(plan.torque_ice_Nm))


@settings(max_examples=12, deadline=None)
@given(
    soc=st.floats(0.21, 0.79),
    load_kW=st.floats(0.0, 210.0),
    swing_kW=st.floats(0.0, 80.0),
    torque_ice=st.floats(0.0, 1400.0),
    speed=st.floats(105.0, 205.0),
)
@pytest.mark.slow
def test_master_plan_respects_constraints_for_random_states(
    ctx, soc, load_kW, swing_kW, torque_ice, speed
):
    p = ctx.params
    load = np.clip(1e3 * (load_kW + swing_kW * np.sin(ctx.offsets_s / 5.0)), 0.0, None)
    meas = _meas(soc=soc, load_W=1e3 * load_kW, torque_ice=torque_ice, speed=speed)
    plan, status = master_step(ctx, make_qp_solver("daqp"), None, meas, load, 0.0)
    assert not status.fallback, status.status  # the reachable windows keep the QP feasible
    p_max = PowertrainConfig().engine.max_power_W
    assert np.all((plan.power_ice_W >= -1e-6) & (plan.power_ice_W <= p_max + 1e-6))  # eq. 4.59
    s = PowertrainConfig().shaft
    assert np.all(plan.speed_rad_s >= s.speed_min_rad_s - 1e-9)
    assert np.all(plan.speed_rad_s <= s.speed_max_rad_s + 1e-9)
    # the first ICE move from the measured power stays within the phlegmatisation rate
    u_prev = torque_ice * speed / plan.speed_rad_s[0]
    step_lo = p.ice_rate_min_Nm_s * p.dt_s - 1e-6
    step_hi = p.ice_rate_max_Nm_s * p.dt_s + 1e-6
    first = plan.torque_ice_Nm[0] - u_prev
    assert step_lo <= first <= step_hi or plan.power_ice_W[0] in (0.0, p_max)
