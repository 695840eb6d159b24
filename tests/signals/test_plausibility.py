"""Plausibility checks against analytic cases and the shipped reference cycles."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from nrmm.signals.plausibility import (
    ImplausibleInputError,
    bridge_energy_J,
    counted_soc,
    counted_soc_findings,
    current_findings,
    current_sign_findings,
    duration_findings,
    enforce,
    fraction_findings,
    load_capacity_findings,
    load_unit_findings,
    temperature_findings,
)


def test_counted_soc_of_a_constant_current_is_linear():
    t = np.arange(0.0, 3600.0 + 1, 1.0)
    soc = counted_soc(t, np.full(t.size, -1.0), capacity_Ah=2.0, soc_start=1.0)
    assert soc[-1] == pytest.approx(0.5)  # 1 A for 1 h out of 2 Ah
    assert soc[0] == 1.0


def test_counted_soc_ignores_current_across_a_log_gap():
    t = np.array([0.0, 1.0, 2.0, 50_000.0, 50_001.0])
    soc = counted_soc(t, np.full(5, -1.0), 2.0, 1.0)
    assert soc[-1] == pytest.approx(1.0 - 3.0 / 7200.0)  # three 1 s steps, not 13.9 h


def test_counted_soc_findings_say_which_slip_explains_it():
    t = np.arange(0.0, 3600.0, 1.0)
    discharge = np.full(t.size, -1.5)
    assert counted_soc_findings(t, discharge, 2.0, 1.0, "x.csv") == []
    flipped = counted_soc_findings(t, -discharge, 2.0, 1.0, "x.csv")
    assert "--current-sign discharge-positive" in flipped[0]
    milli = counted_soc_findings(t, 1000 * discharge, 2.0, 1.0, "x.csv")
    assert "--scale current_A=1e-3" in milli[0] and "x.csv" in milli[0]


def test_current_limit_defaults_to_40c():
    assert current_findings(np.array([0.0, 80.0]), 2.0, "x") == []
    assert "80.1 A" in current_findings(np.array([0.0, 80.1]), 2.0, "x")[0]
    assert current_findings(np.array([10.0]), 2.0, "x", max_current_A=5.0)


def test_current_sign_from_the_ohmic_steps():
    rng = np.random.default_rng(0)
    current = np.repeat(rng.uniform(-3, 3, 40), 25)
    voltage = 3.6 + 0.05 * current + 0.001 * rng.standard_normal(current.size)
    assert current_sign_findings(current, voltage, "x") == []
    assert "voltage falls" in current_sign_findings(-current, voltage, "x")[0]
    assert current_sign_findings(np.zeros(100), voltage[:100], "x") == []  # nothing to tell


def test_reference_cycle_4_momentary_peak_stays_legal():
    from nrmm.cycles import reference_cycle
    from nrmm.powertrain import load_powertrain_config

    config = load_powertrain_config(None)
    bridge = bridge_energy_J(
        config.shaft.inertia_kg_m2,
        config.governor.max_speed_rad_s,
        config.engine.stall_speed_rad_s,
    )
    for k in range(1, 5):
        cycle = reference_cycle(f"reference-{k}")
        t, p = cycle["time_s"].to_numpy(), cycle["load_power_W"].to_numpy()
        assert load_capacity_findings(t, p, config.engine.max_power_W, bridge, "ref") == []
        assert load_unit_findings(p, config.engine.max_power_W, "ref") == []
    assert p.max() > config.engine.max_power_W  # reference 4 does exceed 215 kW momentarily


@settings(max_examples=50, deadline=None)
@given(
    excess=st.lists(st.floats(-5e4, 5e4), min_size=2, max_size=200),
    bridge=st.floats(1.0, 1e5),
)
def test_deficit_is_the_lindley_recursion(excess, bridge):
    """The closed form equals the recursion D_k = max(0, D_{k-1} + (P_k - P_max) dt)."""
    dt, p_max = 0.01, 100e3
    p = p_max + np.asarray(excess)
    t = np.arange(p.size) * dt
    deficit, worst = 0.0, 0.0
    for value in p:
        deficit = max(0.0, deficit + (value - p_max) * dt)
        worst = max(worst, deficit)
    found = load_capacity_findings(t, p, p_max, bridge, "x")
    if worst > bridge * (1 + 1e-9):
        assert found
    elif worst < bridge * (1 - 1e-9):
        assert found == []


def test_a_sustained_overload_and_a_kw_column_are_found():
    t = np.arange(0.0, 10.0, 0.01)
    over = load_capacity_findings(t, np.full(t.size, 300e3), 215e3, 222e3, "c.csv")
    # 85 kW short: the 222 kJ reserve lasts 2.6 s
    assert "from t = 2.6" in over[0]
    assert "kW" in load_unit_findings(np.full(10, 150.0), 215e3, "c.csv")[0]


def test_scalar_checks_and_enforce():
    assert duration_findings(10.0, "--duration", 100.0) == []
    for bad in (0.0, -1.0, np.inf, np.nan, 1e9):
        assert duration_findings(bad, "--duration", 100.0)
    assert temperature_findings(25.0, "--temperature") == []
    assert "kelvin" in temperature_findings(298.15, "--temperature")[0]
    assert fraction_findings(1.0, "--soc") == [] and fraction_findings(5.0, "--soc")
    with pytest.raises(ImplausibleInputError, match="--accept-implausible"):
        enforce(["a: b"], accept=False)
    assert enforce(["a: b"], accept=True) == ["a: b"]
