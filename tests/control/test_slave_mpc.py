"""Slave MPC: LQR equivalence, phlegmatisation in the loop, constraints, fallback, convergence."""

import dataclasses

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from nrmm.control import MasterMpcParameters, SlaveMpcParameters
from nrmm.control.mpc.constraints import (
    LimitComponents,
    LimitMeasurement,
    SlaveConstraintParameters,
    SlaveLimits,
    structured_limits,
)
from nrmm.control.mpc.qp import QpResult, make_qp_solver
from nrmm.control.mpc.slave import SlaveMpc
from nrmm.powertrain import ParallelHybridPlant, PowertrainConfig

WIDE = SlaveLimits(0.0, 1e6, -1e7, 1e7, -1e7, 1e7, "map")
FREE_RATES = SlaveConstraintParameters(
    ice_rate_max_Nm_s=1e9, ice_rate_relaxed_Nm_s=1e9, ice_rate_min_Nm_s=-1e9, isg_rate_max_Nm_s=1e9
)


def _dare_by_iteration(A, B, Q, R, n=50000):
    P = Q.copy()
    for _ in range(n):
        K = np.linalg.solve(R + B.T @ P @ B, B.T @ P @ A)
        P_next = A.T @ P @ A - A.T @ P @ B @ K + Q
        if np.max(np.abs(P_next - P)) < 1e-11 * max(1.0, np.max(np.abs(P))):
            return P_next
        P = P_next
    raise AssertionError("value iteration did not converge")


@pytest.mark.parametrize(("horizon", "divisor"), [(25, 1.0), (60, 1.0), (25, 30.0)])
def test_unconstrained_first_move_equals_lqr_move(horizon, divisor):
    params = SlaveMpcParameters(
        n_p=horizon, n_c=horizon, r_tilde_s=(0.0, 0.0), constraints=FREE_RATES,
        move_weight_divisor=divisor,
    )  # fmt: skip
    mpc = SlaveMpc(params)
    m = mpc.problem.model
    R = np.diag(params.r_s) / divisor
    P = _dare_by_iteration(m.A_s, m.B_s, m.C_s.T @ (params.q_s * m.C_s), R)  # independent
    K = np.linalg.solve(R + m.B_s.T @ P @ m.B_s, m.B_s.T @ P @ m.A_s)
    rng = np.random.default_rng(7)
    for _ in range(5):
        x_prev = np.array([130.0, 400.0, -50.0])
        x = x_prev + rng.normal(0, [0.5, 20.0, 20.0])
        w_dmd = 130.0 + rng.normal(0, 5.0)
        mpc.reset(x_prev, 300.0)
        mpc.state_ = mpc.state_._replace(u_prev=np.array([420.0, -30.0]))
        u_prev = mpc.state_.u_prev.copy()
        u = mpc.step(x, 300.0, None, (w_dmd, 0.0, 0.0), WIDE)  # Δz = 0
        x_tilde = np.concatenate([x - x_prev, [x[0] - w_dmd]])
        np.testing.assert_allclose(u - u_prev, -K @ x_tilde, rtol=1e-6, atol=1e-6)
        assert mpc.last_status_.status == "solved"


def _model_plant(mpc, x, u):
    m = mpc.problem.model
    return m.A @ x + m.B @ u


def test_phlegmatisation_switches_after_exactly_15_active_samples_in_the_loop():
    mpc = SlaveMpc()
    x = np.array([120.0, 200.0, 0.0])
    mpc.reset(x, 200.0)
    mpc.state_ = mpc.state_._replace(u_prev=np.array([200.0, 0.0]))
    limits = SlaveLimits(104.7, 209.4, -300.0, 1500.0, -1000.0, 1000.0, "map")
    increments, rates = [], []
    for _ in range(25):
        u_prev = mpc.state_.u_prev.copy()
        u = mpc.step(x, 200.0, None, (120.0, 800.0, -600.0), limits)
        increments.append(u[0] - u_prev[0])
        rates.append(mpc.last_status_.rate_max_Nm_s)
        x = _model_plant(mpc, x, u) + np.array([-0.001 * 200.0, 0, 0])
    np.testing.assert_allclose(increments[:15], 5.0, atol=1e-6)  # 500 N·m/s x 10 ms
    assert rates[:15] == [500.0] * 15 and rates[15] == 1500.0
    assert increments[15] > 5.0 + 1e-3
    assert max(increments) <= 15.0 + 1e-6


