r"""The LMN plant pack: n_s x n_p cells whose voltage comes from an identified cell LMN.

The accurate nonlinear battery model in the loop of section 1.2 / 3.6, and beside it the
simpler model the controllers get (eq. 4.17): :class:`LmnPack` implements the
:class:`~nrmm.powertrain.pack.BatteryPack` protocol the plants use, and its
``controller_pack`` is the series-resistance :class:`~nrmm.powertrain.pack.EquivalentCircuitPack`
of the V0 and R_int tables extracted from the same LMN (section 2.4,
:meth:`CellTables.from_lookup <nrmm.powertrain.pack.CellTables.from_lookup>`): a real
plant-model mismatch, where the ECM pack's controllers and plant share one model. It is the
shipped machine's pack (``[battery] pack_model = "lmn"``).

The pack, per step of ``t_s`` (the plant's 0.01 s) at pack current ``I`` (positive charging):

* every cell of a parallel group carries ``I / n_p``; the series positions are split into cell
  classes (:class:`CellClass`: how many positions, a capacity factor and a resistance factor,
  the cell-to-cell spread), each a :class:`~nrmm.powertrain.lmn_cell_step.StreamingCell`
  stepped with its own SoC, low-passed currents, hysteresis state and temperature; a class's
  resistance factor scales the current-dependent part of its voltage (``R_0 I + Σ R_τ I_τ``);
* the pack voltage is that of the module model Σ2 (eq. 2.27):
  ``V = Σ_c n_c V_c + R_conn I`` with a connection resistance ``R_conn`` (default 0);
* SoC by coulomb counting per class (eq. 4.11/4.19 with the cell model's η_cha), on the cell
  capacity the model was identified with times the class's factor (the machine file's
  ``cell_capacity_Ah`` stays what the controllers and the BMS believe);
* temperature per class by the thermal model eq. 2.24 (explicit step, as the ECM pack), heated by
  the cell's loss ``q = V I − V_0 η I``: the overpotential loss ``(V − V_0) I`` plus the charge
  lost to the coulombic efficiency (in steady state ``I² R_int``, the ECM pack's heat);
* the reported pack SoC and temperature are the means over the series positions.

The current that delivers a requested DC power solves ``P = −V(I) I`` with the pack voltage
over the next step at frozen validities (the start-of-step SoC and temperature, the hysteresis
branch of the power's sign), ``V ≈ A + B I`` plus ``G I_0 asinh(I / (n_p I_0))`` where the cell
model has the overpotential input: a quadratic without it, else Newton from zero current on
the power's branch, concave for discharge and convex for charge
(:func:`~nrmm.powertrain.lmn_pack_kernel.pack_current_for_power`); the root
nearer zero, beyond the maximum power the maximum-power current with ``feasible = False`` (as
the ECM pack). The
step's voltage is then the network's own output at that current (validities at the end-of-step
SoC), so the power delivered differs from the request by the validities' change over one 10 ms
step (below 1e-4 relative on the shipped model).

**Streaming.** The pack's dynamic state (per class SoC, temperature, low passes, hysteresis) is
carried inside the object between calls, as a plant's is: ``initial_state()`` starts it at rest,
and a call with a :class:`~nrmm.powertrain.pack.PackState` the pack did not produce last restarts
it at rest at that state (a new run, a resumed repetition). ``voltage_V(state, I)`` is therefore
the terminal voltage if ``I`` flows over the *next* step, not a static map: controllers must
read ``controller_pack``, and :class:`~nrmm.powertrain.plants.ParallelHybridPlant` hands them
that (its ``pack_model``).
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from nrmm.powertrain.lmn_cell_step import CellDynamics, StreamingCell
from nrmm.powertrain.lmn_pack_kernel import (
    pack_advance,
    pack_affine_voltage,
    pack_current_for_power,
)
from nrmm.powertrain.pack import CellTables, EquivalentCircuitPack, PackState
from nrmm.powertrain.parameters import BatteryParameters

__all__ = [
    "CONTROLLER_SOC_GRID",
    "DEFAULT_CELL_MODEL",
    "CellClass",
    "LmnPack",
    "cell_model_of",
    "controller_tables",
    "limit_crate",
    "load_cell_model",
    "pack_controller_tables",
]

DEFAULT_CELL_MODEL = "nrmm:cells/lfp_virtual_cell_lmn.json"
CONTROLLER_SOC_GRID = tuple(round(0.05 * k, 2) for k in range(1, 20))  # 0.05 .. 0.95


@dataclass(frozen=True)
class CellClass:
    """``n_series`` series positions whose cells have a scaled capacity and resistance."""

    n_series: int
    capacity_factor: float = 1.0
    resistance_factor: float = 1.0

    def __post_init__(self) -> None:
        if not (isinstance(self.n_series, int) and self.n_series >= 1):
            raise ValueError(f"CellClass.n_series: expected an integer >= 1, got {self.n_series!r}")
        for name in ("capacity_factor", "resistance_factor"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0.0):
                raise ValueError(f"CellClass.{name}: expected a positive factor, got {value!r}")


def load_cell_model(reference: str) -> Any:
    """An LMN cell model file: ``nrmm:cells/...`` (package data) or a path."""
    from importlib import resources

    from nrmm.battery.models.io import load_model
    from nrmm.powertrain.map_files import PACKAGE_PREFIX

    if reference.startswith(PACKAGE_PREFIX):
        resource = resources.files("nrmm") / "data" / reference.removeprefix(PACKAGE_PREFIX)
        with resources.as_file(resource) as path:
            if not path.is_file():
                raise ValueError(f"battery.cell_model_file {reference!r}: no such package file")
            return load_model(path)
    try:
        return load_model(reference)
    except (OSError, ValueError) as err:
        raise ValueError(f"battery.cell_model_file {reference!r}: {err}") from None


def cell_model_of(battery: BatteryParameters) -> Any:
    """The cell model of ``battery.cell_model_file`` (empty: :data:`DEFAULT_CELL_MODEL`), loaded
    once per file and process (a model file is read-only data)."""
    return _cached_cell_model(battery.cell_model_file or DEFAULT_CELL_MODEL)


@functools.lru_cache(maxsize=8)
def _cached_cell_model(reference: str) -> Any:
    return load_cell_model(reference)


def controller_tables(
    model: Any,
    temperatures_degC: tuple[float, ...] | None = None,
    ocv_temperature_degC: float = 25.0,
    resistance_crate: float | None = None,
) -> CellTables:
    """V0(SoC) and R(SoC, ϑ) of a cell model for the controllers (section 2.4, eq. 4.17).

    The SoC nodes are those of :data:`CONTROLLER_SOC_GRID` inside the model's training SoC
    range (outside it the network extrapolates; the tables hold their end values there);
    ``temperatures_degC`` default: the model's training temperature range in 5 steps. Where
    the network's V0 dips with SoC the OCV table is made non-decreasing (its ``source`` says by
    how much): a controller and an EKF need a monotone OCV; the plant keeps the network. R is
    the steady-state chord from zero to ``resistance_crate`` times the capacity (the mean of
    both branches; default: :func:`limit_crate` of the shipped pack): for a model linear in
    the current the steady-state gain of section 2.4 itself; with the Butler-Volmer term,
    whose tangent at zero current is several times the resistance a loaded cell shows, the
    linear model ``V_0 + R I`` the controllers need, exact at that current.
    """
    from nrmm.battery.models.features import SOC_COLUMN
    from nrmm.battery.models.interpret import lookup_tables

    low, high = model.network_.scalers.get(SOC_COLUMN, (0.0, 1.0))
    soc = [s for s in CONTROLLER_SOC_GRID if low <= s <= high]
    if len(soc) < 2:
        raise ValueError(
            f"cell model: its training SoC range {low:.3f}..{high:.3f} holds fewer than two of "
            f"the controller table's SoC nodes {CONTROLLER_SOC_GRID}"
        )
    if resistance_crate is None:
        resistance_crate = limit_crate(BatteryParameters(), model)
    if not (math.isfinite(resistance_crate) and resistance_crate > 0.0):
        raise ValueError(f"resistance_crate: expected a C-rate > 0, got {resistance_crate!r}")
    current = resistance_crate * float(model.capacity_Ah_)
    lookup = lookup_tables(model, soc, temperatures_degC, resistance_current_A=current)
    n_records = len(model.training_.get("sources", ()))
    source = (
        f"V0 and R_int extracted from a cell LMN (section 2.4; {n_records} training sources; "
        f"R_int the steady-state chord to {resistance_crate:.3g}C)"
    )
    return CellTables.from_lookup(lookup, ocv_temperature_degC, source, monotone_ocv=True)


def limit_crate(battery: BatteryParameters, model: Any) -> float:
    """The cell's share of the pack's current limit as a C-rate of the cell model's capacity:
    ``max(I_max, −I_min) / (n_p C)``, the current at which the controllers' windows bind."""
    limit_A = max(battery.current_max_A, -battery.current_min_A)
    return limit_A / battery.n_parallel / float(model.capacity_Ah_)


