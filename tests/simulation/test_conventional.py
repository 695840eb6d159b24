"""The conventional machine: Table 5.2 speeds, the governor, stalling, repetitions."""

import math

import numpy as np
import pandas as pd
import pytest

from nrmm.control.strategies.conventional import governor_step
from nrmm.cycles import REFERENCE_CYCLES, reference_cycle
from nrmm.powertrain import ConventionalPlant
from nrmm.powertrain.parameters import GovernorParameters
from nrmm.simulation import ConventionalStrategy, simulate


@pytest.fixture(scope="module")
def plant():
    return ConventionalPlant()


def _constant_cycle(seconds, load_W, accelerator):
    n = round(seconds / 0.01)
    return pd.DataFrame(
        {
            "time_s": np.arange(n) * 0.01,
            "load_power_W": np.full(n, float(load_W)),
            "accelerator": np.full(n, float(accelerator)),
        }
    )


@pytest.mark.slow
@pytest.mark.parametrize("number", [1, 2, 3, 4])
def test_reference_cycle_mean_speed_on_conventional_machine(plant, number):
    spec = REFERENCE_CYCLES[number]
    result = simulate(reference_cycle(number), ConventionalStrategy(), plant)
    s = result.summary
    assert s["mean_speed_rad_s"] == pytest.approx(spec.mean_speed_rad_s, rel=0.05)
    assert s["mean_load_power_W"] == pytest.approx(spec.mean_load_W, rel=0.05)
    assert s["duration_s"] == pytest.approx(spec.duration_s)
    assert not s["stalled"]
    assert s["fuel_l"] == pytest.approx(s["fuel_g"] / 839.0)
    assert math.isnan(s["delta_soc"]) and s["eec_share"] == 0.0


def test_shaft_energy_is_conserved_over_a_cycle(plant):
    result = simulate(reference_cycle(1), ConventionalStrategy(), plant)
    t = result.table
    w = np.append(t["speed_rad_s"].to_numpy(), result.final_speed_rad_s)
    net = t["torque_ice_Nm"] + t["torque_isg_Nm"] - t["load_power_W"] / t["speed_rad_s"]
    work = np.sum(net.to_numpy() * 0.5 * (w[:-1] + w[1:]) * 0.01)
    e_kin = 0.5 * 10.0 * (w[-1] ** 2 - w[0] ** 2)
    throughput = np.sum(np.abs(t["load_power_W"])) * 0.01
    assert work == pytest.approx(e_kin, abs=1e-9 * throughput)
    # and on the power signals with the rectangle rule, to integration accuracy
    rect = np.sum((t["torque_ice_Nm"] * t["speed_rad_s"] - t["load_power_W"]).to_numpy()) * 0.01
    assert rect == pytest.approx(e_kin, abs=2e-3 * throughput)


def test_governor_holds_the_speed_demand_without_steady_error(plant):
    result = simulate(_constant_cycle(20.0, 80e3, 0.4), ConventionalStrategy(), plant)
    t = result.table.iloc[-100:]
    demand = GovernorParameters().speed_demand_rad_s(0.4)
    np.testing.assert_allclose(t["speed_rad_s"], demand, rtol=1e-4)
    np.testing.assert_allclose(t["torque_ice_Nm"], 80e3 / demand, rtol=1e-3)


def test_anti_windup_limits_the_integrator_during_saturation():
    params = GovernorParameters()
    no_aw = GovernorParameters(anti_windup_gain=0.0)
    x_aw = x_plain = 0.0
    for _ in range(500):  # 5 s with a large error and the set-point on its upper limit
        x_aw, u_aw = governor_step(x_aw, 200.0, 100.0, -300.0, 1500.0, params, 0.01)
        x_plain, _ = governor_step(x_plain, 200.0, 100.0, -300.0, 1500.0, no_aw, 0.01)
    assert u_aw == 1500.0
    # with back-calculation the integrator settles; the plain one winds up without bound
    kp_e = params.kp_Nm_s_rad * 100.0
    # steady back-calculation: u − u_sat = K_p e / g_aw, i.e. u = T_max + K_p e for g_aw = 1
    assert kp_e + x_aw == pytest.approx(1500.0 + kp_e, rel=0.05)
    assert x_plain == pytest.approx(params.ki_Nm_rad * 100.0 * 5.0, rel=1e-9)
    assert x_plain > 10 * abs(x_aw)


def test_overload_stalls_the_conventional_machine_and_is_reported(plant):
    cycle = _constant_cycle(10.0, 60e3, 0.3)
    cycle.loc[300:, "load_power_W"] = 260e3  # above P_ice,max = 215 kW
    result = simulate(cycle, ConventionalStrategy(), plant)
    s = result.summary
    assert s["stalled"]
    assert 3.0 < s["stall_time_s"] < 10.0
    t = result.table
    after = t["time_s"] > s["stall_time_s"]
    assert (t.loc[after, "fuel_g_s"] == 0).all() and (t.loc[after, "speed_rad_s"] == 0).all()
    assert t["stalled"].iloc[-1]


@pytest.mark.slow
def test_repetitions_are_averaged(plant):
    cycle = reference_cycle(1)
    one = simulate(cycle, ConventionalStrategy(), plant)
    three = simulate(cycle, ConventionalStrategy(), plant, n_repeats=3)
    assert len(three.table) == 3 * len(cycle)
    assert three.summary["n_repetitions"] == 3
    assert list(three.per_repetition["repetition"]) == [0, 1, 2]
    assert three.summary["fuel_g"] == pytest.approx(three.per_repetition["fuel_g"].mean())
    # the machine settles into the cycle: repetitions agree with the single run within 2 %
    assert three.summary["fuel_g"] == pytest.approx(one.summary["fuel_g"], rel=0.02)


def test_bad_runs_are_refused(plant):
    no_acc = _constant_cycle(1.0, 10e3, 0.3).drop(columns="accelerator")
    with pytest.raises(ValueError, match="accelerator"):
        simulate(no_acc, ConventionalStrategy(), plant)
    coarse = _constant_cycle(1.0, 10e3, 0.3)
    coarse["time_s"] *= 10
    with pytest.raises(ValueError, match=r"0\.01 s"):
        simulate(coarse, ConventionalStrategy(), plant)
    with pytest.raises(TypeError, match="Strategy"):
        simulate(_constant_cycle(1.0, 10e3, 0.3), object(), plant)
    with pytest.raises(ValueError, match="n_repeats"):
        simulate(_constant_cycle(1.0, 10e3, 0.3), ConventionalStrategy(), plant, n_repeats=0)
