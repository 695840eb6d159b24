r"""The BMS's extended Kalman filter on the LMN cell model the plant pack is built from.

On an LMN plant (``[battery] pack_model = "lmn"``) the BMS's default model is the cell model the
machine file names (``battery.cell_model_file``), with the capacity it was identified with: the
same feedback-free network the plant steps (:class:`~nrmm.powertrain.lmn_cell_step.StreamingCell`).
Its dynamic features besides the SoC are functions of the measured current alone (the low-passed
currents, the hysteresis state) and are propagated from it, as the fuzzy observer of section
2.6.2 does; the filter's state is the SoC ``s``:

.. math::
    s^-(k) = s(k-1) + \frac{\eta\, t_s}{3600\, Q_c} I(k), \qquad P^- = P + q

    \hat v(k) = \sum_i \Phi_i(z) \Big(c_i + b_i s^- + R_{0,i} I(k)
        + \sum_\tau R_{\tau,i} I_\tau(k) + g_i I_0 \operatorname{asinh}(I(k)/I_0)\Big),
    \qquad H = \partial \hat v / \partial s

``H`` by a central difference of the network (its validities move with the SoC). The voltage
is the one the plant's cell gives for the same state and current, so with exact sensors and a
start at the true SoC the innovation is zero and the estimate is the plant's SoC.

**The hysteresis state** follows the measured cell current as the cell model's does (``+1``
after charge, ``−1`` after discharge) beyond ``hysteresis_current_A`` (default: the cell model's
zero-current band, which the BMS keeps: a band wider than the current sensor's noise tracked the
branch worse on the reference cycles).

**Pack level.** With ``n_series`` × ``n_parallel`` identical cells the filter takes the pack's
current and voltage (``V = n_s v(I / n_p)``); the default 1 × 1 is one cell.

Implements the :class:`~nrmm.battery.estimation.base.SocEstimator` protocol; flags and bounded
output as the other estimators (:mod:`nrmm.battery.estimation.base`).
"""

from __future__ import annotations

import math
from typing import Any

import pandas as pd

from nrmm.battery.estimation.base import (
    FLAG_CURRENT_MISSING,
    FLAG_SOC_OUTSIDE,
    FLAG_TIME_IRREGULAR,
    FLAG_VOLTAGE_IMPLAUSIBLE,
    SocEstimate,
    SocTrajectory,
    estimate_by_steps,
)

__all__ = ["LmnEkfSocEstimator"]

_SOC_STEP = 1e-4  # the central difference's half step for ∂v/∂s


