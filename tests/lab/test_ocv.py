import numpy as np
import pytest

from nrmm.lab import ProcedureConfig, VirtualCell
from nrmm.lab.cell import LfpCellConfig
from nrmm.lab.ocv import electrode_stoichiometries, true_ocv
from nrmm.lab.procedure import full_charge_steps


@pytest.mark.slow
def test_true_ocv_is_the_rest_voltage_after_a_long_rest(check):
    # independent route: PyBaMM's own transient relaxed for 2 h at SoC 0.5 (discharge branch)
    cell = VirtualCell(initial_soc=0.5)
    cell.run_protocol(full_charge_steps(LfpCellConfig(), ProcedureConfig()))
    seconds = 0.5 * check.capacity_Ah / 4.4 * 3600.0
    rest = cell.run_protocol([f"Discharge at 1C for {seconds} seconds", "Rest for 7200 seconds"])
    assert rest.voltage_V.iloc[-1] == pytest.approx(
        true_ocv(0.5, check.capacity_Ah, "discharge")[0], abs=1e-3
    )


@pytest.mark.slow
def test_branches_and_inventory():
    soc = np.linspace(0.1, 0.9, 9)
    up, down, mean = (true_ocv(soc, 4.31, b) for b in ("charge", "discharge", None))
    assert up - down == pytest.approx(np.full(9, 0.030))
    assert mean == pytest.approx((up + down) / 2)
    assert np.all(np.diff(mean) > 0)  # OCV rises with SoC
    x, y = electrode_stoichiometries(soc, 4.31)
    assert np.all(np.diff(x) > 0) and np.all(np.diff(y) < 0)
    with pytest.raises(ValueError, match="branch"):
        true_ocv(0.5, 4.31, "up")
    with pytest.raises(ValueError, match="beyond the electrodes"):
        true_ocv(-2.0, 4.31)
