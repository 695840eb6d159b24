"""Features of section 2.2.3: coulomb counting, relaxation input, hysteresis state, τ estimate."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from nrmm.battery.models.features import (
    coulomb_count,
    estimate_relaxation_time_constant,
    hysteresis_state,
    relaxation_input,
)


def test_coulomb_count_matches_charge_over_capacity():
    dt, q_ah = 0.1, 2.0
    i = np.r_[0.0, np.full(36000, -2.0)]  # 1 h at 1C discharge after the first sample
    soc = coulomb_count(i, dt, q_ah, soc_start=1.0)
    assert soc[0] == 1.0
    assert soc[-1] == pytest.approx(0.0, abs=1e-12)


def test_coulomb_count_applies_charge_efficiency_only_when_charging():
    i = np.r_[0.0, np.full(3600, 1.0), np.full(3600, -1.0)]
    soc = coulomb_count(i, 1.0, 1.0, soc_start=0.0, coulombic_efficiency=0.99)
    assert soc[3600] == pytest.approx(0.99)
    assert soc[-1] == pytest.approx(-0.01)


def test_relaxation_input_has_zero_dc_gain():
    dt, tau = 0.1, 20.0
    i = np.r_[np.zeros(100), np.full(20000, -5.0), np.zeros(20000)]
    u = relaxation_input(i, dt, tau)
    assert abs(u[:100]).max() == 0.0  # at rest from the start
    assert abs(u[100:20100]).max() > 1.0  # it answers the step ...
    assert abs(u[20099]) < 1e-6  # ... and converges to zero under constant current
    assert abs(u[-1]) < 1e-6  # and at rest
    # zero DC gain: the sum of its response to a current step is bounded (no integrator)
    assert abs(np.sum(u[100:20100]) * dt) == pytest.approx(5.0 * tau, rel=1e-3)


def test_relaxation_input_is_independent_of_the_sampling_interval():
    t_end, tau = 200.0, 30.0
    fast = relaxation_input(np.r_[0.0, np.full(int(t_end / 0.01), 1.0)], 0.01, tau)
    slow = relaxation_input(np.r_[0.0, np.full(int(t_end / 0.1), 1.0)], 0.1, tau)
    assert fast[::10][1000] == pytest.approx(slow[1000], rel=0.02)


def test_hysteresis_holds_its_sign_through_zero_current():
    i = np.array([0.0, 2.0, 0.0, 0.0, 0.05, -3.0, 0.0, 0.0, 1.0])
    h = hysteresis_state(i, zero_current_A=0.1, initial=-1.0)
    np.testing.assert_array_equal(h, [-1, 1, 1, 1, 1, -1, -1, -1, 1])


def test_hysteresis_rejects_bad_initial_state():
    with pytest.raises(ValueError, match="initial"):
        hysteresis_state(np.zeros(3), initial=0.0)


@pytest.mark.slow
def test_time_constant_recovered_from_rest_after_pulses():
    dt, tau = 0.1, 42.0
    t = np.arange(0, 3000, dt)
    i = np.where((t % 1000) < 100, -3.0, 0.0)
    v = np.full(t.size, 3.6)
    for k in range(1, t.size):
        if i[k] == 0.0:
            since = t[k] - t[np.flatnonzero(i[:k] != 0.0)[-1]]
            v[k] = 3.6 - 0.05 * np.exp(-since / tau)
        else:
            v[k] = 3.5
    table = pd.DataFrame({"time_s": t, "current_A": i, "voltage_V": v, "temperature_degC": 25.0})
    found = estimate_relaxation_time_constant(table)
    assert found["n_rests"] == 3
    assert found["time_constant_s"] == pytest.approx(tau, rel=0.02)


def test_time_constant_needs_a_rest():
    t = np.arange(100) * 0.1
    table = pd.DataFrame(
        {"time_s": t, "current_A": -1.0, "voltage_V": 3.6, "temperature_degC": 25.0}
    )
    with pytest.raises(ValueError, match="rest"):
        estimate_relaxation_time_constant(table)
