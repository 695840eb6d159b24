import numpy as np
import pytest

from nrmm.lab import ProcedureConfig, Signal, VirtualCell, measure
from nrmm.lab.cell import LfpCellConfig
from nrmm.lab.procedure import full_charge_steps
from nrmm.signals import validate_measurement


@pytest.mark.slow
def test_capacity_check_agrees_with_an_independent_constant_current_discharge(check):
    cell = VirtualCell(initial_soc=0.5)
    cell.run_protocol(full_charge_steps(LfpCellConfig(), ProcedureConfig()))
    frame = cell.run_protocol(["Discharge at 1C until 2.0 V"])
    independent_Ah = -frame.attrs["step_charge_As"][0] / 3600.0
    assert check.capacity_Ah == pytest.approx(independent_Ah, rel=0.01)
    assert check.rates_C[0] == 4.0 and check.rates_C[-1] == 1.0 and len(check.rates_C) == 8
    # PyBaMM's cell has no side reactions: every cycle gives back what it took
    assert np.asarray(check.charge_efficiency) == pytest.approx(1.0, abs=2e-3)


@pytest.mark.slow
def test_power_cell_rate_capability(check):
    cell = VirtualCell(initial_soc=0.5)
    cell.run_protocol(full_charge_steps(LfpCellConfig(), ProcedureConfig()))
    frame = cell.run_protocol(["Discharge at 10C until 2.0 V"])
    assert -frame.attrs["step_charge_As"][0] / 3600.0 >= 0.8 * check.capacity_Ah


@pytest.mark.slow
def test_measure_gives_a_valid_table_with_coulomb_counted_soc(check):
    current = np.concatenate([np.full(3000, -22.0), np.zeros(1000), np.full(2000, 11.0)])
    signal = Signal("test", 0.01, current, initial_soc=0.7)
    table = measure(signal, check.capacity_Ah, temperature_degC=20.0, seed=1)
    validate_measurement(table)
    assert table.time_s.to_numpy() == pytest.approx(0.01 * np.arange(current.size))
    assert table.attrs["capacity_Ah"] == check.capacity_Ah
    assert table.soc.iloc[0] == pytest.approx(0.7, abs=0.002)
    expected = 0.7 + np.cumsum(current) * 0.01 / 3600.0 / check.capacity_Ah
    assert table.soc.to_numpy() == pytest.approx(expected, abs=0.002)
    assert (table.ambient_degC == 20.0).all()
    assert table.temperature_degC.max() - 20.0 < 2.0  # stays near the chamber


@pytest.mark.slow
def test_coulomb_counted_soc_matches_the_charge_the_cell_still_holds(check):
    # Independent route to the reference SoC: after a profile, discharge the cell at 1C to the
    # lower limit; what comes out must be soc * capacity (the capacity check's 1C capacity).
    cell = VirtualCell(initial_soc=0.5)
    cell.run_protocol(full_charge_steps(LfpCellConfig(), ProcedureConfig()))
    rng = np.random.default_rng(7)
    current = np.repeat(rng.uniform(-40.0, 10.0, 120), 100)  # 120 s, net discharge
    cell.apply_current(current, 0.01)
    counted = 1.0 + np.sum(current) * 0.01 / 3600.0 / check.capacity_Ah
    cell.run_protocol(["Rest for 1800 seconds"])
    remaining_As = -cell.run_protocol(["Discharge at 1C until 2.0 V"]).attrs["step_charge_As"][0]
    assert counted < 0.95
    assert remaining_As / 3600.0 / check.capacity_Ah == pytest.approx(counted, abs=0.01)
