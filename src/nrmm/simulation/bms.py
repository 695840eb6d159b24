"""The onboard BMS in the closed loop: sensors, an SoC estimator, and what the EMS is told.

Per 10 ms step the runner hands the BMS the observation it built from the plant's true state;
:meth:`OnboardBms.observe` reads the pack's current, voltage and temperature through the
sensor model (:mod:`nrmm.simulation.sensors`), steps the SoC estimator (any
:class:`~nrmm.battery.estimation.base.SocEstimator`) on the measured signals and returns the
observation the EMS sees: the **estimated** SoC and the measured current, voltage and
temperature (a dropped sample holds the last valid reading). The true SoC stays in the
results table (column ``soc``) and the fuel's ΔSoC correction uses it.

At key-on, before the run, the BMS can calibrate the current sensor's zero (the usual practice:
the contactors are open, the true current is zero): it averages ``current_zero_calibration_s``
of readings and subtracts the mean from every reading of the run. The calibration removes the
constant offset up to the noise's average over the calibration (σ/√n); the gain error stays.

The estimator works on one average cell (``estimator_level = "cell"``: current / n_p,
voltage / n_s, the cell model as identified) or on the whole pack (``"pack"``: the model
scaled to n_s × n_p cells). A cell model is of a bare cell, so the BMS first takes the drop
over the pack's known connection resistance off the measured voltage (``V − R_conn I``, module
model Σ2); only the EKF on the pack's own cell tables, which carry that resistance already,
reads the terminal voltage as it is.

Estimators (``soc_source`` of the machine file's ``[bms]`` or ``nrmm simulate --soc-source``):

* ``ekf``: on an ECM plant pack :class:`~nrmm.battery.estimation.ekf.EkfSocEstimator` on an
  ``ecm2rc`` model, from the ``model_file`` named in the machine file, or, without one, built
  from **the pack's own cell tables** (:func:`ecm_from_cell_tables`: OCV(SoC) and R(SoC, ϑ) as
  the series resistance ``R_0``, no RC branches), which is then the controllers' and the plant's
  model too. On an LMN plant pack (``battery.pack_model = "lmn"``) without a ``model_file``:
  :class:`~nrmm.simulation.lmn_ekf.LmnEkfSocEstimator` on **the cell model the machine file
  names** (``battery.cell_model_file``), with the capacity it states; the series-resistance
  tables extracted from it (the controllers' model) lose the SoC on the flat LFP plateau, where
  their monotone OCV is flat and their steady-state R_int overstates a pulse's voltage drop;
* ``coulomb``: :class:`~nrmm.battery.estimation.coulomb.CoulombCounter` (eq. 2.33) on the plant
  cells' capacity and coulombic efficiency (an LMN pack's: its cell model's);
* ``fuzzy``: the fuzzy observer on an LMN model file (``model_file``; on an LMN plant without
  one: the plant's cell model), at the model's sampling rate, which must be the loop's.

An explicit ``model_file`` wins; if its capacity differs from the plant cells' by more than
0.5 %, :func:`make_estimator` warns (:class:`BmsModelMismatchWarning`), naming both fields.
"""

from __future__ import annotations

import math
from typing import Any, cast

import numpy as np

from nrmm.battery.estimation.base import SocEstimator
from nrmm.control.base import Observation
from nrmm.powertrain.bms_parameters import BmsParameters
from nrmm.powertrain.pack import CellTables
from nrmm.powertrain.parameters import BatteryParameters
from nrmm.simulation.sensors import PackSensors

__all__ = [
    "BmsModelMismatchWarning",
    "OnboardBms",
    "check_capacity",
    "ecm_from_cell_tables",
    "make_bms",
    "make_estimator",
    "plant_cell_capacity_Ah",
    "plant_cell_model",
]

# the series-resistance ECM has no RC branches; the EKF still needs positive time constants
_UNUSED_TAU_S = (1.0, 10.0)


