import numpy as np
import pytest

from nrmm.lab import VirtualCell, VoltageLimitError


@pytest.mark.slow
def test_discharge_lowers_charge_and_voltage_and_charge_raises_them():
    cell = VirtualCell(initial_soc=0.5)
    current = np.concatenate([np.zeros(100), np.full(500, -8.8), np.zeros(100), np.full(500, 8.8)])
    frame = cell.apply_current(current, 0.01)
    v, q = frame.voltage_V.to_numpy(), frame.charge_As.to_numpy()
    assert v[599] < v[99] and q[599] < q[99]  # discharge (our sign: negative current)
    assert v[-1] > v[699] and q[-1] > q[699]  # charge


@pytest.mark.slow
def test_step_profile_keeps_its_charge():
    cell = VirtualCell(initial_soc=0.5)
    current = np.repeat([0.0, -44.0, 0.0, 22.0, -13.2, 0.0], 300)
    start = VirtualCell(initial_soc=0.5)  # same start, to read the initial charge state
    frame = cell.apply_current(current, 0.01, interpolation="step")
    q0 = start.apply_current(np.zeros(2), 0.01).charge_As.iloc[0]
    # sample k holds over the interval that ends at it: the first row has its sample's charge
    assert frame.charge_As.iloc[-1] - q0 == pytest.approx(current.sum() * 0.01, abs=0.02)
    assert frame.attrs["interpolation"] == "step"
    assert frame.attrs["charge_error_Ah"] < 1e-5
    assert frame.time_s.to_numpy() == pytest.approx(0.01 * np.arange(1, current.size + 1))


@pytest.mark.slow
def test_profile_beyond_the_cell_is_stopped_with_the_partial_record():
    cell = VirtualCell(initial_soc=0.05)
    with pytest.raises(VoltageLimitError, match="voltage limit reached") as info:
        cell.apply_current(np.full(20000, -88.0), 0.01)
    partial = info.value.partial
    assert 0 < len(partial) < 20000
    assert partial.voltage_V.min() > 1.85


@pytest.mark.slow
def test_bad_profiles_are_refused():
    cell = VirtualCell()
    with pytest.raises(ValueError, match="1-D profile"):
        cell.apply_current(np.zeros((2, 2)), 0.01)
    with pytest.raises(ValueError, match="finite"):
        cell.apply_current(np.array([0.0, np.nan]), 0.01)
    with pytest.raises(ValueError, match="interpolation"):
        cell.apply_current(np.zeros(3), 0.01, interpolation="cubic")
    with pytest.raises(ValueError, match="ambient_degC"):
        cell.apply_current(np.zeros(3), 0.01, ambient_degC=300.0)


@pytest.mark.slow
def test_hysteresis_rest_voltage_after_charge_exceeds_after_discharge():
    after_charge = VirtualCell(initial_soc=0.5)
    after_charge.run_protocol(["Discharge at 1C for 720 seconds", "Charge at 1C for 360 seconds"])
    up = after_charge.run_protocol(["Rest for 1800 seconds"]).voltage_V.iloc[-1]
    after_discharge = VirtualCell(initial_soc=0.5)
    after_discharge.run_protocol(
        ["Charge at 1C for 720 seconds", "Discharge at 1C for 1080 seconds"]
    )
    down = after_discharge.run_protocol(["Rest for 1800 seconds"]).voltage_V.iloc[-1]
    # both end at SoC 0.4 (0.5 - 0.2 + 0.1 and 0.5 + 0.2 - 0.3), one from below, one from above
    assert up - down == pytest.approx(0.030, abs=0.008)  # twice the 15 mV half-gap
