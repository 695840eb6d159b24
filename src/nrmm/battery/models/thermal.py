r"""Lumped thermal model of a cell (eq. 2.24) and its least-squares identification (section 3.5).

.. math::
    c_p \frac{d\vartheta}{dt} = h_{out}\,(\vartheta_{amb} - \vartheta) + I^2 R_{int}

``c_p`` the heat capacity in W·s/K (J/K), ``h_out`` the heat transfer to the ambient in W/K,
``R_int`` the internal resistance exported from the LMN (:func:`lmn_internal_resistance`, the
steady-state gain of section 2.4). Discretised exactly for inputs held over a sample (zero-order
hold), with ``α = exp(-h_out t_s / c_p)``:

.. math::
    \vartheta(k+1) = \alpha\,\vartheta(k)
        + (1 - \alpha)\,\big(\vartheta_{amb}(k) + I(k)^2 R(k) / h_{out}\big)

Identification (:func:`fit_thermal`): the equation error ``Δϑ/t_s`` is linear in ``1/c_p`` and
``h_out/c_p`` (ordinary least squares: the start value), then the output error (simulated minus
measured temperature) is minimised over ``log c_p, log h_out`` by
:func:`scipy.optimize.least_squares`. The dissertation's Cell B: ``c_p = 833.34 W·s/K``,
``h_out = 3.686 W/K``.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

__all__ = ["ThermalModel", "fit_thermal", "lmn_internal_resistance"]


@dataclass(frozen=True)
class ThermalModel:
    """``c_p`` (``heat_capacity_J_K``) and ``h_out`` (``heat_transfer_W_K``) of eq. 2.24."""

    heat_capacity_J_K: float
    heat_transfer_W_K: float
    fit_info: dict[str, Any] = field(default_factory=dict, compare=False)

    def __post_init__(self) -> None:
        if not (self.heat_capacity_J_K > 0.0 and self.heat_transfer_W_K > 0.0):
            raise ValueError(
                "ThermalModel: expected c_p > 0 and h_out > 0, got "
                f"{self.heat_capacity_J_K}, {self.heat_transfer_W_K}"
            )

    @property
    def time_constant_s(self) -> float:
        """``c_p / h_out``."""
        return self.heat_capacity_J_K / self.heat_transfer_W_K

    def simulate(
        self,
        dt_s: float,
        current_A: ArrayLike,
        ambient_degC: ArrayLike,
        r_int_ohm: ArrayLike | Callable[[float, int], float],
        initial_degC: float | None = None,
    ) -> np.ndarray:
        """Cell temperature in °C for every sample (``ϑ(0) = initial_degC``, default ambient).

        ``r_int_ohm``: per-sample resistances, or a callable ``(temperature_degC, k) -> R`` to
        close the loop through the temperature (the R_int lookup of a cell model).
        """
        i = _vector(current_A, "current_A")
        amb = np.broadcast_to(np.asarray(ambient_degC, float), i.shape)
        if not dt_s > 0.0:
            raise ValueError(f"dt_s: expected a positive interval, got {dt_s}")
        theta0 = float(amb[0] if initial_degC is None else initial_degC)
        alpha = np.exp(-self.heat_transfer_W_K * dt_s / self.heat_capacity_J_K)
        if callable(r_int_ohm):
            out = np.empty(i.size)
            out[0] = theta0
            for k in range(i.size - 1):
                heat = i[k] ** 2 * float(r_int_ohm(out[k], k))
                target = amb[k] + heat / self.heat_transfer_W_K
                out[k + 1] = alpha * out[k] + (1.0 - alpha) * target  # eq. 2.24, ZOH
            return out
        r = np.broadcast_to(np.asarray(r_int_ohm, float), i.shape)
        target = amb + i**2 * r / self.heat_transfer_W_K
        return _first_order(alpha, target, theta0)


def fit_thermal(
    dt_s: float,
    current_A: ArrayLike,
    temperature_degC: ArrayLike,
    ambient_degC: ArrayLike,
    r_int_ohm: ArrayLike,
) -> ThermalModel:
    """Identify ``c_p`` and ``h_out`` from a measured temperature (least squares, see module).

    Raises ValueError when the record holds no heating (``I² R`` all zero) or the fit does not
    give positive parameters.
    """
    from scipy.optimize import least_squares

    i = _vector(current_A, "current_A")
    meas = _vector(temperature_degC, "temperature_degC")
    if meas.shape != i.shape:
        raise ValueError(f"temperature_degC: expected shape {i.shape}, got {meas.shape}")
    amb = np.broadcast_to(np.asarray(ambient_degC, float), i.shape)
    r = np.broadcast_to(np.asarray(r_int_ohm, float), i.shape)
    if not np.isfinite(amb).all() or not np.isfinite(r).all():
        raise ValueError("ambient_degC, r_int_ohm: expected finite values")
    heat = i**2 * r
    if not np.any(heat > 0.0):
        raise ValueError("fit_thermal: expected a record with heating (I² R > 0), got none")
    # equation error: Δϑ/t_s = (1/c_p) I²R + (h/c_p)(ϑ_amb - ϑ)
    design = np.column_stack([heat[:-1], amb[:-1] - meas[:-1]])
    rate = np.diff(meas) / dt_s
    (inv_cp, h_over_cp), *_ = np.linalg.lstsq(design, rate, rcond=None)
    if inv_cp > 0.0 and h_over_cp > 0.0:
        start = np.log([1.0 / inv_cp, h_over_cp / inv_cp])
    else:  # noise swamped the derivative: start from the dissertation's Cell B
        start = np.log([833.34, 3.686])

    def residual(p: np.ndarray) -> np.ndarray:
        model = ThermalModel(float(np.exp(p[0])), float(np.exp(p[1])))
        return model.simulate(dt_s, i, amb, r, initial_degC=meas[0]) - meas

    sol = least_squares(residual, start, x_scale=1.0, xtol=1e-10, ftol=1e-12)
    c_p, h = (float(v) for v in np.exp(sol.x))
    return ThermalModel(
        c_p,
        h,
        fit_info={
            "rmse_K": float(np.sqrt(np.mean(sol.fun**2))),
            "max_error_K": float(np.abs(sol.fun).max()),
            "equation_error_start": [float(v) for v in np.exp(start)],
            "n_samples": int(i.size),
            "status": int(sol.status),
        },
    )


def lmn_internal_resistance(
    model: Any, soc: ArrayLike, temperature_degC: ArrayLike, current_A: ArrayLike
) -> np.ndarray:
    """``R_int`` of an LMN cell model at each operating point (section 2.4), in Ω.

    The branch is the current's sign (charge for ``I > 0``, discharge otherwise).
    """
    from nrmm.battery.models.interpret import steady_state

    s, t, i = np.broadcast_arrays(
        np.asarray(soc, float), np.asarray(temperature_degC, float), np.asarray(current_A, float)
    )
    out = np.empty(s.shape)
    for branch, mask in ((1.0, i > 0.0), (-1.0, i <= 0.0)):
        if mask.any():
            out[mask] = steady_state(model, s[mask], t[mask], branch)["r_int_ohm"]
    return out


def _first_order(alpha: float, target: np.ndarray, theta0: float) -> np.ndarray:
    """``ϑ(k+1) = α ϑ(k) + (1-α) target(k)``, ``ϑ(0) = theta0``."""
    from scipy.signal import lfilter

    forced, _ = lfilter([0.0, 1.0 - alpha], [1.0, -alpha], target, zi=[theta0])
    return forced


def _vector(values: ArrayLike, name: str) -> np.ndarray:
    array = np.asarray(values, dtype=float)
    if array.ndim != 1 or array.size < 2:
        raise ValueError(f"{name}: expected a 1-D array of >= 2 samples, got shape {array.shape}")
    if not np.isfinite(array).all():
        raise ValueError(f"{name}: expected finite values")
    return array
