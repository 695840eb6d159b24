"""What happened in one 10 ms step of the closed loop, as bits of one integer (``StepFlag``).

The guard around the energy manager (:mod:`nrmm.control.guard`) and the runner set these bits per
step; the results table keeps them in its ``step_flags`` column and the summary counts them.

* observation checks: a value that is not finite, or frozen (bit-identical where the physics says
  it must move), was replaced before the controller saw it;
* the controller's own fallbacks: the slave or the master MPC used its shifted plan, the load
  forecast failed or was stale;
* the guard's fallbacks: the controller raised or returned a non-finite set-point (then the rule,
  and if that fails too, a safe torque);
* the plant: a set-point was clipped at a component limit, or the battery power request was beyond
  what the pack can deliver; the guard then asks the engine for the ISG torque the plant did not
  apply (``LIMIT_COMPENSATED``).
"""

from __future__ import annotations

from enum import IntFlag

__all__ = ["FALLBACK_LEVELS", "StepFlag", "flag_names"]


class StepFlag(IntFlag):
    """Bits of the ``step_flags`` column."""

    OBSERVATION_NONFINITE = 1
    OBSERVATION_FROZEN = 2
    SLAVE_FALLBACK = 4
    MASTER_FALLBACK = 8
    FORECAST_FAILED = 16
    FORECAST_STALE = 32
    CONTROLLER_ERROR = 64
    RULE_FALLBACK = 128
    SAFE_TORQUE = 256
    SETPOINT_CLIPPED = 512
    BATTERY_POWER_LIMITED = 1024
    LIMIT_COMPENSATED = 2048


# the ``fallback_level`` column: what produced the set-points of a step
FALLBACK_LEVELS = ("none", "shifted plan", "rule", "safe torque")


def flag_names(value: int) -> list[str]:
    """The names of the bits set in ``value`` (lower case), e.g. ``["slave_fallback"]``."""
    return [f.name.lower() for f in StepFlag if value & f and f.name is not None]