def ecm_from_cell_tables(
    cell: CellTables, capacity_Ah: float, coulombic_efficiency: float, dt_s: float
) -> Any:
    """An ``ecm2rc`` model equal to the pack's series-resistance cell model (R_1 = R_2 = 0).

    The OCV and resistance tables are put on one SoC grid (the union of both tables' SoC
    nodes) × the resistance's temperature nodes. Both tables are piecewise (bi)linear on their
    own grids, so on the refined grid the bilinear interpolation of the EKF reproduces them
    exactly, and the EKF's held resistance outside the grid equals the plant's edge clamping.
    """
    from nrmm.battery.models.ecm import Ecm2RcModel
    from nrmm.powertrain.maps import Curve, GridMap

    soc = np.union1d(np.asarray(cell.soc, float), np.asarray(cell.resistance_soc, float))
    temperature = np.asarray(cell.resistance_temperature_degC, float)
    ocv = Curve(np.asarray(cell.soc), np.asarray(cell.ocv_V))(soc)
    resistance = GridMap(
        np.asarray(cell.resistance_soc), temperature, np.asarray(cell.resistance_ohm)
    )
    s_grid, t_grid = np.meshgrid(soc, temperature, indexing="ij")
    zeros = np.zeros_like(s_grid)
    return Ecm2RcModel.from_parameters(
        {
            "dt_s": dt_s,
            "capacity_Ah": capacity_Ah,
            "coulombic_efficiency": coulombic_efficiency,
            "current_delay": 0,
            "soc_grid": soc.tolist(),
            "temperature_grid_degC": temperature.tolist(),
            "tau1_s": _UNUSED_TAU_S[0],
            "tau2_s": _UNUSED_TAU_S[1],
            "ocv_V": np.repeat(ocv[:, None], temperature.size, axis=1).tolist(),
            "r0_ohm": resistance(s_grid, t_grid).tolist(),
            "r1_ohm": zeros.tolist(),
            "r2_ohm": zeros.tolist(),
            "fit_info": {"source": f"pack cell tables: {cell.source}"},
        }
    )


def _ecm_for_loop(model: Any, dt_s: float, n_series: int, n_parallel: int) -> Any:
    """An ``ecm2rc`` model at the loop's step, scaled to ``n_series`` × ``n_parallel`` cells.

    The time constants are continuous-time, so only the sampling step and the dead time (in
    samples) change with ``dt_s``; a pack of identical cells has n_s times the voltage and
    n_s / n_p times the resistance of one cell and n_p times its capacity.
    """
    from nrmm.battery.models.ecm import Ecm2RcModel

    p = model.parameters()
    delay_s = p["current_delay"] * p["dt_s"]
    r_scale = n_series / n_parallel
    p.update(
        dt_s=dt_s,
        current_delay=round(delay_s / dt_s),
        capacity_Ah=p["capacity_Ah"] * n_parallel,
        ocv_V=(np.asarray(p["ocv_V"]) * n_series).tolist(),
        **{n: (np.asarray(p[n]) * r_scale).tolist() for n in ("r0_ohm", "r1_ohm", "r2_ohm")},
    )
    return Ecm2RcModel.from_parameters(p)


def _load_model_file(path: str, kind: str, soc_source: str) -> Any:
    from nrmm.battery.models.io import load_model

    model = load_model(path)
    if getattr(model, "kind", None) != kind:
        raise ValueError(
            f"bms.model_file {path}: a {getattr(model, 'kind', '?')} model; "
            f"soc_source {soc_source!r} expects a {kind} model file"
        )
    return model


class BmsModelMismatchWarning(UserWarning):
    """The BMS's estimator counts with another cell capacity than the plant's cells have."""


def plant_cell_model(battery: BatteryParameters) -> Any | None:
    """The LMN cell model of an LMN plant pack (``battery.cell_model_file``), else None."""
    if battery.pack_model != "lmn":
        return None
    from nrmm.powertrain.lmn_pack import cell_model_of

    return cell_model_of(battery)