class FailingSolver:
    """A real solver that reports a failure on the given calls (fault injection)."""

    def __init__(self, fail_on):
        self.inner = make_qp_solver("daqp")
        self.fail_on = set(fail_on)
        self.calls = 0
        self.backend = "daqp+faults"

    def setup(self, *args):
        self.inner.setup(*args)

    def update(self, **kw):
        self.inner.update(**kw)

    def solve(self):
        self.calls += 1
        if self.calls in self.fail_on:
            return QpResult(np.full(self.inner.n_, np.nan), "failed (injected)")
        return self.inner.solve()


def _ice_ramp(mpc, n=40):
    """ICE increments and rate limits of ``n`` samples asking for far more engine torque."""
    x = np.array([120.0, 200.0, 0.0])
    mpc.reset(x, 200.0)
    mpc.state_ = mpc.state_._replace(u_prev=np.array([200.0, 0.0]))
    limits = SlaveLimits(104.7, 209.4, -300.0, 1500.0, -1000.0, 1000.0, "map")
    increments, rates = [], []
    for _ in range(n):
        u_prev = mpc.state_.u_prev.copy()
        u = mpc.step(x, 200.0, None, (120.0, 1400.0, -1000.0), limits)
        increments.append(u[0] - u_prev[0])
        rates.append(mpc.last_status_.rate_max_Nm_s)
        x = _model_plant(mpc, x, u) + np.array([-0.001 * 200.0, 0, 0])
    return np.array(increments), rates


def test_machine_file_constant_gradient_makes_the_rate_limit_constant():
    """``phlegmatisation = "constant"``: section 5.2.2's 1000 N·m/s at every sample, never
    relaxed, where the testbed's rule (the default) relaxes 500 to 1500 N·m/s."""
    base = PowertrainConfig()
    constant = dataclasses.replace(
        base, controller=dataclasses.replace(base.controller, phlegmatisation="constant")
    )
    gradient = constant.controller.torque_gradient_max_Nm_s
    assert gradient == 1000.0
    increments, rates = _ice_ramp(SlaveMpc(config=constant))
    assert rates == [gradient] * len(rates)
    np.testing.assert_allclose(increments[:30], gradient * 0.01, atol=1e-6)  # held at the limit
    increments, rates = _ice_ramp(SlaveMpc(config=base))
    assert rates[:15] == [500.0] * 15 and set(rates[15:25]) == {1500.0}
    assert max(increments) > gradient * 0.01
    # the master plans with the same rate
    assert MasterMpcParameters.from_config(constant).ice_rate_max_Nm_s == gradient
    assert MasterMpcParameters.from_config(base).ice_rate_max_Nm_s == 500.0


def test_injected_solver_failures_use_the_shifted_plan_and_are_counted():
    solver = FailingSolver(fail_on={5, 6, 7, 30})
    mpc = SlaveMpc(solver=solver)
    x = np.array([120.0, 300.0, 0.0])
    mpc.reset(x, 300.0)
    limits = SlaveLimits(104.7, 209.4, -300.0, 1500.0, -1000.0, 1000.0, "map")
    plans, statuses = [], []
    for _ in range(40):
        prev_plan, u_prev = mpc.state_.plan.copy(), mpc.state_.u_prev.copy()
        u = mpc.step(x, 300.0 + 5.0 * len(statuses), None, (125.0, 400.0, 0.0), limits)
        statuses.append(mpc.last_status_)
        plans.append((prev_plan, u_prev, u))
        x = _model_plant(mpc, x, u) + np.array([-0.001 * 300.0, 0, 0])
    assert mpc.fallback_count_ == 4
    assert [s.fallback for s in statuses].count(True) == 4
    assert statuses[4].status == "fallback: failed (injected)"
    prev_plan, u_prev, u = plans[4]
    np.testing.assert_allclose(u - u_prev, np.clip(prev_plan[2:4], [-50.0, -200.0], [5.0, 200.0]))
    assert statuses[-1].status == "solved"


def test_bad_measurement_falls_back_instead_of_raising():
    mpc = SlaveMpc()
    x = np.array([120.0, 300.0, 0.0])
    mpc.reset(x, 300.0)
    u = mpc.step(np.array([np.nan, 300.0, 0.0]), 300.0, None, (120.0, 300.0, 0.0), WIDE)
    assert mpc.last_status_.fallback and "bad QP data" in mpc.last_status_.status
    assert np.all(np.isfinite(u))


@pytest.fixture(scope="module")
def plant():
    return ParallelHybridPlant()


