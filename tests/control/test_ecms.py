"""ECMS: per-speed map slices, the candidate split against an independent argmin, the limits
of the equivalence factor, and the closed loop on the hybrid plant."""

import math

import numpy as np
import pytest

from nrmm.control.mpc.constraints import SlaveLimits
from nrmm.control.strategies.ecms import (
    EcmsParameters,
    EcmsStrategy,
    battery_chemical_power_W,
    ecms_split,
    electrical_power_at_speed,
    fuel_rate_at_speed,
    pack_v0_r,
)
from nrmm.cycles import reference_cycle
from nrmm.powertrain import ConventionalPlant, PackState
from nrmm.simulation import ConventionalStrategy, CycleInput, simulate
from tests.conftest import ecm_plant

from .timing_checks import assert_step_times_consistent


@pytest.fixture(scope="module")
def plant():
    return ecm_plant()  # controller algebra against the closed-form pack


@pytest.fixture(scope="module")
def run(plant):
    strategy = EcmsStrategy()
    return strategy, simulate(reference_cycle(1), strategy, plant)


def test_map_slices_equal_the_plant_maps(plant):
    rng = np.random.default_rng(3)
    for w in np.concatenate([rng.uniform(50.0, 280.0, 8), [73.3, 251.3]]):  # incl. grid edges
        t = rng.uniform(-400.0, 1600.0, 200)
        assert np.allclose(fuel_rate_at_speed(plant.engine, w, t), plant.engine.fuel_rate_g_s(w, t))
        p_ref = plant.isg.electrical_power_W(w, t)
        assert np.allclose(electrical_power_at_speed(plant.isg, w, t), p_ref, rtol=1e-12)


def test_chemical_power_matches_the_pack_current(plant):
    state = PackState(0.55, 30.0)
    v0, r = pack_v0_r(plant.pack, *state)
    powers = np.array([-80e3, -5e3, 0.0, 3e3, 90e3, v0 * v0 / (4 * r) * 1.01])
    p_chem, current = battery_chemical_power_W(powers, v0, r)
    for p, i, pc in zip(powers[:-1], current[:-1], p_chem[:-1], strict=True):
        expected, ok = plant.pack.current_for_power_A(state, float(p))
        assert ok and i == pytest.approx(expected, rel=1e-12, abs=1e-12)
        assert pc == pytest.approx(-v0 * expected)
        assert pc - p == pytest.approx(r * expected**2, rel=1e-9, abs=1e-9)  # Joule heat
    assert math.isnan(current[-1])  # beyond V_0²/4R: not deliverable


def _cost_scalar(plant, v0, r, w, t_ice, t_isg, s):
    """The equivalent fuel flow of one split from the scalar plant functions (independent)."""
    fuel = float(plant.engine.fuel_rate_g_s(w, t_ice))
    p_el = plant.isg.electrical_power_scalar(w, t_isg)
    disc = v0 * v0 - 4.0 * r * p_el
    if disc < 0:
        return math.inf
    current = (-v0 + math.sqrt(disc)) / (2.0 * r)
    return fuel + s * (-v0 * current) / plant.config.engine.fuel_lhv_J_g


@pytest.mark.slow
def test_split_is_the_independent_argmin_over_the_candidates(plant):
    rng = np.random.default_rng(7)
    for _ in range(25):
        w = rng.uniform(105.0, 209.0)
        t_dmd = rng.uniform(-200.0, 1800.0)
        g = plant.isg.max_torque_scalar(w, 630.0)
        ice = plant.engine.torque_limits_scalar(w)
        lo, hi = max(ice[0], t_dmd - g), max(min(ice[1], t_dmd + g), max(ice[0], t_dmd - g))
        s = rng.uniform(1.5, 3.5)
        v0, r = pack_v0_r(plant.pack, rng.uniform(0.3, 0.7), 25.0)
        n = 31
        candidates = [lo + (hi - lo) * i / (n - 1) for i in range(n)]
        costs = []
        for t_ice in candidates:
            t_isg = min(max(t_dmd - t_ice, -g), g)
            costs.append(_cost_scalar(plant, v0, r, w, t_ice, t_isg, s))
        best = int(np.argmin(costs))
        t_ice, t_isg, cost = ecms_split(
            plant.engine, plant.isg, v0, r, w, t_dmd, (lo, hi), (-g, g), s, n
        )
        assert t_ice == pytest.approx(candidates[best], abs=1e-9)
        assert t_isg == pytest.approx(min(max(t_dmd - candidates[best], -g), g), abs=1e-9)
        assert cost == pytest.approx(costs[best], rel=1e-9)


