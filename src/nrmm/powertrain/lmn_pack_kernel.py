"""The LMN plant pack's per-step arithmetic over all cell classes, compiled with numba.

:class:`~nrmm.powertrain.lmn_pack.LmnPack` calls these once per protocol call instead of
stepping each class through :class:`~nrmm.powertrain.lmn_cell_step.StreamingCell` in Python
(the same operations in the same order, so the same numbers to rounding; the tests compare the
two). Written by hand because the work is a short loop over a few classes and a few local
models per 10 ms step: Python's per-call overhead, not arithmetic, was the cost (about 35 µs
of the plant's step on the shipped model), and no array library helps with that.

The classes' state arrays: ``soc (n_c)``, ``temperature (n_c)``, ``hysteresis (n_c)`` and
``lowpass (n_c, n_τ)``; per class ``counts`` (series positions), ``capacity_As`` (capacity in
A·s) and ``resistance`` (the resistance factor). ``blend`` is the tuple of arrays of
:func:`nrmm.powertrain.lmn_cell_step.blend_into`: the validity-weighted local coefficients
``[c, b_SoC, R_0, R_τ …, g]`` at one operating point, ``g`` the coefficient of
``I_0 asinh(I/I_0)`` (``scale`` = ``I_0``; zero without the overpotential input).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from nrmm.powertrain.lmn_cell_step import blend_into

__all__ = ["pack_advance", "pack_affine_voltage", "pack_current_for_power"]


@njit(cache=True, nogil=True)
def pack_affine_voltage(
    charging, soc, temperature, hysteresis, lowpass, counts, capacity_As, resistance,
    n_parallel, r_connection, dt, alpha, eta_charge, has_hysteresis,
    dims, low, inv_span, centers, inv_sigmas, coefficients,
):  # fmt: skip  # pragma: no cover - compiled
    """``(A, B, G)``: the pack voltage over the next step is about
    ``A + B I + G I_0 asinh(I / (n_p I_0))`` (validities frozen at the present SoC and
    temperature, the branch of the current's sign)."""
    coef = np.empty(coefficients.shape[1])
    a_sum, b_sum, g_sum = 0.0, r_connection, 0.0
    eta = eta_charge if charging else 1.0
    for c in range(soc.size):
        branch = hysteresis[c]
        if has_hysteresis:
            branch = 1.0 if charging else -1.0
        blend_into(coef, soc[c], temperature[c], branch, dims, low, inv_span, centers,
                   inv_sigmas, coefficients)  # fmt: skip
        held, fresh = 0.0, coef[2]
        for j in range(alpha.size):
            held += coef[3 + j] * alpha[j] * lowpass[c, j]
            fresh += coef[3 + j] * (1.0 - alpha[j])
        a = coef[0] + coef[1] * soc[c] + resistance[c] * held
        r = coef[1] * eta * dt / capacity_As[c] + resistance[c] * fresh
        a_sum += counts[c] * a
        b_sum += counts[c] * r / n_parallel
        g_sum += counts[c] * resistance[c] * coef[3 + alpha.size]
    return a_sum, b_sum, g_sum


@njit(cache=True, nogil=True)
def pack_advance(
    current, soc, temperature, hysteresis, lowpass, counts, capacity_As, resistance,
    n_parallel, r_connection, dt, alpha, eta_charge, has_hysteresis, zero_current, thermal,
    scale, dims, low, inv_span, centers, inv_sigmas, coefficients,
    soc_out, temperature_out, hysteresis_out, lowpass_out, heat_out,
):  # fmt: skip  # pragma: no cover - compiled
    """One step at pack current ``current``: every class's SoC, temperature, hysteresis and low
    passes after it (into the ``*_out`` arrays), each cell's loss ``V I − V_0 η I`` in W;
    returns the pack's terminal voltage. The voltage is that of the start-of-step temperature;
    the temperature moves by the explicit step of eq. 2.24 with ``thermal`` = (heat transfer
    W/K, ambient °C, heat capacity J/K)."""
    coef = np.empty(coefficients.shape[1])
    up = np.empty(coefficients.shape[1])
    i_cell = current / n_parallel
    eta = eta_charge if i_cell > 0.0 else 1.0
    voltage = r_connection * current
    for c in range(soc.size):
        for j in range(alpha.size):
            lowpass_out[c, j] = alpha[j] * lowpass[c, j] + (1.0 - alpha[j]) * i_cell
        new_soc = soc[c] + eta * i_cell * dt / capacity_As[c]
        hyst = hysteresis[c]
        if abs(i_cell) > zero_current:
            hyst = 1.0 if i_cell > 0.0 else -1.0
        blend_into(coef, new_soc, temperature[c], hyst, dims, low, inv_span, centers,
                   inv_sigmas, coefficients)  # fmt: skip
        over = coef[2] * i_cell
        for j in range(alpha.size):
            over += coef[3 + j] * lowpass_out[c, j]
        if coef[3 + alpha.size] != 0.0:
            over += coef[3 + alpha.size] * scale * math.asinh(i_cell / scale)
        v = coef[0] + coef[1] * new_soc + resistance[c] * over
        # V_0 at the start of the step: the mean of both branches where the network has them
        blend_into(coef, soc[c], temperature[c], -1.0, dims, low, inv_span, centers,
                   inv_sigmas, coefficients)  # fmt: skip
        if has_hysteresis:
            blend_into(up, soc[c], temperature[c], 1.0, dims, low, inv_span, centers,
                       inv_sigmas, coefficients)  # fmt: skip
            v0 = 0.5 * (up[0] + coef[0] + (up[1] + coef[1]) * soc[c])
        else:
            v0 = coef[0] + coef[1] * soc[c]
        soc_out[c], hysteresis_out[c] = new_soc, hyst
        heat_out[c] = v * i_cell - v0 * eta * i_cell
        flow = thermal[0] * (thermal[1] - temperature[c]) + heat_out[c]
        temperature_out[c] = temperature[c] + dt * flow / thermal[2]
        voltage += counts[c] * v
    return voltage


@njit(cache=True, nogil=True)
def pack_current_for_power(a, b, g, n_parallel, scale, power):  # pragma: no cover - compiled
    """The current ``I`` with ``−I V(I) = power`` for ``V(I) = a + b I + g I_0 asinh(I/(n_p
    I_0))`` (``scale`` = ``I_0``), the root nearer zero, and whether it exists; beyond the
    maximum discharge power the maximum-power current and False.

    Newton from zero current on the branch of the power's sign. With ``b_lo = b + min(g,
    0)/n_p > 0`` (a lower bound of ``dV/dI``) the delivered power ``x V(−x)`` (discharge,
    ``x = −I``) is concave and the absorbed power ``x V(x)`` (charge) convex in ``x``, so the
    iterates rise monotonically to the root (discharge) or, after the first step, fall to it
    (charge), without a bracket. A discharge beyond the maximum shows as a slope ``<= 0``; only
    then is the maximum searched (bisection on the slope below ``a / (2 b_lo)``, where the
    slope is negative). Without resistance left (``b_lo <= 0``) the voltage is taken as ``a``,
    as the ECM pack does.
    """
    b_lo = b + min(g, 0.0) / n_parallel
    if b_lo <= 0.0:
        return -power / a, True
    sign = 1.0 if power > 0.0 else -1.0  # discharge: x = -I, the power delivered is x V(-x)
    target = abs(power)
    tolerance = 1e-12 * max(target, 1.0)
    x_cap = a / (2.0 * b_lo) if sign > 0.0 else np.inf
    x = 0.0
    for _ in range(100):
        f = _power(x, sign, a, b, g, n_parallel, scale) - target
        if abs(f) <= tolerance:
            return -sign * x, True
        slope = _power_slope(x, sign, a, b, g, n_parallel, scale)
        if slope <= 0.0:
            break  # past the maximum discharge power without reaching the target
        x_next = min(x - f / slope, x_cap)
        if abs(x_next - x) <= 1e-15 * max(x, 1.0):
            return -sign * x_next, True
        x = x_next
    if sign < 0.0:
        return -sign * x, True  # not reached for a convex branch (Newton converges)
    top_lo, top_hi = 0.0, x_cap
    for _ in range(60):  # bisection on the slope: its root is the maximum's place
        mid = 0.5 * (top_lo + top_hi)
        if _power_slope(mid, sign, a, b, g, n_parallel, scale) > 0.0:
            top_lo = mid
        else:
            top_hi = mid
    return -0.5 * (top_lo + top_hi), False


@njit(cache=True, nogil=True)
def _power(x, sign, a, b, g, n_parallel, scale):  # pragma: no cover - compiled
    """``x V(−sign x)``: the power's magnitude at ``|I| = x`` on the side ``sign`` (+1
    discharge, −1 charge)."""
    current = -sign * x
    return x * (a + b * current + g * scale * math.asinh(current / (n_parallel * scale)))


@njit(cache=True, nogil=True)
def _power_slope(x, sign, a, b, g, n_parallel, scale):  # pragma: no cover - compiled
    """``d/dx`` of :func:`_power`."""
    current = -sign * x
    u = current / (n_parallel * scale)
    v = a + b * current + g * scale * math.asinh(u)
    dv_dcurrent = b + g / (n_parallel * math.sqrt(1.0 + u * u))
    return v - sign * x * dv_dcurrent
