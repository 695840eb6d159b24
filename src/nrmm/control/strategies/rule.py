"""``hybrid-rule``: a documented stand-in for the master MPC that feeds the slave MPC.

In place of the master MPC (eq. 4.48-4.59, ``hybrid-mpc``), the slave's demands ``(ω_dmd, T_ice,dmd,
T_isg,dmd)`` come from a rule, evaluated every 10 ms:

1. **ICE power**: ``P_ice,dmd = filt(P_load) + k_SoC (SoC_dmd − SoC)``, clipped to
   ``[0, P_ice,max]``; ``filt`` a first-order low-pass (τ = 0.5 s): the engine follows the mean
   load, the ISG the transients, and the proportional SoC correction holds the charge.
2. **Speed (downspeeding)**: ``ω_dmd = ω_OOL(P)``, the optimal operating line of the engine,
   at ``P = P_ice,dmd`` or, with load prediction, ``max(P_ice,dmd, max Z_LP)`` (the speed is raised
   before a predicted peak). The line is built from the fuel map: for each power the *lowest*
   speed of the hybrid range whose fuel flow is within ``ool_fuel_tolerance`` (2 %) of the
   minimum, made non-decreasing in power (the shipped map is flat over speed, its exact
   minimum jumps between 1300 and 1600 rpm). Clipped to ``[ω̂_min, ω_max]`` (eq. 4.24).
3. **Torques**: ``T_ice,dmd = P_ice,dmd/ω_dmd``; ``T_isg,dmd = P_load/ω_dmd − T_ice,dmd``
   (eq. 4.13), clipped to the ISG window of the structured constraints; what the ISG cannot
   take goes back to the engine (clipped to its window).

:class:`HybridRuleStrategy` is the rule on the shared wiring of
:class:`nrmm.control.strategies.slave_driven.SlaveDrivenStrategy` (load prediction, structured
constraints, slave MPC, stall check, step timing).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from nrmm.control.base import CycleInput, HybridPlant, Observation
from nrmm.control.mpc.constraints import SlaveLimits, clip_split
from nrmm.control.strategies.slave_driven import SlaveDrivenStrategy
from nrmm.powertrain.operating_line import OperatingLine

__all__ = ["HybridRuleStrategy", "RuleSupervisorParameters", "rule_demands"]


@dataclass(frozen=True)
class RuleSupervisorParameters:
    """Parameters of the stand-in supervisor (assumptions, see the module docstring)."""

    soc_target: float = 0.5
    soc_gain_W: float = 5e5  # k_SoC: W of extra ICE power per unit SoC below the target
    load_filter_tau_s: float = 0.5
    ool_fuel_tolerance: float = 0.02
    ool_power_step_W: float = 2500.0

    def __post_init__(self) -> None:
        if not 0.0 < self.soc_target < 1.0:
            raise ValueError(
                f"supervisor.soc_target: expected 0 < value < 1, got {self.soc_target!r}"
            )
        for name in ("soc_gain_W", "load_filter_tau_s", "ool_power_step_W"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"supervisor.{name}: expected a number > 0, got {value!r}")
        if not 0.0 <= self.ool_fuel_tolerance < 0.5:
            raise ValueError(
                f"supervisor.ool_fuel_tolerance: expected 0 <= value < 0.5, "
                f"got {self.ool_fuel_tolerance!r}"
            )


def rule_demands(
    line: OperatingLine,
    params: RuleSupervisorParameters,
    max_power_W: float,
    filtered_load_W: float,
    load_power_W: float,
    soc: float,
    predicted_peak_W: float | None,
    limits: SlaveLimits,
    speed_max_rad_s: float,
) -> tuple[float, float, float]:
    """``(ω_dmd, T_ice,dmd, T_isg,dmd)`` of the rule (module docstring, steps 1-3)."""
    p_ice = filtered_load_W + params.soc_gain_W * (params.soc_target - soc)
    p_ice = min(max(p_ice, 0.0), max_power_W)
    p_speed = p_ice if predicted_peak_W is None else max(p_ice, predicted_peak_W)
    w = min(max(line.speed(p_speed), limits.speed_min_rad_s), speed_max_rad_s)
    t_ice, t_isg = clip_split(p_ice / w, load_power_W / w, limits)  # eq. 4.13
    return w, t_ice, t_isg


@dataclass(kw_only=True)
class HybridRuleStrategy(SlaveDrivenStrategy):
    """Rule supervisor + slave MPC (+ optional Bayesian load prediction) as a Strategy.

    Parameters
    ----------
    supervisor : RuleSupervisorParameters
    slave : SlaveMpcParameters, optional
        Default: Table 5.1 from the plant's configuration.
    backend : str
        QP backend of the slave.
    load_predictor : BayesianLoadPredictor, optional
        A fitted predictor; ``None`` runs without load prediction (persistence). Its predicted
        peak raises the speed demand (module docstring, step 2).
    slave_solver : QpSolver, optional
        A ready QP solver object for the slave (fault injection in tests).
    """

    supervisor: RuleSupervisorParameters = field(default_factory=RuleSupervisorParameters)
    name: str = "hybrid-rule"

    def _start(self, plant: HybridPlant, first: CycleInput) -> float:
        c = plant.config
        self.line_ = OperatingLine.from_engine(
            plant.engine,
            c.shaft.speed_min_rad_s,
            c.shaft.speed_max_rad_s,
            self.supervisor.ool_fuel_tolerance,
            self.supervisor.ool_power_step_W,
        )
        self.filter_a_ = math.exp(-self.dt_s_ / self.supervisor.load_filter_tau_s)
        self.filtered_load_W_ = float(first.load_power_W)
        return min(
            max(self.line_.speed(max(first.load_power_W, 0.0)), c.shaft.speed_min_rad_s),
            c.shaft.speed_max_rad_s,
        )

    def _demands(
        self, obs: Observation, limits: SlaveLimits, predicted_load_W: np.ndarray | None
    ) -> tuple[float, float, float]:
        c = self.plant_.config
        a = self.filter_a_
        self.filtered_load_W_ = a * self.filtered_load_W_ + (1.0 - a) * obs.load_power_W
        peak = None if predicted_load_W is None else float(predicted_load_W.max())
        return rule_demands(
            self.line_,
            self.supervisor,
            c.engine.max_power_W,
            self.filtered_load_W_,
            obs.load_power_W,
            obs.soc,
            peak,
            limits,
            c.shaft.speed_max_rad_s,
        )
