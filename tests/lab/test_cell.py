import numpy as np
import pytest

from nrmm.lab import LfpCellConfig, VirtualCell
from nrmm.lab.cell import draw_cell_variations, parameter_values, total_heat_capacity_J_K


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"capacity_Ah": -1.0}, "capacity_Ah: expected a positive"),
        ({"hysteresis_half_gap_V": 0.5}, "hysteresis_half_gap_V"),
        ({"model": "spm"}, "model: expected one of"),
        ({"lower_voltage_V": 3.7}, "lower_voltage_V < upper_voltage_V"),
        ({"contact_resistance_ohm": -0.1}, "contact_resistance_ohm"),
    ],
)
def test_bad_configuration_is_refused(kwargs, match):
    with pytest.raises(ValueError, match=match):
        LfpCellConfig(**kwargs)


@pytest.mark.slow
def test_thermal_parameters_reach_pybamm():
    values = parameter_values(LfpCellConfig())
    assert total_heat_capacity_J_K(values) == pytest.approx(833.34)
    area = float(values["Cell cooling surface area [m2]"])
    assert float(values["Total heat transfer coefficient [W.m-2.K-1]"]) * area == pytest.approx(
        3.686
    )


@pytest.mark.slow
def test_cell_cools_with_the_lumped_time_constant():
    # A cell at 35 degC in a 25 degC chamber at rest: T = 25 + 10 exp(-t h / C), tau = C / h.
    cell = VirtualCell(initial_soc=0.5, ambient_degC=35.0)
    frame = cell.apply_current(np.zeros(600), 1.0, ambient_degC=25.0)
    t = frame.time_s.to_numpy() - frame.time_s.iloc[0] + 1.0
    expected = 25.0 + 10.0 * np.exp(-t * 3.686 / 833.34)
    assert frame.temperature_degC.to_numpy() == pytest.approx(expected, abs=0.02)


def test_cell_variations_are_seeded():
    a = draw_cell_variations(5, seed=3)
    b = draw_cell_variations(5, seed=3)
    c = draw_cell_variations(5, seed=4)
    assert a == b and a != c
    factors = [cfg.capacity_factor for cfg in draw_cell_variations(400, seed=1, capacity_sd=0.02)]
    assert np.mean(factors) == pytest.approx(1.0, abs=0.005)
    assert np.std(factors) == pytest.approx(0.02, rel=0.15)
    with pytest.raises(ValueError, match="n_cells"):
        draw_cell_variations(0, seed=1)
