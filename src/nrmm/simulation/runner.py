"""The fixed-step 10 ms closed loop: duty cycle -> guarded strategy -> plant, then emissions.

Per step k the strategy sees the plant's state at k and the cycle's row k (through
:class:`nrmm.control.guard.GuardedController`, which checks the observation and falls back when
the strategy fails), returns set-points, and the plant advances to k+1. No set-point that is not
finite ever reaches the plant: the runner checks every one and stops with an error if the guard
were ever to let one through. After each repetition, fuel and emission flows are evaluated on its
trajectory at once (vectorised maps, soot with the torque gradient, continued across the
repetition boundary). A cycle repeated n times runs back to back with the states carried over
(the dissertation averages 10 repetitions so that SoC effects cancel); the summary averages the
repetitions.

Long and interruptible runs:

* ``on_repetition`` receives every finished repetition (:class:`RepetitionRecord`: its table,
  its summary row, the plant state after it) as soon as it is done, so a caller can write it
  away; with ``keep_table=False`` the runner keeps no time series, and memory does not grow with
  the number of repetitions;
* ``finished`` are records of repetitions done before (read back from disk): they are not
  simulated again. The controller is brought to exactly the state it had after them by feeding it
  the observations recorded in their tables (the plant is not stepped), and the plant continues
  from the recorded end state, so a resumed run gives the same trajectory as an uninterrupted one.
"""

from __future__ import annotations

import math
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np
import pandas as pd
from threadpoolctl import threadpool_limits
from tqdm import tqdm

from nrmm.control.base import CycleInput, Observation, Strategy
from nrmm.control.flags import StepFlag
from nrmm.control.guard import GuardedController
from nrmm.cycles.schema import validate_duty_cycle
from nrmm.powertrain.plants import ConventionalPlant, ParallelHybridPlant, PlantState
from nrmm.simulation.faults import FaultPlan
from nrmm.simulation.injection import FaultInjector
from nrmm.simulation.results import SimulationResult, combine_repetitions, summarize

if TYPE_CHECKING:
    from nrmm.simulation.bms import OnboardBms

__all__ = ["RepetitionRecord", "repeat_cycle", "simulate"]

_COLUMNS = (
    "speed_rad_s",
    "torque_ice_Nm",
    "torque_isg_Nm",
    "torque_ice_set_Nm",
    "torque_isg_set_Nm",
    "soc",
    "current_A",
    "voltage_V",
    "battery_degC",
    "isg_degC",
    "stalled",
    "step_flags",
    "fallback_level",
    "faults_injected",
)
_CLIPPED_TOLERANCE_NM = 1e-6


@dataclass
class RepetitionRecord:
    """One finished repetition: its results table, its summary row and the plant state after it
    (``end_state``) with the battery current of its last step (``end_current_A``), and the
    pack's hidden state then where it has one (``end_pack``: the LMN pack's cells, see
    :meth:`nrmm.powertrain.lmn_pack.LmnPack.snapshot`)."""

    index: int
    table: pd.DataFrame
    summary: dict[str, Any]
    end_state: PlantState
    end_current_A: float
    end_pack: dict[str, Any] | None = None


def _pack_snapshot(plant: Any) -> dict[str, Any] | None:
    """The plant pack's hidden state (cells beyond the mean SoC and temperature), if it has one."""
    snapshot = getattr(getattr(plant, "pack", None), "snapshot", None)
    return snapshot() if callable(snapshot) else None


def _restore_pack(plant: Any, snapshot: dict[str, Any]) -> None:
    """The plant pack's cells as a :func:`_pack_snapshot` left them."""
    restore = getattr(getattr(plant, "pack", None), "restore", None)
    if not callable(restore):
        raise ValueError(
            "finished: a repetition recorded the cells of an LMN pack; this plant's pack has none"
        )
    restore(snapshot)


def repeat_cycle(cycle: pd.DataFrame, n_repeats: int, dt_s: float = 0.01) -> pd.DataFrame:
    """The cycle ``n_repeats`` times back to back, time continuing, with a ``repetition`` column."""
    if not (isinstance(n_repeats, int) and n_repeats >= 1):
        raise ValueError(f"n_repeats: expected an integer >= 1, got {n_repeats!r}")
    n = len(cycle)
    out = pd.concat([cycle] * n_repeats, ignore_index=True)
    out["time_s"] = np.arange(n * n_repeats) * dt_s
    out["repetition"] = np.repeat(np.arange(n_repeats), n)
    return out


