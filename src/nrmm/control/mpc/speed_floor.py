"""Stall protection of the slave's demands: the torque that returns the shaft to its speed floor.

The torque split of eq. 4.13 is taken at the *demanded* speed, ``z = P_load/ω_dmd``. While the
shaft runs near ω_dmd that is the load torque; on a load peak the phlegmatised engine
(section 5.2.3) cannot follow, the speed sinks, and the load torque at the *measured* speed,
``P_load/ω``, grows beyond ``z`` by ``ω_dmd/ω``. A split at ω_dmd then leaves the shaft short
of torque just when it is short of speed: with the ICE set-point at its rate limit above the
demand, eq. 4.13 even asks the ISG to *generate*, and the slave's deviation term (eq. 4.38)
pulls it there, against its own speed tracking. The slave's soft speed bound gives no help
once the speed is already below it: its one slack is set by the first predicted samples, which
no input can move, so the later samples' recovery is free of cost.

Near the speed floor ``ω̂_min`` (eq. 4.24: the hybrid minimum speed or the driver's) the
demands are therefore raised towards what the shaft balance (eq. 4.4) needs to reach the floor
within ``τ_r`` and not sink below it:

.. math::
    T_{need} = \\frac{P_{load}}{\\omega} + \\Theta \\frac{\\hat\\omega_{min} - \\omega}{\\tau_r}

    T^{floor}_{isg} = \\min(T_{need} - T_{ice}, \\hat T_{isg,max}) \\qquad
    T^{floor}_{ice} = \\min(T_{need} - \\hat T_{isg,max}, \\hat T_{ice,max})

    T_{x,dmd} \\leftarrow T_{x,dmd} + s \\max(0, T^{floor}_x - T_{x,dmd}), \\qquad
    s = \\mathrm{clip}\\left(\\frac{\\hat\\omega_{min} + \\Delta\\omega - \\omega}{\\Delta\\omega},
    0, 1\\right)

with ``T_ice`` the measured engine torque: the ISG, whose torque is not rate limited by
phlegmatisation, carries at once what the engine does not deliver yet, up to its full
motoring torque of the structured constraints (eq. 4.28, so SoC, temperature and battery
current/voltage limits still hold), and the engine is asked for what the ISG cannot give.
Above the floor ``T_need`` lets the shaft decelerate no faster than it reaches the floor in
``τ_r``; the weight ``s`` fades the raise out over the band ``Δω`` above the floor, so the
demands stay continuous in the speed (no switching at the floor) and, above
``ω̂_min + Δω``, the economic and tracking plans keep their split. ``τ_r`` (0.5 s, two master
steps) and ``Δω`` (50 rpm) are assumptions.
"""

from __future__ import annotations

import math
from typing import NamedTuple

from nrmm.control.mpc.constraints import SlaveLimits
from nrmm.powertrain.parameters import rpm_to_rad_s

__all__ = ["SpeedFloor", "floor_demands"]


class SpeedFloor(NamedTuple):
    """What the stall protection reads: the shaft inertia Θ (kg·m², eq. 4.4), the recovery
    time τ_r (s) and the band Δω above the floor over which the raise fades out (rad/s)."""

    inertia_kg_m2: float
    recovery_time_s: float = 0.5
    band_rad_s: float = rpm_to_rad_s(50.0)

    def check(self) -> SpeedFloor:
        """``self``, or a ValueError naming the field that is not a finite number > 0."""
        for name in self._fields:
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"speed floor.{name}: expected a number > 0, got {value!r}")
        return self


def floor_demands(
    floor: SpeedFloor,
    speed_rad_s: float,
    load_power_W: float,
    torque_ice_Nm: float,
    demands_Nm: tuple[float, float],
    limits: SlaveLimits,
) -> tuple[float, float]:
    """``(T_ice,dmd, T_isg,dmd)`` raised to hold the shaft at ``limits.speed_min_rad_s``.

    Parameters
    ----------
    floor : SpeedFloor
    speed_rad_s, load_power_W, torque_ice_Nm : float
        Measured ω (rad/s), P_load (W) and engine torque (N·m).
    demands_Nm : (float, float)
        The split's ``(T_ice,dmd, T_isg,dmd)``, returned unchanged at or above
        ``ω̂_min + Δω``.
    limits : SlaveLimits
        The structured constraints of this sample.
    """
    w_floor = limits.speed_min_rad_s
    t_ice, t_isg = demands_Nm
    share = (w_floor + floor.band_rad_s - speed_rad_s) / floor.band_rad_s
    if not share > 0.0 or speed_rad_s <= 0.0:
        return t_ice, t_isg
    share = min(share, 1.0)
    need = load_power_W / speed_rad_s + floor.inertia_kg_m2 * (w_floor - speed_rad_s) / (
        floor.recovery_time_s
    )  # eq. 4.4 solved for the driving torque
    t_isg += share * max(0.0, min(need - torque_ice_Nm, limits.isg_max_Nm) - t_isg)
    t_ice += share * max(0.0, min(need - limits.isg_max_Nm, limits.ice_max_Nm) - t_ice)
    return t_ice, t_isg