def test_huge_equivalence_factor_never_discharges_and_tiny_never_charges(plant):
    rng = np.random.default_rng(11)
    v0, r = pack_v0_r(plant.pack, 0.5, 25.0)
    for _ in range(25):
        w = rng.uniform(105.0, 209.0)
        t_dmd = rng.uniform(0.0, 1200.0)
        g = plant.isg.max_torque_scalar(w, 630.0)
        window = (max(0.0, t_dmd - g), min(1400.0, t_dmd + g))
        args = (plant.engine, plant.isg, v0, r, w, t_dmd, window, (-g, g))
        _, t_isg, _ = ecms_split(*args, 1e6, 41)
        assert t_isg <= 0.0  # generating or idle: the battery is never discharged
        _, t_isg_cheap, _ = ecms_split(*args, 1e-6, 41)
        assert t_isg_cheap >= 0.0  # free electricity: never charge


@pytest.mark.slow
def test_huge_equivalence_factor_charges_in_the_closed_loop(plant):
    cycle = reference_cycle(1).iloc[:1500]
    result = simulate(cycle, EcmsStrategy(ecms=EcmsParameters(s0=1e4, kp=0.0)), plant)
    current = result.table["current_A"].to_numpy()
    assert result.summary["delta_soc"] > 0.03
    # only the slave's speed transients draw current: with downspeeding the rate-limited engine
    # carries more torque per kW, so the ISG covers the torque ramps a larger share of the time
    assert np.mean(current < 0) < 0.15


@pytest.mark.slow
def test_ecms_runs_a_reference_cycle_charge_sustaining(plant, run):
    _, result = run
    s = result.summary
    assert s["strategy"] == "ecms" and not s["stalled"] and s["fallback_count"] == 0
    assert abs(s["delta_soc"]) < 0.01
    # the discharge phase rides the current limit; the structured limit maps it through the ISG
    # efficiency at the predicted operating point, within 1 % of the limit
    current = result.table["current_A"].to_numpy()
    b = plant.config.battery
    assert np.all((current >= 1.01 * b.current_min_A) & (current <= 1.01 * b.current_max_A))
    assert s["time_speed_below_min_s"] < 0.5
    assert s["controller_steps"] == len(result.table)
    assert_step_times_consistent(s)
    assert 2.0 < s["ecms_s_min"] <= s["ecms_s_mean"] <= s["ecms_s_max"] < 3.5
    rates = np.diff(result.table["torque_ice_set_Nm"].to_numpy()) / 0.01
    assert rates.max() <= 1500.0 + 1e-6  # phlegmatisation through the slave


@pytest.mark.slow
def test_ecms_saves_fuel_against_the_conventional_machine(plant, run):
    _, result = run
    conventional = simulate(
        reference_cycle(1), ConventionalStrategy(), ConventionalPlant(engine=plant.engine)
    ).summary
    credit = 2000.0 * result.summary["delta_soc"]  # generous: >= the marginal value of charge
    assert result.summary["fuel_g"] - credit < conventional["fuel_g"]


def test_equivalence_factor_pi_law(plant):
    strategy = EcmsStrategy(ecms=EcmsParameters(s0=2.5, kp=10.0, ki_1_s=4.0, soc_target=0.5))
    strategy.reset(plant, CycleInput(0.0, 60e3, 0.5, 0.0))
    values = [strategy.equivalence_factor(0.45) for _ in range(100)]
    e, dt = 0.05, plant.dt_s
    assert values[0] == pytest.approx(2.5 + 10.0 * e + 4.0 * e * dt)
    assert values[-1] == pytest.approx(2.5 + 10.0 * e + 4.0 * e * dt * 100)


@pytest.mark.parametrize(
    ("kwargs", "name"),
    [
        ({"s0": 0.0}, "s0"),
        ({"s0": math.nan}, "s0"),
        ({"kp": -1.0}, "kp"),
        ({"ki_1_s": -0.1}, "ki_1_s"),
        ({"soc_target": 1.2}, "soc_target"),
        ({"n_candidates": 1}, "n_candidates"),
        ({"load_filter_tau_s": 0.0}, "load_filter_tau_s"),
    ],
)
def test_bad_parameters_name_themselves(kwargs, name):
    with pytest.raises(ValueError, match=name):
        EcmsParameters(**kwargs)


def test_ecms_needs_a_hybrid_plant():
    with pytest.raises(ValueError, match="plant"):
        simulate(reference_cycle(1).iloc[:10], EcmsStrategy(), ConventionalPlant())


def test_limits_window_of_the_split_is_respected(plant):
    limits = SlaveLimits(104.7, 209.4, 300.0, 700.0, -200.0, 400.0, "map")
    v0, r = pack_v0_r(plant.pack, 0.5, 25.0)
    t_ice, t_isg, _ = ecms_split(
        plant.engine, plant.isg, v0, r, 150.0, 650.0,
        (limits.ice_min_Nm, limits.ice_max_Nm), (limits.isg_min_Nm, limits.isg_max_Nm), 2.5, 41,
    )  # fmt: skip
    assert 300.0 <= t_ice <= 700.0 and -200.0 <= t_isg <= 400.0
