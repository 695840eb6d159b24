"""ISG + pack: energy balance against the map, limits, the current fit (eq. 4.14-4.16)."""

import numpy as np
import pytest

from nrmm.powertrain import EquivalentCircuitPack, Isg, PackState
from nrmm.powertrain.current_fit import CurrentSurfaceFit
from nrmm.powertrain.maps import read_package_csv
from nrmm.powertrain.pack import LFP_CELL_TABLES, CellTables
from nrmm.powertrain.parameters import BatteryParameters


@pytest.fixture(scope="module")
def isg():
    return Isg()


def test_battery_energy_balance_equals_shaft_energy_and_map_losses(isg):
    data = read_package_csv("isg", "uqm_pm100_eff.csv")
    points = data[(data["speed_rad_s"].round(3) == 314.159) & (data["torque_Nm"].abs() == 300)]
    pack = EquivalentCircuitPack()
    state = pack.initial_state()
    dt, n = 0.01, 500
    e_terminal = e_shaft = e_loss = e_chem = e_joule = charge = 0.0
    for _, row in points.iterrows():
        w, t, eta = 0.5 * row["speed_rad_s"], 2.4 * row["torque_Nm"], row["efficiency"]
        mech = t * w
        loss_map = mech * (1 / eta - 1) if mech > 0 else -mech * (1 - eta)
        for _ in range(n):
            p_el = isg.electrical_power_scalar(w, t)
            current, ok = pack.current_for_power_A(state, p_el)
            assert ok
            voltage = pack.voltage_V(state, current)
            assert -voltage * current == pytest.approx(p_el, rel=1e-10)
            e_terminal += -voltage * current * dt
            e_shaft += mech * dt
            e_loss += loss_map * dt
            e_chem += -pack.open_circuit_voltage_V(state) * current * dt
            e_joule += pack.heat_W(state, current) * dt
            eff = 0.99 if current > 0 else 1.0
            charge += eff * current * dt
            state = pack.step(state, current, dt)
    assert e_terminal == pytest.approx(e_shaft + e_loss, rel=1e-10)
    assert e_chem == pytest.approx(e_terminal + e_joule, rel=1e-10)
    assert state.soc - pack.initial_state().soc == pytest.approx(charge / (8.8 * 3600), rel=1e-10)


def test_sign_conventions(isg):
    # driving torque discharges the battery (negative current), generating charges it
    assert isg.battery_current_A(150.0, 500.0, 630.0) < 0
    assert isg.battery_current_A(150.0, -500.0, 630.0) > 0
    assert isg.loss_W(150.0, 500.0) > 0 and isg.loss_W(150.0, -500.0) > 0


def test_isg_limits_over_speed_and_voltage(isg):
    w = np.linspace(105, 209, 30)
    t630 = isg.max_torque_Nm(w, 630.0)
    assert np.max(t630 * w) == pytest.approx(120e3, rel=0.02)  # 120 kW peak
    assert np.all(isg.max_torque_Nm(w, 550.0) <= t630 + 1e-9)
    assert np.all(isg.max_torque_Nm(w, 700.0) >= t630 - 1e-9)
    assert isg.max_torque_scalar(180.0, 600.0) == pytest.approx(
        float(isg.max_torque_Nm(180.0, 600.0))
    )
    assert isg.max_torque_scalar(300.0, 630.0) == 0.0
    with pytest.raises(ValueError, match="voltage_V"):
        isg.max_torque_Nm(100.0, 0.0)


def test_current_fit_error_is_reported_and_small(isg):
    fit = CurrentSurfaceFit().fit(isg)
    assert len(fit.fit_error_) == 4
    for err in fit.fit_error_:
        lo, hi = err["current_range_A"]
        assert err["rmse_A"] < 0.02 * (hi - lo)
    w, t, v = 160.0, 300.0, 625.0
    exact = isg.battery_current_A(w, t, v)
    assert float(fit.current_A(w, t, v)) == pytest.approx(float(exact), abs=10.0)
    # k_I against the finite difference of the exact current, and negative in our signs
    dk = float((isg.battery_current_A(w, t + 20, v) - isg.battery_current_A(w, t - 20, v)) / 40)
    k = float(fit.k_I(w, t, v))
    assert k < 0
    assert k == pytest.approx(dk, rel=0.1)
    # eq. 4.16: k_I at a level equals the level's own derivative
    c = fit.coefficients_[1]
    assert float(fit.k_I(w, t, 600.0)) == pytest.approx(c[2] + 2 * c[4] * t + c[5] * w)


