"""The LMN plant pack and the controllers' tables extracted from its cell model."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pandas as pd
import pytest

from nrmm.battery.models.features import (
    HYST_COLUMN,
    OVERPOTENTIAL_COLUMN,
    SOC_COLUMN,
    lowpass_column,
    overpotential_current,
)
from nrmm.battery.models.interpret import lookup_tables, steady_state
from nrmm.powertrain.lmn_pack import (
    DEFAULT_CELL_MODEL,
    CellClass,
    LmnPack,
    controller_tables,
    limit_crate,
    load_cell_model,
)
from nrmm.powertrain.pack import CellTables, EquivalentCircuitPack
from nrmm.powertrain.parameters import BatteryParameters

DT = 0.01


@pytest.fixture(scope="module")
def model():
    return load_cell_model(DEFAULT_CELL_MODEL)


def _steady_free_run(model, soc, temperature, hyst, current):
    """The network's own free run on inputs held at a steady state (every low pass equal to
    the current, SoC held): its last output is the steady-state voltage."""
    net = model.network_
    n = 20
    frame = pd.DataFrame(
        {
            "time_s": np.arange(n) * net.dt_s,
            SOC_COLUMN: np.full(n, soc),
            "temperature_degC": np.full(n, temperature),
            HYST_COLUMN: np.full(n, hyst),
            "current_A": np.full(n, current),
            **{lowpass_column(t): np.full(n, current) for t in (3.0, 30.0, 300.0)},
        }
    )
    scale = model.structure_.overpotential_scale_A
    if scale is not None:
        frame[OVERPOTENTIAL_COLUMN] = overpotential_current(frame["current_A"], scale)
    return float(net.simulate(frame, np.zeros(net.max_lag))[-1])


def test_from_lookup_reproduces_the_models_steady_state_at_its_nodes(model):
    temps = (20.0, 25.0, 30.0)
    grid = np.arange(0.2, 0.81, 0.1)
    v0_25 = np.asarray(lookup_tables(model, grid, temps)["v0_V"])[:, 1]
    nodes = [grid[0]]  # nodes where the model's V0 rises (it may dip on the plateau)
    for s, v in zip(grid[1:], v0_25[1:], strict=True):
        if v >= v0_25[list(grid).index(nodes[-1])]:
            nodes.append(s)
    assert len(nodes) >= 3
    tables = CellTables.from_lookup(lookup_tables(model, nodes, temps), ocv_temperature_degC=25.0)
    small = 1e-3  # A: R_int is the tangent at zero current (the asinh term bends V(I))
    for i, soc in enumerate(tables.soc):
        v0 = np.mean([_steady_free_run(model, soc, 25.0, h, 0.0) for h in (1.0, -1.0)])
        assert tables.ocv_V[i] == pytest.approx(v0, abs=1e-9)
        for j, temp in enumerate(temps):
            r = []
            for h in (1.0, -1.0):
                rest = _steady_free_run(model, soc, temp, h, 0.0)
                r.append((_steady_free_run(model, soc, temp, h, h * small) - rest) / (h * small))
            assert tables.resistance_ohm[i][j] == pytest.approx(np.mean(r), rel=1e-6)


def test_from_lookup_refuses_a_falling_ocv_and_names_it():
    lookup = {
        "soc": [0.2, 0.5, 0.8],
        "temperature_degC": [25.0],
        "v0_V": [[3.2], [3.1], [3.3]],
        "r_int_charge_ohm": [[0.01], [0.01], [0.01]],
        "r_int_discharge_ohm": [[0.01], [0.01], [0.01]],
    }
    with pytest.raises(ValueError, match=r"v0_V falls with SoC between 0\.2 and 0\.5"):
        CellTables.from_lookup(lookup)
    repaired = CellTables.from_lookup(lookup, monotone_ocv=True, source="test")
    assert np.all(np.diff(repaired.ocv_V) >= 0)
    assert repaired.ocv_V == pytest.approx((3.15, 3.15, 3.3))  # isotonic: the pair's mean
    assert "largest change 50.0 mV" in repaired.source
    with pytest.raises(ValueError, match="lacks 'v0_V'"):
        CellTables.from_lookup({k: v for k, v in lookup.items() if k != "v0_V"})


def test_lookup_chord_resistance_is_the_free_runs_steady_voltage_difference(model):
    """R_int with ``resistance_current_A``: (V(±I) − V(0)) / ±I of the network's own steady
    free run on each branch; at zero current the tangent differs (the asinh term bends V)."""
    current = 25.0
    look = lookup_tables(model, [0.3, 0.6], (25.0,), resistance_current_A=current)
    tangent = lookup_tables(model, [0.3, 0.6], (25.0,))
    for i, soc in enumerate((0.3, 0.6)):
        for h, key in ((1.0, "r_int_charge_ohm"), (-1.0, "r_int_discharge_ohm")):
            rest = _steady_free_run(model, soc, 25.0, h, 0.0)
            loaded = _steady_free_run(model, soc, 25.0, h, h * current)
            assert look[key][i][0] == pytest.approx((loaded - rest) / (h * current), rel=1e-9)
            assert look[key][i][0] < 0.8 * tangent[key][i][0]
    with pytest.raises(ValueError, match="resistance_current_A"):
        lookup_tables(model, [0.5], (25.0,), resistance_current_A=0.0)
    with pytest.raises(ValueError, match="resistance_crate: expected a C-rate > 0"):
        controller_tables(model, resistance_crate=-1.0)


def test_controller_tables_are_those_of_the_lookup(model):
    tables = controller_tables(model, (20.0, 30.0), ocv_temperature_degC=25.0)
    chord_A = limit_crate(BatteryParameters(), model) * model.capacity_Ah_
    look = lookup_tables(model, tables.soc, (20.0, 30.0), resistance_current_A=chord_A)
    v0 = np.asarray(look["v0_V"]).mean(axis=1)  # 25 °C lies midway between 20 and 30
    rising = np.all(np.diff(v0) >= 0)
    if rising:
        np.testing.assert_allclose(tables.ocv_V, v0, rtol=1e-12)
    else:  # made monotone: the least-squares non-decreasing fit keeps the mean
        assert np.mean(tables.ocv_V) == pytest.approx(np.mean(v0), rel=1e-12)
        assert "non-decreasing" in tables.source
    assert np.all(np.diff(tables.ocv_V) >= 0)
    r = 0.5 * (np.asarray(look["r_int_charge_ohm"]) + np.asarray(look["r_int_discharge_ohm"]))
    np.testing.assert_allclose(tables.resistance_ohm, r, rtol=1e-12)
    low, high = model.network_.scalers[SOC_COLUMN]
    assert low <= tables.soc[0] and tables.soc[-1] <= high


def _power_profile(n, amplitude_W=60e3, seed=0):
    """Pulses of both signs with rests, about zero mean."""
    rng = np.random.default_rng(seed)
    levels = rng.choice([-1.0, -0.5, 0.0, 0.4, 1.0], size=n // 50 + 1) * amplitude_W
    return np.repeat(levels, 50)[:n]


def _drive(pack, power_W):
    """The plant's calls per step; returns current, voltage, SoC and temperature per step
    (SoC and temperature after it; ``temperature_before`` the cell's input of the step)."""
    state = pack.initial_state()
    out = {k: np.empty(power_W.size) for k in ("current", "voltage", "soc", "t_before", "t")}
    for k, p in enumerate(power_W):
        current, ok = pack.current_for_power_A(state, float(p))
        assert ok
        out["current"][k] = current
        out["voltage"][k] = pack.voltage_V(state, current)
        out["t_before"][k] = state.temperature_degC
        state = pack.step(state, current, DT)
        out["soc"][k], out["t"][k] = state
    return out


def test_pack_of_identical_cells_is_n_series_times_the_cell_models_free_run(model):
    params = BatteryParameters()
    pack = LmnPack(params, model)
    run = _drive(pack, _power_profile(3000))
    cell = pd.DataFrame(
        {
            "time_s": np.arange(run["current"].size) * DT,
            "current_A": run["current"] / params.n_parallel,
            "temperature_degC": run["t_before"],
            "soc": run["soc"],  # the start SoC: after the first step, as coulomb_count has it
        }
    )
    expected = params.n_series * model.simulate(cell, np.zeros(model.warmup_samples))
    np.testing.assert_allclose(run["voltage"], expected, rtol=0, atol=1e-8)
    # the requested power is met up to the validities' change within a step
    requested = _power_profile(3000)
    delivered = -run["voltage"] * run["current"]
    assert np.max(np.abs(delivered - requested)) < 1e-4 * np.max(np.abs(requested))


def test_soc_follows_coulomb_counting_of_the_pack_current(model):
    params = BatteryParameters()
    pack = LmnPack(params, model)
    run = _drive(pack, _power_profile(2000, seed=3))
    i = run["current"]
    eta = np.where(i > 0, model.coulombic_efficiency_, 1.0)
    capacity_As = params.n_parallel * model.capacity_Ah_ * 3600.0
    expected = params.initial_soc + np.cumsum(eta * i * DT) / capacity_As  # eq. 4.11/4.19
    np.testing.assert_allclose(run["soc"], expected, rtol=0, atol=1e-12)
    assert pack.capacity_Ah == pytest.approx(params.n_parallel * model.capacity_Ah_)


def test_energy_balance_terminal_equals_chemical_plus_heat(model):
    # a strong heat transfer keeps the cells at ambient, so V0(SoC) holds at one temperature
    params = replace(BatteryParameters(), cell_heat_transfer_W_K=1e4)
    pack = LmnPack(params, model)
    power = _power_profile(3000, seed=5)
    run = _drive(pack, power)
    n_cells = params.n_series * params.n_parallel
    terminal_J = float(np.sum(run["voltage"] * run["current"]) * DT)  # into the pack
    soc = np.linspace(params.initial_soc, run["soc"][-1], 2001)
    v0 = np.mean([steady_state(model, soc, 25.0, b)["voltage_V"] for b in (1.0, -1.0)], axis=0)
    chemical_J = n_cells * model.capacity_Ah_ * 3600.0 * float(np.trapezoid(v0, soc))
    t_before = run["t_before"]
    stored = params.cell_heat_capacity_J_K * (run["t"][-1] - params.initial_degC)
    to_ambient = params.cell_heat_transfer_W_K * float(np.sum(t_before - params.ambient_degC)) * DT
    heat_J = n_cells * (stored + to_ambient)  # eq. 2.24 summed over the run
    throughput_J = float(np.sum(np.abs(run["voltage"] * run["current"])) * DT)
    assert heat_J > 0.0  # the cells dissipate
    assert terminal_J == pytest.approx(chemical_J + heat_J, abs=1e-4 * throughput_J)


def test_equal_classes_equal_one_class_and_the_spread_acts_per_class(model):
    params = BatteryParameters()
    power = _power_profile(600, seed=7)
    one = _drive(LmnPack(params, model), power)
    split = _drive(LmnPack(params, model, (CellClass(100), CellClass(92))), power)
    np.testing.assert_allclose(split["voltage"], one["voltage"], rtol=1e-12)
    spread = LmnPack(
        params, model, (CellClass(96), CellClass(96, capacity_factor=0.9, resistance_factor=1.3))
    )
    run = _drive(spread, power)
    strong, weak = spread.cells
    q0 = model.capacity_Ah_
    moved = np.sum(np.where(run["current"] > 0, model.coulombic_efficiency_, 1.0) * run["current"])
    moved_Ah = moved * DT / 3600.0 / params.n_parallel
    assert strong.soc - params.initial_soc == pytest.approx(moved_Ah / q0, rel=1e-9)
    assert weak.soc - params.initial_soc == pytest.approx(moved_Ah / (0.9 * q0), rel=1e-9)
    assert weak.temperature_degC > strong.temperature_degC  # more resistance, more heat


def test_connection_resistance_adds_r_i_to_the_voltage(model):
    params = BatteryParameters()
    plain = LmnPack(params, model)
    with_r = LmnPack(params, model, connection_resistance_ohm=0.05)
    state = plain.initial_state()
    assert with_r.voltage_V(state, -80.0) == pytest.approx(plain.voltage_V(state, -80.0) - 4.0)
    # the controllers know the connections too: their V_0 + R I drops by the same R_conn I
    controllers = with_r.controller_pack, plain.controller_pack
    v = [pack.voltage_V(pack.initial_state(), -80.0) for pack in controllers]
    assert v[0] == pytest.approx(v[1] - 4.0, rel=1e-12)
    assert "connection resistance 0.05" in with_r.cell.source


def test_a_foreign_state_restarts_the_cells_at_rest(model):
    pack = LmnPack(BatteryParameters(), model)
    state = pack.initial_state()
    for _ in range(200):
        state = pack.step(state, -100.0, DT)
    polarised = pack.voltage_V(state, 0.0)
    fresh = type(state)(state.soc, state.temperature_degC + 1e-9)  # not what the pack produced
    assert pack.voltage_V(fresh, 0.0) > polarised + 0.5  # the polarisation is gone
    assert all(v == 0.0 for v in pack.cells[0].lowpass_A)


def test_a_restored_snapshot_continues_the_cells_exactly(model):
    import json

    params = BatteryParameters()
    classes = (CellClass(96), CellClass(96, capacity_factor=0.9, resistance_factor=1.3))
    pack = LmnPack(params, model, classes)
    state = pack.initial_state()
    for _ in range(300):
        state = pack.step(state, -120.0, DT)
    saved = json.loads(json.dumps(pack.snapshot()))  # as a repetition record stores it
    expected = [pack.voltage_V(state, 40.0)]
    for _ in range(50):
        state = pack.step(state, 40.0, DT)
        expected.append(pack.voltage_V(state, 40.0))
    other = LmnPack(params, model, classes)  # a new process: cells at rest
    other.initial_state()
    other.restore(saved)
    resumed = type(state)(*saved["pack_state"])
    got = [other.voltage_V(resumed, 40.0)]
    for _ in range(50):
        resumed = other.step(resumed, 40.0, DT)
        got.append(other.voltage_V(resumed, 40.0))
    assert got == expected and resumed == state  # bit for bit
    with pytest.raises(
        ValueError, match=r"pack snapshot: soc has shape \(2,\), this pack's \(1,\)"
    ):
        LmnPack(params, model).restore(saved)
    with pytest.raises(ValueError, match=r"pack snapshot: expected the fields"):
        other.restore({"soc": [0.5, 0.5]})


def test_pack_is_refused_with_a_mismatched_class_count_and_a_wrong_step(model):
    with pytest.raises(ValueError, match=r"add up to 100, expected the pack's battery\.n_series"):
        LmnPack(BatteryParameters(), model, (CellClass(100),))
    pack = LmnPack(BatteryParameters(), model)
    with pytest.raises(ValueError, match=r"steps by 0\.01 s"):
        pack.step(pack.initial_state(), 0.0, 0.1)


def test_controller_pack_is_the_series_resistance_model_of_the_tables(model):
    pack = LmnPack(BatteryParameters(), model)
    assert isinstance(pack.controller_pack, EquivalentCircuitPack)
    assert pack.controller_pack.cell is pack.cell


def test_the_compiled_pack_step_equals_the_streaming_cells_class_by_class(model):
    """The pack's compiled step against :class:`StreamingCell` stepped per class in Python
    (the reference: the same equations one call at a time), with a spread and R_conn."""
    from nrmm.powertrain.lmn_cell_step import StreamingCell

    classes = (CellClass(100, 1.0, 1.0), CellClass(60, 0.93, 1.2), CellClass(32, 1.05, 0.85))
    params = BatteryParameters()
    pack = LmnPack(params, model, classes, connection_resistance_ohm=0.02, dt_s=DT)
    cell = StreamingCell(model)
    n_p, cap = float(params.n_parallel), cell.capacity_Ah
    cells = [cell.at_rest(params.initial_soc, params.initial_degC) for _ in classes]
    state = pack.initial_state()
    rng = np.random.default_rng(5)
    for current in np.concatenate([rng.normal(0.0, 60.0, 300), np.zeros(50), [150.0] * 30]):
        i_cell = current / n_p
        a_ref, b_ref, g_ref = 0.0, 0.02, 0.0  # A, B from R_conn, G
        for c, k in zip(cells, classes, strict=True):
            a, r, g = cell.affine_voltage(c, DT, cap * k.capacity_factor, k.resistance_factor,
                                          current > 0.0)  # fmt: skip
            a_ref, b_ref = a_ref + k.n_series * a, b_ref + k.n_series * r / n_p
            g_ref += k.n_series * g
        expected = (a_ref, b_ref, g_ref)
        assert pack.affine_voltage(state, current > 0.0) == pytest.approx(expected, 1e-12)
        v_ref, heat_ref, stepped = 0.02 * current, 0.0, []
        for c, k in zip(cells, classes, strict=True):
            new, v = cell.advance(c, i_cell, DT, cap * k.capacity_factor, k.resistance_factor)
            eta = cell.coulombic_efficiency if i_cell > 0.0 else 1.0
            v0 = cell.open_circuit_voltage_V(c.soc, c.temperature_degC)
            q = v * i_cell - v0 * eta * i_cell
            v_ref, heat_ref = v_ref + k.n_series * v, heat_ref + k.n_series * q * n_p
            flow = params.cell_heat_transfer_W_K * (params.ambient_degC - c.temperature_degC) + q
            t = c.temperature_degC + DT * flow / params.cell_heat_capacity_J_K
            stepped.append(new._replace(temperature_degC=t))
        assert pack.voltage_V(state, current) == pytest.approx(v_ref, rel=1e-12)
        assert pack.heat_W(state, current) == pytest.approx(
            heat_ref + 0.02 * current**2, rel=1e-9, abs=1e-9
        )
        state = pack.step(state, current, DT)
        cells = stepped
        for got, want in zip(pack.cells, cells, strict=True):
            assert got.soc == pytest.approx(want.soc, rel=1e-12)
            assert got.temperature_degC == pytest.approx(want.temperature_degC, rel=1e-12)
            assert got.hysteresis == want.hysteresis
            np.testing.assert_allclose(got.lowpass_A, want.lowpass_A, rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize("g", [0.0, 0.4, 2.0, -0.3])
def test_current_for_power_solves_the_asinh_voltage_against_brentq(g):
    """``pack_current_for_power`` against a bracketed root of ``−I V(I) = P`` (scipy's brentq
    on the branch nearer zero) and the maximum discharge power found on a fine grid."""
    from scipy.optimize import brentq

    from nrmm.powertrain.lmn_pack_kernel import pack_current_for_power

    a, b, n_p, scale = 620.0, 0.35, 2.0, 2.5

    def voltage(i):
        return a + b * i + g * scale * np.arcsinh(i / (n_p * scale))

    x = np.linspace(0.0, a / (2.0 * (b + min(g, 0.0) / n_p)), 200001)
    power_max = float(np.max(x * voltage(-x)))
    for power in (-4e5, -5e4, -1.0, 0.0, 1.0, 3e4, 0.6 * power_max, 0.999 * power_max):
        current, ok = pack_current_for_power(a, b, g, n_p, scale, power)
        assert ok
        if power == 0.0:
            assert current == 0.0
            continue
        x_top = x[np.argmax(x * voltage(-x))]
        lo, hi = (-x_top, 0.0) if power > 0.0 else (0.0, 1e5)
        expected = brentq(lambda i, p=power: -i * voltage(i) - p, lo, hi, xtol=1e-12)
        assert current == pytest.approx(expected, rel=1e-9, abs=1e-9)
    current, ok = pack_current_for_power(a, b, g, n_p, scale, 1.01 * power_max)
    assert not ok
    assert -current * voltage(current) == pytest.approx(power_max, rel=1e-6)
