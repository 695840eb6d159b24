"""Battery current of the ISG as polynomial surfaces per voltage level (eq. 4.14-4.16).

For the master controller the current is approximated at each voltage level v by

.. math::
    I_v(\\omega, T) = p_{00} + p_{10}\\omega + p_{01}T + p_{20}\\omega^2 + p_{02}T^2
                    + p_{11}\\omega T \\qquad (4.14)

    k_{I,v} = \\partial I_v / \\partial T = p_{01} + 2 p_{02} T + p_{11} \\omega \\qquad (4.15)

and k_I is interpolated linearly in the terminal voltage between the levels (eq. 4.16). The fit
samples the ISG model (efficiency map, limits at that voltage) on the hybrid speed range and
reports its error. Signs follow docs/conventions.md: I > 0 charges, T > 0 drives, so k_I < 0.
"""

from __future__ import annotations

import math
from bisect import bisect_right

import numpy as np

from nrmm.powertrain.isg import Isg
from nrmm.powertrain.maps import clip

__all__ = ["CurrentSurfaceFit"]


def _design(speed: np.ndarray, torque: np.ndarray) -> np.ndarray:
    w, t = np.ravel(speed), np.ravel(torque)
    return np.column_stack([np.ones_like(w), w, t, w * w, t * t, w * t])  # eq. 4.14


