"""Model inputs of the LMN cell model from a uniformly sampled measurement table (section 2.2.3).

* **SoC** by coulomb counting, eq. 2.33, with the coulombic efficiency of eq. 4.19
  (``η = 0.99`` while charging, ``1`` while discharging); current positive charges the cell.
* **Relaxation input**, eq. 2.7: ``u_relax = filt(Δ i)``, a third-order low pass of the current
  increment, so its DC gain from the current is zero: it converges to zero at rest and under
  constant current. The filter is three equal first-order stages of ``τ/3`` each, so the mean
  delay of its impulse response is ``τ``; the output is scaled by ``τ/dt_s`` so it reads in A
  (``τ · d/dt`` of the low-passed current), independent of the sampling rate.
* **Relaxation time constant** ``τ`` from the rest-voltage convergence after a pulse
  (:func:`estimate_relaxation_time_constant`): an exponential fitted to every rest that follows
  a current pulse, the median taken.
* **Hysteresis state**: ``sign(i)``, held at its last value while ``|i| <= zero_current_A``;
  or, with a charge span ``q_h`` (:func:`hysteresis_state`), a state that moves towards
  ``sign(i)`` with the charge passed, ``h(k) = h(k-1) + min(1, |i| t_s/q_h) (sign(i) - h(k-1))``:
  the one-state hysteresis of an OCV that takes a charge of about ``q_h`` to change branch
  (the one-state model of G. L. Plett, *Battery Management Systems*, vol. I, 2015, ch. 2) where
  the sign would flip with every short pulse.
* **Low-passed currents** ``i_τ`` (:func:`lowpass_current`): the current through a first-order
  lag of time constant ``τ``, from rest, ``i_τ(k) = α i_τ(k-1) + (1-α) i(k)``,
  ``α = e^{-t_s/τ}``. A set of them spanning the cell's time constants is an orthonormal-
  basis-like input set (Laguerre filters of order one at several poles): a local model linear
  in them holds the polarisation voltages of an RC ladder with those time constants, and needs
  no output feedback (:mod:`nrmm.battery.models.structures`, the Panasonic preset).
* **Knee terms** (:func:`knee_factor`): the polarisation term of Shepherd's discharge model
  (C. M. Shepherd, J. Electrochem. Soc. 112, 1965; in the form of Tremblay and Dessaint,
  World Electric Vehicle Journal 3, 2009), ``K · Q/(Q - it) · i``, a resistance that grows
  as the cell empties. Here ``κ = s_0/(SoC + s_0)`` (the SoC held at ``-s_0/2`` and above, so
  κ stays bounded at and beyond a counted empty cell) and its products with the current and
  each low-passed current (column ``<current column>_knee``): a local model linear in them
  bends its OCV and its resistances towards the end of discharge, which local models affine
  in the SoC can only follow by splitting there.
* **An OCV curve** (:func:`ocv_curve_value`): a measured open-circuit voltage against SoC
  (e.g. the mean of a C/20 test's discharge and charge branches), read at the counted SoC
  (column :data:`OCV_COLUMN`). In Q in place of the SoC, each local model's SoC response
  takes the curve's shape, scaled and offset, instead of a straight line: the knee at the end
  of discharge then comes from a test that reaches it at every temperature, where a local
  model affine in the SoC extrapolates from the lowest SoC its training data reached.

The column names of the features are fixed here: :data:`SOC_COLUMN`, :data:`RELAX_COLUMN`,
:data:`HYST_COLUMN`, :func:`lowpass_column`.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import pandas as pd
from numba import njit
from numpy.typing import ArrayLike

__all__ = [
    "DEFAULT_COULOMBIC_EFFICIENCY",
    "HYST_COLUMN",
    "KNEE_COLUMN",
    "KNEE_SUFFIX",
    "LOWPASS_PREFIX",
    "OCV_COLUMN",
    "OVERPOTENTIAL_COLUMN",
    "RELAX_COLUMN",
    "SOC_COLUMN",
    "add_features",
    "charge_hysteresis_step",
    "coulomb_count",
    "estimate_relaxation_time_constant",
    "hysteresis_state",
    "knee_column",
    "knee_factor",
    "knee_factor_slope",
    "lowpass_column",
    "lowpass_current",
    "ocv_curve_slope",
    "ocv_curve_value",
    "overpotential_current",
    "overpotential_slope",
    "relaxation_input",
]

SOC_COLUMN = "soc_counted"
RELAX_COLUMN = "relax_A"
HYST_COLUMN = "hyst"
KNEE_COLUMN = "soc_knee"
KNEE_SUFFIX = "_knee"
OCV_COLUMN = "ocv_curve_V"
OVERPOTENTIAL_COLUMN = "current_asinh_A"
DEFAULT_COULOMBIC_EFFICIENCY = 0.99  # η_cha of eq. 4.19
LOWPASS_PREFIX = "current_lp_"  # columns of low-passed currents: current_lp_<τ>s


def coulomb_count(
    current_A: ArrayLike,
    dt_s: float,
    capacity_Ah: float,
    soc_start: float,
    coulombic_efficiency: float = DEFAULT_COULOMBIC_EFFICIENCY,
) -> np.ndarray:
    r"""State of charge by coulomb counting (eq. 2.33 with η of eq. 4.19).

    .. math::
        \mathrm{SoC}(k) = \mathrm{SoC}(k-1) + \frac{t_s}{Q_c}\,\eta(I(k))\,I(k),
        \quad \eta = \eta_{cha} \text{ if } I > 0 \text{ else } 1

    ``SoC(0) = soc_start``; the current of sample ``k`` flows over ``(t_{k-1}, t_k]``.
    """
    i = _vector(current_A, "current_A")
    if not dt_s > 0.0:
        raise ValueError(f"dt_s: expected a positive interval, got {dt_s}")
    if not capacity_Ah > 0.0:
        raise ValueError(f"capacity_Ah: expected a positive capacity, got {capacity_Ah}")
    if not 0.0 < coulombic_efficiency <= 1.0:
        raise ValueError(f"coulombic_efficiency: expected 0 < η <= 1, got {coulombic_efficiency}")
    eta = np.where(i > 0.0, coulombic_efficiency, 1.0)  # eq. 4.19
    increments = dt_s / (3600.0 * capacity_Ah) * eta * i  # eq. 2.33
    increments[0] = 0.0
    return float(soc_start) + np.cumsum(increments)


def relaxation_input(current_A: ArrayLike, dt_s: float, time_constant_s: float) -> np.ndarray:
    """Relaxation input ``u_relax = filt(Δi)`` of eq. 2.7, in A (see the module notes).

    The filter starts at rest at the first current (the increment before the record is zero).
    """
    from scipy.signal import lfilter

    i = _vector(current_A, "current_A")
    if not dt_s > 0.0:
        raise ValueError(f"dt_s: expected a positive interval, got {dt_s}")
    if not time_constant_s > 0.0:
        raise ValueError(
            f"time_constant_s: expected a positive time constant, got {time_constant_s}"
        )
    a = np.exp(-dt_s / (time_constant_s / 3.0))
    increment = np.diff(i, prepend=i[0])  # Δu_Current, eq. 2.7
    out = increment
    for _ in range(3):  # three first-order stages: x(k) = a x(k-1) + (1-a) u(k)
        out = lfilter([1.0 - a], [1.0, -a], out)
    return out * (time_constant_s / dt_s)


def lowpass_column(time_constant_s: float) -> str:
    """Column name of the current low-passed with ``time_constant_s``, e.g. ``current_lp_30s``."""
    return f"{LOWPASS_PREFIX}{float(time_constant_s):g}s"


def lowpass_current(current_A: ArrayLike, dt_s: float, time_constant_s: float) -> np.ndarray:
    """The current through a first-order lag ``τ``, from rest, in A (see the module notes)."""
    from scipy.signal import lfilter

    i = _vector(current_A, "current_A")
    if not dt_s > 0.0:
        raise ValueError(f"dt_s: expected a positive interval, got {dt_s}")
    if not time_constant_s > 0.0:
        raise ValueError(
            f"time_constant_s: expected a positive time constant, got {time_constant_s}"
        )
    alpha = np.exp(-dt_s / time_constant_s)
    return lfilter([1.0 - alpha], [1.0, -alpha], i)


def knee_factor(soc: ArrayLike, knee_soc: float) -> np.ndarray:
    """``κ = s_0/(max(SoC, -s_0/2) + s_0)`` with ``s_0 = knee_soc`` (see the module notes):
    1 at an empty cell, 2 at its floor, ``s_0/(1 + s_0)`` at a full one."""
    if not knee_soc > 0.0:
        raise ValueError(f"knee_soc: expected a positive SoC, got {knee_soc}")
    s = _vector(soc, "soc")
    return knee_soc / (np.maximum(s, -0.5 * knee_soc) + knee_soc)


def ocv_curve_value(
    soc: ArrayLike, curve: tuple[tuple[float, ...], tuple[float, ...]]
) -> np.ndarray:
    """The OCV ``curve = (soc points, volts)`` at ``soc``: linear between its points, held at
    its end values beyond them."""
    return np.interp(_vector(soc, "soc"), curve[0], curve[1])


def ocv_curve_slope(soc: ArrayLike, curve: tuple[ArrayLike, ArrayLike]) -> np.ndarray:
    """The slope of the segment of the piecewise-linear ``curve = (soc points, volts)`` that
    holds each ``soc`` (``[s_j, s_{j+1})``, at a breakpoint the segment to its right), that of
    the end segment beyond the points: where the curve is held flat (:func:`ocv_curve_value`)
    its derivative is zero, and a caller that needs it says so."""
    points, volts = (np.asarray(v, float) for v in curve)
    j = np.clip(np.searchsorted(points, _vector(soc, "soc"), side="right") - 1, 0, points.size - 2)
    return (volts[j + 1] - volts[j]) / (points[j + 1] - points[j])


def knee_factor_slope(soc: ArrayLike, knee_soc: float) -> np.ndarray:
    """``dκ/dSoC`` of :func:`knee_factor`: ``-s_0/(SoC + s_0)²``, zero where κ is held (SoC at
    or below ``-s_0/2``)."""
    s = _vector(soc, "soc")
    floor = -0.5 * knee_soc
    return np.where(s > floor, -knee_soc / (np.maximum(s, floor) + knee_soc) ** 2, 0.0)


def overpotential_current(current_A: ArrayLike, scale_A: float) -> np.ndarray:
    """``I0 · asinh(I / I0)`` with ``I0 = scale_A``: the current as a Butler-Volmer
    overpotential sees it (linear below ``I0``, logarithmic above; column
    :data:`OVERPOTENTIAL_COLUMN`). A local model linear in it and in the current carries a
    charge-transfer voltage that grows less than linearly with the current, which a model linear
    in the current alone overstates at high rates."""
    if not scale_A > 0.0:
        raise ValueError(f"overpotential scale: expected a positive current, got {scale_A}")
    return scale_A * np.arcsinh(np.asarray(current_A, float) / scale_A)


def overpotential_slope(current_A: ArrayLike, scale_A: float) -> np.ndarray:
    """``d/dI`` of :func:`overpotential_current`: ``1/√(1 + (I/I0)²)``."""
    return 1.0 / np.sqrt(1.0 + (np.asarray(current_A, float) / scale_A) ** 2)


def knee_column(current_column: str) -> str:
    """Column name of a current column times the knee factor, e.g. ``current_A_knee``."""
    return f"{current_column}{KNEE_SUFFIX}"


def hysteresis_state(
    current_A: ArrayLike,
    zero_current_A: float = 0.1,
    initial: float = -1.0,
    dt_s: float | None = None,
    charge_span_As: float | None = None,
) -> np.ndarray:
    """``sign(i)``, held at its last value while ``|i| <= zero_current_A`` (section 2.2.3); with
    ``charge_span_As`` (and ``dt_s``) the throughput-driven state of the module notes, which
    needs no threshold (a small current moves it little) and ignores ``zero_current_A``.

    ``initial`` (+1 or -1) is the state before the record: -1 after the procedure of section
    3.1.1 (charge, then discharge to the start SoC).
    """
    i = _vector(current_A, "current_A")
    if not zero_current_A >= 0.0:
        raise ValueError(f"zero_current_A: expected a threshold >= 0, got {zero_current_A}")
    if initial not in (-1.0, 1.0):
        raise ValueError(f"initial: expected +1 or -1, got {initial}")
    if charge_span_As is not None:
        if not charge_span_As > 0.0 or dt_s is None or not dt_s > 0.0:
            raise ValueError(
                f"charge_span_As, dt_s: expected positive values, got {charge_span_As}, {dt_s}"
            )
        return _throughput_hysteresis(i, float(dt_s), float(charge_span_As), float(initial))
    active = np.abs(i) > zero_current_A
    index = np.where(active, np.arange(i.size), -1)
    last = np.maximum.accumulate(index)
    return np.where(last >= 0, np.sign(i[np.maximum(last, 0)]), float(initial))


@njit(cache=True, nogil=True)
def charge_hysteresis_step(h: float, current_A: float, dt_s: float, span_As: float) -> float:
    """One sample of the throughput-driven hysteresis state (module notes): ``h`` moved towards
    ``sign(i)`` by ``min(1, |i| t_s / q_h)``; shared with the fuzzy observer's kernel."""
    rate = min(1.0, abs(current_A) * dt_s / span_As)
    target = 1.0 if current_A > 0.0 else (-1.0 if current_A < 0.0 else 0.0)
    return h + rate * (target - h)