def _column(table: pd.DataFrame, name: str) -> list[float]:
    if name in table.columns:
        return table[name].to_numpy(dtype=float).tolist()
    return [math.nan] * len(table)


class _Loop:
    """The inputs of a run as lists (fast per-step access) and the objects that step."""

    def __init__(
        self,
        table: pd.DataFrame,
        guard: GuardedController,
        plant: ConventionalPlant | ParallelHybridPlant,
        injector: FaultInjector | None,
        bms: OnboardBms | None = None,
    ) -> None:
        self.times = table["time_s"].to_numpy().tolist()
        self.load = table["load_power_W"].to_numpy().tolist()
        self.acc = _column(table, "accelerator")
        self.vel = _column(table, "driving_speed_m_s")
        self.guard, self.plant, self.injector = guard, plant, injector
        self.bms = bms

    def observation(self, k: int, state: PlantState, current_A: float) -> Observation:
        w, t_ice, t_isg, soc, b_deg, g_deg, v = state[:7]
        obs = Observation(
            self.times[k], w, t_ice, t_isg, self.load[k], self.acc[k], self.vel[k], soc, v,
            current_A, b_deg, g_deg,
        )  # fmt: skip
        if self.bms is not None:  # the EMS sees what the BMS measures and estimates
            obs = self.bms.observe(obs)
        return self.injector.observe(k, obs) if self.injector is not None else obs

    def run(
        self, lo: int, hi: int, state: PlantState, current: float
    ) -> tuple[list[tuple[Any, ...]], PlantState, float]:
        """Steps ``lo .. hi-1`` from ``state``: the table rows, the state and current after."""
        rows: list[tuple[Any, ...]] = []
        append, guard_step, plant_step = rows.append, self.guard.step, self.plant.step
        guard_applied = self.guard.applied
        injector, load = self.injector, self.load
        for k in range(lo, hi):
            obs = self.observation(k, state, current)
            t_ice_set, t_isg_set, flags, level = guard_step(obs)
            if not (math.isfinite(t_ice_set) and math.isfinite(t_isg_set)):
                raise RuntimeError(
                    f"step {k}: the guard let a non-finite set-point through "
                    f"({t_ice_set!r}, {t_isg_set!r}); the plant was not stepped"
                )
            factor, injected = 1.0, 0
            if injector is not None:
                factor, injected = injector.isg_limit_factor(k), injector.injected(k)
            w, t_ice, t_isg, soc, b_deg, g_deg, _, stalled = state[:8]
            state, current, v_k, ti_app, tg_app = plant_step(
                state, t_ice_set, t_isg_set, load[k], isg_limit_factor=factor
            )
            guard_applied(t_isg_set, tg_app)
            if not stalled and (
                abs(ti_app - t_ice_set) > _CLIPPED_TOLERANCE_NM
                or abs(tg_app - t_isg_set) > _CLIPPED_TOLERANCE_NM
            ):
                flags |= StepFlag.SETPOINT_CLIPPED
            if state.battery_power_limited:
                flags |= StepFlag.BATTERY_POWER_LIMITED
            append((w, t_ice, t_isg, ti_app, tg_app, soc, current, v_k, b_deg, g_deg, stalled,
                    flags, level, injected))  # fmt: skip
        return rows, state, current

    def replay(self, lo: int, record: RepetitionRecord, voltage_V: float, current: float) -> None:
        """Feed the controller the observations recorded in a finished repetition."""
        t = record.table
        speed, t_ice, t_isg = (t[c].to_numpy().tolist() for c in _COLUMNS[:3])
        soc, cur, volt, b_deg, g_deg, isg_applied = (
            t[c].to_numpy().tolist()
            for c in ("soc", "current_A", "voltage_V", "battery_degC", "isg_degC",
                      "torque_isg_set_Nm")
        )  # fmt: skip
        for j in range(len(t)):
            k = lo + j
            state = PlantState(speed[j], t_ice[j], t_isg[j], soc[j], b_deg[j], g_deg[j], voltage_V,
                               False)  # fmt: skip
            _, t_isg_set, _, _ = self.guard.step(self.observation(k, state, current))
            self.guard.applied(t_isg_set, isg_applied[j])
            voltage_V, current = volt[j], cur[j]


