"""The wiring every supervisor over the slave MPC shares: ``hybrid-rule``, ``hybrid-mpc``,
``ecms`` and the DP replay.

Each 10 ms sample :class:`SlaveDrivenStrategy`

1. returns zero set-points once the machine has stalled (speed at or below the stall speed, or
   not finite) and counts the sample;
2. lets the subclass observe the sample (:meth:`SlaveDrivenStrategy._observe`, e.g. the
   master's load forecaster);
3. runs the optional Bayesian short-term load prediction ``Z_LP`` (eq. 4.75-4.78);
4. evaluates the structured constraints (eq. 4.24-4.33) at the measured state, the load torque
   taken at the subclass's speed guess (:meth:`SlaveDrivenStrategy._speed_guess_rad_s`);
5. asks the subclass for the slave's demands ``(ω_dmd, T_ice,dmd, T_isg,dmd)``
   (:meth:`SlaveDrivenStrategy._demands`) and, when the strategy has a stall protection
   (``floor_recovery_time_s`` set), raises them near the speed floor
   (:mod:`nrmm.control.mpc.speed_floor`), counting the samples so raised;
6. runs the slave MPC (eq. 4.45) with ``ΔZ_LP`` when predicting, and times the whole step;
   :meth:`SlaveDrivenStrategy.step_flags` says whether the slave used its shifted plan.

:meth:`SlaveDrivenStrategy.controller_stats` reports the step times (ms) of the controller and
of the slave alone, the slave's fallback moves and the QP backend.
"""

from __future__ import annotations

import math
import time
from abc import abstractmethod
from dataclasses import dataclass
from typing import Any

import numpy as np

from nrmm.control.base import CycleInput, HybridPlant, Observation, Plant, Strategy
from nrmm.control.base import require_hybrid_plant as _require_hybrid_plant
from nrmm.control.flags import StepFlag
from nrmm.control.forecast.bayesian import BayesianLoadPredictor, incremental_trajectory
from nrmm.control.mpc.constraints import (
    LimitComponents,
    LimitMeasurement,
    SlaveLimits,
    clip_split,
    phlegmatisation_rate_Nm_s,
    structured_limits,
)
from nrmm.control.mpc.qp import QpSolver
from nrmm.control.mpc.slave import SlaveMpc, SlaveMpcParameters
from nrmm.control.mpc.speed_floor import SpeedFloor, floor_demands
from nrmm.control.timing import slave_controller_stats

__all__ = ["SlaveDrivenStrategy"]


