"""Physical part-load model of a diesel engine map: the Willans line, fitted to the measured region.

A public engine map is often measured (or fitted to measurements) only above some load, and its
values below are polynomial extrapolations. The Willans line (Guzzella & Onder, *Introduction to
Modeling and Control of Internal Combustion Engine Systems*, 2nd ed., 2010, section 2.3) describes
the fuel power of a diesel engine at part load as affine in the brake power at each speed:

.. math::
    P_{fuel}(\\omega, T) = \\dot m_{fuel} H_l = \\frac{P_e + P_{loss}(\\omega)}{e(\\omega)},
    \\qquad P_{loss}(\\omega) = \\omega\\, T_{loss}(\\omega)

with the indicated (thermodynamic) efficiency ``e(ω)`` and the friction and pumping losses
``P_loss``, whose torque rises with speed. Here:

1. The line is fitted to the map points of a *fit band* of loads (default 25-60 % of the full-load
   torque: measured, and the part of the measured region nearest to where the line is used).
2. Over speed the two parameters have physical forms, in the normalised speed
   ``x = (ω − ω_lo)/(ω_hi − ω_lo)`` of the map: ``e(ω)`` a cubic polynomial in ``x``,
   ``T_loss(ω) = c_0 + c_1 x + c_2 x²`` with ``c_i >= 0`` (friction and pumping mean effective
   pressure rising with the mean piston speed). All seven parameters are fitted at once by bounded
   least squares on the relative fuel error (``scipy.optimize.least_squares``). For reference the
   per-speed affine fits ``P_fuel = a P_e + b`` are kept as well.
3. Below the measured region the map is replaced by the line, plus the line's residual at the first
   measured grid point faded in linearly with torque, so that the map stays continuous there and
   equals the Willans line at zero brake torque (the no-load fuel that keeps the engine turning).

Emission maps get the same treatment in their natural coordinate, the emission index (g pollutant
per g fuel): affine in the load fraction over the fit band, extrapolated below with the same
continuity fade, bounded to ``[0, max index of the measured region at that speed]``, and multiplied
by the Willans fuel flow.

Hand-written around SciPy's least squares: no engine-modelling package offers the Willans fit on
a tabulated map.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.optimize import least_squares

__all__ = ["WillansLine", "bounded_emission_index", "fit_willans_line", "willans_fuel_map"]


_EFFICIENCY_DEGREE = 3


@dataclass(frozen=True)
class WillansLine:
    """``P_fuel = (P_e + ω T_loss(ω)) / e(ω)`` over the speed range of the map.

    Attributes
    ----------
    speed_range_rad_s : (float, float)
        ``ω_lo, ω_hi`` of the normalised speed ``x``.
    efficiency_coefficients : ndarray (4,)
        ``e = polyval(coefficients, x)`` (highest power first).
    loss_torque_coefficients : ndarray (3,)
        ``T_loss = c_0 + c_1 x + c_2 x²`` as ``(c_0, c_1, c_2)``, all ``>= 0``.
    row_speed_rad_s, row_efficiency, row_loss_torque_Nm : ndarray
        The per-speed affine fits (for plots and checks).
    """

    speed_range_rad_s: tuple[float, float]
    efficiency_coefficients: np.ndarray
    loss_torque_coefficients: np.ndarray
    row_speed_rad_s: np.ndarray
    row_efficiency: np.ndarray
    row_loss_torque_Nm: np.ndarray

    def _x(self, speed_rad_s: np.ndarray | float) -> np.ndarray:
        lo, hi = self.speed_range_rad_s
        return (np.asarray(speed_rad_s, float) - lo) / (hi - lo)

    def efficiency(self, speed_rad_s: np.ndarray | float) -> np.ndarray:
        """Indicated efficiency ``e(ω)``."""
        return np.polyval(self.efficiency_coefficients, self._x(speed_rad_s))

    def loss_torque_Nm(self, speed_rad_s: np.ndarray | float) -> np.ndarray:
        """Friction and pumping torque ``T_loss(ω)`` (N·m), non-decreasing in speed."""
        c0, c1, c2 = self.loss_torque_coefficients
        x = np.clip(self._x(speed_rad_s), 0.0, None)
        return c0 + c1 * x + c2 * x * x

    def fuel_power_W(
        self, speed_rad_s: np.ndarray | float, torque_Nm: np.ndarray | float
    ) -> np.ndarray:
        """Fuel power ``P_fuel`` (W) on the line."""
        w = np.asarray(speed_rad_s, float)
        return (w * np.asarray(torque_Nm, float) + w * self.loss_torque_Nm(w)) / self.efficiency(w)


def _fit_band(load: np.ndarray, band: tuple[float, float]) -> np.ndarray:
    lo, hi = band
    if not 0.0 <= lo < hi <= 1.0:
        raise ValueError(f"fit band: expected 0 <= low < high <= 1 load fraction, got {band!r}")
    return (load >= lo) & (load <= hi)


def fit_willans_line(
    speed_rad_s: np.ndarray,
    torque_Nm: np.ndarray,
    fuel_g_s: np.ndarray,
    full_load_Nm: np.ndarray,
    lhv_J_g: float,
    band: tuple[float, float] = (0.25, 0.6),
) -> WillansLine:
    """Fit the Willans line to the map points of the fit band (module docstring, steps 1-2).

    Parameters
    ----------
    speed_rad_s : ndarray (n_w,)
    torque_Nm : ndarray (n_t,)
    fuel_g_s : ndarray (n_w, n_t)
        The fuel map on that grid.
    full_load_Nm : ndarray (n_w,)
        Full-load torque at each grid speed (the load fraction's reference).
    lhv_J_g : float
        Lower heating value of the fuel.
    band : (float, float)
        Load fractions of the fit.
    """
    w = np.asarray(speed_rad_s, float)
    t = np.asarray(torque_Nm, float)
    load = t[None, :] / np.asarray(full_load_Nm, float)[:, None]
    mask = _fit_band(load, band)
    rows = [i for i in range(w.size) if mask[i].sum() >= 3]
    if len(rows) < 3:
        raise ValueError(
            f"fuel map: expected >= 3 speeds with >= 3 points in the load band {band}, got "
            f"{len(rows)}"
        )
    eff, loss = [], []
    for i in rows:
        p_e = w[i] * t[mask[i]]
        slope, intercept = np.polyfit(p_e, fuel_g_s[i, mask[i]] * lhv_J_g, 1)
        eff.append(1.0 / slope)
        loss.append(intercept / slope / w[i])
    speed_range = (float(w[0]), float(w[-1]))
    ww, tt = np.broadcast_arrays(w[:, None], t[None, :])
    w_fit, t_fit, fuel_power = ww[mask], tt[mask], fuel_g_s[mask] * lhv_J_g
    n_e = _EFFICIENCY_DEGREE + 1

    def relative_error(p: np.ndarray) -> np.ndarray:
        line = WillansLine(speed_range, p[:n_e], p[n_e:], w_fit, w_fit, w_fit)
        return line.fuel_power_W(w_fit, t_fit) / fuel_power - 1.0

    start = np.r_[np.zeros(_EFFICIENCY_DEGREE), np.median(eff), max(np.median(loss), 0.0), 0, 0]
    lower = np.r_[np.full(n_e, -np.inf), np.zeros(3)]
    fit = least_squares(relative_error, start, bounds=(lower, np.full(n_e + 3, np.inf)))
    return WillansLine(
        speed_range, fit.x[:n_e], fit.x[n_e:], w[rows], np.asarray(eff), np.asarray(loss)
    )


def _first_measured(load: np.ndarray, low_load_fraction: float) -> np.ndarray:
    """Index of the first grid torque at or above the low-load boundary, per speed row."""
    measured = load >= low_load_fraction
    first = np.argmax(measured, axis=1)
    return np.where(measured.any(axis=1), first, load.shape[1] - 1)


def willans_fuel_map(
    line: WillansLine,
    speed_rad_s: np.ndarray,
    torque_Nm: np.ndarray,
    fuel_g_s: np.ndarray,
    full_load_Nm: np.ndarray,
    lhv_J_g: float,
    low_load_fraction: float,
) -> np.ndarray:
    """The fuel map with its region below ``low_load_fraction`` replaced (module docstring, 3).

    Returns the new ``(n_w, n_t)`` map in g/s; at and above the first measured grid torque of each
    speed row it equals ``fuel_g_s``.
    """
    w = np.asarray(speed_rad_s, float)
    t = np.asarray(torque_Nm, float)
    load = t[None, :] / np.asarray(full_load_Nm, float)[:, None]
    first = _first_measured(load, low_load_fraction)
    model = line.fuel_power_W(w[:, None], t[None, :]) / lhv_J_g
    rows = np.arange(w.size)
    t_b = t[first]
    residual = fuel_g_s[rows, first] - model[rows, first]
    fade = np.clip(t[None, :] / t_b[:, None], 0.0, 1.0)
    below = np.arange(t.size)[None, :] < first[:, None]
    return np.where(below, model + residual[:, None] * fade, fuel_g_s)


def bounded_emission_index(
    speed_rad_s: np.ndarray,
    torque_Nm: np.ndarray,
    fuel_g_s: np.ndarray,
    emission_g_s: np.ndarray,
    full_load_Nm: np.ndarray,
    low_load_fraction: float,
    band: tuple[float, float] = (0.25, 0.6),
) -> np.ndarray:
    """Emission index (g/g fuel) with the low-load region from the fit (module docstring).

    At and above the first measured grid torque of each row it is the map's index; below it is the
    affine fit over the band, continuity-faded, bounded to ``[0, max measured index of the row]``.
    """
    t = np.asarray(torque_Nm, float)
    load = t[None, :] / np.asarray(full_load_Nm, float)[:, None]
    fuel = np.maximum(fuel_g_s, 1e-12)
    index = np.maximum(emission_g_s, 0.0) / fuel
    mask = _fit_band(load, band)
    measured = load >= low_load_fraction
    first = _first_measured(load, low_load_fraction)
    out = index.copy()
    for i in range(index.shape[0]):
        j_b = first[i]
        if j_b == 0:
            continue
        cap = index[i, measured[i]].max() if measured[i].any() else index[i].max()
        if mask[i].sum() >= 2:
            slope, intercept = np.polyfit(load[i, mask[i]], index[i, mask[i]], 1)
        else:  # too few points: hold the boundary value
            slope, intercept = 0.0, index[i, j_b]
        fit = intercept + slope * load[i, :j_b]
        residual = index[i, j_b] - (intercept + slope * load[i, j_b])
        fade = np.clip(t[:j_b] / t[j_b], 0.0, 1.0)
        out[i, :j_b] = np.clip(fit + residual * fade, 0.0, cap)
    return out
