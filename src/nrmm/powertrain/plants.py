"""The plants: the parallel diesel-electric hybrid of Fig. 1.4 and the conventional machine.

Both step at ``dt_s`` (0.01 s) with the same signature, so one runner drives either:

``state, current_A, voltage_V, t_ice_set, t_isg_set =``
``plant.step(state, T_ice_set, T_isg_set, P_load)``

Order of one step k (all of it from the values at k, as eq. 4.8-4.10):

1. the set-points are clipped to the limits at ω(k) (engine full-load/motoring torque; ISG
   torque limits at ω(k) and the terminal voltage of the previous step);
2. the ISG's DC power at (ω(k), T_isg(k)) gives the battery current from the pack model;
3. the shaft speed follows eq. 4.4, the torques follow eq. 4.5/4.6 towards the clipped set-points;
4. the pack (SoC, temperature) and the ISG temperature advance with the step's current and loss;
5. a speed below the engine's stall speed stalls the machine: it stays at rest from then on and the
   state says ``stalled`` (the runner reports it; nothing is hidden or clipped away).

A battery power request the pack cannot meet is flagged in the state after the step
(``battery_power_limited``): a discharge beyond the maximum power ``V_0²/(4R)`` of the pack's
``V_0``/``R`` source (the pack then delivers that maximum), or a charge whose terminal voltage
exceeds the pack's voltage limit, i.e. beyond ``V_max (V_max − V_0) / R``.

The hybrid plant's ``isg_limit_factor`` (0..1, default 1) scales the ISG torque limit of one step:
an inverter derating, as fault injection uses it.
"""

from __future__ import annotations

from typing import NamedTuple

from nrmm.powertrain.engine import Engine
from nrmm.powertrain.isg import Isg
from nrmm.powertrain.map_files import cell_tables_of
from nrmm.powertrain.pack import BatteryPack, EquivalentCircuitPack, PackState
from nrmm.powertrain.parameters import PowertrainConfig
from nrmm.powertrain.shaft import Shaft

__all__ = ["ConventionalPlant", "ParallelHybridPlant", "PlantState"]

_NAN = float("nan")


class PlantState(NamedTuple):
    """State of a plant between steps (SoC, temperatures and voltage NaN without a battery)."""

    speed_rad_s: float
    torque_ice_Nm: float
    torque_isg_Nm: float
    soc: float
    battery_degC: float
    isg_degC: float
    voltage_V: float
    stalled: bool
    battery_power_limited: bool = False  # the step that led here asked the pack for too much


def _check_dt(dt_s: float, expected: float) -> float:
    if not dt_s > 0:
        raise ValueError(f"dt_s: expected a positive step, got {dt_s!r}")
    if expected and abs(dt_s - expected) > 1e-12:
        raise ValueError(
            f"dt_s: the plant runs at {expected} s, got {dt_s} s (resample explicitly)"
        )
    return dt_s


def _configured_pack(config: PowertrainConfig) -> BatteryPack:
    """The pack ``config.battery.pack_model`` names."""
    battery = config.battery
    if battery.pack_model == "lmn":
        from nrmm.powertrain.lmn_pack import CellClass, LmnPack

        classes = tuple(
            CellClass(int(n), c, r)
            for n, c, r in zip(
                battery.cell_class_n_series or (),
                battery.cell_class_capacity_factors or (),
                battery.cell_class_resistance_factors or (),
                strict=True,
            )
        )
        return LmnPack(
            battery,
            cell_classes=classes or None,
            connection_resistance_ohm=battery.connection_resistance_ohm,
            dt_s=config.dt_s,
        )
    return EquivalentCircuitPack(battery, cell_tables_of(battery))


def _stalled_state(state: PlantState) -> PlantState:
    return state._replace(speed_rad_s=0.0, torque_ice_Nm=0.0, torque_isg_Nm=0.0, stalled=True)