def plant_cell_capacity_Ah(battery: BatteryParameters) -> tuple[float, str]:
    """The capacity of the plant's cells and the field it comes from."""
    model = plant_cell_model(battery)
    if model is None:
        return battery.cell_capacity_Ah, "battery.cell_capacity_Ah"
    reference = battery.cell_model_file or "the shipped cell model"
    return float(model.capacity_Ah_), f"capacity_Ah of battery.cell_model_file ({reference})"


def check_capacity(capacity_Ah: float, field: str, battery: BatteryParameters) -> None:
    """Warn (:class:`BmsModelMismatchWarning`) when the estimator's cell capacity differs from
    the plant's by more than 0.5 %, naming both fields."""
    plant_Ah, plant_field = plant_cell_capacity_Ah(battery)
    if abs(capacity_Ah / plant_Ah - 1.0) > 0.005:
        import warnings

        warnings.warn(
            f"{field} = {capacity_Ah:.4g} Ah, but the plant's cells have {plant_Ah:.4g} Ah "
            f"({plant_field}): the BMS counts the charge with another capacity than the "
            "plant's cells have",
            BmsModelMismatchWarning,
            stacklevel=3,
        )


def make_estimator(
    bms: BmsParameters, battery: BatteryParameters, cell: CellTables, dt_s: float
) -> SocEstimator:
    """The SoC estimator of ``bms.soc_source`` (not ``true``), at cell or pack level.

    On an LMN plant pack the default model is the plant's cell model (its capacity too);
    an explicit ``bms.model_file`` wins, with a warning if its capacity is not the plant's.
    """
    from nrmm.battery.estimation.coulomb import CoulombCounter

    cell_level = bms.estimator_level == "cell"
    n_s, n_p = (1, 1) if cell_level else (battery.n_series, battery.n_parallel)
    lmn = plant_cell_model(battery)
    capacity_Ah = plant_cell_capacity_Ah(battery)[0]
    if bms.soc_source == "coulomb":
        efficiency = battery.charge_efficiency if lmn is None else lmn.coulombic_efficiency_
        return CoulombCounter(capacity_Ah=capacity_Ah * n_p, coulombic_efficiency=efficiency)
    noise_V = bms.ekf_voltage_noise_V / (battery.n_series if cell_level else 1)
    if bms.soc_source == "ekf" and lmn is not None and not bms.model_file:
        from nrmm.simulation.lmn_ekf import LmnEkfSocEstimator

        return LmnEkfSocEstimator(
            lmn,
            soc_process_noise=bms.ekf_soc_process_noise,
            measurement_noise_V=noise_V,
            initial_soc_sd=bms.initial_soc_sd_percent / 100.0,
            voltage_margin_V=max(1.0, 50.0 * noise_V),
            n_series=n_s,
            n_parallel=n_p,
        )
    if bms.soc_source == "ekf":
        from nrmm.battery.estimation.ekf import EkfSocEstimator

        if bms.model_file:
            cell_model = _load_model_file(bms.model_file, "ecm2rc", "ekf")
            check_capacity(
                float(cell_model.capacity_Ah_), f"capacity_Ah of bms.model_file {bms.model_file}",
                battery,
            )  # fmt: skip
        else:
            cell_model = ecm_from_cell_tables(cell, capacity_Ah, battery.charge_efficiency, dt_s)
        return EkfSocEstimator(
            _ecm_for_loop(cell_model, dt_s, n_s, n_p),
            process_noise=(bms.ekf_soc_process_noise, 1e-4, 1e-4),
            measurement_noise_V=noise_V,
            initial_soc_sd=bms.initial_soc_sd_percent / 100.0,
            voltage_margin_V=max(1.0, 50.0 * noise_V),
        )
    if bms.soc_source == "fuzzy":
        return _fuzzy_observer(bms, battery, lmn, dt_s)
    raise ValueError(f"soc_source {bms.soc_source!r}: no estimator (expected ekf|coulomb|fuzzy)")


