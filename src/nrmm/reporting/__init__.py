"""Plots and tables for people (matplotlib is imported inside the plotting functions).

* ``build_report``: ``nrmm simulate`` output folders -> comparison report
* ``read_result_folder``: one output folder -> :class:`ResultFolder`
* ``ResultFolder``: a run's label, summary (g, l, rpm, kW, SoC) and table
* ``compare``: runs -> one row each, changes against the first (fraction)
* ``run_demo_report``: the ``nrmm demo`` report (virtual lab run length in s)
* ``plot_measurement``: a measurement table: voltage (V), current (A), °C, SoC (0-1)
* ``plot_validation``: measured vs simulated voltage (V) and the error (mV)
* ``plot_lookup_tables``: R_int (Ω) and V_0 (V) lookup tables over SoC and temperature
* ``plot_soc_runs``: estimated vs reference SoC (0-1) and the errors (%)
* ``plot_optimal_excitation``: voltage (V), current with its bounds (A) and SoC over time (s)
* ``plot_bsfc_operating_points``: operating points on the engine's BSFC map (g/kWh, rpm, N·m)
* ``plot_peak_event``: speed, ICE and ISG torque (N·m), load (W) through a load peak
* ``plot_convergence``: slave trajectories (ω rad/s, T_ice, T_isg N·m) from a start
* ``plot_cycle_change``: cycle detection (load W, true vs detected period s)
* ``plot_horizon_rmse``: forecast RMSE of the load (W) over the prediction offset (s)

>>> from nrmm.reporting import ResultFolder, compare
>>> fields = {"fuel_g": 200.0, "fuel_l": 0.24, "nox_g": 20.0, "soot_g": 0.3,
...           "co_g": 1.0, "hc_g": 0.7}  # g and l per cycle
>>> runs = [ResultFolder("conventional", fields, None),
...         ResultFolder("hybrid", {**fields, "fuel_g": 180.0}, None)]
>>> round(float(compare(runs)["fuel_g_change"].iloc[1]), 6)  # fraction of the first run
-0.1
"""

from nrmm.reporting.battery_plots import plot_lookup_tables, plot_validation
from nrmm.reporting.control_plots import plot_convergence, plot_peak_event
from nrmm.reporting.cycle_detection_plots import plot_cycle_change, plot_horizon_rmse
from nrmm.reporting.demo import run_demo_report
from nrmm.reporting.doe_plots import plot_optimal_excitation
from nrmm.reporting.lab_plots import plot_measurement
from nrmm.reporting.plant_plots import plot_bsfc_operating_points
from nrmm.reporting.report import ResultFolder, build_report, compare, read_result_folder
from nrmm.reporting.soc_plots import plot_soc_runs

__all__ = [
    "ResultFolder",
    "build_report",
    "compare",
    "plot_bsfc_operating_points",
    "plot_convergence",
    "plot_cycle_change",
    "plot_horizon_rmse",
    "plot_lookup_tables",
    "plot_measurement",
    "plot_optimal_excitation",
    "plot_peak_event",
    "plot_soc_runs",
    "plot_validation",
    "read_result_folder",
    "run_demo_report",
]