@njit(cache=True, nogil=True)
def _throughput_hysteresis(i: np.ndarray, dt_s: float, span_As: float, h0: float) -> np.ndarray:
    # a nonlinear recursion (the step saturates at 1): a compiled loop, no library has it
    out = np.empty(i.size)
    h = h0
    for k in range(i.size):
        h = charge_hysteresis_step(h, i[k], dt_s, span_As)
        out[k] = h
    return out


def add_features(
    table: pd.DataFrame,
    dt_s: float,
    capacity_Ah: float,
    soc_start: float,
    relaxation_time_constant_s: float | None,
    zero_current_A: float = 0.1,
    hysteresis_start: float = -1.0,
    coulombic_efficiency: float = DEFAULT_COULOMBIC_EFFICIENCY,
    lowpass_time_constants_s: tuple[float, ...] = (),
    knee_soc: float | None = None,
    ocv_curve: tuple[tuple[float, ...], tuple[float, ...]] | None = None,
    overpotential_scale_A: float | None = None,
    hysteresis_soc_span: float | None = None,
) -> pd.DataFrame:
    """A copy of a uniformly sampled ``table`` with the columns ``soc_counted, relax_A, hyst``
    and one low-passed current per entry of ``lowpass_time_constants_s``; with ``knee_soc``
    also ``soc_knee`` and the knee products of the current and of every low-passed current;
    with ``ocv_curve`` also the curve at the counted SoC (:data:`OCV_COLUMN`); with
    ``overpotential_scale_A`` also :func:`overpotential_current` (:data:`OVERPOTENTIAL_COLUMN`).

    ``relax_A`` is left out when ``relaxation_time_constant_s`` is None.
    """
    i = table["current_A"].to_numpy(float)
    out = table.copy()
    out.attrs = dict(table.attrs)
    out[SOC_COLUMN] = coulomb_count(i, dt_s, capacity_Ah, soc_start, coulombic_efficiency)
    if relaxation_time_constant_s is not None:
        out[RELAX_COLUMN] = relaxation_input(i, dt_s, relaxation_time_constant_s)
    span = None if hysteresis_soc_span is None else hysteresis_soc_span * 3600.0 * capacity_Ah
    out[HYST_COLUMN] = hysteresis_state(i, zero_current_A, hysteresis_start, dt_s, span)
    for tau in lowpass_time_constants_s:
        out[lowpass_column(tau)] = lowpass_current(i, dt_s, tau)
    if knee_soc is not None:
        knee = knee_factor(out[SOC_COLUMN].to_numpy(), knee_soc)
        out[KNEE_COLUMN] = knee
        for column in ("current_A", *(lowpass_column(tau) for tau in lowpass_time_constants_s)):
            out[knee_column(column)] = out[column].to_numpy(float) * knee
    if ocv_curve is not None:
        out[OCV_COLUMN] = ocv_curve_value(out[SOC_COLUMN].to_numpy(), ocv_curve)
    if overpotential_scale_A is not None:
        out[OVERPOTENTIAL_COLUMN] = overpotential_current(i, overpotential_scale_A)
    return out


