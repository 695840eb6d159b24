"""The strategy interface: what an energy manager sees each 10 ms step and what it returns.

A strategy receives an :class:`Observation` (the plant's measured state and the driver's and the
load's current values, never future samples) and returns the set-points ``(T_ice,set, T_isg,set)``
in N·m. The plant clips them to the component limits and reports what it applied.

:class:`Strategy` is the base class of every energy manager of ``nrmm.control``: the
conventional governor (:mod:`nrmm.control.strategies.conventional`) and, through
:class:`nrmm.control.strategies.slave_driven.SlaveDrivenStrategy` (the wiring they share), the
hybrid supervisors. A class that does not derive from it still counts as a :class:`Strategy`
when its class has a ``name`` and the methods ``reset`` and ``step`` (a structural check, as
:mod:`collections.abc` does), so a user's own controller needs no import from here.

:class:`Plant`, :class:`HybridPlant` and :class:`Pack` are the read-only views of the plant a
controller uses (:class:`nrmm.powertrain.ConventionalPlant`,
:class:`nrmm.powertrain.ParallelHybridPlant` and any :class:`nrmm.powertrain.BatteryPack`
satisfy them).
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from typing import TYPE_CHECKING, Any, NamedTuple, Protocol, runtime_checkable

if TYPE_CHECKING:
    from nrmm.powertrain.engine import Engine
    from nrmm.powertrain.isg import Isg
    from nrmm.powertrain.pack import PackState
    from nrmm.powertrain.parameters import PowertrainConfig

__all__ = [
    "CycleInput",
    "HybridPlant",
    "Observation",
    "Pack",
    "Plant",
    "RunConfigurationError",
    "Strategy",
]


class RunConfigurationError(ValueError):
    """A strategy finds during a run that the run cannot be what it was built for (e.g. a
    replayed plan shorter than the cycle). Unlike a controller fault, which the closed loop's
    guard absorbs with a fallback, this stops the run."""


class CycleInput(NamedTuple):
    """One row of the duty cycle (accelerator and driving speed NaN where unknown).

    Fields: ``time_s`` (s), ``load_power_W`` (W, hydraulic/traction load at the shaft),
    ``accelerator`` (0-1), ``driving_speed_m_s`` (m/s).
    """

    time_s: float
    load_power_W: float
    accelerator: float
    driving_speed_m_s: float


class Observation(NamedTuple):
    """What the energy manager measures at step k (SI units, battery current positive charging).

    Fields: ``time_s`` (s), ``speed_rad_s`` (rad/s), ``torque_ice_Nm`` and ``torque_isg_Nm``
    (N·m, applied), ``load_power_W`` (W), ``accelerator`` (0-1), ``driving_speed_m_s`` (m/s),
    ``soc`` (0-1), ``voltage_V`` (V), ``current_A`` (A, of the previous step), ``battery_degC``
    and ``isg_degC`` (°C).
    """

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


class Pack(Protocol):
    """The battery pack as a controller reads it (any :class:`nrmm.powertrain.BatteryPack`)."""

    def initial_state(self) -> PackState:
        """SoC (0-1) and temperature (°C) at the start of a run."""
        ...

    def open_circuit_voltage_V(self, state: PackState) -> float:
        """``V_0`` in V at a state."""
        ...

    def voltage_V(self, state: PackState, current_A: float) -> float:
        """Terminal voltage in V at a current in A (positive charging)."""
        ...


@runtime_checkable
class Plant(Protocol):
    """The plant as a controller reads it (both plants of :mod:`nrmm.powertrain.plants`)."""

    @property
    def config(self) -> PowertrainConfig:
        """Component parameters (Table 5.1)."""
        ...

    @property
    def dt_s(self) -> float:
        """Sampling time in s (0.01)."""
        ...

    @property
    def engine(self) -> Engine:
        """Engine maps and limits."""
        ...

    @property
    def has_battery(self) -> bool:
        """True for the hybrid plant."""
        ...


@runtime_checkable
class HybridPlant(Plant, Protocol):
    """A plant with ISG and battery pack (:class:`nrmm.powertrain.ParallelHybridPlant`)."""

    @property
    def isg(self) -> Isg:
        """ISG + inverter maps and limits."""
        ...

    @property
    def pack(self) -> Pack:
        """The plant's battery pack (the plant steps it; controllers do not read it)."""
        ...

    @property
    def pack_model(self) -> Pack:
        """The battery pack as the controllers know it (``V_0`` and ``V_0 + R I`` at any state):
        the plant's own pack, or a simpler model of it (the LMN pack's extracted tables)."""
        ...


class Strategy(ABC):
    """An energy manager driven by :func:`nrmm.simulation.simulate`.

    Subclasses set ``name`` (shown in summaries) and implement :meth:`reset` and :meth:`step`;
    :meth:`controller_stats` adds entries (step times in ms, fallbacks) to the run's summary.
    """

    name: str

    @classmethod
    def __subclasshook__(cls, other: type) -> bool | Any:
        """Any class with ``name``, ``reset`` and ``step`` is a Strategy (duck typing)."""
        if cls is Strategy:
            members = ("name", "reset", "step")
            if all(any(m in vars(k) for k in other.__mro__) for m in members):
                return True
        return NotImplemented

    @abstractmethod
    def reset(self, plant: Plant, first: CycleInput) -> float:
        """Prepare a run on ``plant``; return the initial shaft speed in rad/s."""

    @abstractmethod
    def step(self, obs: Observation) -> tuple[float, float]:
        """Set-points ``(T_ice,set, T_isg,set)`` in N·m for this step."""

    def controller_stats(self) -> dict[str, Any]:
        """Entries the run's summary gets from the controller (none by default)."""
        return {}


def require_hybrid_plant(plant: Plant, strategy_name: str) -> HybridPlant:
    """``plant`` as a :class:`HybridPlant`; ValueError naming the strategy if it has no battery."""
    if not (getattr(plant, "has_battery", False) and isinstance(plant, HybridPlant)):
        raise ValueError(
            f"plant: {strategy_name} needs a ParallelHybridPlant, got {type(plant).__name__}"
        )
    return plant
