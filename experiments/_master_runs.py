"""The runs of the Table 5.3 analog (``exp_master.py``): every strategy and the offline optimum
over one table of ten repetitions of a reference cycle, identical or varied.

Each run is one closed loop over the whole table (the states carried from one repetition to
the next), and keeps its totals; the report divides by the number of repetitions. The offline
optimum is :func:`nrmm.control.strategies.dp_speed.solve_speed_dp` over the same table (speed
and ICE torque as decisions on the relaxed plant: its model fuel is a lower bound) and its plan
replayed through the slave in the closed loop (a feasible run). Its marginal value of charge λ
is the one SoC correction of every row of that table: ``m − λ ΔSoC``.
"""

from __future__ import annotations

import dataclasses
import math
import time

import numpy as np
import pandas as pd
from _cycle_detection_varied import tables

from nrmm.control import BayesianLoadPredictor, make_strategy
from nrmm.control.strategies.dp import DpReplayStrategy
from nrmm.control.strategies.dp_speed import solve_speed_dp
from nrmm.cycles import operating_session
from nrmm.powertrain import ConventionalPlant, ParallelHybridPlant
from nrmm.simulation import simulate

DT = 0.01
RPM = 60.0 / (2.0 * math.pi)
LP_TRAINING = {"duration_s": 3600.0, "seed": 1}  # as `nrmm simulate --load-prediction`
#: Row label → (strategy name, its parameters; ``lp``: with the Bayesian load prediction;
#: ``constant``: section 5.2.2's constant ICE torque-rate limit instead of the testbed's rule).
STRATEGIES: dict[str, tuple[str, dict]] = {
    "conventional": ("conventional", {}),
    "hybrid-rule": ("hybrid-rule", {}),
    "ecms": ("ecms", {}),
    "mpc tracking Q_m 10, CD": (
        "hybrid-mpc", {"cost": "tracking", "q_m": 10.0, "forecaster": "cycle-detection"}
    ),
    "mpc tracking Q_m 0.1, CD": (
        "hybrid-mpc", {"cost": "tracking", "q_m": 0.1, "forecaster": "cycle-detection"}
    ),
    "mpc tracking Q_m 10, no CD": (
        "hybrid-mpc", {"cost": "tracking", "q_m": 10.0, "forecaster": "persistence"}
    ),
    "mpc economic, CD": ("hybrid-mpc", {"cost": "economic", "forecaster": "cycle-detection"}),
    "mpc economic, no CD": ("hybrid-mpc", {"cost": "economic", "forecaster": "persistence"}),
    "mpc economic, CD + LP": (
        "hybrid-mpc", {"cost": "economic", "forecaster": "cycle-detection", "lp": True}
    ),
    "mpc economic, CD, constant rate": (
        "hybrid-mpc", {"cost": "economic", "forecaster": "cycle-detection", "constant": True}
    ),
}  # fmt: skip
SUMMARY_KEYS = (
    "fuel_g", "co_g", "hc_g", "nox_g", "soot_g", "eec_share", "time_speed_below_min_s",
    "engine_work_J", "wall_clock_s",
)  # fmt: skip
CONTROLLER_KEYS = (
    "fallback_count", "master_fallback_count", "master_cpu_ms_p50", "master_cpu_ms_p99",
    "slave_step_ms_p99", "controller_step_ms_p50",
)  # fmt: skip


def duty_table(number: int, variation: str) -> pd.DataFrame:
    """Ten repetitions of reference cycle ``number``, ``identical`` or ``varied``."""
    return tables(number)[variation]


def _plant(label: str) -> ParallelHybridPlant:
    """The shipped plant; with ``phlegmatisation = "constant"`` for a ``constant`` row (the
    slave and the master read the rate rule from the plant's configuration)."""
    plant = ParallelHybridPlant()
    if not STRATEGIES[label][1].get("constant"):
        return plant
    c = plant.config
    controller = dataclasses.replace(c.controller, phlegmatisation="constant")
    return ParallelHybridPlant(dataclasses.replace(c, controller=controller))


def _strategy(label: str, plant: ParallelHybridPlant):
    name, params = STRATEGIES[label]
    params = dict(params)
    if params.pop("constant", False):  # the master's rate from the same configuration
        params["config"] = plant.config
    if params.pop("lp", False):
        session = operating_session(LP_TRAINING["duration_s"], seed=LP_TRAINING["seed"])
        params["load_predictor"] = BayesianLoadPredictor(dt_s=DT).fit(session)
    return make_strategy(name, **params)


def _record(result, table: pd.DataFrame, has_battery: bool) -> dict:
    s = result.summary
    out = {k: float(s[k]) for k in SUMMARY_KEYS}
    out.update({k: float(s[k]) for k in CONTROLLER_KEYS if k in s})
    speed = result.table["speed_rad_s"].to_numpy()
    out["mean_speed_rpm"] = float(speed.mean() * RPM)
    out["min_speed_rpm"] = float(speed[~result.table["stalled"].to_numpy()].min() * RPM)
    out["stalled"] = bool(s["stalled"])
    out["stall_time_s"] = float(s["stall_time_s"]) if s["stalled"] else None
    out["delta_soc"] = float(s["total_delta_soc"]) if has_battery else 0.0
    out["duration_s"] = float(len(table) * DT)
    return out


def run_strategy(number: int, variation: str, label: str) -> dict:
    """One row's closed loop over the whole table (totals, not per cycle)."""
    table = duty_table(number, variation)
    hybrid = _plant(label)
    if label == "conventional":
        plant = ConventionalPlant(engine=hybrid.engine)
    else:
        plant = hybrid
    result = simulate(table, _strategy(label, hybrid), plant)
    return _record(result, table, plant.has_battery)


def run_optimum(number: int, variation: str) -> dict:
    """The speed-aware bound over the table (default grid) and its replay in the closed loop."""
    table = duty_table(number, variation)
    start = time.process_time()
    solution = solve_speed_dp(table, ParallelHybridPlant())
    bound = {
        "fuel_g": float(solution.fuel_g),
        "soc_value_g": float(solution.soc_value_g),
        "mean_speed_rpm": float(np.mean(solution.speed_rad_s) * RPM),
        "relaxed_steps": int(solution.relaxed_steps),
        "solve_cpu_s": time.process_time() - start,
    }
    plant = ParallelHybridPlant()
    replay = simulate(table, DpReplayStrategy(solution=solution.replay_plan(table, plant)), plant)
    return {"bound": bound, "replay": _record(replay, table, True)}