def _fuzzy_observer(
    bms: BmsParameters, battery: BatteryParameters, lmn: Any | None, dt_s: float
) -> SocEstimator:
    """The fuzzy observer on ``bms.model_file``, else on the LMN plant's cell model."""
    from nrmm.battery.estimation.fuzzy import FuzzySocObserver

    if bms.estimator_level != "cell" or not (bms.model_file or lmn is not None):
        raise ValueError(
            "soc_source 'fuzzy': expected bms.estimator_level = 'cell' and an LMN cell model: "
            "bms.model_file, or the plant's (battery.pack_model = 'lmn'); or another estimator "
            "(bms.soc_source, --soc-source ekf|coulomb|true)"
        )
    if bms.model_file:
        model = _load_model_file(bms.model_file, "lmn", "fuzzy")
        check_capacity(
            float(model.capacity_Ah_), f"capacity_Ah of bms.model_file {bms.model_file}", battery
        )
        name = f"bms.model_file {bms.model_file}"
    else:
        model, name = lmn, "battery.cell_model_file"
    if abs(float(model.dt_s_) - dt_s) > 1e-9:
        raise ValueError(
            f"soc_source 'fuzzy': the LMN of {name} is sampled at {model.dt_s_} s, the loop at "
            f"{dt_s} s (the observer runs at its model's rate)"
        )
    observer = FuzzySocObserver(model, measurement_noise=bms.fuzzy_measurement_noise)
    return cast(SocEstimator, observer)


