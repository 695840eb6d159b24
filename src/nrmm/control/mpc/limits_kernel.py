"""The structured constraints (eq. 4.24-4.30) at one sample, compiled with numba.

:func:`nrmm.control.mpc.constraints.structured_limits` is the readable definition and the path
for any pack model; with the controllers' series-resistance pack
(:class:`~nrmm.powertrain.pack.EquivalentCircuitPack`) it calls :func:`limits_at` here instead:
the same operations in the same order on the same map arrays (the tests compare the two on
random states), in one call. Written by hand because the work is a few dozen scalar operations
and eight map look-ups per 10 ms sample: Python's per-call overhead, not arithmetic, was the
cost (about 20 µs of the loop's 200 µs per sample), and no array library helps with that.

Look-ups follow :class:`~nrmm.powertrain.maps.Curve` and
:class:`~nrmm.powertrain.maps.GridMap` (piecewise linear, bilinear; edge values held).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

__all__ = ["BINDING_NAMES", "limits_at"]

BINDING_NAMES = ("map", "temperature", "soc", "current/voltage")  # the codes limits_at returns


@njit(cache=True, nogil=True)
def _curve(xs, ys, x):  # pragma: no cover - compiled
    """``Curve.scalar``."""
    i = np.searchsorted(xs, x, side="right") - 1
    if i < 0:
        return ys[0]
    if i >= xs.size - 1:
        return ys[-1]
    x0 = xs[i]
    w = (x - x0) / (xs[i + 1] - x0)
    return ys[i] + w * (ys[i + 1] - ys[i])


@njit(cache=True, nogil=True)
def _segment(axis, v):  # pragma: no cover - compiled
    if v <= axis[0]:
        return 0, 0.0
    if v >= axis[-1]:
        return axis.size - 2, 1.0
    # NaN passes both tests above and sorts last: clamp, so it reads inside the axis (NaN out)
    i = min(np.searchsorted(axis, v, side="right") - 1, axis.size - 2)
    return i, (v - axis[i]) / (axis[i + 1] - axis[i])


@njit(cache=True, nogil=True)
def _grid(xs, ys, zs, x, y):  # pragma: no cover - compiled
    """``GridMap.scalar``."""
    i, wx = _segment(xs, x)
    j, wy = _segment(ys, y)
    return (1.0 - wx) * ((1.0 - wy) * zs[i, j] + wy * zs[i, j + 1]) + wx * (
        (1.0 - wy) * zs[i + 1, j] + wy * zs[i + 1, j + 1]
    )


@njit(cache=True, nogil=True)
def _ramp(distance, band):  # pragma: no cover - compiled
    return 0.0 if distance <= 0.0 else (1.0 if distance >= band else distance / band)


@njit(cache=True, nogil=True)
def limits_at(
    measurement, eff_w, eff_t, eff, peak_w, peak_t, isg_scalars, full_w, full_t, motor_w,
    motor_t, max_power_W, ocv_soc, ocv_V, r_soc, r_degC, r_ohm, pack_scalars, limits,
):  # fmt: skip  # pragma: no cover - compiled
    """The window of eq. 4.24-4.30 as ``(ω_min, ω_max, T_ice,min, T_ice,max, T_isg,min,
    T_isg,max, binding code)``.

    ``measurement`` = (ω, ω_dmd, P_load, α, SoC, V, ϑ_batt, ϑ_isg); ``isg_scalars`` = (reference
    voltage, top speed of the peak curve); ``pack_scalars`` = (n_s, n_s / n_p);
    ``limits`` = (ω_min, ω_max, accelerator threshold, ω_max,driver, ϑ_isg,max, ϑ_isg derate
    start, battery derate band, SoC derate band, I_min, I_max, V_min, V_max, SoC_min, SoC_max,
    ϑ_batt,min, ϑ_batt,max).
    """
    w_meas, w_dmd, load_W, accelerator, soc, voltage, b_deg, g_deg = measurement
    w = max(w_meas, 1.0)
    speed_min = limits[0]
    if math.isfinite(accelerator):  # eq. 4.24, driver_min_speed_rad_s
        share = (accelerator - limits[2]) / (1.0 - limits[2])
        share = 0.0 if share < 0.0 else (1.0 if share > 1.0 else share)
        speed_min = max(speed_min, limits[0] + share * max(0.0, limits[3] - limits[0]))
    w_iso = w * isg_scalars[0] / voltage  # Isg.max_torque_scalar
    t_map = _curve(peak_w, peak_t, w_iso) if w_iso <= isg_scalars[1] else 0.0
    thermal = min(
        _ramp(limits[4] - g_deg, limits[4] - limits[5]),
        _ramp(limits[15] - b_deg, limits[6]),
        _ramp(b_deg - limits[14], limits[6]),
    )
    # constraints._isg_power_torques on the series-resistance pack
    v0 = pack_scalars[0] * _curve(ocv_soc, ocv_V, soc)
    r = max(v0 + pack_scalars[1] * _grid(r_soc, r_degC, r_ohm, soc, b_deg) * 1.0 - v0, 1e-9)
    i_lo = min(max(limits[8], (limits[10] - v0) / r), 0.0)
    i_hi = max(min(limits[9], (limits[11] - v0) / r), 0.0)
    p_discharge = -i_lo * (v0 + r * i_lo)
    p_charge = i_hi * (v0 + r * i_hi)
    t_max = p_discharge / w
    t_min = -p_charge / w
    for _ in range(2):
        t_max = p_discharge * _grid(eff_w, eff_t, eff, w, t_max) / w
        t_min = -p_charge / (_grid(eff_w, eff_t, eff, w, t_min) * w)
    # the tightest of each side, the first named on a tie (constraints._tightest)
    upper = (t_map, thermal * t_map, _ramp(soc - limits[12], limits[7]) * t_map, t_max)
    lower = (t_map, thermal * t_map, _ramp(limits[13] - soc, limits[7]) * t_map, -t_min)
    isg_max, bind_max = upper[0], 0
    neg_min, bind_min = lower[0], 0
    for k in range(1, 4):
        if upper[k] < isg_max:
            isg_max, bind_max = upper[k], k
        if lower[k] < neg_min:
            neg_min, bind_min = lower[k], k
    isg_min = -neg_min
    binding = bind_max if isg_max <= -isg_min else bind_min
    t_full = _curve(full_w, full_t, w)  # Engine.torque_limits_scalar
    p_lim = max_power_W / max(w, 1e-9)
    t_ice_min = _curve(motor_w, motor_t, w)
    t_ice_max = t_full if t_full < p_lim else p_lim
    demand_torque = load_W / max(w_dmd, 1.0)
    ice_min = min(max(t_ice_min, demand_torque - isg_max), t_ice_max)  # eq. 4.25, clipped
    ice_max = max(min(t_ice_max, demand_torque - isg_min), t_ice_min)  # eq. 4.26, clipped
    return speed_min, limits[1], ice_min, ice_max, isg_min, isg_max, binding