class ConventionalPlant:
    """Engine-only machine: engine + shaft (the ISG torque must stay zero).

    Parameters
    ----------
    config : PowertrainConfig, optional
    engine : Engine, optional
        Reuse an engine (its maps take a moment to build).
    """

    has_battery = False

    def __init__(
        self, config: PowertrainConfig | None = None, engine: Engine | None = None
    ) -> None:
        self.config = config if config is not None else PowertrainConfig()
        self.dt_s = _check_dt(self.config.dt_s, 0.0)
        self.engine = engine if engine is not None else Engine(self.config.engine)
        self.shaft = Shaft(self.config.shaft)
        self._a_ice = self.engine.lag_coefficient(self.dt_s)
        self._k_shaft = self.dt_s / self.shaft.inertia_kg_m2
        self._stall = self.config.engine.stall_speed_rad_s

    def initial_state(self, speed_rad_s: float) -> PlantState:
        """At rest in torque, running at ``speed_rad_s``."""
        if not speed_rad_s >= self._stall:
            raise ValueError(
                f"speed_rad_s: expected a running engine (>= {self._stall:.1f} rad/s), "
                f"got {speed_rad_s!r}"
            )
        return PlantState(float(speed_rad_s), 0.0, 0.0, _NAN, _NAN, _NAN, _NAN, False)

    def step(
        self,
        state: PlantState,
        torque_ice_set_Nm: float,
        torque_isg_set_Nm: float,
        load_power_W: float,
        isg_limit_factor: float = 1.0,
    ) -> tuple[PlantState, float, float, float, float]:
        """One step: ``(state, current_A, voltage_V, applied T_ice_set, applied T_isg_set)``
        (``isg_limit_factor`` is accepted for a uniform signature; there is no ISG)."""
        if torque_isg_set_Nm != 0.0:
            raise ValueError(
                f"torque_isg_set_Nm: the conventional machine has no ISG, got {torque_isg_set_Nm!r}"
            )
        if state.stalled:
            return state, 0.0, _NAN, 0.0, 0.0
        w = state.speed_rad_s
        t_min, t_max = self.engine.torque_limits_scalar(w)
        t_set = t_min if torque_ice_set_Nm < t_min else min(torque_ice_set_Nm, t_max)
        t_ice = state.torque_ice_Nm
        w_next = w + self._k_shaft * (t_ice - load_power_W / w)  # eq. 4.4
        a = self._a_ice
        t_next = a * t_ice + (1.0 - a) * t_set  # eq. 4.5
        new = state._replace(speed_rad_s=w_next, torque_ice_Nm=t_next)
        if w_next < self._stall:
            new = _stalled_state(new)
        return new, 0.0, _NAN, t_set, 0.0


