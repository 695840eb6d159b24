"""Shaft dynamics of the parallel powertrain (eq. 4.4) and first-order torque lags (eq. 4.5-4.6).

.. math::
    T_{ice} + T_{isg} - P_{load} / \\omega = \\Theta \\dot\\omega \\qquad (4.4)

    \\tau \\dot T + T = T_{set} \\qquad (4.5, 4.6)

Discretisation at the plant step ``dt_s`` (the structure of eq. 4.8-4.10, with the load entering
with a minus sign as eq. 4.4 demands; docs/conventions.md notes the sign slip of eq. 4.10):

* speed: explicit Euler with the torques of step k,
  ``ω(k+1) = ω(k) + dt/Θ · (T_ice(k) + T_isg(k) − P_load(k)/ω(k))``. With this update the change of
  kinetic energy equals the net torque times the trapezoidal mean speed of the step exactly, so
  the shaft's energy balance closes to rounding.
* torque lags: exact zero-order hold, ``T(k+1) = a T(k) + (1 − a) T_set(k)``, ``a = exp(−dt/τ)``,
  which matches the continuous step response at every sample.
"""

from __future__ import annotations

import math

from nrmm.powertrain.parameters import ShaftParameters

__all__ = ["Shaft", "first_order_lag_step", "shaft_speed_step"]


def shaft_speed_step(
    speed_rad_s: float,
    torque_ice_Nm: float,
    torque_isg_Nm: float,
    load_power_W: float,
    inertia_kg_m2: float,
    dt_s: float,
) -> float:
    """One explicit step of eq. 4.4; the load torque is ``P_load / ω``."""
    load_torque = load_power_W / speed_rad_s  # T_load = P_load / ω
    return speed_rad_s + dt_s / inertia_kg_m2 * (torque_ice_Nm + torque_isg_Nm - load_torque)


def first_order_lag_step(torque_Nm: float, setpoint_Nm: float, a: float) -> float:
    """One exact step of eq. 4.5/4.6 with pole ``a = exp(-dt/τ)``."""
    return a * torque_Nm + (1.0 - a) * setpoint_Nm


class Shaft:
    """Rigid shaft with the total inertia Θ of Table 5.1.

    Parameters
    ----------
    params : ShaftParameters, optional
    """

    def __init__(self, params: ShaftParameters | None = None) -> None:
        self.params = params if params is not None else ShaftParameters()

    @property
    def inertia_kg_m2(self) -> float:
        """Θ in kg m²."""
        return self.params.inertia_kg_m2

    def step(
        self,
        speed_rad_s: float,
        torque_ice_Nm: float,
        torque_isg_Nm: float,
        load_power_W: float,
        dt_s: float,
    ) -> float:
        """Speed after one step of ``dt_s`` (eq. 4.4)."""
        if not speed_rad_s > 0:
            raise ValueError(f"speed_rad_s: expected a positive speed, got {speed_rad_s!r}")
        return shaft_speed_step(
            speed_rad_s, torque_ice_Nm, torque_isg_Nm, load_power_W, self.params.inertia_kg_m2, dt_s
        )

    def kinetic_energy_J(self, speed_rad_s: float) -> float:
        """½ Θ ω²."""
        return 0.5 * self.params.inertia_kg_m2 * speed_rad_s * speed_rad_s

    @staticmethod
    def lag_coefficient(tau_s: float, dt_s: float) -> float:
        """``a = exp(-dt/τ)`` of the exact discrete first-order lag."""
        if not (tau_s > 0 and dt_s > 0):
            raise ValueError(f"tau_s, dt_s: expected positive values, got {tau_s!r}, {dt_s!r}")
        return math.exp(-dt_s / tau_s)
