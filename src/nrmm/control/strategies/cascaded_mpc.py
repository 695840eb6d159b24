"""``hybrid-mpc``: the cascaded energy manager, master MPC every 0.25 s feeding the slave MPC
every 10 ms (section 4.3.1, Fig. 4.2).

Per 10 ms sample the strategy

1. feeds the measured load to the :class:`nrmm.control.forecast.base.LoadForecaster`;
2. every ``t_s,m / t_s,s`` samples (25) runs the master (:class:`MasterMpc`) on the measured
   state and the means of speed, ISG torque, voltage and current over the last master interval,
   and holds its first demands ``ω_dmd``, ``T_ice,dmd`` until the next master step;
3. splits the torque by eq. 4.13 at the *current* load, ``T_isg,dmd = P_load/ω_dmd − T_ice,dmd``,
   clipped to the ISG window of the structured constraints (what the ISG cannot take goes back to
   the engine, as ``hybrid-rule``), and ``ω_dmd`` to the speed window (eq. 4.24). With the
   economic master cost (:mod:`nrmm.control.mpc.master_economic`) the decision held is the
   *ISG's* planned torque ``T_isg,plan = Z_CD(0)/ω_dmd − T_ice,dmd``: the ICE is asked for
   ``P_load/ω_dmd − T_isg,plan`` (at least ``P_ice,min/ω_dmd``) and the ISG for what the ICE
   cannot reach this sample (as ECMS), so the load's deviation from the forecast goes to the
   engine, whose marginal fuel is flat in torque, and not through the battery, whose losses are
   convex; the master restarts each plan from its previous one
   (:mod:`nrmm.control.mpc.master`);
4. near the speed floor ω̂_min (within ``Δω`` = 50 rpm above it, or below it) raises the ISG
   and ICE demands towards the torque that holds the shaft at the floor
   (:mod:`nrmm.control.mpc.speed_floor`): the split at ω_dmd understates the load torque once
   the speed sinks on a peak the phlegmatised engine cannot follow, and left alone it stalled
   the engine; the samples so raised are counted (``speed_floor_steps``);
5. runs the slave MPC (optionally with the Bayesian load prediction, whose predicted peak raises
   ``ω_dmd`` to the operating-line speed of that peak, as ``hybrid-rule``).

Faults: a forecaster that tells its age (an attribute ``last_update_time_s``, in s) and has not
been updated for more than ``forecast_stale_after_s`` is *stale*; the master then plans on a
persistence forecast of the measured load instead. A forecast that raises, a failed master QP or a
non-finite measurement make the master use its previous plan shifted by one step
(:func:`nrmm.control.mpc.master.master_step`). :meth:`HybridMpcStrategy.step_flags` reports these
(``FORECAST_STALE``, ``FORECAST_FAILED``, ``MASTER_FALLBACK``) for every sample the master's
decision holds, besides the slave's own fallback.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from nrmm.control.base import CycleInput, HybridPlant, Observation
from nrmm.control.flags import StepFlag
from nrmm.control.forecast.base import LoadForecaster, PersistenceForecaster
from nrmm.control.mpc.constraints import SlaveLimits, clip_split
from nrmm.control.mpc.master import MasterMeasurement, MasterMpc, MasterMpcParameters
from nrmm.control.mpc.qp import QpSolver
from nrmm.control.strategies.slave_driven import SlaveDrivenStrategy
from nrmm.control.timing import percentiles_ms, slave_controller_stats

__all__ = ["HybridMpcStrategy", "split_demands"]


def split_demands(
    speed_dmd_rad_s: float, torque_ice_dmd_Nm: float, load_power_W: float, limits: SlaveLimits
) -> tuple[float, float, float]:
    """``(ω_dmd, T_ice,dmd, T_isg,dmd)``: eq. 4.13 at the current load, clipped to the windows."""
    w = min(max(speed_dmd_rad_s, limits.speed_min_rad_s), limits.speed_max_rad_s)  # eq. 4.24
    t_ice, t_isg = clip_split(torque_ice_dmd_Nm, load_power_W / w, limits)  # eq. 4.13
    return w, t_ice, t_isg


@dataclass(kw_only=True)
class HybridMpcStrategy(SlaveDrivenStrategy):
    """Master MPC + slave MPC as a :class:`nrmm.control.base.Strategy`.

    Parameters
    ----------
    forecaster : LoadForecaster
        Source of Z_CD (default persistence; ``KnownCycleForecaster`` for perfect prediction).
    master : MasterMpcParameters, optional
        Default: Table 5.1 from the plant's configuration.
    slave : SlaveMpcParameters, optional
    backend : str
        QP backend of both MPCs.
    load_predictor : BayesianLoadPredictor, optional
        Short-term prediction for the slave; ``None``: persistence.
    master_solver, slave_solver : QpSolver, optional
        Ready QP solver objects (fault injection in tests).
    forecast_stale_after_s : float
        Age (s) beyond which a forecaster that tells its age is stale (default 0.5 s, two
        master steps).
    floor_recovery_time_s : float
        τ_r of the stall protection (:mod:`nrmm.control.mpc.speed_floor`): below the speed
        floor the demands are raised to return the shaft to it within this time (s).
        ``None`` switches the protection off.
    """

    forecaster: LoadForecaster = field(default_factory=PersistenceForecaster)
    master: MasterMpcParameters | None = None
    master_solver: QpSolver | None = None
    forecast_stale_after_s: float = 0.5
    floor_recovery_time_s: float | None = 0.5
    name: str = "hybrid-mpc"

    def _start(self, plant: HybridPlant, first: CycleInput) -> float:
        c = plant.config
        params = self.master if self.master is not None else MasterMpcParameters.from_config(c)
        self.master_ = MasterMpc(params, plant, self.backend, self.master_solver)
        self.ratio_ = max(1, round(params.dt_s / plant.dt_s))
        self.forecaster.reset()
        line = self.master_.context.line
        w0 = float(np.clip(line.speed(max(first.load_power_W, 0.0)),
                           c.shaft.speed_min_rad_s, c.shaft.speed_max_rad_s))  # fmt: skip
        self.k_ = 0
        self.sums_ = [0.0, 0.0, 0.0, 0.0]  # speed, T_isg, V, I over the master interval
        self.count_ = 0
        self.master_demand_ = (w0, max(first.load_power_W, 0.0) / w0)
        self.isg_plan_Nm_ = 0.0  # the master's ISG torque for its first step (N·m)
        self.ice_min_W_ = params.power_min_W
        self.hold_isg_ = params.cost == "economic"
        self.persistence_ = PersistenceForecaster()  # the stale forecaster's stand-in
        self.master_flags_ = 0
        return w0

    def _master(self, obs: Observation, limits: SlaveLimits) -> None:
        n = self.count_
        if n:
            mean = [total / n for total in self.sums_]
        else:
            mean = [obs.speed_rad_s, obs.torque_isg_Nm, obs.voltage_V, obs.current_A]
        meas = MasterMeasurement(
            obs.soc, obs.voltage_V, obs.battery_degC, obs.speed_rad_s, obs.torque_ice_Nm,
            obs.load_power_W, limits.speed_min_rad_s, *(float(v) for v in mean),
        )  # fmt: skip
        age_s = obs.time_s - getattr(self.forecaster, "last_update_time_s", obs.time_s)
        stale = age_s > self.forecast_stale_after_s
        plan = self.master_.step(meas, self.persistence_ if stale else self.forecaster)
        w0 = float(plan.speed_rad_s[0])
        self.master_demand_ = (w0, float(plan.torque_ice_Nm[0]))
        load_W = float(plan.load_power_W[0])  # Z_CD(0); a failed forecast: the measured load
        load_W = load_W if math.isfinite(load_W) else obs.load_power_W
        self.isg_plan_Nm_ = load_W / w0 - self.master_demand_[1]
        self.sums_ = [0.0, 0.0, 0.0, 0.0]
        self.count_ = 0
        flags = StepFlag.FORECAST_STALE if stale else 0
        if self.master_.forecast_failed_:
            flags |= StepFlag.FORECAST_FAILED
        if self.master_.statuses_[-1].fallback:
            flags |= StepFlag.MASTER_FALLBACK
        self.master_flags_ = int(flags)

    def _observe(self, obs: Observation) -> None:
        self.forecaster.update(obs.time_s, obs.load_power_W)
        self.persistence_.update(obs.time_s, obs.load_power_W)

    def _speed_guess_rad_s(self, obs: Observation) -> float:
        return self.master_demand_[0]

    def _demands(
        self, obs: Observation, limits: SlaveLimits, predicted_load_W: np.ndarray | None
    ) -> tuple[float, float, float]:
        """The master's demands held and split at this sample (module docstring, 3-4); the
        base class raises them near the speed floor."""
        if self.k_ % self.ratio_ == 0:
            self._master(obs, limits)
        self.k_ += 1
        sums = self.sums_  # Python floats: a numpy add per 10 ms sample costs more
        sums[0] += obs.speed_rad_s
        sums[1] += obs.torque_isg_Nm
        sums[2] += obs.voltage_V
        sums[3] += obs.current_A
        self.count_ += 1
        w_dmd, t_ice_dmd = self.master_demand_
        if predicted_load_W is not None:
            w_dmd = max(w_dmd, self.master_.context.line.speed(float(predicted_load_W.max())))
        if self.hold_isg_:  # economic: the ISG holds its plan, the ICE takes the rest
            w = min(max(w_dmd, limits.speed_min_rad_s), limits.speed_max_rad_s)  # eq. 4.24
            t_dmd = obs.load_power_W / w
            t_ice = max(t_dmd - self.isg_plan_Nm_, self.ice_min_W_ / w)  # no planned motoring
            return w, *self._split_demands(t_ice, t_dmd, limits)
        return split_demands(w_dmd, t_ice_dmd, obs.load_power_W, limits)

    def step_flags(self) -> int:
        """The slave's fallback of this sample and the master's flags of its interval."""
        return int(self.flags_) | self.master_flags_

    def controller_stats(self) -> dict[str, Any]:
        """Step-time statistics (ms) of controller, slave and master; fallbacks; iterations."""
        m = self.master_
        m50, m99, mmax = percentiles_ms(m.step_times_s_)
        u50, u99, umax = percentiles_ms(m.step_cpu_s_)
        solved = [s for s in m.statuses_ if not s.fallback]

        def share(field_name: str) -> float:
            values = [getattr(s, field_name) for s in solved]
            return float(np.mean(values)) if values else math.nan

        return {
            **slave_controller_stats(self.step_times_s_, self.mpc_),
            "master_step_ms_p50": m50,
            "master_step_ms_p99": m99,
            "master_step_ms_max": mmax,
            "master_cpu_ms_p50": u50,
            "master_cpu_ms_p99": u99,
            "master_cpu_ms_max": umax,
            "master_fallback_count": int(m.fallback_count_),
            "master_steps": len(m.statuses_),
            "master_outer_iterations_mean": share("outer_iterations"),
            "master_outer_converged_share": share("outer_converged"),
            "master_inner_converged_share": share("inner_converged"),
            "speed_floor_steps": int(self.floor_steps_),
            "forecaster": type(self.forecaster).__name__,
            "load_prediction": self.load_predictor is not None,
        }
