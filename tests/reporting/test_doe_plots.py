"""The DoE plots draw what they are given and refuse tables that do not match the design."""

import numpy as np
import pandas as pd
import pytest

from nrmm.reporting.doe_plots import plot_excitation_temperatures


def _design(n: int) -> pd.DataFrame:
    t = np.arange(n) * 0.01
    current = np.sin(t)
    return pd.DataFrame(
        {"time_s": t, "current_A": current, "lower_A": current - 1, "upper_A": current + 1}
    )


def _measured(n: int, offset: float) -> pd.DataFrame:
    return pd.DataFrame({"voltage_V": np.full(n, 3.3 + offset), "soc": np.linspace(0.9, 0.1, n)})


@pytest.mark.slow
def test_excitation_temperatures_one_line_per_temperature(tmp_path):
    design = _design(500)
    path = tmp_path / "fig34.png"
    fig = plot_excitation_temperatures(
        {"12.5 °C": _measured(500, 0.0), "35 °C": _measured(500, 0.1)}, design, path
    )
    ax_v, ax_i, ax_s = fig.axes
    assert len(ax_v.lines) == 2 and len(ax_s.lines) == 2
    np.testing.assert_allclose(ax_v.lines[1].get_ydata(), 3.4)
    assert len(ax_i.lines) == 3  # upper, lower, current
    assert path.stat().st_size > 0


@pytest.mark.slow
def test_excitation_temperatures_rejects_other_lengths():
    with pytest.raises(ValueError, match="'35 °C' has 499 samples"):
        plot_excitation_temperatures({"35 °C": _measured(499, 0.0)}, _design(500))
