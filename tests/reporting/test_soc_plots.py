"""SoC plots write a figure and refuse empty input."""

from __future__ import annotations

import numpy as np
import pytest

from nrmm.reporting.soc_plots import plot_soc_runs


@pytest.mark.slow
def test_plot_soc_runs_writes_png(tmp_path):
    t = np.linspace(0.0, 3600.0, 50)
    ref = 1.0 - t / 7200.0
    panel = {"title": "x", "time_s": t, "soc_reference": ref, "estimates": {"a": ref + 0.01}}
    fig = plot_soc_runs([panel], tmp_path / "soc.png")
    assert (tmp_path / "soc.png").stat().st_size > 0
    assert len(fig.axes) == 2
    with pytest.raises(ValueError, match="at least one panel"):
        plot_soc_runs([])
