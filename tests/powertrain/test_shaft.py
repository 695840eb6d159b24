"""Shaft and torque lags against analytic responses; the shaft's energy balance."""

import math

import numpy as np
import pytest

from nrmm.powertrain import ParallelHybridPlant
from nrmm.powertrain.shaft import Shaft, first_order_lag_step, shaft_speed_step


def test_torque_lag_matches_first_order_step_response():
    for tau in (0.1, 0.05):
        dt = 0.01
        a = Shaft.lag_coefficient(tau, dt)
        torque, out = 0.0, []
        for _ in range(100):
            out.append(torque)
            torque = first_order_lag_step(torque, 500.0, a)
        t = dt * np.arange(100)
        np.testing.assert_allclose(out, 500.0 * (1 - np.exp(-t / tau)), rtol=0, atol=1e-9)


def _speed_response(dt, t_end=1.0, tau=0.1, theta=10.0, torque_set=200.0, w0=120.0):
    a = Shaft.lag_coefficient(tau, dt)
    w, torque = w0, 0.0
    n = round(t_end / dt)
    for _ in range(n):
        w = shaft_speed_step(w, torque, 0.0, 0.0, theta, dt)
        torque = first_order_lag_step(torque, torque_set, a)
    exact = w0 + torque_set / theta * (t_end - tau * (1 - math.exp(-t_end / tau)))
    return w, exact


def test_shaft_speed_matches_analytic_torque_step_response():
    # ω(t) = ω0 + T_s/Θ (t − τ (1 − e^{−t/τ})) for a set-point step through the lag, no load
    w, exact = _speed_response(0.01)
    assert abs(w - exact) <= 200.0 / 10.0 * 0.01  # first-order (Euler) error bound T_s/Θ·dt
    w2, _ = _speed_response(0.005)
    assert abs(w2 - exact) == pytest.approx(abs(w - exact) / 2, rel=0.05)  # converges at order 1


def test_constant_load_power_decelerates_as_expected():
    # T_load = P/ω: with no drive torque, ω² falls linearly: d(½Θω²)/dt = −P
    theta, p, w0, dt = 10.0, 20e3, 150.0, 1e-4
    w = w0
    for _ in range(round(1.0 / dt)):
        w = shaft_speed_step(w, 0.0, 0.0, p, theta, dt)
    assert w == pytest.approx(math.sqrt(w0**2 - 2 * p * 1.0 / theta), rel=1e-4)


def test_shaft_rejects_non_positive_speed():
    with pytest.raises(ValueError, match="positive speed"):
        Shaft().step(0.0, 1.0, 0.0, 0.0, 0.01)


@pytest.mark.slow
def test_hybrid_plant_shaft_energy_is_conserved():
    plant = ParallelHybridPlant()
    rng = np.random.default_rng(3)
    state = plant.initial_state(150.0)
    n = 3000
    load = 60e3 + 40e3 * np.sin(np.arange(n) * 0.01) + rng.normal(0, 5e3, n)
    w = np.empty(n + 1)
    t_ice = np.empty(n)
    t_isg = np.empty(n)
    w[0] = state.speed_rad_s
    for k in range(n):
        t_ice[k], t_isg[k] = state.torque_ice_Nm, state.torque_isg_Nm
        err = 150.0 - state.speed_rad_s
        state, *_ = plant.step(state, load[k] / 150.0 + 80 * err, 30 * err, load[k])
        w[k + 1] = state.speed_rad_s
    assert not state.stalled
    e_kin = 0.5 * 10.0 * (w[-1] ** 2 - w[0] ** 2)
    net = t_ice + t_isg - load / w[:-1]
    work = np.sum(net * 0.5 * (w[:-1] + w[1:]) * 0.01)  # ∫(T_ice + T_isg − T_load) ω dt
    throughput = np.sum(np.abs(load)) * 0.01
    assert work == pytest.approx(e_kin, abs=1e-9 * throughput)
    # the rectangle rule on the power signals agrees to integration accuracy
    work_rect = np.sum((t_ice + t_isg) * w[:-1] - load) * 0.01
    assert work_rect == pytest.approx(e_kin, abs=2e-3 * throughput)
