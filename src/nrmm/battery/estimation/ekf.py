r"""Extended Kalman filter on the 2-RC equivalent-circuit baseline ``ecm2rc`` (own code).

The standard estimator the fuzzy observer is compared with (section 2.6: "the filter gain as
well as the data dependent local linearization of the EKF cannot be precalculated").
Written in filterpy's notation: ``x, P, F, Q, H, R, K, y`` (innovation), ``S`` (innovation
variance).

State ``x = [s, x_1, x_2]`` (SoC, and the RC states of :mod:`nrmm.battery.models.ecm`: the current
low-passed with ``τ_j``, in A), input the (delayed) current ``i``:

.. math::
    s(k) = s(k-1) + \frac{\eta\, t_s}{Q_c} i(k),\qquad
    x_j(k) = \alpha_j x_j(k-1) + (1 - \alpha_j)\, i(k)

    v(k) = V_0(s, T) + R_0(s, T)\, i(k) + R_1(s, T)\, x_1(k) + R_2(s, T)\, x_2(k)

``H = [∂v/∂s, R_1, R_2]``; the SoC slope is that of the bilinear tables. Outside the SoC grid
``V_0`` is extrapolated linearly from the edge segment (so a 200 % start keeps a gradient) and
the resistances are held; inside the grid the measurement function equals
:meth:`Ecm2RcModel.simulate`. The same protocol, flags and bounded output as the fuzzy observer
(:mod:`nrmm.battery.estimation.base`); ``soc_sd`` is ``√P[0, 0]``.
"""

from __future__ import annotations

import math
from collections import deque

import numpy as np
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
from nrmm.battery.models.ecm import TABLES

__all__ = ["EkfSocEstimator", "ekf_predict", "ekf_update"]