def simulate(
    cycle: pd.DataFrame,
    strategy: Strategy,
    plant: ConventionalPlant | ParallelHybridPlant | None = None,
    n_repeats: int = 1,
    progress: bool = False,
    soot_transient_gain: float | None = None,
    *,
    faults: FaultPlan | None = None,
    on_repetition: Callable[[RepetitionRecord], None] | None = None,
    finished: Sequence[RepetitionRecord] = (),
    keep_table: bool = True,
    initial_state: PlantState | None = None,
    bms: OnboardBms | None = None,
    bms_resumes: bool = False,
) -> SimulationResult:
    """Run ``strategy`` on ``plant`` over a duty cycle (repeated ``n_repeats`` times).

    Parameters
    ----------
    cycle : DataFrame
        Duty-cycle table at the plant's ``dt_s`` (validated here).
    strategy : Strategy
        The energy manager (e.g. :class:`nrmm.simulation.ConventionalStrategy`).
    plant : ConventionalPlant or ParallelHybridPlant, optional
        Default: a :class:`ConventionalPlant` on the shipped configuration.
    n_repeats : int
        Back-to-back repetitions; the summary averages them.
    progress : bool
        Show a progress bar on standard error.
    soot_transient_gain : float, optional
        k_tr for the soot post-processing; default the engine parameter.
    faults : FaultPlan, optional
        Faults to inject (:mod:`nrmm.simulation.faults`); the schedule covers the whole run.
    on_repetition : callable, optional
        Called with each newly finished :class:`RepetitionRecord`.
    finished : sequence of RepetitionRecord
        Repetitions 0 .. len-1 done before (module docstring); not simulated again.
    keep_table : bool
        Keep the time series in the result (``False``: ``result.table`` is empty).
    initial_state : PlantState, optional
        Start the plant here instead of at rest at the strategy's initial speed.
    bms : OnboardBms, optional
        An onboard BMS (:func:`nrmm.simulation.bms.make_bms`): the strategy then sees its SoC
        estimate and measured signals instead of the plant's truth (faults act on what it
        delivers); the tables gain the estimate and the readings, the summary the estimation
        error. Default: the true SoC.
    bms_resumes : bool
        The BMS goes on from its estimate at the end of its previous run (a shift continued
        from ``initial_state``) instead of starting at the true SoC plus its initial error.

    Returns
    -------
    SimulationResult
    """
    if not isinstance(strategy, Strategy):
        raise TypeError(f"strategy: expected a Strategy, got {type(strategy).__name__}")
    with threadpool_limits(limits=1, user_api="blas"):  # module docstring: BLAS threads
        return _simulate(
            cycle, strategy, plant, n_repeats, progress, soot_transient_gain, faults,
            on_repetition, finished, keep_table, initial_state, bms, bms_resumes,
        )  # fmt: skip


