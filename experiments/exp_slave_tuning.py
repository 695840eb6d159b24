"""Experiment: the slave MPC's speed-tracking tuning (Table 5.1's weights and their units).

Table 5.1 gives ``Q_s = 100``, ``R_s = diag(10, 2)``, ``R̃_s = diag(0.5, 1)`` without units. In
SI (ω in rad/s, torque moves per 10 ms sample in N·m: the library's defaults) the slave settles
in 5-7 s; the dissertation's reaches its terminal set within ~25 samples (Fig. 4.4). Only the
ratio of tracking to move weights matters (up to the slack weights ρ), so each setting keeps
``Q_s = 100`` and ρ and divides ``R_s``, ``R̃_s`` by k ("×k"; ``Q_s ×100`` multiplies Q_s
instead: does ρ matter?). Readings of the units: *rpm* (ω in rpm, torques in N·m: k = (30/π)²)
and *normalised* (ω / ω_max, torques / their maxima: k = 62 ICE, 30 ISG); ``rpm, R̃_s,ice ×10``
is a tuning beyond the units, reported, not a candidate.

Measured per setting (cached per setting under ``results/experiments/slave_tuning/``, keyed by
its weights, the cases and the code; rerun with ``--force``):

1. **Steps** of the slave alone in the closed loop on ``ParallelHybridPlant`` (a harness
   strategy with constant demands ``T_ice,dmd = P_load/ω_dmd``, ``T_isg,dmd = 0``; 60 kW, 15 s
   warm-up): speed demand 1100→1400, 1400→1100, 1200→1250 and 1300→1000 rpm (onto the floor):
   2 % settling time, overshoot, minimum speed, peak ICE/ISG set-point rates; load 40→120 kW at
   1100 rpm: droop, recovery to ±1 %.
2. **Training cycles** (``generate_cycle``, 90 s, v / y / load-carry, seeds 21 and 22; no
   reference or held-out cycle): ``hybrid-rule``, ECMS and ``hybrid-mpc`` (economic master, cycle
   detection): SoC-corrected fuel ``fuel − 1175 g × ΔSoC``, soot, minimum speed, time below ω_min
   (1000 rpm) and below the driver's floor ω̂_min(α), shortfall ω_dmd − ω, slave step p99,
   fallbacks (slave and master); cond(H) of the slave QP.

Choice (``choose``): worst speed step settled within 2 s; SoC-corrected fuel within +0.3 % of
the shipped tuning and no more time below ω_min or outside the battery current limit, for every
strategy; no stall, no fallback. Of those, the least hybrid-rule time below ω_min, ties (0.1 s)
to the smaller cond(H). Page: ``docs/results/slave-tuning.md``.

Run: ``python experiments/exp_slave_tuning.py [--force]`` (about 2 min).
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import re
from dataclasses import dataclass
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
import pandas as pd
from _cache import cached_json, commits_of
from _results import markdown_table, write_results_page

from nrmm.control import make_strategy
from nrmm.control.mpc.constraints import SlaveConstraintParameters, clip_split
from nrmm.control.mpc.constraints import driver_min_speed_rad_s as driver_floor
from nrmm.control.mpc.slave import SlaveMpc, SlaveMpcParameters
from nrmm.control.strategies.slave_driven import SlaveDrivenStrategy
from nrmm.cycles import generate_cycle
from nrmm.powertrain import ParallelHybridPlant
from nrmm.simulation import simulate

OUT = Path("results/experiments/slave_tuning")
VERSION = 4  # bump when what is computed changes
RPM = 60.0 / (2.0 * math.pi)
SOC_VALUE_G = 1175.0
TRAINING = tuple((kind, seed) for kind in ("v", "y", "load-carry") for seed in (21, 22))
CYCLE_S = 90.0
STRATEGIES = ("hybrid-rule", "ecms", "hybrid-mpc")
WARMUP_S, AFTER_S = 15.0, 12.0
# name: (ω_dmd before, after in rpm; load before, after in W)
SPEEDS = ((1100.0, 1400.0), (1400.0, 1100.0), (1200.0, 1250.0))
STEPS = {f"{a:.0f}→{b:.0f} rpm": (a, b, 60e3, 60e3) for a, b in SPEEDS}
STEPS |= {"1300→1000 rpm (floor)": (1300.0, 1000.0, 60e3, 60e3)}
STEPS |= {"load 40→120 kW at 1100 rpm": (1100.0, 1100.0, 40e3, 120e3)}
FACTORS = {"SI (shipped)": 1.0, "×10": 10.0, "×30": 30.0, "rpm (×91.2)": RPM**2}
FACTORS |= {"×300": 300.0, "×1000": 1000.0}
VARIANT = "rpm, R̃_s,ice ×10"  # a tuning beyond the units: reported, not a candidate
CYCLE_PLOT = ("y", 21, 30.0, 60.0)  # cycle, seed, window in s of the hybrid-mpc excerpt


def settings(plant: ParallelHybridPlant) -> dict[str, SlaveMpcParameters]:
    """Every setting: Q_s = 100, ρ as shipped, R_s and R̃_s divided per input (docstring)."""
    base = SlaveMpcParameters.from_config(plant.config)
    out = {name: _divided(base, (k, k)) for name, k in FACTORS.items()}
    w = np.linspace(plant.config.shaft.speed_min_rad_s, plant.config.shaft.speed_max_rad_s, 41)
    t_ice = max(float(plant.engine.max_torque_Nm(x)) for x in w)
    t_isg = max(float(plant.isg.max_torque_scalar(x, 630.0)) for x in w)
    w_max = plant.config.shaft.speed_max_rad_s
    out["normalised"] = _divided(base, ((t_ice / w_max) ** 2, (t_isg / w_max) ** 2))
    out["Q_s ×100"] = dataclasses.replace(base, q_s=100.0 * base.q_s)
    rpm = out["rpm (×91.2)"]
    out[VARIANT] = dataclasses.replace(rpm, r_tilde_s=(10 * rpm.r_tilde_s[0], rpm.r_tilde_s[1]))
    return out


def _divided(base: SlaveMpcParameters, k: tuple[float, float]) -> SlaveMpcParameters:
    r_s = tuple(r / f for r, f in zip(base.r_s, k, strict=True))
    r_tilde = tuple(r / f for r, f in zip(base.r_tilde_s, k, strict=True))
    return dataclasses.replace(base, r_s=r_s, r_tilde_s=r_tilde)


@dataclass(kw_only=True)
class StepDemand(SlaveDrivenStrategy):
    """The slave alone: constant demands, the speed demand stepped at ``WARMUP_S``."""

    speed_rad_s: tuple[float, float] = (115.0, 147.0)  # before, after the step at WARMUP_S
    name: str = "step-demand"

    def _start(self, plant, first) -> float:
        return self.speed_rad_s[0]

    def _demands(self, obs, limits, predicted_load_W) -> tuple[float, float, float]:
        w = self.speed_rad_s[int(obs.time_s >= WARMUP_S - 1e-9)]
        t_ice, t_isg = clip_split(obs.load_power_W / w, obs.load_power_W / w, limits)
        return w, t_ice, t_isg


def _constant_cycle(load_W: tuple[float, float]) -> pd.DataFrame:
    n, k0 = int((WARMUP_S + AFTER_S) / 0.01), int(WARMUP_S / 0.01)
    load = np.where(np.arange(n) >= k0, load_W[1], load_W[0])
    zeros = np.zeros(n)
    return pd.DataFrame(
        {"time_s": np.arange(n) * 0.01, "load_power_W": load, "accelerator": zeros + 0.3,
         "driving_speed_m_s": zeros}
    )  # fmt: skip


def step_response(params: SlaveMpcParameters, case: tuple) -> dict:
    """One step of STEPS: settling, overshoot, rates; the series every 20 ms."""
    w0, w1, p0, p1 = case
    strategy = StepDemand(slave=params, speed_rad_s=(w0 / RPM, w1 / RPM))
    result = simulate(_constant_cycle((p0, p1)), strategy, ParallelHybridPlant())
    t, k0 = result.table, int(WARMUP_S / 0.01)
    w = t["speed_rad_s"].to_numpy() * RPM
    ice = np.diff(t["torque_ice_set_Nm"].to_numpy()[k0 - 1 :]) / 0.01
    isg = np.diff(t["torque_isg_set_Nm"].to_numpy()[k0 - 1 :]) / 0.01
    after = w[k0:]
    if w1 != w0:
        band, sign = 0.02 * abs(w1 - w0), np.sign(w1 - w0)
        overshoot = 100.0 * max(0.0, float(np.max(sign * (after - w1)))) / abs(w1 - w0)
    else:  # load step: recovery to ±1 % of the demand, droop below it
        band, overshoot = 0.01 * w1, float("nan")
    out = np.flatnonzero(np.abs(after - w1) > band)
    return {
        "pre_step_error_rpm": float(w[k0 - 1] - w0),
        "settling_s": _settling(out, after.size),
        "overshoot_pct": overshoot,
        "min_speed_rpm": float(after.min()),
        "droop_rpm": float(w1 - after.min()),
        "ice_rate_up_Nm_s": float(ice.max()),
        "ice_rate_down_Nm_s": float(ice.min()),
        "isg_rate_abs_Nm_s": float(np.abs(isg).max()),
        "fallbacks": int(result.summary["fallback_count"]),
        "speed_rpm": w[k0 - 50 :: 2].tolist(),
    }


def _settling(outside: np.ndarray, n: int) -> float | None:
    """Time after the last sample outside the band (None: outside at the window's end)."""
    if not outside.size:
        return 0.0
    return None if outside[-1] == n - 1 else float((outside[-1] + 1) * 0.01)


def cycle_run(params: SlaveMpcParameters, name: str, kind: str, seed: int) -> dict:
    """One strategy on one training cycle: fuel, droop and tracking figures."""
    cycle = generate_cycle(kind, CYCLE_S, seed=seed)
    strategy = make_strategy(name, slave=params)
    plant = ParallelHybridPlant()
    result = simulate(cycle, strategy, plant)
    s, t = result.summary, result.table
    w = t["speed_rad_s"].to_numpy()
    demand = np.array([d[0] for d in strategy.demands_])
    short = (demand - w[: demand.size]) * RPM
    floor_args = (plant.config.shaft.speed_min_rad_s, SlaveConstraintParameters())
    floor = np.array([driver_floor(a, *floor_args) for a in t["accelerator"].to_numpy()])
    stalled = t["stalled"].to_numpy()
    out = {
        "fuel_g": s["fuel_g"],
        "delta_soc": s["delta_soc"],
        "fuel_corrected_g": s["fuel_g"] - SOC_VALUE_G * s["delta_soc"],
        "soot_g": s["soot_g"],
        "min_speed_rpm": float(w.min() * RPM),
        "below_min_s": s["time_speed_below_min_s"],
        "below_driver_floor_s": float(np.sum((w < floor - 1e-9) & ~stalled) * 0.01),
        "current_outside_s": s["time_current_outside_s"],
        "shortfall_mean_rpm": float(np.mean(np.abs(short))),
        "shortfall_max_rpm": float(short.max()),
        "stalled": bool(s["stalled"]),
        "fallbacks": int(s["fallback_count"]) + int(s.get("master_fallback_count", 0)),
        "slave_step_ms_p99": s["slave_step_ms_p99"],
    }
    if (kind, seed) == CYCLE_PLOT[:2] and name == "hybrid-mpc":
        a, b = (int(x / 0.01) for x in CYCLE_PLOT[2:])
        out["series"] = {"speed_rpm": (w[a:b:5] * RPM).tolist(),
                         "demand_rpm": (demand[a:b:5] * RPM).tolist()}  # fmt: skip
    return out


def compute(params: SlaveMpcParameters) -> dict:
    """All of one setting (parts 1 and 2)."""
    steps = {label: step_response(params, case) for label, case in STEPS.items()}
    runs = {n: {f"{k}:{s}": cycle_run(params, n, k, s) for k, s in TRAINING} for n in STRATEGIES}
    cond = float(np.linalg.cond(SlaveMpc(params).problem.H))
    return {"steps": steps, "runs": runs, "cond_H": cond}


AGGREGATE = {"fuel_corrected_g": sum, "soot_g": sum, "below_min_s": sum, "stalled": sum,
             "below_driver_floor_s": sum, "current_outside_s": sum, "min_speed_rpm": min,
             "shortfall_mean_rpm": np.mean, "shortfall_max_rpm": max, "fallbacks": sum,
             "slave_step_ms_p99": max}  # fmt: skip


def totals(r: dict) -> dict:
    """Per strategy: the training cycles aggregated (AGGREGATE: sums, min, mean, max)."""
    return {
        name: {k: float(f([x[k] for x in runs.values()])) for k, f in AGGREGATE.items()}
        for name, runs in r["runs"].items()
    }


def worst_settling(r: dict) -> float:
    """The slowest speed-demand step (s; inf when one does not settle in the window)."""
    values = [s["settling_s"] for label, s in r["steps"].items() if "load" not in label]
    return max(math.inf if v is None else v for v in values)


def choose(results: dict) -> tuple[str | None, dict[str, list[str]]]:
    """The recommended setting and, per setting, the criteria it fails (docstring)."""
    ref = totals(results["SI (shipped)"])
    fails = {}
    for name, r in results.items():
        tot, why = totals(r), []
        if worst_settling(r) > 2.0:
            why.append(f"settling {worst_settling(r):.1f} s > 2 s")
        for strat in STRATEGIES:
            a, b = tot[strat], ref[strat]
            if a["fuel_corrected_g"] > 1.003 * b["fuel_corrected_g"]:
                why.append(f"{strat} fuel > +0.3 %")
            if a["below_min_s"] > b["below_min_s"] + 1e-6:
                why.append(f"{strat} more time below ω_min")
            if a["current_outside_s"] > b["current_outside_s"] + 1e-6:
                why.append(f"{strat} more time outside the battery current limit")
            if a["stalled"] or a["fallbacks"]:
                why.append(f"{strat} stall or fallback")
        if any(s["fallbacks"] for s in r["steps"].values()):
            why.append("fallback in a step response")
        fails[name] = why + ["not a candidate: a tuning beyond the units"] * (name == VARIANT)
    below = {n: totals(results[n])["hybrid-rule"]["below_min_s"] for n in fails if not fails[n]}
    if not below:
        return None, fails
    near = [n for n, v in below.items() if v <= min(below.values()) + 0.1]
    return min(near, key=lambda n: results[n]["cond_H"]), fails


def _rel(t: dict, b: dict, key: str, fmt: str) -> str:
    return f"{t[key]:{fmt}} ({100.0 * (t[key] / b[key] - 1.0):+.2f} %)"


def weights_table(results: dict) -> str:
    rows = [
        [n, f"{r['weights']['q_s']:g}", *(", ".join(f"{x:.3g}" for x in r["weights"][k])
         for k in ("r_s", "r_tilde_s")), f"{r['cond_H']:.2g}"]
        for n, r in results.items()
    ]  # fmt: skip
    return markdown_table(["setting", "Q_s", "R_s", "R̃_s", "cond(H)"], rows)


def steps_table(results: dict) -> str:
    rows = []
    for n, r in results.items():
        for label, s in r["steps"].items():
            over = "–" if math.isnan(s["overshoot_pct"]) else f"{s['overshoot_pct']:.1f}"
            settling = "> 12" if s["settling_s"] is None else f"{s['settling_s']:.2f}"
            rows.append([
                n, label, settling, over, f"{s['min_speed_rpm']:.0f}",
                f"{s['droop_rpm']:.0f}" if "load" in label else "–",
                f"{s['ice_rate_up_Nm_s']:.0f} / {s['ice_rate_down_Nm_s']:.0f}",
                f"{s['isg_rate_abs_Nm_s']:.0f}", f"{s['pre_step_error_rpm']:+.1f}", s["fallbacks"],
            ])  # fmt: skip
    header = ["setting", "step", "settling 2 % [s]", "overshoot [%]", "min speed [rpm]",
              "droop [rpm]", "ICE rate max up / down [N·m/s]", "ISG |rate| max [N·m/s]",
              "error at the step [rpm]", "fallbacks"]  # fmt: skip
    return markdown_table(header, rows)


def cycles_table(results: dict) -> str:
    ref = totals(results["SI (shipped)"])
    rows = []
    for n, r in results.items():
        for strat, t in totals(r).items():
            b = ref[strat]
            rows.append([
                n, strat, _rel(t, b, "fuel_corrected_g", ".1f"), _rel(t, b, "soot_g", ".3f"),
                f"{t['min_speed_rpm']:.0f}",
                f"{t['below_min_s']:.2f}", f"{t['below_driver_floor_s']:.2f}",
                f"{t['current_outside_s']:.2f}",
                f"{t['shortfall_mean_rpm']:.1f} / {t['shortfall_max_rpm']:.0f}", int(t["stalled"]),
                int(t["fallbacks"]), f"{t['slave_step_ms_p99']:.3f}",
            ])  # fmt: skip
    header = ["setting", "strategy", "fuel SoC-corr. [g] (vs SI)", "soot [g] (vs SI)",
              "min speed [rpm]", "below ω_min [s]", "below ω̂_min(α) [s]",
              "outside the current limit [s]",
              "|ω_dmd − ω| mean / max shortfall [rpm]", "stalls", "fallbacks (slave + master)",
              "slave p99 [ms]"]  # fmt: skip
    return markdown_table(header, rows)


def markdown(results: dict) -> str:
    choice, fails = choose(results)
    verdict = [[n, "; ".join(w) if w else "passes"] for n, w in fails.items()]
    lines = [
        "Table 5.1's slave weights under readings of their units (module docstring): every "
        "setting keeps Q_s = 100 and the slack weights ρ and divides R_s, R̃_s by k; *Q_s ×100* "
        "multiplies Q_s instead. *rpm*: ω in rpm, torques in N·m (k = (30/π)² = 91.2); "
        "*normalised*: ω / ω_max, each torque / its maximum over the speed range (k = 62 for "
        "the ICE, 30 for the ISG). The weights below in SI (ω in rad/s, torque moves per 10 ms "
        "sample in N·m), cond(H) the slave QP's Hessian:",
        weights_table(results),
        "### Step responses (the slave alone, 60 kW unless stated)",
        steps_table(results),
        "### Training cycles (90 s, v / y / load-carry, seeds 21 and 22; sums, min, max)",
        f"SoC-corrected fuel `fuel − {SOC_VALUE_G:.0f} g × ΔSoC`; ω_min = 1000 rpm, ω̂_min(α) "
        "the driver's floor of the structured constraints (eq. 4.24); the shortfall is "
        "ω_dmd − ω (mean of |·| over the cycles, maximum); p99 the worst cycle's (wall time, "
        "a shared machine).",
        cycles_table(results),
        "### Choice",
        "Criteria: worst speed-step settling ≤ 2 s; SoC-corrected fuel ≤ +0.3 % of the "
        "shipped tuning and time below ω_min not above it, for every strategy; no stall, no "
        "fallback, no more time outside the battery current limit (eq. 4.29). Of the settings "
        "that pass, the least hybrid-rule time below ω_min, ties "
        "(0.1 s) to the better-conditioned QP (smaller cond(H)).",
        markdown_table(["setting", "verdict"], verdict),
        f"**Recommended: {choice or 'none'}.**",
        "![Speed-demand steps](img/slave_tuning_steps.png)",
        "![hybrid-mpc on y:21, speed and demand](img/slave_tuning_cycle.png)",
    ]
    return "\n\n".join(lines)


def plot_steps(results: dict, path: Path) -> None:
    labels = [k for k in STEPS if k != "1200→1250 rpm"]
    fig, axes = plt.subplots(len(labels), 1, figsize=(9, 2.4 * len(labels)), sharex=True)
    for ax, label in zip(axes, labels, strict=True):
        for name, r in results.items():
            w = np.asarray(r["steps"][label]["speed_rpm"])
            ax.plot(np.arange(w.size) * 0.02 - 0.5, w, lw=1, label=name)
        ax.set(ylabel="speed [rpm]", title=label)
        ax.grid(True, alpha=0.3)
    axes[0].legend(fontsize=7, ncol=4)
    axes[-1].set(xlabel="time after the step [s]", xlim=(-0.5, 8.0))
    _save(fig, path)


def plot_cycle(results: dict, path: Path, names: tuple[str, ...]) -> None:
    fig, ax = plt.subplots(figsize=(10, 3.5))
    label = f"{CYCLE_PLOT[0]}:{CYCLE_PLOT[1]}"
    for name in names:
        s = results[name]["runs"]["hybrid-mpc"][label]["series"]
        t = CYCLE_PLOT[2] + np.arange(len(s["speed_rpm"])) * 0.05
        (line,) = ax.plot(t, s["speed_rpm"], lw=1, label=f"{name}: ω")
        ax.plot(t, s["demand_rpm"], lw=0.8, ls="--", color=line.get_color(), label=f"{name}: ω_dmd")
    ax.set(xlabel="time [s]", ylabel="speed [rpm]")
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=7, ncol=2)
    _save(fig, path)