@pytest.mark.slow
@settings(max_examples=12, deadline=None, derandomize=True)
@given(seed=st.integers(0, 10_000), peak_W=st.floats(0.0, 250e3), w_dmd=st.floats(100.0, 215.0))
def test_applied_inputs_never_violate_the_constraints(plant, seed, peak_W, w_dmd):
    rng = np.random.default_rng(seed)
    n = 250
    load = 40e3 + rng.normal(0, 8e3, n).cumsum() * 0.2
    load[80:140] += peak_W
    load[180:] -= 0.8 * peak_W
    mpc = SlaveMpc()
    state = plant.initial_state(140.0)
    mpc.reset(np.array([140.0, 0.0, 0.0]), load[0] / 140.0)
    cp = mpc.params.constraints
    components = LimitComponents.from_plant(plant, cp)
    for k in range(n):
        w = state.speed_rad_s
        if state.stalled:
            break
        measured = LimitMeasurement(
            w, w_dmd, load[k], 0.5, state.soc, state.voltage_V, state.battery_degC, state.isg_degC
        )
        lim = structured_limits(components, measured)
        t_ice_dmd = float(np.clip(load[k] / w_dmd, lim.ice_min_Nm, lim.ice_max_Nm))
        u_prev = mpc.state_.u_prev.copy()
        x = np.array([w, state.torque_ice_Nm, state.torque_isg_Nm])
        u = mpc.step(x, load[k] / w, None, (w_dmd, t_ice_dmd, load[k] / w_dmd - t_ice_dmd), lim)
        rate = mpc.last_status_.rate_max_Nm_s
        du = u - u_prev
        tol = 1e-6
        # rate limits (phlegmatisation) hold exactly
        assert cp.ice_rate_min_Nm_s * 0.01 - tol <= du[0] <= rate * 0.01 + tol
        assert abs(du[1]) <= cp.isg_rate_max_Nm_s * 0.01 + tol
        # structured windows hold wherever the rates can reach them
        lo = np.array([lim.ice_min_Nm, lim.isg_min_Nm])
        hi = np.array([lim.ice_max_Nm, lim.isg_max_Nm])
        reach_lo = np.minimum(lo, u_prev + np.array([rate, cp.isg_rate_max_Nm_s]) * 0.01)
        reach_hi = np.maximum(
            hi, u_prev + np.array([cp.ice_rate_min_Nm_s, -cp.isg_rate_max_Nm_s]) * 0.01
        )
        assert np.all(u >= reach_lo - tol) and np.all(u <= reach_hi + tol)
        # and the component maps, checked independently of structured_limits
        t_min, t_max = plant.engine.torque_limits_scalar(w)
        inside_prev = t_min - tol <= u_prev[0] <= t_max + tol
        if inside_prev:
            assert t_min - 50.0 - tol <= u[0] <= t_max + tol
        isg_map = plant.isg.max_torque_scalar(w, state.voltage_V)
        assert abs(u[1]) <= max(isg_map, abs(u_prev[1])) + tol
        state, *_ = plant.step(state, u[0], u[1], load[k])
    assert mpc.fallback_count_ == 0


@pytest.mark.slow
@pytest.mark.parametrize("w0", [110.0, 80.0, 230.0])
def test_closed_loop_converges_from_inside_and_outside_the_speed_window(w0):
    mpc = SlaveMpc()
    x = np.array([w0, 500.0, 0.0])
    mpc.reset(x, 500.0)
    mpc.state_ = mpc.state_._replace(u_prev=np.array([500.0, 0.0]))
    limits = SlaveLimits(104.7, 209.4, -300.0, 1500.0, -1000.0, 1000.0, "map")
    speeds = []
    for _ in range(1000):
        u = mpc.step(x, 500.0, None, (150.0, 500.0, 0.0), limits)
        x = _model_plant(mpc, x, u) + np.array([-0.001 * 500.0, 0, 0])
        speeds.append(x[0])
    speeds = np.array(speeds)
    assert abs(speeds[-1] - 150.0) < 0.1  # Table 5.1 tuning: converges in ~8 s from 40 rad/s
    assert np.all(np.abs(np.diff(np.abs(speeds[100:] - 150.0))) < 0.5)  # no oscillation
    inside = (speeds >= 104.7 - 1e-6) & (speeds <= 209.4 + 1e-6)
    first = int(np.argmax(inside))
    assert first <= 100 and inside[first:].all()  # re-enters the window within 1 s, stays
    assert mpc.fallback_count_ == 0