def pack_controller_tables(
    model: Any, battery: BatteryParameters, connection_resistance_ohm: float
) -> CellTables:
    """The controllers' tables of a pack of ``model`` cells (eq. 4.17): :func:`controller_tables`
    at the pack's initial temperature with the resistance chord to the cell's share of the
    current limit (:func:`limit_crate`), the pack's connection resistance folded in.

    Why the chord at the limit: the controllers' one use of R that must not be wrong is the
    current and voltage window (how much power the pack gives before its voltage floor, eq.
    4.30-4.32); with the Butler-Volmer term the chord to a small current is several times the
    resistance the loaded cell shows: with a chord at 6.3C ECMS drew only 98 A on a load step
    beyond the engine and stalled it, with the chord at the limit it draws 206 A and holds the
    shaft (`python tools/pack_capability.py`). Below the limit the chord under-states the loss
    (a mismatch of the plant against its controllers' model)."""
    cell = controller_tables(
        model,
        ocv_temperature_degC=battery.initial_degC,
        resistance_crate=limit_crate(battery, model),
    )
    return cell.with_connection_resistance(
        connection_resistance_ohm, battery.n_series, battery.n_parallel
    )


_SNAPSHOT_FIELDS = ("soc", "temperature_degC", "hysteresis", "lowpass_A")


