"""The strategy interface: what an energy manager sees each 10 ms step and what it returns.

A strategy receives an :class:`Observation` (the plant's measured state and the driver's and the
load's current values, never future samples) and returns the set-points ``(T_ice,set, T_isg,set)``
in N·m. The plant clips them to the component limits and reports what it applied. The
conventional machine (:mod:`nrmm.control.strategies.conventional`) and the hybrid controllers of
``nrmm.control`` implement this protocol.
"""

from __future__ import annotations

from typing import Any, NamedTuple, Protocol, runtime_checkable

__all__ = ["CycleInput", "Observation", "Strategy"]


class CycleInput(NamedTuple):
    """One row of the duty cycle (accelerator and driving speed NaN where unknown)."""

    time_s: float
    load_power_W: float
    accelerator: float
    driving_speed_m_s: float


class Observation(NamedTuple):
    """What the energy manager measures at step k (SI units, battery current positive charging)."""

    time_s: float
    speed_rad_s: float
    torque_ice_Nm: float
    torque_isg_Nm: float
    load_power_W: float
    accelerator: float
    driving_speed_m_s: float
    soc: float
    voltage_V: float
    current_A: float
    battery_degC: float
    isg_degC: float


@runtime_checkable
class Strategy(Protocol):
    """An energy manager driven by :func:`nrmm.simulation.simulate`.

    Attributes
    ----------
    name : str
        Shown in summaries.
    """

    name: str

    def reset(self, plant: Any, first: CycleInput) -> float:
        """Prepare a run on ``plant``; return the initial shaft speed in rad/s."""
        ...

    def step(self, obs: Observation) -> tuple[float, float]:
        """Set-points ``(T_ice,set, T_isg,set)`` in N·m for this step."""
        ...
