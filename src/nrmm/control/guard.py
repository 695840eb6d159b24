"""The guard around an energy manager: checked observations in, finite set-points out, always.

:class:`GuardedController` wraps any :class:`nrmm.control.base.Strategy` for the closed loop
(:func:`nrmm.simulation.simulate` always uses it). Per 10 ms step it

1. **checks the observation**: a measured value that is not finite is replaced, and so is a value
   that is *frozen*, bit-identical over consecutive steps where the physics says it must move:

   * shaft speed (frozen after ``frozen_speed_steps`` identical samples while running): replaced
     by the shaft model eq. 4.4 from the last good sample,
     ``ω(k) = ω(k−1) + t_s/Θ (T_ice + T_isg − P_load/ω)(k−1)``;
   * load power (frozen after ``frozen_load_steps`` identical samples *and* disagreeing with the
     shaft balance by more than ``load_residual_W`` + ``load_residual_share`` of it): replaced by
     the load the shaft balance implies for the previous step,
     ``P_load(k−1) = ω(k−1) (T_ice + T_isg − Θ (ω(k) − ω(k−1))/t_s)``. A load that is
     really constant agrees with the balance and is not flagged;
   * SoC (frozen after ``frozen_soc_steps`` identical samples while ``|I|`` exceeds
     ``frozen_soc_min_current_A``): replaced by counting the measured current from the last good
     value (eq. 4.11 without the efficiency);
   * torques, voltage, current and temperatures: a non-finite value holds the last good one.

   SoC, voltage and temperatures are checked on plants with a battery only (they are NaN by
   design on the conventional machine); the driver's accelerator and the driving speed are passed
   through (NaN where the cycle has no such column).
2. **runs the strategy** on the checked observation and reads its own fallbacks (a
   ``step_flags()`` method, as the slave-driven strategies have: shifted MPC plan, persistence
   forecast);
3. **falls back** when the strategy raises or returns a non-finite set-point: to the rule, the
   machine's ECU speed governor with the ISG idle (:class:`ConventionalStrategy`, taken over
   bumplessly: its integrator starts so that its output equals the last engine set-point), and
   when that cannot give a finite set-point either (e.g. no accelerator signal), to a *safe
   torque*: the engine carries the load torque
   within its limits, the ISG idle.

4. **compensates a limit it was not told of**: when the plant applied less ISG torque than asked
   (:meth:`GuardedController.applied`, e.g. a derated inverter), the ISG torque it applied is
   taken as the ISG's limit for the next steps, and the torque beyond it is asked of the engine
   (flag ``LIMIT_COMPENSATED``), so the shaft is not left short of torque; the limit is forgotten
   after a step the plant applied as asked.

Every step returns its :class:`nrmm.control.flags.StepFlag` bits and the fallback level
(:data:`nrmm.control.flags.FALLBACK_LEVELS`). Catching every exception of the strategy is
deliberate: this is the boundary where a controller fault must not stop the machine; each such
step is flagged ``CONTROLLER_ERROR`` and counted in the run's summary. The one exception that
passes is :class:`nrmm.control.base.RunConfigurationError`: the run itself is wrong.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from nrmm.control.base import CycleInput, Observation, Plant, RunConfigurationError, Strategy
from nrmm.control.flags import StepFlag
from nrmm.control.strategies.conventional import ConventionalStrategy

__all__ = ["GuardSettings", "GuardedController"]

_CONTROLLER_FALLBACKS = StepFlag.SLAVE_FALLBACK | StepFlag.MASTER_FALLBACK
_FORECAST = StepFlag.FORECAST_FAILED | StepFlag.FORECAST_STALE
_DEGRADED = int(_CONTROLLER_FALLBACKS | _FORECAST)  # level 1 of the fallback chain
# measured values that hold the last good one when not finite (speed, load, SoC are modelled)
_HELD = ("torque_ice_Nm", "torque_isg_Nm", "current_A")
_HELD_BATTERY = ("voltage_V", "battery_degC", "isg_degC")


@dataclass(frozen=True)
class GuardSettings:
    """Thresholds of the observation checks (see the module docstring)."""

    frozen_speed_steps: int = 3
    frozen_load_steps: int = 5
    load_residual_W: float = 5e3
    load_residual_share: float = 0.1
    frozen_soc_steps: int = 20
    frozen_soc_min_current_A: float = 1.0

    def __post_init__(self) -> None:
        for name in ("frozen_speed_steps", "frozen_load_steps", "frozen_soc_steps"):
            value = getattr(self, name)
            if not (isinstance(value, int) and value >= 2):
                raise ValueError(f"guard.{name}: expected an integer >= 2, got {value!r}")
        for name in ("load_residual_W", "load_residual_share", "frozen_soc_min_current_A"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0):
                raise ValueError(f"guard.{name}: expected a number >= 0, got {value!r}")


class _Repeats:
    """How many consecutive samples a raw signal has been bit-identical."""

    def __init__(self) -> None:
        self.last = math.nan
        self.count = 0

    def update(self, value: float) -> int:
        self.count = self.count + 1 if value == self.last else 1
        self.last = value
        return self.count


class GuardedController:
    """``strategy`` behind observation checks and the fallback chain (module docstring).

    Parameters
    ----------
    strategy : Strategy
    settings : GuardSettings, optional
    """

    def __init__(self, strategy: Strategy, settings: GuardSettings | None = None) -> None:
        self.strategy = strategy
        self.settings = settings if settings is not None else GuardSettings()

    def reset(self, plant: Plant, first: CycleInput) -> float:
        """Reset the strategy and the rule for a run; return the initial speed in rad/s."""
        w0 = float(self.strategy.reset(plant, first))
        self.plant_ = plant
        self.dt_s_ = plant.dt_s
        self.inertia_ = plant.config.shaft.inertia_kg_m2
        self.capacity_A_s_ = plant.config.battery.capacity_Ah * 3600.0
        self.has_battery_ = bool(plant.has_battery)
        self.rule_: ConventionalStrategy | None = ConventionalStrategy()
        try:
            self.rule_.reset(plant, first)
        except ValueError:  # no accelerator signal: no governor, the safe torque remains
            self.rule_ = None
        soc0 = v0 = b0 = g0 = math.nan
        pack = getattr(plant, "pack_model", None)  # the pack as the controllers know it
        if self.has_battery_ and pack is not None:
            state = pack.initial_state()
            soc0, b0 = state.soc, state.temperature_degC
            v0 = pack.open_circuit_voltage_V(state)
            g0 = plant.config.isg.initial_degC
        load0 = first.load_power_W if math.isfinite(first.load_power_W) else 0.0
        self.good_ = Observation(
            first.time_s, w0, 0.0, 0.0, load0, first.accelerator, first.driving_speed_m_s,
            soc0, v0, 0.0, b0, g0,
        )  # fmt: skip
        self.repeats_ = {name: _Repeats() for name in ("speed", "load", "soc")}
        self.last_ice_set_Nm_ = 0.0
        self.level_ = 0
        self.isg_limit_Nm_ = math.inf
        return w0

    def applied(self, isg_requested_Nm: float, isg_applied_Nm: float) -> None:
        """What the plant applied of the ISG set-point (called by the loop after each step)."""
        clipped = abs(isg_applied_Nm - isg_requested_Nm) > 1e-6
        self.isg_limit_Nm_ = abs(isg_applied_Nm) if clipped else math.inf

    # -- observation checks --------------------------------------------------------------------
    def _predicted_speed(self, good: Observation) -> float:
        w = good.speed_rad_s
        if not w > 0:
            return w
        torque = good.torque_ice_Nm + good.torque_isg_Nm - good.load_power_W / w
        return w + self.dt_s_ / self.inertia_ * torque  # eq. 4.4

    def _balance_load_W(self, previous: Observation, speed_now: float) -> float:
        """The load of the previous step that the shaft balance implies (NaN if unknown)."""
        w = previous.speed_rad_s
        torque = previous.torque_ice_Nm + previous.torque_isg_Nm
        return w * (torque - self.inertia_ * (speed_now - w) / self.dt_s_)

    def check(self, obs: Observation) -> tuple[Observation, int]:
        """The observation with bad values replaced, and the flags of what was replaced."""
        s, good, flags = self.settings, self.good_, 0
        replaced: dict[str, float] = {}
        for name in _HELD + (_HELD_BATTERY if self.has_battery_ else ()):
            if not math.isfinite(getattr(obs, name)):
                replaced[name] = getattr(good, name)
                flags |= StepFlag.OBSERVATION_NONFINITE
        w = obs.speed_rad_s
        repeats = self.repeats_["speed"].update(w)
        if not math.isfinite(w):
            w = replaced["speed_rad_s"] = self._predicted_speed(good)
            flags |= StepFlag.OBSERVATION_NONFINITE
        elif w > 0 and repeats >= s.frozen_speed_steps:
            w = replaced["speed_rad_s"] = self._predicted_speed(good)
            flags |= StepFlag.OBSERVATION_FROZEN
        load, found = self._check_load(obs, w, 0)
        if found:  # every replacement is flagged
            replaced["load_power_W"] = load
            flags |= found
        if self.has_battery_:
            soc, found = self._check_soc(obs, replaced.get("current_A", obs.current_A), 0)
            if found:
                replaced["soc"] = soc
                flags |= found
        clean = obs._replace(**replaced) if replaced else obs
        self.good_ = clean
        return clean, flags

    def _check_load(self, obs: Observation, speed: float, flags: int) -> tuple[float, int]:
        s, good = self.settings, self.good_
        load = obs.load_power_W
        repeats = self.repeats_["load"].update(load)
        balance = self._balance_load_W(good, speed) if good.speed_rad_s > 0 else math.nan
        if not math.isfinite(load):
            substitute = balance if math.isfinite(balance) else good.load_power_W
            return substitute, flags | StepFlag.OBSERVATION_NONFINITE
        if repeats >= s.frozen_load_steps and math.isfinite(balance):
            tolerance = s.load_residual_W + s.load_residual_share * abs(balance)
            if abs(load - balance) > tolerance:
                return balance, flags | StepFlag.OBSERVATION_FROZEN
        return load, flags

    def _check_soc(self, obs: Observation, current_A: float, flags: int) -> tuple[float, int]:
        s, good = self.settings, self.good_
        soc = obs.soc
        repeats = self.repeats_["soc"].update(soc)
        counted = good.soc + current_A * self.dt_s_ / self.capacity_A_s_  # eq. 4.11
        if not math.isfinite(soc):
            return counted, flags | StepFlag.OBSERVATION_NONFINITE
        moving = abs(current_A) > s.frozen_soc_min_current_A
        if moving and repeats >= s.frozen_soc_steps:
            return counted, flags | StepFlag.OBSERVATION_FROZEN
        return soc, flags

    # -- the fallback chain --------------------------------------------------------------------
    def step(self, obs: Observation) -> tuple[float, float, int, int]:
        """``(T_ice,set, T_isg,set, flags, fallback level)`` for this step; always finite."""
        clean, flags = self.check(obs)
        try:
            t_ice, t_isg = self.strategy.step(clean)
            report = getattr(self.strategy, "step_flags", None)
            flags |= int(report()) if callable(report) else 0
            if math.isfinite(t_ice) and math.isfinite(t_isg):
                level = 1 if flags & _DEGRADED else 0
                return self._out(float(t_ice), float(t_isg), flags, level)
        except RunConfigurationError:  # not a fault of the controller: the run is wrong
            raise
        except Exception:  # the fault boundary, see the module docstring
            pass
        flags |= StepFlag.CONTROLLER_ERROR
        rule = self._rule(clean)
        if rule is not None:
            return self._out(rule, 0.0, flags | StepFlag.RULE_FALLBACK, 2)
        return self._out(self._safe_torque(clean), 0.0, flags | StepFlag.SAFE_TORQUE, 3)

    def _out(
        self, t_ice: float, t_isg: float, flags: int, level: int
    ) -> tuple[float, float, int, int]:
        limit = self.isg_limit_Nm_
        if math.isfinite(limit) and abs(t_isg) > limit:
            t_ice += t_isg - math.copysign(limit, t_isg)
            flags |= StepFlag.LIMIT_COMPENSATED
        self.last_ice_set_Nm_ = t_ice
        self.level_ = level
        return t_ice, t_isg, flags, level

    def _rule(self, obs: Observation) -> float | None:
        """The governor's engine torque, or None when it cannot give a finite one."""
        if self.rule_ is None:
            return None
        rule = self.rule_
        if self.level_ < 2:  # bumpless transfer: PI output = the last set-point at this error
            error = rule.speed_demand_rad_s(obs.accelerator) - obs.speed_rad_s
            rule.integral_ = self.last_ice_set_Nm_ - rule.params_.kp_Nm_s_rad * error
        try:
            t_ice, _ = rule.step(obs)
        except Exception:  # the fault boundary
            return None
        return float(t_ice) if math.isfinite(t_ice) else None

    def _safe_torque(self, obs: Observation) -> float:
        """The load torque within the engine's limits; else the last set-point; else zero."""
        w = obs.speed_rad_s
        if math.isfinite(w) and w > 0 and math.isfinite(obs.load_power_W):
            t_min, t_max = self.plant_.engine.torque_limits_scalar(w)
            return min(max(obs.load_power_W / w, t_min), t_max)
        last = self.last_ice_set_Nm_
        return last if math.isfinite(last) else 0.0