class LmnEkfSocEstimator:
    """EKF on a feedback-free LMN cell model (see the module notes).

    Parameters
    ----------
    cell_model
        A fitted :class:`~nrmm.battery.models.cell.LmnCellModel` the plant pack can step.
    capacity_Ah
        The cell capacity the filter counts with (default: the model's own).
    soc_process_noise
        ``q``: the SoC's process noise variance per sample (fraction²).
    measurement_noise_V
        Standard deviation of the voltage measurement (``R = σ²``; of the ``n_series`` cells).
    initial_soc_sd
        Standard deviation of the start guess (``P(0)``).
    voltage_margin_V
        A voltage further than this from the model's prediction is treated as missing.
    hysteresis_current_A
        The cell current beyond which the hysteresis state follows its sign (default: the model's
        zero-current band).
    hysteresis_start
        The hysteresis state before the first sample (the plant's cells start after discharge).
    n_series, n_parallel
        The cells the measured voltage and current are of (1, 1: one cell).
    """

    def __init__(
        self,
        cell_model: Any,
        capacity_Ah: float | None = None,
        soc_process_noise: float = 1e-10,
        measurement_noise_V: float = 0.005,
        initial_soc_sd: float = 0.02,
        voltage_margin_V: float = 1.0,
        hysteresis_current_A: float | None = None,
        hysteresis_start: float = -1.0,
        n_series: int = 1,
        n_parallel: int = 1,
    ) -> None:
        from nrmm.powertrain.lmn_cell_step import StreamingCell

        self.cell = StreamingCell(cell_model)
        self.capacity_Ah = self.cell.capacity_Ah if capacity_Ah is None else float(capacity_Ah)
        band = self.cell.zero_current_A if hysteresis_current_A is None else hysteresis_current_A
        checks = {
            "capacity_Ah": (self.capacity_Ah, self.capacity_Ah > 0.0),
            "soc_process_noise": (soc_process_noise, soc_process_noise >= 0.0),
            "measurement_noise_V": (measurement_noise_V, measurement_noise_V > 0.0),
            "initial_soc_sd": (initial_soc_sd, initial_soc_sd > 0.0),
            "voltage_margin_V": (voltage_margin_V, voltage_margin_V > 0.0),
            "hysteresis_current_A": (band, band >= 0.0),
        }
        for name, (value, ok) in checks.items():
            if not (math.isfinite(value) and ok):
                raise ValueError(f"{name}: expected a finite number in range, got {value!r}")
        for name, n in (("n_series", n_series), ("n_parallel", n_parallel)):
            if not (isinstance(n, int) and n >= 1):
                raise ValueError(f"{name}: expected an integer >= 1, got {n!r}")
        self._ns, self._inv_np = float(n_series), 1.0 / n_parallel
        if hysteresis_start not in (-1.0, 1.0):
            raise ValueError(f"hysteresis_start: expected +1 or -1, got {hysteresis_start!r}")
        self.q = float(soc_process_noise)
        self.R = float(measurement_noise_V) ** 2
        self.initial_soc_sd = float(initial_soc_sd)
        self.voltage_margin_V = float(voltage_margin_V)
        self.hysteresis_current_A = float(band)
        self.hysteresis_start = float(hysteresis_start)
        self.reset(0.5)

    # -- the SocEstimator protocol ---------------------------------------------------------
    def reset(self, soc0: float) -> None:
        """Start from ``soc0``, the cell at rest, ``P(0) = initial_soc_sd²``."""
        if not math.isfinite(soc0):
            raise ValueError(f"soc0: expected a finite SoC, got {soc0}")
        self.soc, self.P = float(soc0), self.initial_soc_sd**2
        self.lowpass = [0.0] * self.cell.n_lowpass
        self.hysteresis = self.hysteresis_start
        self.temperature_degC = math.nan
        self._last: SocEstimate | None = None

    def step(
        self, current_A: float, voltage_V: float, temperature_degC: float, dt_s: float
    ) -> SocEstimate:
        """One sample: propagate over ``dt_s`` (none on the first sample), then correct."""
        flags, first = 0, self._last is None
        if not first and not dt_s > 0.0:  # a repeated sample: hold the estimate
            last = self._last
            assert last is not None
            return SocEstimate(
                last.soc, last.soc_sd, last.soc_internal, last.voltage_hat_V,
                last.flags | FLAG_TIME_IRREGULAR,
            )  # fmt: skip
        if not math.isfinite(current_A):
            flags |= FLAG_CURRENT_MISSING
            current_A = 0.0
        current_A *= self._inv_np  # the cell's current
        if math.isfinite(temperature_degC):
            self.temperature_degC = float(temperature_degC)
        elif not math.isfinite(self.temperature_degC):
            self.temperature_degC = 25.0
        if not first:
            self._propagate(current_A, dt_s)
        v_hat = self._voltage(self.soc, current_A)
        if math.isfinite(voltage_V) and abs(voltage_V - v_hat) <= self.voltage_margin_V:
            h = (
                self._voltage(self.soc + _SOC_STEP, current_A)
                - self._voltage(self.soc - _SOC_STEP, current_A)
            ) / (2.0 * _SOC_STEP)
            s = h * self.P * h + self.R
            gain = self.P * h / s
            self.soc += gain * (voltage_V - v_hat)
            self.P = (1.0 - gain * h) ** 2 * self.P + self.R * gain * gain  # Joseph form
        else:
            flags |= FLAG_VOLTAGE_IMPLAUSIBLE
        return self._emit(v_hat, flags)

    def estimate(self, table: pd.DataFrame, soc_init: float) -> SocTrajectory:
        """SoC for every row of a measurement table, from ``soc_init`` (one step per row)."""
        return estimate_by_steps(self, table, soc_init)

    # -- helpers ---------------------------------------------------------------------------
    def _propagate(self, current_A: float, dt_s: float) -> None:
        """Coulomb count, low passes and hysteresis over one step at ``current_A``."""
        cell = self.cell
        self.soc += cell.soc_increment(current_A, dt_s, self.capacity_Ah)
        self.P += self.q
        self.lowpass = [
            a * x + (1.0 - a) * current_A
            for a, x in zip(cell.alphas(dt_s), self.lowpass, strict=True)
        ]
        if abs(current_A) > self.hysteresis_current_A:
            self.hysteresis = 1.0 if current_A > 0.0 else -1.0

    def _voltage(self, soc: float, current_A: float) -> float:
        """The terminal voltage (of ``n_series`` cells) at ``soc`` and the cell current
        ``current_A`` with the present dynamic features: the network's output."""
        coef = self.cell.blend(soc, self.temperature_degC, self.hysteresis)
        over = self.cell.overpotential_V(coef, current_A, self.lowpass)
        return self._ns * (coef[0] + coef[1] * soc + over)

    def _emit(self, voltage_hat_V: float, flags: int) -> SocEstimate:
        s = self.soc
        if not 0.0 <= s <= 1.0:
            flags |= FLAG_SOC_OUTSIDE
        self._last = SocEstimate(
            soc=min(max(s, 0.0), 1.0),
            soc_sd=math.sqrt(max(self.P, 0.0)),
            soc_internal=s,
            voltage_hat_V=voltage_hat_V,
            flags=flags,
        )
        return self._last
