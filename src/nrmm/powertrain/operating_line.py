"""The engine's (near-)optimal operating line: the lowest speed that delivers a power within a fuel
tolerance of the minimum fuel flow, tabulated over power (the speed demand of the supervisors)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

__all__ = ["OperatingLine"]


@dataclass(frozen=True)
class OperatingLine:
    """Speed of the engine's (near-)optimal operating line over power, tabulated."""

    power_W: np.ndarray
    speed_rad_s: np.ndarray

    @classmethod
    def from_engine(
        cls,
        engine: Any,
        speed_min_rad_s: float,
        speed_max_rad_s: float,
        fuel_tolerance: float = 0.02,
        power_step_W: float = 2500.0,
    ) -> OperatingLine:
        """Lowest speed within ``fuel_tolerance`` of the minimum fuel flow, non-decreasing."""
        w = np.linspace(speed_min_rad_s, speed_max_rad_s, 201)
        p_max = engine.params.max_power_W
        power = np.arange(power_step_W, p_max + 0.5 * power_step_W, power_step_W)
        torque = power[:, None] / w[None, :]
        feasible = torque <= engine.max_torque_Nm(w)[None, :]
        fuel = np.where(feasible, engine.fuel_rate_g_s(w[None, :], torque), np.inf)
        best = fuel.min(axis=1, keepdims=True)
        first = np.argmax(fuel <= best * (1.0 + fuel_tolerance), axis=1)
        speed = np.maximum.accumulate(w[first])
        return cls(np.concatenate([[0.0], power]), np.concatenate([[speed[0]], speed]))

    def speed(self, power_W: float) -> float:
        """ω_OOL at ``power_W`` (held at the ends)."""
        return float(np.interp(power_W, self.power_W, self.speed_rad_s))