class OnboardBms:
    """Sensors + SoC estimator between the plant and the EMS (see the module docstring).

    Parameters
    ----------
    estimator : SocEstimator
    sensors : PackSensors
    n_series, n_parallel : int
        The divisors of voltage and current for a cell-level estimator (1, 1 at pack level).
    dt_s : float
        The loop's step.
    initial_soc_error : float
        The estimator's start guess minus the true initial SoC (fraction).
    name : str
        The ``soc_source`` (stated in the summary).
    zero_calibration_samples : int
        Readings of the current sensor at zero current averaged at key-on (0: none).
    connection_resistance_ohm : float
        The pack's connection resistance whose drop ``R_conn I`` comes off the measured voltage
        before the estimator sees it (0: the estimator's model carries it).
    """

    def __init__(
        self,
        estimator: SocEstimator,
        sensors: PackSensors,
        n_series: int,
        n_parallel: int,
        dt_s: float,
        initial_soc_error: float = 0.0,
        name: str = "",
        zero_calibration_samples: int = 0,
        connection_resistance_ohm: float = 0.0,
    ) -> None:
        if not isinstance(estimator, SocEstimator):
            raise TypeError(f"estimator: expected a SocEstimator, got {type(estimator).__name__}")
        self.estimator, self.sensors, self.name = estimator, sensors, name
        self._ns, self._np = float(n_series), float(n_parallel)
        self.dt_s = float(dt_s)
        self.initial_soc_error = float(initial_soc_error)
        self.zero_calibration_samples = int(zero_calibration_samples)
        self.connection_resistance_ohm = float(connection_resistance_ohm)
        self.current_zero_A = 0.0
        self._step = estimator.step
        self.reset(0.5)

    def reset(self, true_soc0: float) -> None:
        """Start a run whose true initial SoC is ``true_soc0``."""
        self.estimator.reset(true_soc0 + self.initial_soc_error)
        self.current_zero_A = self._calibrate_zero()
        self._first = True
        self._held = (math.nan, math.nan, math.nan)
        self.log: list[tuple[float, float, float, float]] = []

    def resume(self) -> None:
        """Go on from the end of the previous run (the BMS stayed powered): the estimator
        keeps its state and the zero-current calibration holds; only the log starts anew."""
        self.log = []

    def _calibrate_zero(self) -> float:
        """Mean reading of the current sensor at zero current (0 without a calibration)."""
        if self.zero_calibration_samples <= 0:
            return 0.0
        read = self.sensors.current.read
        readings = np.array([read(0.0) for _ in range(self.zero_calibration_samples)])
        valid = readings[np.isfinite(readings)]
        return float(valid.mean()) if valid.size else 0.0

    def observe(self, obs: Observation) -> Observation:
        """The EMS's observation: estimated SoC, measured current, voltage and temperature."""
        i_m, v_m, t_m = self.sensors.read(obs.current_A, obs.voltage_V, obs.battery_degC)
        i_m -= self.current_zero_A
        v_cells = v_m - self.connection_resistance_ohm * i_m
        estimate = self._step(
            i_m / self._np, v_cells / self._ns, t_m, 0.0 if self._first else self.dt_s
        )
        if self._first:  # before any valid reading the BMS reports the first true values
            self._held = (obs.current_A, obs.voltage_V, obs.battery_degC)
            self._first = False
        held_i, held_v, held_t = self._held
        i = i_m if i_m == i_m else held_i  # x == x is False only for NaN (fast path)
        v = v_m if v_m == v_m else held_v
        t = t_m if t_m == t_m else held_t
        self._held = (i, v, t)
        soc = estimate.soc
        self.log.append((soc, i_m, v_m, t_m))
        return obs._replace(soc=soc, current_A=i, voltage_V=v, battery_degC=t)

    def columns(self) -> dict[str, np.ndarray]:
        """The run's estimate and readings, one entry per step (results-table columns)."""
        data = np.array(self.log, dtype=float).reshape(-1, 4)
        return {
            "soc_estimated": data[:, 0],
            "current_measured_A": data[:, 1],
            "voltage_measured_V": data[:, 2],
            "battery_measured_degC": data[:, 3],
        }

    def error_summary(self, true_soc: np.ndarray) -> dict[str, Any]:
        """RMSE and largest absolute error of the estimate against the true SoC (fractions)."""
        estimate = self.columns()["soc_estimated"]
        error = estimate - np.asarray(true_soc, float)
        readings = np.array(self.log, dtype=float).reshape(-1, 4)[:, 1:]
        return {
            "soc_source": self.name,
            "soc_estimation_rmse": float(np.sqrt(np.mean(error**2))),
            "soc_estimation_max_error": float(np.max(np.abs(error))),
            "soc_estimation_final_error": float(error[-1]),
            "sensor_dropouts": int(np.sum(~np.isfinite(readings))),
            "current_zero_calibration_A": self.current_zero_A,
        }


def make_bms(
    bms: BmsParameters,
    battery: BatteryParameters,
    cell: CellTables,
    dt_s: float,
    soc_source: str | None = None,
) -> OnboardBms | None:
    """The onboard BMS of the machine file's ``[bms]`` (None for ``soc_source = "true"``).

    ``soc_source`` overrides the machine file's choice (the ``--soc-source`` option).
    """
    from dataclasses import replace

    if soc_source is not None:
        bms = replace(bms, soc_source=soc_source)
    if bms.soc_source == "true":
        return None
    estimator = make_estimator(bms, battery, cell, dt_s)
    cell_level = bms.estimator_level == "cell"
    on_tables = bms.soc_source == "ekf" and not bms.model_file and battery.pack_model != "lmn"
    return OnboardBms(
        estimator,
        PackSensors(bms.sensors, dt_s, bms.seed),
        battery.n_series if cell_level else 1,
        battery.n_parallel if cell_level else 1,
        dt_s,
        initial_soc_error=bms.initial_soc_error_percent / 100.0,
        name=bms.soc_source,
        zero_calibration_samples=round(bms.current_zero_calibration_s / dt_s),
        connection_resistance_ohm=0.0 if on_tables else battery.connection_resistance_ohm,
    )