class LmnPack:
    """Pack of LMN cells in the plant (see the module notes).

    Parameters
    ----------
    params : BatteryParameters, optional
        Arrangement, limits, thermal constants, initial state.
    cell_model : LmnCellModel, optional
        A feedback-free cell LMN (default: the shipped virtual-cell model
        :data:`DEFAULT_CELL_MODEL`).
    cell_classes : sequence of CellClass, optional
        The series positions by class; their ``n_series`` add up to ``params.n_series``
        (default: one class of identical cells).
    connection_resistance_ohm : float
        ``R_conn`` of the module model Σ2 (eq. 2.27), pack level, >= 0.
    controller_cell : CellTables, optional
        The controllers' tables (default :func:`controller_tables` of ``cell_model`` at the
        pack's initial temperature).
    dt_s : float
        The step the pack is advanced by (the plant's; the network holds at any step).
    """

    def __init__(
        self,
        params: BatteryParameters | None = None,
        cell_model: Any | None = None,
        cell_classes: tuple[CellClass, ...] | list[CellClass] | None = None,
        connection_resistance_ohm: float = 0.0,
        controller_cell: CellTables | None = None,
        dt_s: float = 0.01,
    ) -> None:
        self.params = params if params is not None else BatteryParameters()
        p = self.params
        if not (math.isfinite(dt_s) and dt_s > 0.0):
            raise ValueError(f"dt_s: expected a positive step, got {dt_s!r}")
        self.dt_s = float(dt_s)
        self.cell_model = cell_model if cell_model is not None else cell_model_of(p)
        self.cell_step = StreamingCell(self.cell_model)
        classes = tuple(cell_classes) if cell_classes else (CellClass(p.n_series),)
        if sum(c.n_series for c in classes) != p.n_series:
            raise ValueError(
                f"cell_classes: their n_series add up to {sum(c.n_series for c in classes)}, "
                f"expected the pack's battery.n_series = {p.n_series}"
            )
        self.cell_classes = classes
        if not (math.isfinite(connection_resistance_ohm) and connection_resistance_ohm >= 0.0):
            raise ValueError(
                f"connection_resistance_ohm: expected >= 0, got {connection_resistance_ohm!r}"
            )
        self.connection_resistance_ohm = float(connection_resistance_ohm)
        if controller_cell is None:
            controller_cell = pack_controller_tables(
                self.cell_model, p, self.connection_resistance_ohm
            )
        self.cell = controller_cell
        self.controller_pack = EquivalentCircuitPack(p, controller_cell)
        self._np = float(p.n_parallel)
        self._counts = np.array([c.n_series for c in classes], float)
        self._weights = self._counts / self._counts.sum()
        self._count_list = [float(c.n_series) for c in classes]
        nominal = self.cell_step.capacity_Ah
        self._capacity = [nominal * c.capacity_factor for c in classes]
        self._capacity_As = 3600.0 * np.array(self._capacity)
        self._resistance = np.array([c.resistance_factor for c in classes])
        self._alpha = np.array(self.cell_step.alphas(self.dt_s))
        n_classes, n_lowpass = len(classes), self.cell_step.n_lowpass
        # the classes' state now and after the next step: swapped by step(), never reallocated
        # soc, temperature, hysteresis, heat (of the step into it), low passes
        self._now, self._next = (
            (*(np.zeros(n_classes) for _ in range(4)), np.zeros((n_classes, n_lowpass)))
            for _ in range(2)
        )
        self._blend = self.cell_step.blend_arrays
        self._thermal = np.array(
            [p.cell_heat_transfer_W_K, p.ambient_degC, p.cell_heat_capacity_J_K], float
        )
        self._state: PackState | None = None
        self._pending: tuple[Any, ...] | None = None
        self.restart(self.initial_state())

    # -- state ----------------------------------------------------------------------------
    @property
    def capacity_Ah(self) -> float:
        """The pack's capacity: n_p times the mean cell capacity over the series positions."""
        return self._np * float(self._counts @ np.asarray(self._capacity)) / self._counts.sum()

    @property
    def cells(self) -> tuple[CellDynamics, ...]:
        """The present state of each cell class."""
        soc, temperature, hysteresis, _, lowpass = self._now
        return tuple(
            CellDynamics(float(s), float(t), tuple(float(x) for x in lp), float(h))
            for s, t, lp, h in zip(soc, temperature, lowpass, hysteresis, strict=True)
        )

    def initial_state(self) -> PackState:
        """SoC and temperature from the parameters; the cells start at rest there."""
        state = PackState(self.params.initial_soc, self.params.initial_degC)
        self.restart(state)
        return state

    def restart(self, state: PackState) -> None:
        """Every class at rest at ``state`` (SoC, temperature), hysteresis after discharge."""
        rest = self.cell_step.at_rest(state.soc, state.temperature_degC)
        soc, temperature, hysteresis, heat, lowpass = self._now
        soc[:], temperature[:], hysteresis[:] = rest.soc, rest.temperature_degC, rest.hysteresis
        heat[:], lowpass[:] = 0.0, 0.0
        self._state = PackState(float(state.soc), float(state.temperature_degC))
        self._pending = None

    def snapshot(self) -> dict[str, Any]:
        """The cells' state now, as plain lists (JSON-ready): what the mean SoC and temperature
        of :class:`PackState` do not carry (per class: SoC, temperature, hysteresis state, low
        passes). :meth:`restore` puts it back, so a resumed run continues exactly."""
        assert self._state is not None  # set by restart() in __init__
        soc, temperature, hysteresis, _, lowpass = self._now
        return {
            "pack_state": [self._state.soc, self._state.temperature_degC],
            "soc": soc.tolist(),
            "temperature_degC": temperature.tolist(),
            "hysteresis": hysteresis.tolist(),
            "lowpass_A": lowpass.tolist(),
        }

    def restore(self, snapshot: dict[str, Any]) -> None:
        """The cells at a :meth:`snapshot` of a pack of the same classes and cell model."""
        soc, temperature, hysteresis, heat, lowpass = self._now
        try:
            values = [np.asarray(snapshot[k], float) for k in _SNAPSHOT_FIELDS]
            mean = PackState(*map(float, snapshot["pack_state"]))
        except (KeyError, TypeError, ValueError) as err:
            raise ValueError(f"pack snapshot: expected the fields of snapshot() ({err})") from None
        for name, value, target in zip(
            _SNAPSHOT_FIELDS, values, (soc, temperature, hysteresis, lowpass), strict=True
        ):
            if value.shape != target.shape:
                raise ValueError(
                    f"pack snapshot: {name} has shape {value.shape}, this pack's {target.shape} "
                    "(another number of cell classes or low passes)"
                )
            target[...] = value
        heat[:] = 0.0
        self._state, self._pending = mean, None

    def _sync(self, state: PackState) -> None:
        if self._state is None or state != self._state:  # PackState: a tuple, compared as one
            self.restart(state)

    # -- the protocol ---------------------------------------------------------------------
    def open_circuit_voltage_V(self, state: PackState) -> float:
        """``Σ_c n_c V_0(SoC_c, ϑ_c)`` of the cells as they are (``state`` syncs them)."""
        self._sync(state)
        soc, temperature = self._now[:2]
        return sum(
            n * self.cell_step.open_circuit_voltage_V(float(s), float(t))
            for n, s, t in zip(self._count_list, soc, temperature, strict=True)
        )

    def affine_voltage(self, state: PackState, charging: bool) -> tuple[float, float, float]:
        """``(A, B, G)``: the pack voltage over the next step is about
        ``A + B I + G I_0 asinh(I / (n_p I_0))`` (``G = 0`` without the overpotential input)."""
        self._sync(state)
        soc, temperature, hysteresis, _, lowpass = self._now
        return pack_affine_voltage(
            bool(charging), soc, temperature, hysteresis, lowpass,
            self._counts, self._capacity_As, self._resistance, self._np,
            self.connection_resistance_ohm, self.dt_s, self._alpha,
            self.cell_step.coulombic_efficiency, self.cell_step.has_hysteresis,
            *self._blend,
        )  # fmt: skip

    def current_for_power_A(self, state: PackState, power_W: float) -> tuple[float, bool]:
        """Current delivering ``power_W`` to the DC bus (positive = discharge), linearised
        (see the module notes); beyond the maximum power the maximum-power current, False."""
        a, b, g = self.affine_voltage(state, charging=power_W < 0.0)
        if g != 0.0:
            current, feasible = pack_current_for_power(
                a, b, g, self._np, self.cell_step.overpotential_scale_A, float(power_W)
            )
            return float(current), bool(feasible)
        if b <= 0.0:  # no resistance left in the linearisation: P = −A I
            return -power_W / a, True
        disc = a * a - 4.0 * b * power_W
        if disc < 0.0:
            return -a / (2.0 * b), False
        return (-a + math.sqrt(disc)) / (2.0 * b), True

    def voltage_V(self, state: PackState, current_A: float) -> float:
        """Terminal voltage if ``current_A`` flows over the next step (the network's output)."""
        return self._advance(state, current_A)

    def heat_W(self, state: PackState, current_A: float) -> float:
        """Loss of the whole pack over the next step at ``current_A``: the cells' ``V I − V_0 η
        I`` and the connection's ``R_conn I²``."""
        self._advance(state, current_A)
        cells = float(self._counts @ self._next[3]) * self._np
        return cells + self.connection_resistance_ohm * current_A * current_A

    def step(self, state: PackState, current_A: float, dt_s: float) -> PackState:
        """Advance every class by one step at ``current_A``: SoC, low passes, hysteresis,
        temperature (eq. 2.24); returns the mean SoC and temperature."""
        if abs(dt_s - self.dt_s) > 1e-12:
            raise ValueError(
                f"dt_s: this pack steps by {self.dt_s} s (its dt_s), got {dt_s} s; build it "
                "with the plant's step"
            )
        self._advance(state, current_A)
        self._now, self._next = self._next, self._now
        soc, temperature = self._now[:2]
        if len(soc) == 1:
            mean_soc, mean_temperature = float(soc[0]), float(temperature[0])
        else:
            mean_soc = float(self._weights @ soc)
            mean_temperature = float(self._weights @ temperature)
        self._state = PackState(mean_soc, mean_temperature)
        self._pending = None
        return self._state

    # -- helpers --------------------------------------------------------------------------
    def _advance(self, state: PackState, current_A: float) -> float:
        """The next step at ``current_A`` into ``self._next``: the classes after it, each
        cell's loss in W; returns the pack voltage. Cached for the step that follows."""
        self._sync(state)
        cached = self._pending
        if cached is not None and cached[0] == state and cached[1] == current_A:
            return float(cached[2])
        soc, temperature, hysteresis, _, lowpass = self._now
        soc_out, temperature_out, hysteresis_out, heat_out, lowpass_out = self._next
        voltage = pack_advance(  # type: ignore[call-arg]
            float(current_A), soc, temperature, hysteresis, lowpass,
            self._counts, self._capacity_As, self._resistance, self._np,
            self.connection_resistance_ohm, self.dt_s, self._alpha,
            self.cell_step.coulombic_efficiency, self.cell_step.has_hysteresis,
            self.cell_step.zero_current_A, self._thermal,
            self.cell_step.overpotential_scale_A, *self._blend,
            soc_out, temperature_out, hysteresis_out, lowpass_out, heat_out,
        )  # fmt: skip
        self._pending = (state, current_A, voltage)
        return voltage