class CurrentSurfaceFit:
    """Least-squares fit of eq. 4.14 per voltage level, with k_I of eq. 4.15-4.16.

    Parameters
    ----------
    voltages_V : sequence of float
        Voltage levels v (increasing), default 550, 600, 650, 700 V (the range of Table 5.1).
    speed_range_rad_s : (float, float)
        Speeds sampled, default 1000..2000 rpm.
    n_speed, n_torque : int
        Sample grid per level.

    Attributes
    ----------
    coefficients_ : ndarray, shape (n_levels, 6)
        ``p00, p10, p01, p20, p02, p11`` per level.
    fit_error_ : list of dict
        Per level: ``voltage_V, rmse_A, max_abs_error_A, current_range_A``.
    """

    def __init__(
        self,
        voltages_V: tuple[float, ...] = (550.0, 600.0, 650.0, 700.0),
        speed_range_rad_s: tuple[float, float] = (104.71975511965977, 209.43951023931953),
        n_speed: int = 21,
        n_torque: int = 41,
    ) -> None:
        self.voltages_V = voltages_V
        self.speed_range_rad_s = speed_range_rad_s
        self.n_speed = n_speed
        self.n_torque = n_torque

    def fit(self, isg: Isg) -> CurrentSurfaceFit:
        """Sample the ISG's battery current at each voltage level and fit eq. 4.14."""
        v = np.asarray(self.voltages_V, float)
        if v.ndim != 1 or v.size < 1 or np.any(np.diff(v) <= 0) or np.any(v <= 0):
            raise ValueError(
                f"voltages_V: expected increasing positive levels, got {self.voltages_V!r}"
            )
        lo, hi = self.speed_range_rad_s
        if not 0 < lo < hi:
            raise ValueError(
                f"speed_range_rad_s: expected 0 < low < high, got {self.speed_range_rad_s!r}"
            )
        speed = np.linspace(lo, hi, self.n_speed)
        frac = np.linspace(-1.0, 1.0, self.n_torque)
        coefficients, errors = [], []
        for level in v:
            w = np.repeat(speed, frac.size)
            t = np.tile(frac, speed.size) * isg.max_torque_Nm(w, level)
            current = isg.battery_current_A(w, t, level)
            p, *_ = np.linalg.lstsq(_design(w, t), current, rcond=None)
            residual = _design(w, t) @ p - current
            coefficients.append(p)
            errors.append(
                {
                    "voltage_V": float(level),
                    "rmse_A": float(np.sqrt(np.mean(residual**2))),
                    "max_abs_error_A": float(np.max(np.abs(residual))),
                    "current_range_A": (float(current.min()), float(current.max())),
                }
            )
        self.coefficients_ = np.asarray(coefficients)
        self.fit_error_ = errors
        # the same in floats, for current_scalar_A
        self._scalar_levels = [float(level) for level in self.voltages_V]
        self._scalar_rows = self.coefficients_.tolist()
        return self

    def _levels(self, voltage_V: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        v = np.asarray(self.voltages_V, float)
        if v.size == 1:
            return np.zeros_like(voltage_V, dtype=int), np.zeros_like(voltage_V, dtype=float)
        i = clip(np.searchsorted(v, voltage_V, side="right") - 1, 0, v.size - 2)
        w = (voltage_V - v[i]) / (v[i + 1] - v[i])  # eq. 4.16 (linear, extrapolating outside)
        return i, w

    def current_A(
        self, speed_rad_s: np.ndarray, torque_Nm: np.ndarray, voltage_V: np.ndarray
    ) -> np.ndarray:
        """Fitted current, linearly interpolated between the voltage levels."""
        w, t, vv = np.broadcast_arrays(
            *(np.asarray(a, float) for a in (speed_rad_s, torque_Nm, voltage_V))
        )
        return self.between_levels_A(self.level_currents_A(w, t), vv.ravel()).reshape(w.shape)

    def current_scalar_A(self, speed_rad_s: float, torque_Nm: float, voltage_V: float) -> float:
        """:meth:`current_A` at one point, in floats (the master's offset filter asks for one
        point every 0.25 s; the array path costs tens of microseconds in numpy overhead)."""
        levels, rows = self._scalar_levels, self._scalar_rows
        w, t, v = float(speed_rad_s), float(torque_Nm), float(voltage_V)
        terms = (1.0, w, t, w * w, t * t, w * t)  # eq. 4.14

        def at(level: int) -> float:
            return math.fsum(c * x for c, x in zip(rows[level], terms, strict=True))

        if len(levels) == 1:
            return at(0)
        i = min(max(bisect_right(levels, v) - 1, 0), len(levels) - 2)
        s = (v - levels[i]) / (levels[i + 1] - levels[i])  # eq. 4.16 (extrapolating outside)
        lower, upper = at(i), at(i + 1)
        return lower + s * (upper - lower)

    def level_currents_A(self, speed_rad_s: np.ndarray, torque_Nm: np.ndarray) -> np.ndarray:
        """Eq. 4.14 at every voltage level: shape (number of points, number of levels).

        With :meth:`between_levels_A` this splits :meth:`current_A`, so that a loop over the
        voltage at fixed speeds and torques (the master's inner loop) evaluates the surfaces once.
        """
        return _design(speed_rad_s, torque_Nm) @ self.coefficients_.T

    def between_levels_A(self, level_currents_A: np.ndarray, voltage_V: np.ndarray) -> np.ndarray:
        """The currents of :meth:`level_currents_A` interpolated linearly at ``voltage_V``."""
        i, s = self._levels(np.asarray(voltage_V, float))
        rows = np.arange(level_currents_A.shape[0])
        lower = level_currents_A[rows, i]
        upper = level_currents_A[rows, np.minimum(i + 1, level_currents_A.shape[1] - 1)]
        return lower + s * (upper - lower)

    def k_I(
        self, speed_rad_s: np.ndarray, torque_Nm: np.ndarray, voltage_V: np.ndarray
    ) -> np.ndarray:
        """dI/dT_isg in A/(N·m): eq. 4.15 per level, eq. 4.16 between levels."""
        w, t, vv = np.broadcast_arrays(
            *(np.asarray(a, float) for a in (speed_rad_s, torque_Nm, voltage_V))
        )
        c = self.coefficients_
        i, s = self._levels(vv.ravel())
        j = np.minimum(i + 1, c.shape[0] - 1)

        def k_level(rows: np.ndarray) -> np.ndarray:
            return rows[:, 2] + 2.0 * rows[:, 4] * t.ravel() + rows[:, 5] * w.ravel()  # eq. 4.15

        k_i, k_j = k_level(c[i]), k_level(c[j])
        return (k_i + s * (k_j - k_i)).reshape(w.shape)  # eq. 4.16