@dataclass(kw_only=True)
class SlaveDrivenStrategy(Strategy):
    """A supervisor that drives the slave MPC, as a :class:`nrmm.control.base.Strategy`.

    Subclasses implement ``_start(plant, first) -> ω_0`` (rad/s) and
    ``_demands(obs, limits, predicted_load_W) -> (ω_dmd, T_ice,dmd, T_isg,dmd)`` (rad/s, N·m);
    they may override ``_observe`` and ``_speed_guess_rad_s``.

    Parameters
    ----------
    slave : SlaveMpcParameters, optional
        Default: Table 5.1 from the plant's configuration.
    backend : str
        QP backend of the slave (:data:`nrmm.control.mpc.qp.QP_BACKENDS`).
    load_predictor : BayesianLoadPredictor, optional
        A fitted predictor of the load power (W) over the slave's horizon; ``None`` runs the
        slave without it (persistence).
    slave_solver : QpSolver, optional
        A ready QP solver object for the slave (fault injection in tests).
    floor_recovery_time_s : float, optional
        τ_r of the stall protection (:mod:`nrmm.control.mpc.speed_floor`): near and below the
        speed floor the demands are raised to return the shaft to it within this time (s);
        ``None``: no stall protection.
    """

    slave: SlaveMpcParameters | None = None
    backend: str = "daqp"
    load_predictor: BayesianLoadPredictor | None = None
    slave_solver: QpSolver | None = None
    floor_recovery_time_s: float | None = None
    name: str = "slave-driven"

    def reset(self, plant: Plant, first: CycleInput) -> float:
        """Build the slave (and the subclass's state) for ``plant``; return ω_0 in rad/s."""
        hybrid = _require_hybrid_plant(plant, self.name)
        self.plant_ = hybrid
        self.dt_s_ = hybrid.dt_s
        params = (
            self.slave if self.slave is not None else SlaveMpcParameters.from_config(hybrid.config)
        )
        self.mpc_ = SlaveMpc(params, hybrid.config, backend=self.backend, solver=self.slave_solver)
        self.limit_components_ = LimitComponents.from_plant(hybrid, params.constraints)
        self.stall_speed_rad_s_ = hybrid.config.engine.stall_speed_rad_s
        if self.load_predictor is not None:
            self.lp_state_ = self.load_predictor.initial_state(first.load_power_W)
        self.step_times_s_: list[float] = []
        self.stalled_steps_ = 0
        self.demands_: list[tuple[float, float, float]] = []
        self.flags_ = 0
        self.floor_: SpeedFloor | None = None
        if self.floor_recovery_time_s is not None:
            inertia = hybrid.config.shaft.inertia_kg_m2
            self.floor_ = SpeedFloor(inertia, self.floor_recovery_time_s).check()
        self.floor_steps_ = 0  # samples whose demands the stall protection raised
        w0 = self._start(hybrid, first)
        self.mpc_.reset(np.array([w0, 0.0, 0.0]), first.load_power_W / w0)
        return w0

    @abstractmethod
    def _start(self, plant: HybridPlant, first: CycleInput) -> float:
        """Subclass hook: prepare a run, return the initial speed in rad/s."""

    @abstractmethod
    def _demands(
        self, obs: Observation, limits: SlaveLimits, predicted_load_W: np.ndarray | None
    ) -> tuple[float, float, float]:
        """Subclass hook: the slave's demands ``(ω_dmd, T_ice,dmd, T_isg,dmd)``.

        ``predicted_load_W`` is ``Z_LP`` over the slave's horizon (W), ``None`` without a load
        predictor.
        """

    def _observe(self, obs: Observation) -> None:
        """Subclass hook, called first at every running sample (default: nothing)."""

    def _speed_guess_rad_s(self, obs: Observation) -> float:
        """The speed at which the structured constraints take the load torque (rad/s): the
        last speed demand, the measured speed at the first sample."""
        return self.demands_[-1][0] if self.demands_ else obs.speed_rad_s

    def _limits(self, obs: Observation, speed_guess_rad_s: float) -> SlaveLimits:
        """The structured constraints (eq. 4.24-4.33) at this sample."""
        m = LimitMeasurement.from_observation(obs, speed_guess_rad_s)
        return structured_limits(self.limit_components_, m)

    def _reachable_ice_window(self, limits: SlaveLimits) -> tuple[float, float]:
        """ICE set-points the slave can reach this sample: its rate limits (phlegmatisation
        included) from the last set-point, within the structured window; if the window is out
        of reach, the reachable point nearest to it."""
        state, c = self.mpc_.state_, self.mpc_.params.constraints
        u = float(state.u_prev[0])
        lo = u + c.ice_rate_min_Nm_s * self.dt_s_
        hi = u + phlegmatisation_rate_Nm_s(state.phlegmatisation, c) * self.dt_s_
        if hi < limits.ice_min_Nm:
            return hi, hi
        if lo > limits.ice_max_Nm:
            return lo, lo
        return max(lo, limits.ice_min_Nm), min(hi, limits.ice_max_Nm)

    def _split_demands(
        self, torque_ice_target_Nm: float, torque_demand_Nm: float, limits: SlaveLimits
    ) -> tuple[float, float]:
        """``(T_ice,dmd, T_isg,dmd)`` for an ICE target: the ICE is asked for the target (in
        its window), the ISG for the rest of the demand after what the ICE can reach this
        sample (eq. 4.13), so a rate-limited ICE does not leave the shaft short of torque."""
        lo, hi = self._reachable_ice_window(limits)
        t_ice = min(max(torque_ice_target_Nm, limits.ice_min_Nm), limits.ice_max_Nm)
        _, t_isg = clip_split(min(max(t_ice, lo), hi), torque_demand_Nm, limits)
        return t_ice, t_isg

    def step(self, obs: Observation) -> tuple[float, float]:
        """Set-points for this 10 ms sample (zero once the machine has stalled)."""
        start = time.perf_counter()
        self.flags_ = 0
        w = obs.speed_rad_s
        if not (math.isfinite(w) and w > self.stall_speed_rad_s_):
            self.stalled_steps_ += 1
            return 0.0, 0.0
        self._observe(obs)
        z_lp = None
        if self.load_predictor is not None:
            self.lp_state_, z_lp = self.load_predictor.predict_step(
                self.lp_state_, obs.accelerator, abs(obs.driving_speed_m_s), obs.load_power_W
            )
        limits = self._limits(obs, self._speed_guess_rad_s(obs))
        demand = self._protected(obs, self._demands(obs, limits, z_lp), limits)
        self.demands_.append(demand)
        dz = None
        if z_lp is not None:
            dz = incremental_trajectory(z_lp, obs.load_power_W)[:-1] / w  # ΔZ_LP in N·m
        x_d = np.array([w, obs.torque_ice_Nm, obs.torque_isg_Nm])
        u = self.mpc_.step(x_d, obs.load_power_W / w, dz, demand, limits)
        status = self.mpc_.last_status_
        if status is not None and status.fallback:
            self.flags_ |= StepFlag.SLAVE_FALLBACK
        self.step_times_s_.append(time.perf_counter() - start)
        return float(u[0]), float(u[1])

    def _protected(
        self, obs: Observation, demand: tuple[float, float, float], limits: SlaveLimits
    ) -> tuple[float, float, float]:
        """The demands raised near the speed floor (unchanged without stall protection)."""
        if self.floor_ is None:
            return demand
        w, *planned = demand
        split = (planned[0], planned[1])
        t_ice, t_isg = floor_demands(
            self.floor_, obs.speed_rad_s, obs.load_power_W, obs.torque_ice_Nm, split, limits
        )
        self.floor_steps_ += (t_ice, t_isg) != split
        return w, t_ice, t_isg

    def step_flags(self) -> int:
        """The :class:`nrmm.control.flags.StepFlag` bits of the last step (the slave's shifted
        plan; subclasses add their own)."""
        return int(self.flags_)

    def controller_stats(self) -> dict[str, Any]:
        """Step times (ms) of the controller and of the slave alone, fallbacks, QP backend, and
        whether the slave had the load prediction."""
        stats = {
            **slave_controller_stats(self.step_times_s_, self.mpc_),
            "load_prediction": self.load_predictor is not None,
        }
        if self.floor_ is not None:
            stats["speed_floor_steps"] = int(self.floor_steps_)
        return stats