def ekf_predict(
    x: np.ndarray, P: np.ndarray, F: np.ndarray, u: np.ndarray, Q: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """``x = F x + u``, ``P = F P Fᵀ + Q`` (the model is linear in the state)."""
    return F @ x + u, F @ P @ F.T + Q


def ekf_update(
    x: np.ndarray, P: np.ndarray, y: float, H: np.ndarray, R: float
) -> tuple[np.ndarray, np.ndarray]:
    """Measurement update with innovation ``y`` and Jacobian ``H`` (Joseph form)."""
    S = float(H @ P @ H) + R  # innovation variance
    K = P @ H / S  # Kalman gain
    x = x + K * y
    I_KH = np.eye(x.size) - np.outer(K, H)
    P = I_KH @ P @ I_KH.T + R * np.outer(K, K)  # P = (I-KH)P(I-KH)' + KRK'
    return x, P


class EkfSocEstimator:
    """EKF SoC estimator on a fitted :class:`~nrmm.battery.models.ecm.Ecm2RcModel`.

    Implements the :class:`~nrmm.battery.estimation.base.SocEstimator` protocol. filterpy's
    ``ExtendedKalmanFilter`` computes the same predict/update (the tests use it as the
    reference); it is not used here because its generic matrix code and per-call bookkeeping
    (deep copies of ``z``, ``x``, ``P`` every update) cost several times this 3-state filter's
    step, which a BMS runs every sample.

    Parameters
    ----------
    model
        The ``ecm2rc`` model (``nrmm battery identify --structure ecm2rc``).
    process_noise
        Diagonal of ``Q``: SoC (fraction²) and the two RC states (A²) per sample.
    measurement_noise_V
        Standard deviation of the voltage measurement (``R = σ²``).
    initial_soc_sd
        Standard deviation of the initial SoC (``P(0)``).
    voltage_margin_V
        A voltage further than this outside the model's OCV range is treated as missing.
    """

    def __init__(
        self,
        model,
        process_noise: tuple[float, float, float] = (1e-10, 1e-4, 1e-4),
        measurement_noise_V: float = 0.01,
        initial_soc_sd: float = 0.5,
        voltage_margin_V: float = 1.0,
    ) -> None:
        model._check_fitted()
        q = np.asarray(process_noise, float)
        if q.shape != (3,) or np.any(q < 0.0) or not np.isfinite(q).all():
            raise ValueError(f"process_noise: expected 3 finite values >= 0, got {process_noise}")
        if not (measurement_noise_V > 0.0 and initial_soc_sd > 0.0):
            raise ValueError(
                "measurement_noise_V, initial_soc_sd: expected positive values, got "
                f"{measurement_noise_V}, {initial_soc_sd}"
            )
        self.model = model
        self.Q = np.diag(q)
        self.R = float(measurement_noise_V) ** 2
        self.initial_soc_sd = float(initial_soc_sd)
        self.voltage_margin_V = float(voltage_margin_V)
        self.tables_ = np.stack([getattr(model, f"{n}_") for n in TABLES])  # (4, n_soc, n_T)
        self.voltage_range_V_ = (
            float(self.tables_[0].min()) - self.voltage_margin_V,
            float(self.tables_[0].max()) + self.voltage_margin_V,
        )
        alphas = np.exp(-model.dt_s_ / np.array([model.tau1_s_, model.tau2_s_]))
        self.alphas_ = alphas
        self.F_ = np.diag([1.0, alphas[0], alphas[1]])
        self.reset(0.5)

    # -- the SocEstimator protocol ---------------------------------------------------------
    def reset(self, soc0: float) -> None:
        """Start from ``soc0`` with ``P(0) = diag(initial_soc_sd², 1e-2, 1e-2)``."""
        if not math.isfinite(soc0):
            raise ValueError(f"soc0: expected a finite SoC, got {soc0}")
        self.x = np.array([float(soc0), 0.0, 0.0])
        self.P = np.diag([self.initial_soc_sd**2, 1e-2, 1e-2])
        self._currents: deque[float] = deque(maxlen=self.model.current_delay_ + 1)
        self._temperature = float(np.median(self.model.temperature_grid_))
        self._last: SocEstimate | None = None

    def step(
        self, current_A: float, voltage_V: float, temperature_degC: float, dt_s: float
    ) -> SocEstimate:
        """One sample: predict over ``dt_s`` (none on the first sample), then correct."""
        m, flags = self.model, 0
        first = self._last is None
        if not first and not dt_s > 0.0:  # a repeated sample: hold the estimate
            return self._held(FLAG_TIME_IRREGULAR)
        if not first and dt_s > 1.5 * m.dt_s_:
            flags |= FLAG_TIME_IRREGULAR
        if not math.isfinite(current_A):
            flags |= FLAG_CURRENT_MISSING
            current_A = 0.0
        if math.isfinite(temperature_degC):
            self._temperature = float(temperature_degC)
        if first:  # the RC states at rest on the first current
            self._currents.extend([current_A] * self._currents.maxlen)  # type: ignore[operator]
            self.x[1:] = current_A
        else:
            self._currents.append(current_A)
        i_d = self._currents[0]  # the current ``current_delay`` samples ago
        if not first:
            eta = m.coulombic_efficiency_ if current_A > 0.0 else 1.0
            delta = dt_s / (3600.0 * m.capacity_Ah_) * eta * current_A  # eq. 2.33
            a = self.alphas_
            u = np.array([delta, (1 - a[0]) * i_d, (1 - a[1]) * i_d])
            self.x, self.P = ekf_predict(self.x, self.P, self.F_, u, self.Q)
        blended = self._tables_at_temperature(self._temperature)
        params, slope = self._tables_at(blended, self.x[0])
        x = self.x
        v_hat = params[0] + params[1] * i_d + params[2] * x[1] + params[3] * x[2]
        low, high = self.voltage_range_V_
        if math.isfinite(voltage_V) and low <= voltage_V <= high:
            H = np.array([slope[0] + slope[1] * i_d + slope[2] * x[1] + slope[3] * x[2],
                          params[2], params[3]])  # fmt: skip
            x_new, P_new = ekf_update(x, self.P, voltage_V - v_hat, H, self.R)
            if math.isfinite(float(x_new.sum())) and np.isfinite(P_new).all():
                self.x, self.P = x_new, 0.5 * (P_new + P_new.T)
        else:
            flags |= FLAG_VOLTAGE_IMPLAUSIBLE
        return self._emit(float(v_hat), flags)

    def estimate(self, table: pd.DataFrame, soc_init: float) -> SocTrajectory:
        """SoC for every row of a measurement table, from ``soc_init`` (one step per row)."""
        return estimate_by_steps(self, table, soc_init)

    # -- helpers ---------------------------------------------------------------------------
    def _emit(self, voltage_hat_V: float, flags: int) -> SocEstimate:
        s = float(self.x[0])
        if not 0.0 <= s <= 1.0:
            flags |= FLAG_SOC_OUTSIDE
        self._last = SocEstimate(
            soc=min(max(s, 0.0), 1.0),
            soc_sd=math.sqrt(max(float(self.P[0, 0]), 0.0)),
            soc_internal=s,
            voltage_hat_V=voltage_hat_V,
            flags=flags,
        )
        return self._last

    def _held(self, flag: int) -> SocEstimate:
        last = self._last
        assert last is not None
        return SocEstimate(
            last.soc, last.soc_sd, last.soc_internal, last.voltage_hat_V, last.flags | flag
        )

    def _tables_at_temperature(self, temperature_degC: float) -> np.ndarray:
        """``[V0, R0, R1, R2]`` tables over SoC at one temperature (held outside the grid)."""
        grid, tabs = self.model.temperature_grid_, self.tables_
        if grid.size == 1:
            return tabs[:, :, 0]
        j = min(max(int(np.searchsorted(grid, temperature_degC)) - 1, 0), grid.size - 2)
        f = min(max((temperature_degC - grid[j]) / (grid[j + 1] - grid[j]), 0.0), 1.0)
        return (1.0 - f) * tabs[:, :, j] + f * tabs[:, :, j + 1]

    def _tables_at(self, blended: np.ndarray, s: float) -> tuple[np.ndarray, np.ndarray]:
        """``[V0, R0, R1, R2]`` at SoC ``s`` and their SoC slopes (V0 extrapolated linearly)."""
        grid = self.model.soc_grid_
        j = min(max(int(np.searchsorted(grid, s)) - 1, 0), grid.size - 2)
        width = grid[j + 1] - grid[j]
        slope = (blended[:, j + 1] - blended[:, j]) / width
        f = (s - grid[j]) / width
        clipped = min(max(f, 0.0), 1.0)
        params = blended[:, j] + clipped * (blended[:, j + 1] - blended[:, j])
        params[0] = blended[0, j] + f * (blended[0, j + 1] - blended[0, j])  # V0 extrapolated
        if clipped != f:
            slope[1:] = 0.0  # resistances held outside the grid
        return params, slope
