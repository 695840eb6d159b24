"""Battery pack: the interface the plants use, and the default equivalent-circuit pack.

The interface :class:`BatteryPack` is what the powertrain needs from any pack model: open-circuit
voltage and terminal voltage at a state and current, the current that delivers a requested DC
power, and one time step of SoC and temperature. The default :class:`EquivalentCircuitPack` is the
192S2P module of section 3.6 built from the 4.4 Ah LFP cell B: a series resistance model after
Fig. 4.3 / eq. 4.17,

.. math::
    V = n_s \\left( V_0(\\mathrm{SoC}) + R(\\mathrm{SoC}, \\vartheta) \\, I / n_p \\right)

(current positive when charging, so charging raises the terminal voltage), the coulomb counter of
eq. 4.11 with the coulombic efficiency of eq. 4.19, and the lumped cell thermal model of eq. 2.24
with c_p = 833.34 J/K and h_out = 3.686 W/K per cell (section 3.6.3),

.. math::
    c_p \\dot\\vartheta = h_{out} (\\vartheta_{amb} - \\vartheta) + (I/n_p)^2 R.

The cell tables are data passed in (:class:`CellTables`); the defaults (:data:`LFP_CELL_TABLES`)
are documented generic LFP/graphite values for a 4.4 Ah cylindrical power cell: a flat OCV
plateau around 3.3 V (630 V nominal for 192 cells, as section 3.6), 3.0 mΩ at 25 °C and mid SoC,
rising towards low SoC and by ×1.6 at 10 °C and ×2.3 at 0 °C. They are assumptions, not
measurements; the virtual cell lab (``nrmm.lab``) or a fitted LMN can supply measured tables.
The resistance does not depend on the current in the default (eq. 4.17 allows it).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any, NamedTuple, Protocol, runtime_checkable

import numpy as np

from nrmm.powertrain.maps import Curve, GridMap
from nrmm.powertrain.parameters import BatteryParameters

__all__ = [
    "LFP_CELL_TABLES",
    "BatteryPack",
    "CellTables",
    "EquivalentCircuitPack",
    "PackState",
]


@dataclass(frozen=True)
class CellTables:
    """Open-circuit voltage and internal resistance tables of one cell.

    Parameters
    ----------
    soc : tuple of float
        SoC axis of the OCV table, 0..1, increasing.
    ocv_V : tuple of float
        Cell OCV at ``soc``.
    resistance_soc : tuple of float
        SoC axis of the resistance table.
    resistance_temperature_degC : tuple of float
        Temperature axis of the resistance table.
    resistance_ohm : tuple of tuple of float
        ``R[i][j]`` at ``resistance_soc[i]``, ``resistance_temperature_degC[j]``.
    source : str
        Where the tables come from (stated in every result that uses them).
    """

    soc: tuple[float, ...]
    ocv_V: tuple[float, ...]
    resistance_soc: tuple[float, ...]
    resistance_temperature_degC: tuple[float, ...]
    resistance_ohm: tuple[tuple[float, ...], ...]
    source: str = ""

    def __post_init__(self) -> None:
        soc = np.asarray(self.soc, float)
        if soc.ndim != 1 or soc.size < 2 or np.any(np.diff(soc) <= 0):
            raise ValueError("CellTables.soc: expected >= 2 strictly increasing values")
        if soc[0] < 0 or soc[-1] > 1:
            raise ValueError(f"CellTables.soc: expected values in 0..1, got {soc[0]}..{soc[-1]}")
        if len(self.ocv_V) != soc.size or np.any(np.diff(np.asarray(self.ocv_V)) < 0):
            raise ValueError(
                f"CellTables.ocv_V: expected {soc.size} non-decreasing voltages, got {self.ocv_V!r}"
            )
        r = np.asarray(self.resistance_ohm, float)
        shape = (len(self.resistance_soc), len(self.resistance_temperature_degC))
        if r.shape != shape:
            raise ValueError(f"CellTables.resistance_ohm: expected shape {shape}, got {r.shape}")
        if not np.all(r > 0):
            raise ValueError("CellTables.resistance_ohm: expected positive resistances")

    @classmethod
    def from_lookup(
        cls,
        lookup: Mapping[str, Any],
        ocv_temperature_degC: float = 25.0,
        source: str = "",
        monotone_ocv: bool = False,
    ) -> CellTables:
        """The controllers' tables from a cell model's lookup tables (section 2.4).

        ``lookup`` is what :func:`nrmm.battery.models.interpret.lookup_tables` returns: V0 and
        R_int over SoC x temperature. The OCV table is V0 (the mean of both hysteresis
        branches) at ``ocv_temperature_degC``, interpolated linearly between the lookup's
        temperatures; the resistance table is the mean of the charge and discharge R_int on the
        lookup's grid. A V0 that falls with SoC somewhere raises ValueError naming the nodes,
        unless ``monotone_ocv``: then the OCV table is the closest non-decreasing one (isotonic
        least squares) and ``source`` states the largest change. A non-positive R_int raises.
        """
        try:
            soc = np.asarray(lookup["soc"], float)
            temps = np.asarray(lookup["temperature_degC"], float)
            v0 = np.asarray(lookup["v0_V"], float)
            r = 0.5 * (
                np.asarray(lookup["r_int_charge_ohm"], float)
                + np.asarray(lookup["r_int_discharge_ohm"], float)
            )
        except KeyError as err:
            raise ValueError(f"CellTables.from_lookup: the lookup lacks {err}") from None
        if v0.shape != (soc.size, temps.size) or r.shape != v0.shape:
            raise ValueError(
                f"CellTables.from_lookup: expected tables of shape ({soc.size}, {temps.size}), "
                f"got v0_V {v0.shape}, r_int {r.shape}"
            )
        if temps.size > 1:
            order = np.argsort(temps)
            ocv = np.array(
                [np.interp(ocv_temperature_degC, temps[order], row[order]) for row in v0]
            )
        else:
            ocv = v0[:, 0]
        falling = np.flatnonzero(np.diff(ocv) < 0)
        if falling.size and monotone_ocv:
            from scipy.optimize import isotonic_regression

            raw, ocv = ocv, isotonic_regression(ocv).x
            change_mV = 1e3 * float(np.abs(ocv - raw).max())
            source = f"{source}; V0 made non-decreasing in SoC (largest change {change_mV:.1f} mV)"
        elif falling.size:
            k = int(falling[0])
            raise ValueError(
                f"CellTables.from_lookup: v0_V falls with SoC between {soc[k]:g} and "
                f"{soc[k + 1]:g} ({ocv[k]:.4f} -> {ocv[k + 1]:.4f} V at "
                f"{ocv_temperature_degC:g} °C)"
            )
        return cls(
            soc=tuple(float(v) for v in soc),
            ocv_V=tuple(float(v) for v in ocv),
            resistance_soc=tuple(float(v) for v in soc),
            resistance_temperature_degC=tuple(float(v) for v in temps),
            resistance_ohm=tuple(tuple(float(v) for v in row) for row in r),
            source=source or "lookup tables of a cell model (V0, R_int; section 2.4)",
        )

    def with_connection_resistance(
        self, connection_resistance_ohm: float, n_series: int, n_parallel: int
    ) -> CellTables:
        """These tables with a pack's connection resistance (Σ2, eq. 2.27) folded into every R
        entry as its per-cell share ``R_conn n_p / n_s``: ``n_s (V_0 + R I / n_p)`` then
        carries the pack's ``R_conn I`` exactly (a series-resistance pack's voltage; its heat is
        then counted in the cells)."""
        if connection_resistance_ohm == 0.0:
            return self
        share = connection_resistance_ohm * n_parallel / n_series
        return dataclasses.replace(
            self,
            resistance_ohm=tuple(tuple(r + share for r in row) for row in self.resistance_ohm),
            source=f"{self.source}; plus the pack's connection resistance "
            f"{connection_resistance_ohm:g} Ω",
        )


def _default_resistance() -> tuple[tuple[float, ...], ...]:
    at_25 = (4.2e-3, 3.4e-3, 3.1e-3, 3.0e-3, 3.05e-3, 3.15e-3, 3.4e-3)
    factor = (2.3, 1.6, 1.0, 0.8)  # 0, 10, 25, 40 °C
    return tuple(tuple(r * f for f in factor) for r in at_25)


LFP_CELL_TABLES = CellTables(
    soc=(0.0, 0.05, 0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8, 0.9, 0.95, 1.0),
    ocv_V=(2.80, 3.13, 3.20, 3.245, 3.27, 3.285, 3.295, 3.305, 3.32, 3.33, 3.345, 3.38, 3.50),
    resistance_soc=(0.0, 0.1, 0.2, 0.5, 0.8, 0.9, 1.0),
    resistance_temperature_degC=(0.0, 10.0, 25.0, 40.0),
    resistance_ohm=_default_resistance(),
    source="generic LFP/graphite 4.4 Ah power cell (nrmm default assumption, not a measurement)",
)


class PackState(NamedTuple):
    """State of a pack: SoC (0..1) and lumped cell temperature (°C)."""

    soc: float
    temperature_degC: float


@runtime_checkable
class BatteryPack(Protocol):
    """What the powertrain needs from a battery pack model (current positive when charging)."""

    params: BatteryParameters

    def initial_state(self) -> PackState:
        """State at the start of a run."""
        ...

    def open_circuit_voltage_V(self, state: PackState) -> float:
        """Pack open-circuit voltage."""
        ...

    def voltage_V(self, state: PackState, current_A: float) -> float:
        """Terminal voltage at ``current_A``."""
        ...

    def current_for_power_A(self, state: PackState, power_W: float) -> tuple[float, bool]:
        """Current delivering ``power_W`` to the DC bus (positive = discharge), and feasibility."""
        ...

    def step(self, state: PackState, current_A: float, dt_s: float) -> PackState:
        """State after ``dt_s`` at constant ``current_A``."""
        ...


class EquivalentCircuitPack:
    """Series-resistance pack model of n_s x n_p identical cells with lumped temperature.

    Parameters
    ----------
    params : BatteryParameters, optional
        Arrangement, capacity, limits, coulombic efficiencies, thermal constants.
    cell : CellTables, optional
        OCV and resistance tables of one cell (default :data:`LFP_CELL_TABLES`).
    """

    def __init__(
        self, params: BatteryParameters | None = None, cell: CellTables | None = None
    ) -> None:
        self.params = params if params is not None else BatteryParameters()
        self.cell = cell if cell is not None else LFP_CELL_TABLES
        self._ocv = Curve(np.asarray(self.cell.soc), np.asarray(self.cell.ocv_V))
        self._r = GridMap(
            np.asarray(self.cell.resistance_soc),
            np.asarray(self.cell.resistance_temperature_degC),
            np.asarray(self.cell.resistance_ohm),
        )
        p = self.params
        self._ns, self._np = float(p.n_series), float(p.n_parallel)
        self._coulomb_A_s = p.capacity_Ah * 3600.0
        # the last state's (pack V_0, cell R): one sample asks for them several times
        self._memo_state: tuple[float, float] | None = None
        self._memo = (math.nan, math.nan)
        self._grid: tuple[bytes, np.ndarray, np.ndarray] | None = None  # tables_at_temperature

    def lookup_arrays(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray,
                                     np.ndarray]:  # fmt: skip
        """What compiled code needs for :meth:`open_circuit_voltage_V` and :meth:`voltage_V`:
        the OCV curve (SoC, V), the resistance map (SoC, °C, Ω per cell) and ``[n_s, n_s /
        n_p]`` (pack V_0 = n_s OCV, pack R = n_s / n_p R_cell)."""
        return (self._ocv.x, self._ocv.y, self._r.x, self._r.y, self._r.z,
                np.array([self._ns, self._ns / self._np]))  # fmt: skip

    def _ocv_r_cell(self, state: PackState) -> tuple[float, float]:
        """(pack V_0, cell R) at ``state``, remembered for the last state asked."""
        key = (state.soc, state.temperature_degC)
        if key != self._memo_state:
            self._memo = (
                self._ns * self._ocv.scalar(state.soc),
                self._r.scalar(state.soc, state.temperature_degC),
            )
            self._memo_state = key
        return self._memo

    def initial_state(self) -> PackState:
        """SoC and temperature from the parameters."""
        return PackState(self.params.initial_soc, self.params.initial_degC)

    def open_circuit_voltage_V(self, state: PackState) -> float:
        """n_s · V_0(SoC)."""
        return self._ocv_r_cell(state)[0]

    def resistance_ohm(self, state: PackState) -> float:
        """Pack resistance n_s / n_p · R_cell(SoC, ϑ)."""
        return self._ns / self._np * self._ocv_r_cell(state)[1]

    def voltage_V(self, state: PackState, current_A: float) -> float:
        """Terminal voltage V = V_0 + R I (eq. 4.17 with charging-positive current)."""
        v0, r_cell = self._ocv_r_cell(state)
        return v0 + self._ns / self._np * r_cell * current_A

    def tables_at_temperature(
        self, soc: np.ndarray, temperature_degC: float
    ) -> tuple[np.ndarray, np.ndarray]:
        """V_0 (V) and R (Ω) of the pack at the SoCs ``soc`` and one temperature (vectorised
        :meth:`open_circuit_voltage_V` and :meth:`resistance_ohm`). The last ``soc``'s values
        at every temperature node are kept (the master asks for one grid at every step), so a
        call with it interpolates in the temperature only; ``V_0`` is returned read-only."""
        soc = np.asarray(soc, float)
        key = soc.tobytes()
        if self._grid is None or self._grid[0] != key:
            ocv = self._ns * self._ocv(soc)
            ocv.flags.writeable = False
            self._grid = (key, ocv, self._ns / self._np * self._r.at_y_nodes(soc))
        _, ocv, rows = self._grid
        j, w = self._r.y_segment(float(temperature_degC))
        return ocv, (1.0 - w) * rows[j] + w * rows[j + 1]

    def current_for_power_A(self, state: PackState, power_W: float) -> tuple[float, bool]:
        """Solve ``P = −V I = −(V_0 + R I) I`` for the current (the root nearer zero).

        Returns the current and whether the power is deliverable; beyond the maximum power
        ``V_0² / (4 R)`` the current at maximum power is returned with ``False``.
        """
        v0, r_cell = self._ocv_r_cell(state)
        r = self._ns / self._np * r_cell
        disc = v0 * v0 - 4.0 * r * power_W
        if disc < 0.0:
            return -v0 / (2.0 * r), False
        return (-v0 + math.sqrt(disc)) / (2.0 * r), True

    def heat_W(self, state: PackState, current_A: float) -> float:
        """Joule heat of the whole pack, n_s n_p (I/n_p)² R_cell."""
        return self.resistance_ohm(state) * current_A * current_A

    def step(self, state: PackState, current_A: float, dt_s: float) -> PackState:
        """Coulomb counting (eq. 4.11, 4.19) and the cell thermal model (eq. 2.24), explicit."""
        p = self.params
        eta = p.charge_efficiency if current_A > 0 else p.discharge_efficiency  # eq. 4.19
        soc = state.soc + eta * current_A * dt_s / self._coulomb_A_s  # eq. 4.11
        i_cell = current_A / self._np
        r_cell = self._ocv_r_cell(state)[1]
        heat = i_cell * i_cell * r_cell
        flow = p.cell_heat_transfer_W_K * (p.ambient_degC - state.temperature_degC) + heat
        temperature = state.temperature_degC + dt_s * flow / p.cell_heat_capacity_J_K  # eq. 2.24
        return PackState(soc, temperature)
