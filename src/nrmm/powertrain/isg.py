"""Integrated starter generator (ISG) + inverter: limits, efficiency, lag (eq. 4.6), temperature.

Built from the UQM 100 kW PM motor/inverter map (``nrmm/data/isg``, see its NOTICE.md), scaled
explicitly to the 120 kW ISG on the 1000-2000 rpm engine shaft:

* speed: ``ω = s_ω · ω_src`` with ``s_ω = 0.5`` (the source's ~2000 rpm corner of constant power
  lands at ~1000 rpm, its 4400 rpm top speed at 2200 rpm);
* torque: ``T = s_T · T_src`` with ``s_T = (120/100) / s_ω = 2.4``, so power scales by 1.2;
* efficiency at the scaled point equals the source efficiency: ``η(ω, T) = η_src(ω/s_ω, T/s_T)``.

Torque limits over speed and DC voltage: the scaled peak-torque curve holds at the reference
voltage (630 V, the pack's nominal); at another voltage the field-weakening region moves with the
voltage, ``T_max(ω, V) = T_peak(ω · V_ref / V)`` (assumption: back-EMF proportional to speed).
The limits are symmetric (motoring and generating).

Signs (docs/conventions.md): ISG torque positive drives the shaft; the electrical power drawn
from the DC bus is ``P_el = T ω / η`` when motoring and ``T ω η`` when generating (negative);
the battery current, positive when charging, is ``I = −P_el / V``.

The lumped temperature model (assumption, parameters in the TOML file):
``C dϑ/dt = P_loss − h (ϑ − ϑ_coolant)`` with ``P_loss = |P_el − T ω|``.
"""

from __future__ import annotations

import math

import numpy as np

from nrmm.powertrain.map_files import read_map_file
from nrmm.powertrain.maps import Curve, GridMap
from nrmm.powertrain.parameters import IsgParameters

__all__ = ["Isg"]


class Isg:
    """The scaled 120 kW ISG + inverter.

    Parameters
    ----------
    params : IsgParameters, optional

    Attributes
    ----------
    efficiency_map : GridMap
        Combined motor + inverter efficiency over the scaled (speed rad/s, torque N·m) grid.
    peak_torque_curve : Curve
        Scaled peak torque over speed at the reference voltage.
    """

    def __init__(self, params: IsgParameters | None = None) -> None:
        self.params = params if params is not None else IsgParameters()
        s_w, s_t = self.params.speed_scale, self.params.torque_scale
        table = read_map_file(self.params.efficiency_file, "isg.efficiency_file")
        source = GridMap.from_long_table(table, "speed_rad_s", "torque_Nm", "efficiency")
        if not np.all((source.z > 0) & (source.z <= 1)):
            raise ValueError(
                f"isg.efficiency_file {self.params.efficiency_file!r}: expected efficiencies "
                "in (0, 1]"
            )
        self.source_efficiency_map = source
        self.efficiency_map = GridMap(s_w * source.x, s_t * source.y, source.z)
        limits = read_map_file(self.params.limits_file, "isg.limits_file")
        self.peak_torque_curve = Curve(
            s_w * limits["speed_rad_s"].to_numpy(float),
            s_t * limits["peak_torque_Nm"].to_numpy(float),
        )
        self.max_speed_rad_s = float(self.peak_torque_curve.x[-1])

    # -- limits --------------------------------------------------------------------------------
    def _check_voltage(self, voltage_V: np.ndarray | float) -> None:
        if np.any(np.asarray(voltage_V) <= 0):
            raise ValueError(f"voltage_V: expected a positive DC voltage, got {voltage_V!r}")

    def max_torque_Nm(
        self, speed_rad_s: np.ndarray | float, voltage_V: np.ndarray | float
    ) -> np.ndarray:
        """Peak torque magnitude at speed and DC voltage (vectorised); the limits are ±this."""
        self._check_voltage(voltage_V)
        w = (
            np.asarray(speed_rad_s, float)
            * self.params.reference_voltage_V
            / np.asarray(voltage_V, float)
        )
        return np.where(w <= self.max_speed_rad_s, self.peak_torque_curve(w), 0.0)

    def max_torque_scalar(self, speed_rad_s: float, voltage_V: float) -> float:
        """:meth:`max_torque_Nm` at one point, for the time-step loop (the last point's value
        is remembered: controller and plant ask at the same point every 10 ms)."""
        memo = getattr(self, "_peak_memo", None)
        if memo is not None and memo[0] == speed_rad_s and memo[1] == voltage_V:
            return memo[2]
        w = speed_rad_s * self.params.reference_voltage_V / voltage_V
        peak = self.peak_torque_curve.scalar(w) if w <= self.max_speed_rad_s else 0.0
        self._peak_memo = (speed_rad_s, voltage_V, peak)
        return peak

    def lag_coefficient(self, dt_s: float) -> float:
        """Exact zero-order-hold pole of eq. 4.6."""
        if not dt_s > 0:
            raise ValueError(f"dt_s: expected a positive step, got {dt_s!r}")
        return math.exp(-dt_s / self.params.tau_s)

    # -- power flow ------------------------------------------------------------------------------
    def efficiency(
        self, speed_rad_s: np.ndarray | float, torque_Nm: np.ndarray | float
    ) -> np.ndarray:
        """Motor + inverter efficiency (bilinear on the scaled map)."""
        return self.efficiency_map(speed_rad_s, torque_Nm)

    def electrical_power_W(
        self, speed_rad_s: np.ndarray | float, torque_Nm: np.ndarray | float
    ) -> np.ndarray:
        """DC power drawn from the battery (positive motoring, negative generating), vectorised."""
        w, t = np.broadcast_arrays(np.asarray(speed_rad_s, float), np.asarray(torque_Nm, float))
        mech = t * w
        eta = self.efficiency_map(w, t)
        return np.where(mech >= 0, mech / eta, mech * eta)

    def electrical_power_scalar(self, speed_rad_s: float, torque_Nm: float) -> float:
        """:meth:`electrical_power_W` at one point, for the time-step loop."""
        mech = torque_Nm * speed_rad_s
        eta = self.efficiency_map.scalar(speed_rad_s, torque_Nm)
        return mech / eta if mech >= 0 else mech * eta

    def battery_current_A(
        self,
        speed_rad_s: np.ndarray | float,
        torque_Nm: np.ndarray | float,
        voltage_V: np.ndarray | float,
    ) -> np.ndarray:
        """Battery current at a given terminal voltage, positive when charging: I = −P_el / V."""
        self._check_voltage(voltage_V)
        return -self.electrical_power_W(speed_rad_s, torque_Nm) / np.asarray(voltage_V, float)

    def loss_W(self, speed_rad_s: np.ndarray | float, torque_Nm: np.ndarray | float) -> np.ndarray:
        """Motor + inverter losses ``|P_el − T ω|`` in W."""
        w, t = np.broadcast_arrays(np.asarray(speed_rad_s, float), np.asarray(torque_Nm, float))
        return np.abs(self.electrical_power_W(w, t) - t * w)

    # -- temperature -----------------------------------------------------------------------------
    def temperature_step(self, temperature_degC: float, loss_W: float, dt_s: float) -> float:
        """One explicit step of ``C dϑ/dt = P_loss − h (ϑ − ϑ_coolant)``."""
        p = self.params
        flow = loss_W - p.heat_transfer_W_K * (temperature_degC - p.coolant_degC)
        return temperature_degC + dt_s * flow / p.thermal_capacity_J_K