def estimate_relaxation_time_constant(
    table: pd.DataFrame,
    rest_current_A: float = 0.1,
    min_pulse_A: float = 0.5,
    min_rest_s: float = 20.0,
    max_window_s: float = 1800.0,
    skip_s: float = 1.0,
) -> dict[str, Any]:
    r"""Relaxation time constant from the rest-voltage convergence after current pulses.

    Every rest (``|i| <= rest_current_A`` for at least ``min_rest_s``) that follows a sample
    with ``|i| >= min_pulse_A`` is fitted, from ``skip_s`` after its start (past the ohmic step)
    up to ``max_window_s``, by

    .. math:: v(t) = v_\infty + c\, e^{-t/\tau}

    (nonlinear least squares); the result is the median ``τ`` over the rests.

    Returns
    -------
    dict
        ``time_constant_s`` (median), ``n_rests`` and ``rests``: one dict per fitted rest with
        ``start_s, duration_s, time_constant_s, v_inf_V, rms_residual_V``.

    Raises
    ------
    ValueError
        If the table holds no rest after a pulse.
    """
    t = table["time_s"].to_numpy(float)
    i = table["current_A"].to_numpy(float)
    v = table["voltage_V"].to_numpy(float)
    rest = np.abs(i) <= rest_current_A
    edges = np.diff(np.concatenate([[0], rest.astype(np.int8), [0]]))
    starts, stops = np.flatnonzero(edges == 1), np.flatnonzero(edges == -1)
    fits = []
    for start, stop in zip(starts, stops, strict=True):
        if start == 0 or abs(i[start - 1]) < min_pulse_A:
            continue
        if t[stop - 1] - t[start] < min_rest_s:
            continue
        tr = t[start:stop] - t[start]
        keep = (tr >= skip_s) & (tr <= max_window_s)
        if keep.sum() < 10:
            continue
        fit = _fit_exponential(tr[keep], v[start:stop][keep])
        if fit is not None:
            fits.append({"start_s": float(t[start]), "duration_s": float(tr[-1]), **fit})
    if not fits:
        raise ValueError(
            "estimate_relaxation_time_constant: expected at least one rest "
            f"(|i| <= {rest_current_A} A for >= {min_rest_s} s) after a pulse "
            f"(|i| >= {min_pulse_A} A), found none"
        )
    taus = np.array([f["time_constant_s"] for f in fits])
    return {"time_constant_s": float(np.median(taus)), "n_rests": len(fits), "rests": fits}