def test_pack_voltage_and_power_solution():
    pack = EquivalentCircuitPack()
    s = PackState(0.5, 25.0)
    v0, r = pack.open_circuit_voltage_V(s), pack.resistance_ohm(s)
    assert v0 == pytest.approx(192 * 3.295)
    assert r == pytest.approx(96 * 3.0e-3)
    assert pack.voltage_V(s, 100.0) == pytest.approx(v0 + 100 * r)
    i, ok = pack.current_for_power_A(s, 80e3)
    assert ok and i < 0 and -pack.voltage_V(s, i) * i == pytest.approx(80e3)
    i, ok = pack.current_for_power_A(s, 1e7)
    assert not ok and i == pytest.approx(-v0 / (2 * r))


def test_pack_thermal_model_matches_analytic_response():
    cell = CellTables(
        soc=LFP_CELL_TABLES.soc,
        ocv_V=LFP_CELL_TABLES.ocv_V,
        resistance_soc=(0.0, 1.0),
        resistance_temperature_degC=(0.0, 40.0),
        resistance_ohm=((3e-3, 3e-3), (3e-3, 3e-3)),
        source="test: constant resistance",
    )
    pack = EquivalentCircuitPack(BatteryParameters(), cell)
    state = PackState(0.5, 25.0)
    dt = 0.1
    for k in range(5000):  # ±100 A square wave: SoC nearly stays, heat (50 A)² R per cell
        state = pack.step(state, 100.0 if k % 2 == 0 else -100.0, dt)
    rise = 50.0**2 * 3e-3 / 3.686
    expected = 25.0 + rise * (1 - np.exp(-500.0 * 3.686 / 833.34))
    assert state.temperature_degC == pytest.approx(expected, abs=0.01)
    # eq. 4.19: 1 % of the charge is lost on every charging step
    assert state.soc - 0.5 == pytest.approx(-0.01 * 100.0 * dt * 2500 / (8.8 * 3600), rel=1e-9)


def test_cell_tables_are_validated():
    with pytest.raises(ValueError, match="ocv_V"):
        CellTables((0.0, 1.0), (3.3,), (0.0, 1.0), (25.0, 30.0), ((1e-3, 1e-3), (1e-3, 1e-3)))
    with pytest.raises(ValueError, match="positive resistances"):
        CellTables((0.0, 1.0), (3.0, 3.4), (0.0, 1.0), (25.0, 30.0), ((0.0, 1e-3), (1e-3, 1e-3)))


def test_current_fit_scalar_path_equals_the_array_path(isg):
    fit = CurrentSurfaceFit().fit(isg)
    rng = np.random.default_rng(3)
    w, t = rng.uniform(100.0, 220.0, 50), rng.uniform(-500.0, 500.0, 50)
    v = rng.uniform(450.0, 800.0, 50)  # inside and outside the levels (extrapolation)
    expected = fit.current_A(w, t, v)
    got = [fit.current_scalar_A(*point) for point in zip(w, t, v, strict=True)]
    np.testing.assert_allclose(got, expected, rtol=1e-12, atol=1e-9)


def test_tables_at_temperature_equal_the_pack_at_each_state():
    """The vectorised tables (kept per SoC grid, interpolated in the temperature) against the
    pack's own scalar V_0 and R at every point, inside, on and beyond the temperature nodes;
    a second grid replaces the first."""
    pack = EquivalentCircuitPack()
    nodes = LFP_CELL_TABLES.resistance_temperature_degC
    temperatures = [nodes[0] - 10.0, nodes[0], 0.5 * (nodes[0] + nodes[1]), nodes[-1] + 5.0]
    for soc in (np.linspace(0.0, 1.0, 21), np.array([0.05, 0.33, 0.9])):
        for temperature in temperatures:
            ocv, r = pack.tables_at_temperature(soc, temperature)
            for s, v0, r_pack in zip(soc, ocv, r, strict=True):
                state = PackState(float(s), float(temperature))
                assert v0 == pytest.approx(pack.open_circuit_voltage_V(state), rel=1e-12)
                assert r_pack == pytest.approx(pack.resistance_ohm(state), rel=1e-12)
    _, r_nan = pack.tables_at_temperature(np.linspace(0.0, 1.0, 21), float("nan"))
    assert np.isnan(r_nan).all()  # an unknown temperature gives unknown R, not an error