def _save(fig, path: Path) -> None:
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def main() -> int:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--force", action="store_true")
    args = parser.parse_args()
    results = {}
    for name, params in settings(ParallelHybridPlant()).items():
        print(f"setting {name}", flush=True)
        weights = {"q_s": params.q_s, "r_s": list(params.r_s), "r_tilde_s": list(params.r_tilde_s)}
        config = {"stage": "slave_tuning", "version": VERSION, "weights": weights,
                  "slack": [params.slack_linear, params.slack_quadratic], "steps": STEPS,
                  "training": TRAINING, "cycle_s": CYCLE_S, "warmup_s": WARMUP_S,
                  "after_s": AFTER_S, "plot": CYCLE_PLOT}  # fmt: skip
        slug = re.sub(r"[^a-z0-9]+", "_", name.lower().replace("×", "x")).strip("_")
        r = cached_json(OUT, slug, args.force, lambda p=params: compute(p), config)
        results[name] = r | {"weights": weights}
    choice, _ = choose(results)
    plot_steps(results, OUT / "slave_tuning_steps.png")
    plot_cycle(results, OUT / "slave_tuning_cycle.png", ("SI (shipped)", choice or "×10"))
    body = markdown(results)
    figures = [OUT / "slave_tuning_steps.png", OUT / "slave_tuning_cycle.png"]
    write_results_page("slave-tuning", "Slave MPC speed-tracking tuning", body,
                       "python experiments/exp_slave_tuning.py", figures,
                       commits_of(results))  # fmt: skip
    print(body)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