def _fit_exponential(t: np.ndarray, v: np.ndarray) -> dict[str, float] | None:
    from scipy.optimize import least_squares

    span = float(t[-1] - t[0])
    if np.ptp(v) <= 0.0 or span <= 0.0:
        return None
    t0 = t - t[0]

    def residual(p: np.ndarray) -> np.ndarray:
        return p[0] + p[1] * np.exp(-t0 / np.exp(p[2])) - v

    guess = np.array([v[-1], v[0] - v[-1], np.log(span / 3.0)])
    bounds = ([-np.inf, -np.inf, np.log(1e-2 * span)], [np.inf, np.inf, np.log(20.0 * span)])
    sol = least_squares(residual, guess, bounds=bounds, x_scale=[1e-2, 1e-2, 1.0])
    if not sol.success:
        return None
    return {
        "time_constant_s": float(np.exp(sol.x[2])),
        "v_inf_V": float(sol.x[0]),
        "rms_residual_V": float(np.sqrt(np.mean(sol.fun**2))),
    }


def _vector(values: ArrayLike, name: str) -> np.ndarray:
    array = np.asarray(values, dtype=float)
    if array.ndim != 1 or array.size == 0:
        raise ValueError(f"{name}: expected a non-empty 1-D array, got shape {array.shape}")
    if not np.isfinite(array).all():
        raise ValueError(
            f"{name}: expected finite values, got "
            f"{np.count_nonzero(~np.isfinite(array))} non-finite"
        )
    return array
