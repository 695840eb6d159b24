r"""Extended Kalman filter on the 2-RC equivalent-circuit baseline ``ecm2rc`` (own code).

The standard estimator the fuzzy observer is compared with (section 2.6: "the filter gain as
well as the data dependent local linearization of the EKF cannot be precalculated").
filterpy is not installed; the filter is written here in its notation: ``x, P, F, Q, H, R, K,
y`` (innovation), ``S`` (innovation variance).

State ``x = [s, x_1, x_2]`` (SoC, and the RC states of :mod:`nrmm.battery.models.ecm`: the current
low-passed with ``τ_j``, in A), input the (delayed) current ``i``:

.. math::
    s(k) = s(k-1) + \frac{\eta\, t_s}{Q_c} i(k),\qquad
    x_j(k) = \alpha_j x_j(k-1) + (1 - \alpha_j)\, i(k)

    v(k) = V_0(s, T) + R_0(s, T)\, i(k) + R_1(s, T)\, x_1(k) + R_2(s, T)\, x_2(k)

``H = [∂v/∂s, R_1, R_2]``; the SoC slope is that of the bilinear tables. Outside the SoC grid
``V_0`` is extrapolated linearly from the edge segment (so a 200 % start keeps a gradient) and
the resistances are held; inside the grid the measurement function equals
:meth:`Ecm2RcModel.simulate`. The same flags and bounded output as the fuzzy observer
(:class:`~nrmm.battery.estimation.fuzzy.SocEstimate`).
"""

from __future__ import annotations

import math

import numpy as np
import pandas as pd

from nrmm.battery.estimation.coulomb import coulomb_soc
from nrmm.battery.estimation.fuzzy import (
    FLAG_CURRENT_MISSING,
    FLAG_SOC_OUTSIDE,
    FLAG_TIME_IRREGULAR,
    FLAG_VOLTAGE_IMPLAUSIBLE,
    SocEstimate,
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

    def estimate(self, table: pd.DataFrame, soc_init: float) -> SocEstimate:
        """SoC for every row of a measurement table, from ``soc_init``."""
        m = self.model
        missing = [
            c for c in ("time_s", "current_A", "voltage_V", "temperature_degC") if c not in table
        ]
        if missing:
            raise ValueError(f"expected column(s) {missing}; the table has {list(table.columns)}")
        if not np.isfinite(soc_init):
            raise ValueError(f"soc_init: expected a finite SoC, got {soc_init}")
        t = table["time_s"].to_numpy(float)
        i = table["current_A"].to_numpy(float)
        v = table["voltage_V"].to_numpy(float)
        temp = pd.Series(table["temperature_degC"].to_numpy(float)).ffill().bfill().to_numpy()
        flags = np.zeros(t.size, dtype=np.int64)
        step = np.diff(t, prepend=-np.inf)
        repeated = step <= 0.0
        flags[repeated | ((step > 1.5 * m.dt_s_) & np.isfinite(step))] |= FLAG_TIME_IRREGULAR
        bad_i = ~np.isfinite(i)
        flags[bad_i] |= FLAG_CURRENT_MISSING
        i = np.where(bad_i, 0.0, i)
        v_low, v_high = float(self.tables_[0].min()), float(self.tables_[0].max())
        bad_v = ~np.isfinite(v) | (v < v_low - self.voltage_margin_V)
        bad_v |= v > v_high + self.voltage_margin_V
        flags[bad_v] |= FLAG_VOLTAGE_IMPLAUSIBLE
        d = m.current_delay_
        i_d = np.concatenate([np.full(d, i[0]), i[: i.size - d]]) if d else i
        counted = coulomb_soc(
            t, i, m.capacity_Ah_, 0.0, coulombic_efficiency=m.coulombic_efficiency
        )
        delta = np.diff(counted, prepend=0.0)  # Δ(k); a repeated sample (zero step) adds none
        alphas = np.exp(-m.dt_s_ / np.array([m.tau1_s_, m.tau2_s_]))
        F = np.diag([1.0, alphas[0], alphas[1]])
        x = np.array([float(soc_init), i_d[0], i_d[0]])  # RC states at rest on the first current
        P = np.diag([self.initial_soc_sd**2, 1e-2, 1e-2])
        t_blend = self._temperature_blend(temp)
        soc = np.empty(t.size)
        v_hat = np.empty(t.size)
        for k in range(t.size):
            if repeated[k] and k > 0:
                soc[k], v_hat[k] = soc[k - 1], v_hat[k - 1]
                continue
            u = np.array([delta[k], (1 - alphas[0]) * i_d[k], (1 - alphas[1]) * i_d[k]])
            if k > 0:
                x, P = ekf_predict(x, P, F, u, self.Q)
            params, slope = self._tables_at(t_blend[k], x[0])
            h = params[0] + params[1] * i_d[k] + params[2] * x[1] + params[3] * x[2]
            H = np.array([slope[0] + slope[1] * i_d[k] + slope[2] * x[1] + slope[3] * x[2],
                          params[2], params[3]])  # fmt: skip
            v_hat[k] = h
            if not bad_v[k]:
                x_new, P_new = ekf_update(x, P, v[k] - h, H, self.R)
                if math.isfinite(float(x_new.sum())) and np.isfinite(P_new).all():
                    x, P = x_new, 0.5 * (P_new + P_new.T)
            soc[k] = x[0]
        flags[(soc < 0.0) | (soc > 1.0)] |= FLAG_SOC_OUTSIDE
        return SocEstimate(
            time_s=t, soc=np.clip(soc, 0.0, 1.0), soc_internal=soc, voltage_hat_V=v_hat, flags=flags
        )

    def _temperature_blend(self, temp: np.ndarray) -> np.ndarray | _LazyBlend:
        """Tables interpolated in temperature for every sample, (N, 4, n_soc) (lazy per row)."""
        grid = self.model.temperature_grid_
        tabs = self.tables_
        if grid.size == 1:
            return np.broadcast_to(tabs[:, :, 0], (temp.size, *tabs.shape[:2]))
        j = np.clip(np.searchsorted(grid, temp) - 1, 0, grid.size - 2)
        f = np.clip((temp - grid[j]) / (grid[j + 1] - grid[j]), 0.0, 1.0)
        return _LazyBlend(tabs, j, f)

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


class _LazyBlend:
    """``blend[k]`` = tables interpolated at the temperature of sample ``k``, (4, n_soc)."""

    def __init__(self, tables: np.ndarray, j: np.ndarray, f: np.ndarray) -> None:
        self.tables, self.j, self.f = tables, j, f

    def __getitem__(self, k: int) -> np.ndarray:
        j, f = self.j[k], self.f[k]
        return (1.0 - f) * self.tables[:, :, j] + f * self.tables[:, :, j + 1]
