"""The conventional machine's ECU speed governor: PI with back-calculation anti-windup.

On the testbed (section 5.2.3) the conventional engine runs on its ECU speed controller, whose
demand is proportional to the accelerator position:

.. math::
    \\omega_{dmd} = \\omega_{idle} + \\alpha (\\omega_{max} - \\omega_{idle})

    u = K_p e + x_I, \\quad e = \\omega_{dmd} - \\omega, \\quad
    T_{ice,set} = \\mathrm{sat}_{[T_{min}(\\omega), T_{max}(\\omega)]}(u)

    \\dot x_I = K_i e + K_{aw} (T_{ice,set} - u), \\quad K_{aw} = g_{aw} K_i / K_p

(back-calculation: while the set-point saturates, the integrator is pulled back towards the limit
with the tracking time ``T_i / g_aw``, so the governor leaves the full-load curve without windup).
"""

from __future__ import annotations

import math

from nrmm.control.base import CycleInput, Observation, Plant, Strategy
from nrmm.powertrain.parameters import GovernorParameters

__all__ = ["ConventionalStrategy", "governor_step"]


def governor_step(
    integral_Nm: float,
    speed_demand_rad_s: float,
    speed_rad_s: float,
    torque_min_Nm: float,
    torque_max_Nm: float,
    params: GovernorParameters,
    dt_s: float,
) -> tuple[float, float]:
    """One step of the PI governor; returns ``(integral state, torque set-point)``."""
    e = speed_demand_rad_s - speed_rad_s
    u = params.kp_Nm_s_rad * e + integral_Nm
    u_sat = torque_min_Nm if u < torque_min_Nm else (torque_max_Nm if u > torque_max_Nm else u)
    k_aw = params.anti_windup_gain * params.ki_Nm_rad / params.kp_Nm_s_rad
    integral_Nm += dt_s * (params.ki_Nm_rad * e + k_aw * (u_sat - u))  # back-calculation
    return integral_Nm, u_sat


class ConventionalStrategy(Strategy):
    """Engine-only operation on the ECU speed governor (the baseline of Table 5.3).

    Parameters
    ----------
    params : GovernorParameters, optional
        Default: the governor of the plant's configuration.
    """

    name = "conventional"

    def __init__(self, params: GovernorParameters | None = None) -> None:
        self.params = params

    def reset(self, plant: Plant, first: CycleInput) -> float:
        """Start at the first speed demand, the integrator holding the first load torque."""
        if math.isnan(first.accelerator):
            raise ValueError(
                "cycle: the conventional strategy needs the 'accelerator' column "
                "(its speed demand is proportional to the accelerator), got none"
            )
        self.params_ = self.params if self.params is not None else plant.config.governor
        self.plant_ = plant
        self.dt_s_ = plant.dt_s
        speed = self.params_.speed_demand_rad_s(first.accelerator)
        self.integral_ = first.load_power_W / speed
        return speed

    def speed_demand_rad_s(self, accelerator: float) -> float:
        """The governor's speed demand for an accelerator angle."""
        return self.params_.speed_demand_rad_s(accelerator)

    def step(self, obs: Observation) -> tuple[float, float]:
        """PI governor towards the accelerator's speed demand; ISG torque zero."""
        w = obs.speed_rad_s
        t_min, t_max = self.plant_.engine.torque_limits_scalar(w)
        self.integral_, t_set = governor_step(
            self.integral_,
            self.params_.speed_demand_rad_s(obs.accelerator),
            w,
            t_min,
            t_max,
            self.params_,
            self.dt_s_,
        )
        return t_set, 0.0
