"""Stall protection of the demands of ``hybrid-mpc`` and ``ecms`` near the speed floor
(eq. 4.4, 4.24)."""

import math

import numpy as np
import pandas as pd
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from nrmm.control.mpc.constraints import SlaveLimits
from nrmm.control.mpc.speed_floor import SpeedFloor, floor_demands
from nrmm.powertrain.parameters import rpm_to_rad_s

W_MIN = rpm_to_rad_s(1000.0)
FLOOR = SpeedFloor(inertia_kg_m2=10.0, recovery_time_s=0.5, band_rad_s=rpm_to_rad_s(50.0))


def _limits(isg_max=1000.0, ice_max=1600.0):
    return SlaveLimits(W_MIN, rpm_to_rad_s(2000.0), 0.0, ice_max, -1000.0, isg_max, "map")


def test_above_the_band_the_demands_are_unchanged():
    w = W_MIN + FLOOR.band_rad_s + 1e-9
    assert floor_demands(FLOOR, w, 150e3, 900.0, (700.0, -300.0), _limits()) == (700.0, -300.0)


def test_below_the_floor_the_isg_carries_what_returns_the_shaft_in_the_recovery_time():
    w, load_W, t_ice = 90.0, 135e3, 1200.0
    need = load_W / w + 10.0 * (W_MIN - w) / 0.5  # eq. 4.4: reaches ω_min after τ_r
    t_ice_dmd, t_isg_dmd = floor_demands(FLOOR, w, load_W, t_ice, (600.0, -300.0), _limits())
    assert t_isg_dmd == pytest.approx(need - t_ice)
    assert t_ice_dmd == pytest.approx(need - 1000.0)  # what the full ISG does not give
    assert floor_demands(FLOOR, w, load_W, t_ice, (900.0, -300.0), _limits())[0] == 900.0
    # with that torque the shaft balance accelerates at (ω_min − ω)/τ_r
    accel = (t_ice + t_isg_dmd - load_W / w) / 10.0
    assert accel == pytest.approx((W_MIN - w) / 0.5)


def test_the_raise_stays_within_the_structured_windows():
    t_ice, t_isg = floor_demands(FLOOR, 70.0, 150e3, 0.0, (0.0, 0.0), _limits(400.0, 1500.0))
    assert (t_ice, t_isg) == (1500.0, 400.0)


def test_the_raise_fades_out_continuously_over_the_band():
    top = W_MIN + FLOOR.band_rad_s
    args = (150e3, 1000.0, (900.0, -300.0), _limits())
    just_below = floor_demands(FLOOR, top - 1e-6, *args)
    assert just_below == pytest.approx((900.0, -300.0), abs=1e-3)
    mid = floor_demands(FLOOR, top - 0.5 * FLOOR.band_rad_s, *args)
    full = floor_demands(FLOOR, W_MIN, *args)
    assert -300.0 < mid[1] < full[1]


@settings(max_examples=60, deadline=None)
@given(
    w=st.floats(10.0, 250.0),
    load_kW=st.floats(-50.0, 215.0),
    t_ice_meas=st.floats(-150.0, 1600.0),
    ice_dmd=st.floats(0.0, 1600.0),
    isg_dmd=st.floats(-1000.0, 1000.0),
    isg_max=st.floats(0.0, 1300.0),
)
def test_the_floor_never_lowers_a_demand_nor_lifts_it_beyond_its_window(
    w, load_kW, t_ice_meas, ice_dmd, isg_dmd, isg_max
):
    lim = _limits(isg_max=isg_max)
    isg_dmd = min(isg_dmd, isg_max)
    t_ice, t_isg = floor_demands(FLOOR, w, 1e3 * load_kW, t_ice_meas, (ice_dmd, isg_dmd), lim)
    assert t_ice >= ice_dmd and t_isg >= isg_dmd
    assert t_ice <= max(ice_dmd, lim.ice_max_Nm) + 1e-9
    assert t_isg <= max(isg_dmd, lim.isg_max_Nm) + 1e-9


def test_bad_settings_are_refused_by_name():
    with pytest.raises(ValueError, match="recovery_time_s"):
        SpeedFloor(10.0, recovery_time_s=0.0).check()
    with pytest.raises(ValueError, match="inertia_kg_m2"):
        SpeedFloor(math.nan).check()


@pytest.mark.slow
@pytest.mark.parametrize("number", [1, 4])
def test_persistence_rides_through_the_first_load_peak_of_reference_cycles(number):
    # the load jumps from motoring to ~150 kW: the phlegmatised engine lags, the speed sinks
    from nrmm.control import make_strategy
    from nrmm.cycles import reference_cycle
    from nrmm.powertrain import ParallelHybridPlant
    from nrmm.simulation import simulate

    strategy = make_strategy("hybrid-mpc", forecaster="persistence")
    result = simulate(reference_cycle(number), strategy, ParallelHybridPlant())
    assert not result.summary["stalled"]
    assert result.table["speed_rad_s"].min() > rpm_to_rad_s(900.0)  # held near the floor


@pytest.mark.slow
@pytest.mark.parametrize(("pack", "held_rpm"), [("ecm", 940.0), ("lmn", 880.0)])
def test_ecms_holds_the_floor_under_a_load_beyond_the_engine(pack, held_rpm):
    # 30 kW, then a ramp within 0.5 s to 230 kW (beyond the engine's 215 kW): the phlegmatised
    # engine lags and the speed sinks; without the protection ECMS lets it fall far below the
    # floor (1000 rpm at this load) or stalls, with it the ISG holds the shaft near the floor.
    # The LMN pack sags below its controllers' tables at its current limit, so less is held.
    from dataclasses import replace

    from nrmm.control.strategies.ecms import EcmsStrategy
    from nrmm.powertrain import ParallelHybridPlant, PowertrainConfig
    from nrmm.simulation import simulate

    t = np.arange(0.0, 20.0, 0.01)
    load = np.interp(t, [0.0, 5.0, 5.5, 20.0], [30e3, 30e3, 230e3, 230e3])
    cycle = pd.DataFrame({"time_s": t, "load_power_W": load, "accelerator": np.full_like(t, 0.8)})
    config = PowertrainConfig()
    plant = ParallelHybridPlant(replace(config, battery=config.battery.with_pack_model(pack)))
    unprotected = simulate(cycle, EcmsStrategy(floor_recovery_time_s=None), plant)
    lowest = unprotected.table["speed_rad_s"].min()
    assert unprotected.summary["stalled"] or lowest < rpm_to_rad_s(800.0)  # it needs it
    result = simulate(cycle, EcmsStrategy(floor_recovery_time_s=0.5), plant)
    assert not result.summary["stalled"]
    assert result.table["speed_rad_s"].min() > rpm_to_rad_s(held_rpm)
    assert result.summary["speed_floor_steps"] > 0
