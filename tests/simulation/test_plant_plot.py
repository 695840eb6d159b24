"""The BSFC operating-point plot renders a run (smoke test, no pixels compared)."""

import pytest

from nrmm.cycles import reference_cycle
from nrmm.powertrain import ConventionalPlant
from nrmm.reporting.plant_plots import plot_bsfc_operating_points
from nrmm.simulation import ConventionalStrategy, simulate


@pytest.mark.slow
def test_bsfc_plot_writes_a_figure(tmp_path):
    plant = ConventionalPlant()
    result = simulate(reference_cycle(1), ConventionalStrategy(), plant)
    fig = plot_bsfc_operating_points(plant.engine, {"ref 1": result.table}, tmp_path / "b.png")
    assert (tmp_path / "b.png").stat().st_size > 10_000
    assert len(fig.axes[0].collections) >= 2  # contours + the scatter