def _simulate(
    cycle: pd.DataFrame,
    strategy: Strategy,
    plant: ConventionalPlant | ParallelHybridPlant | None,
    n_repeats: int,
    progress: bool,
    soot_transient_gain: float | None,
    faults: FaultPlan | None,
    on_repetition: Callable[[RepetitionRecord], None] | None,
    finished: Sequence[RepetitionRecord],
    keep_table: bool,
    initial_state: PlantState | None,
    bms: OnboardBms | None,
    bms_resumes: bool,
) -> SimulationResult:
    """The body of :func:`simulate`, under its BLAS thread limit."""
    plant = plant if plant is not None else ConventionalPlant()
    dt = plant.dt_s
    table = validate_duty_cycle(cycle, source="cycle", dt_s=dt)
    table = table.drop(columns=[c for c in ("cycle_type", "cycle_index") if c in table.columns])
    n_cycle = len(table)
    table = repeat_cycle(table, n_repeats, dt)
    if len(finished) > n_repeats:
        raise ValueError(f"finished: {len(finished)} repetitions, the run has {n_repeats}")
    start = time.perf_counter()
    guard = GuardedController(strategy)
    names = ("time_s", "load_power_W", "accelerator", "driving_speed_m_s")
    first = CycleInput(*(float(table[c].iloc[0]) if c in table else math.nan for c in names))
    w0 = guard.reset(plant, first)
    state = initial_state if initial_state is not None else plant.initial_state(w0)
    if bms is not None and bms_resumes:
        bms.resume()
    elif bms is not None:
        bms.reset(state.soc)
    injector = None
    if faults is not None and not faults.empty:
        injector = FaultInjector(faults, faults.schedule(len(table), dt))
        injector.attach(strategy)
    loop = _Loop(table, guard, plant, injector, bms)
    true_soc: list[np.ndarray] = []
    current, previous_torque = 0.0, None
    first_soc = last_soc = math.nan
    parts: list[pd.DataFrame] = []
    rows: list[dict[str, Any]] = []
    bar = tqdm(total=len(table), disable=not progress, file=sys.stderr, unit="step",
               mininterval=0.5, leave=False)  # fmt: skip
    try:  # the bar ends its line before anything else is printed (an interrupt's message)
        for r in range(n_repeats):
            lo, hi = r * n_cycle, (r + 1) * n_cycle
            if r < len(finished):
                record = finished[r]
                loop.replay(lo, record, state.voltage_V, current)
                if record.end_pack is not None:  # the next repetition continues from its cells
                    _restore_pack(plant, record.end_pack)
            else:
                steps, end, end_current = loop.run(lo, hi, state, current)
                part = _repetition_table(steps, table.iloc[lo:hi], plant, previous_torque,
                                         soot_transient_gain)  # fmt: skip
                if bms is not None:
                    for name, values in bms.columns().items():
                        part[name] = values[lo:hi]
                summary = summarize(part, dt, plant.config)
                summary["repetition"] = r
                record = RepetitionRecord(r, part, summary, end, end_current, _pack_snapshot(plant))
                if on_repetition is not None:
                    on_repetition(record)
            state, current = record.end_state, record.end_current_A
            previous_torque = float(record.table["torque_ice_Nm"].iloc[-1])
            first_soc = float(record.table["soc"].iloc[0]) if r == 0 else first_soc
            last_soc = float(record.table["soc"].iloc[-1])
            rows.append(record.summary)
            if bms is not None:
                true_soc.append(record.table["soc"].to_numpy())
            if keep_table:
                parts.append(record.table)
            bar.update(hi - lo)
    finally:
        bar.close()
    wall = time.perf_counter() - start
    per = pd.DataFrame(rows)
    summary = combine_repetitions(per)
    summary["strategy"] = getattr(strategy, "name", type(strategy).__name__)
    summary["total_delta_soc"] = last_soc - first_soc if plant.has_battery else math.nan
    if bms is not None:
        summary.update(bms.error_summary(np.concatenate(true_soc)))
    summary["wall_clock_s"] = wall
    summary["realtime_factor"] = len(table) * dt / wall if wall > 0 else math.inf
    summary["fault_plan"] = faults.to_mapping() if faults is not None else None
    stats = getattr(strategy, "controller_stats", None)
    if callable(stats):  # controllers report step times (ms) and fallback moves
        summary.update(stats())
    out = pd.concat(parts, ignore_index=True) if parts else pd.DataFrame()
    return SimulationResult(out, summary, per, final_speed_rad_s=state.speed_rad_s)


def _repetition_table(
    steps: list[tuple[Any, ...]],
    cycle: pd.DataFrame,
    plant: ConventionalPlant | ParallelHybridPlant,
    previous_torque_Nm: float | None,
    soot_transient_gain: float | None,
) -> pd.DataFrame:
    """The results table of one repetition from its step rows and its part of the cycle."""
    out = pd.DataFrame(np.array(steps, dtype=float), columns=list(_COLUMNS))
    out["stalled"] = out["stalled"].astype(bool)
    for name in ("step_flags", "faults_injected"):
        out[name] = out[name].astype(np.int32)
    out["fallback_level"] = out["fallback_level"].astype(np.int8)
    out.insert(0, "time_s", cycle["time_s"].to_numpy())
    out.insert(4, "load_power_W", cycle["load_power_W"].to_numpy())
    out.insert(
        5, "accelerator", cycle["accelerator"].to_numpy() if "accelerator" in cycle else np.nan
    )
    rates = _emission_rates(plant, out, plant.dt_s, soot_transient_gain, previous_torque_Nm)
    for name, values in rates.items():
        out[name] = values
    out["repetition"] = cycle["repetition"].to_numpy()
    return out


def _emission_rates(
    plant: ConventionalPlant | ParallelHybridPlant,
    table: pd.DataFrame,
    dt_s: float,
    soot_transient_gain: float | None,
    previous_torque_Nm: float | None = None,
) -> dict[str, np.ndarray]:
    """Fuel and emission flows of a stretch of the run in one vectorised pass (zero when
    stalled); the torque gradient continues from ``previous_torque_Nm`` (the step before)."""
    torque = table["torque_ice_Nm"].to_numpy()
    before = torque[0] if previous_torque_Nm is None else previous_torque_Nm
    rate = np.diff(torque, prepend=before) / dt_s
    rates = plant.engine.emission_rates(
        table["speed_rad_s"].to_numpy(), torque, rate, soot_transient_gain
    )
    running = ~table["stalled"].to_numpy()
    return {name: np.where(running, values, 0.0) for name, values in rates.items()}