class ParallelHybridPlant:
    """Parallel hybrid of Fig. 1.4: engine and ISG on one shaft, ISG fed by the battery pack.

    Parameters
    ----------
    config : PowertrainConfig, optional
    pack : BatteryPack, optional
        The plant's pack. Default by ``config.battery.pack_model``: ``"ecm"`` the
        :class:`EquivalentCircuitPack` of the battery parameters and cell tables
        (:func:`nrmm.powertrain.map_files.cell_tables_of`), ``"lmn"`` the
        :class:`~nrmm.powertrain.lmn_pack.LmnPack` of ``battery.cell_model_file``.
    engine : Engine, optional
    isg : Isg, optional
    pack_model : BatteryPack, optional
        The pack as the onboard software (energy managers, BMS) knows it, read as ``V_0`` and
        ``V_0 + R I`` at any state. Default: the pack's ``controller_pack`` where it has one
        (the LMN pack's extracted tables), else the pack itself.
    """

    has_battery = True

    def __init__(
        self,
        config: PowertrainConfig | None = None,
        pack: BatteryPack | None = None,
        engine: Engine | None = None,
        isg: Isg | None = None,
        pack_model: BatteryPack | None = None,
    ) -> None:
        self.config = config if config is not None else PowertrainConfig()
        self.dt_s = _check_dt(self.config.dt_s, 0.0)
        self.engine = engine if engine is not None else Engine(self.config.engine)
        self.isg = isg if isg is not None else Isg(self.config.isg)
        self.pack = pack if pack is not None else _configured_pack(self.config)
        if not isinstance(self.pack, BatteryPack):
            raise TypeError(f"pack: expected a BatteryPack, got {type(self.pack).__name__}")
        if pack_model is None:
            pack_model = getattr(self.pack, "controller_pack", self.pack)
        if not isinstance(pack_model, BatteryPack):
            raise TypeError(f"pack_model: expected a BatteryPack, got {type(pack_model).__name__}")
        self.pack_model = pack_model
        self.shaft = Shaft(self.config.shaft)
        self._a_ice = self.engine.lag_coefficient(self.dt_s)
        self._a_isg = self.isg.lag_coefficient(self.dt_s)
        self._k_shaft = self.dt_s / self.shaft.inertia_kg_m2
        self._stall = self.config.engine.stall_speed_rad_s
        self._voltage_max = self.config.battery.voltage_max_V

    def initial_state(self, speed_rad_s: float) -> PlantState:
        """Running at ``speed_rad_s``, torques zero, the pack at its initial state with its
        terminal voltage at rest (zero current: the OCV of the ECM pack; the LMN pack's cells on
        the hysteresis branch they start on, not the mean of both branches)."""
        if not speed_rad_s >= self._stall:
            raise ValueError(
                f"speed_rad_s: expected a running engine (>= {self._stall:.1f} rad/s), "
                f"got {speed_rad_s!r}"
            )
        pack = self.pack.initial_state()
        v = self.pack.voltage_V(pack, 0.0)
        return PlantState(
            float(speed_rad_s), 0.0, 0.0, pack.soc, pack.temperature_degC,
            self.config.isg.initial_degC, v, False,
        )  # fmt: skip

    def step(
        self,
        state: PlantState,
        torque_ice_set_Nm: float,
        torque_isg_set_Nm: float,
        load_power_W: float,
        isg_limit_factor: float = 1.0,
    ) -> tuple[PlantState, float, float, float, float]:
        """One step: ``(state, current_A, voltage_V, applied T_ice_set, applied T_isg_set)``."""
        if state.stalled:
            return state._replace(battery_power_limited=False), 0.0, state.voltage_V, 0.0, 0.0
        w = state.speed_rad_s
        t_min, t_max = self.engine.torque_limits_scalar(w)
        ti_set = t_min if torque_ice_set_Nm < t_min else min(torque_ice_set_Nm, t_max)
        g_max = self.isg.max_torque_scalar(w, state.voltage_V) * isg_limit_factor
        tg_set = -g_max if torque_isg_set_Nm < -g_max else min(torque_isg_set_Nm, g_max)
        t_ice, t_isg = state.torque_ice_Nm, state.torque_isg_Nm
        pack_state = PackState(state.soc, state.battery_degC)
        p_el = self.isg.electrical_power_scalar(w, t_isg)
        current, feasible = self.pack.current_for_power_A(pack_state, p_el)
        voltage = self.pack.voltage_V(pack_state, current)
        limited = not feasible or (current > 0.0 and voltage > self._voltage_max)
        w_next = w + self._k_shaft * (t_ice + t_isg - load_power_W / w)  # eq. 4.4
        a, b = self._a_ice, self._a_isg
        ti_next = a * t_ice + (1.0 - a) * ti_set  # eq. 4.5
        tg_next = b * t_isg + (1.0 - b) * tg_set  # eq. 4.6
        pack_next = self.pack.step(pack_state, current, self.dt_s)
        loss = abs(p_el - t_isg * w)
        isg_deg = self.isg.temperature_step(state.isg_degC, loss, self.dt_s)
        new = PlantState(
            w_next, ti_next, tg_next, pack_next.soc, pack_next.temperature_degC, isg_deg, voltage,
            False, limited,
        )  # fmt: skip
        if w_next < self._stall:
            new = _stalled_state(new)
        return new, current, voltage, ti_set, tg_set
