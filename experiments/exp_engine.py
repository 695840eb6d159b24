"""Experiment: the representative engine (downspeeding) and a load prediction that helps.

Parts (cached by configuration and code version in ``results/experiments/engine/``; rerun
with ``--force``):

0. **BSFC maps** before and after: *before* is the engine as shipped previously (the 3126E speed
   axis, torque-only scaling, the source's polynomial part load), *after* the similarity scaling
   onto the 2000 rpm rated speed with the Willans part load (``nrmm.powertrain.engine``). Each with
   its optimal operating line (``OperatingLine.from_engine``) and the best-BSFC speed in the
   machine's 1000-2000 rpm range at 60 / 100 / 140 kW.
1. **lp-threshold**: the load predictor's ``min_confidence`` chosen on a split of its training
   session (``operating_session(3600 s, seed=1)``: first 2400 s fitted, last 1200 s scored):
   RMSE at peak onsets (P(k+h) − P(k) > 40 kW) per threshold, persistence for reference.
2. **reference**: conventional, ``hybrid-rule``, ECMS and ``hybrid-mpc`` (cycle detection, the
   machine file's master tuning and cost) on the four reference cycles, ``--repeat``
   repetitions: mean speed, fuel, SoC-corrected fuel (λ = 1175 g per unit SoC, the DP's
   marginal value of charge), NOx, soot.
3. **lp** (Fig. 5.3 analog on whole cycles): ``hybrid-rule`` and ``hybrid-mpc`` with and without
   the Bayesian load prediction (trained on ``operating_session(3600 s, seed=1)``, as the CLI) on
   the reference cycles and on generated v, y and load-carry cycles (``generate_cycle``, 90 s,
   seeds 501-503, never used for training or tuning): stall, time below ω_min, minimum speed,
   SoC-corrected fuel.

Figures: ``engine_bsfc.png`` (both maps with their operating lines, the after map with the
operating points of reference cycle 3). Results page: ``docs/results/engine.md``.

Run: ``python experiments/exp_engine.py [--repeat 1] [--force]``.
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
from _cache import cached_json, commits_of
from _results import markdown_table, write_results_page

from nrmm.control import (
    BayesianLoadPredictor,
    CycleDetector,
    EcmsParameters,
    EcmsStrategy,
    HybridMpcStrategy,
    HybridRuleStrategy,
    MasterMpcParameters,
)
from nrmm.cycles import REFERENCE_CYCLES, generate_cycle, operating_session, reference_cycle
from nrmm.powertrain import ConventionalPlant, Engine, ParallelHybridPlant
from nrmm.powertrain.maps import GridMap
from nrmm.powertrain.operating_line import OperatingLine
from nrmm.powertrain.parameters import EngineParameters, rpm_to_rad_s
from nrmm.simulation import ConventionalStrategy, simulate

OUT = Path("results/experiments")
RPM = 60.0 / (2.0 * math.pi)
SOC_VALUE_G = 1175.0  # g fuel per unit SoC: the DP's marginal value of charge λ
GENERATED = (("v", 501), ("y", 502), ("load-carry", 503))
GENERATED_S = 90.0
STRATEGIES = ("conventional", "hybrid-rule", "ecms", "hybrid-mpc")
POWERS_W = (60e3, 100e3, 140e3)


# -- part 0 ------------------------------------------------------------------------------------
class PreviousEngine:
    """The engine as shipped before: source speed axis, torque-only scaling, polynomial part load.

    Only what the operating line and the BSFC map need (limits, fuel flow).
    """

    def __init__(self) -> None:
        source = EngineParameters().source_rated_speed_rad_s
        self._engine = Engine(EngineParameters(rated_speed_rad_s=source))
        self.params = self._engine.params
        self.speed_range_rad_s = self._engine.speed_range_rad_s
        raw = self._engine.raw_maps["fuel"]
        self._fuel = GridMap(raw.x, raw.y, np.maximum(raw.z, 0.0))

    def max_torque_Nm(self, speed_rad_s: Any) -> np.ndarray:
        return self._engine.max_torque_Nm(speed_rad_s)

    def min_torque_Nm(self, speed_rad_s: Any) -> np.ndarray:
        return self._engine.min_torque_Nm(speed_rad_s)

    def fuel_rate_g_s(self, speed_rad_s: Any, torque_Nm: Any) -> np.ndarray:
        w, t = np.broadcast_arrays(np.asarray(speed_rad_s, float), np.asarray(torque_Nm, float))
        positive = self._fuel(w, np.maximum(t, 0.0))
        t_min = self.min_torque_Nm(w)
        weight = np.clip((t - t_min) / np.maximum(-t_min, 1e-9), 0.0, 1.0)
        return np.where(t > 0, positive, positive * weight)

    def bsfc_g_kWh(self, speed_rad_s: Any, torque_Nm: Any) -> np.ndarray:
        w, t = np.broadcast_arrays(np.asarray(speed_rad_s, float), np.asarray(torque_Nm, float))
        p = w * t
        with np.errstate(divide="ignore", invalid="ignore"):
            return np.where(p > 0, self.fuel_rate_g_s(w, t) / np.where(p > 0, p, 1) * 3.6e6, np.nan)


def _best_speed_rpm(engine: Any, power_W: float) -> tuple[float, float]:
    w = np.linspace(rpm_to_rad_s(1000.0), rpm_to_rad_s(2000.0), 401)
    t = power_W / w
    bsfc = np.where(t <= engine.max_torque_Nm(w), engine.bsfc_g_kWh(w, t), np.inf)
    i = int(np.argmin(bsfc))
    return float(w[i] * RPM), float(bsfc[i])


def _line(engine: Any) -> OperatingLine:
    return OperatingLine.from_engine(engine, rpm_to_rad_s(1000.0), rpm_to_rad_s(2000.0))


def bsfc_part() -> dict:
    out = {}
    engines: tuple[tuple[str, Any], ...] = (("before", PreviousEngine()), ("after", Engine()))
    for name, engine in engines:
        line = _line(engine)
        best = {f"{p / 1e3:.0f}": _best_speed_rpm(engine, p) for p in POWERS_W}
        out[name] = {
            "best_speed_rpm_bsfc": best,
            "ool_speed_rpm": {f"{p / 1e3:.0f}": line.speed(p) * RPM for p in POWERS_W},
        }
    w = Engine().willans_line
    out["willans"] = {
        "efficiency_coefficients": w.efficiency_coefficients.tolist(),
        "loss_torque_coefficients": w.loss_torque_coefficients.tolist(),
    }
    return out


def plot_bsfc(reference_tables: dict[str, pd.DataFrame], path: Path) -> None:
    from matplotlib.figure import Figure

    fig = Figure(figsize=(12.0, 5.0), layout="constrained")
    levels = [200, 205, 210, 215, 220, 230, 240, 260, 280, 320, 400]
    engines: tuple[tuple[str, Any], ...] = (("before", PreviousEngine()), ("after", Engine()))
    for k, (name, engine) in enumerate(engines):
        ax = fig.add_subplot(1, 2, k + 1)
        w = np.linspace(rpm_to_rad_s(700.0), rpm_to_rad_s(2300.0), 140)
        t_max = engine.max_torque_Nm(w)
        tt = np.linspace(5.0, float(t_max.max()), 120)
        ww, gt = np.meshgrid(w, tt)
        bsfc = np.where(gt <= engine.max_torque_Nm(ww), engine.bsfc_g_kWh(ww, gt), np.nan)
        cs = ax.contour(ww * RPM, gt, bsfc, levels=levels, colors="0.55", linewidths=0.8)
        ax.clabel(cs, fmt="%d", fontsize=7)
        ax.plot(w * RPM, t_max, "k-", lw=1.5, label="full load (215 kW limit)")
        line = _line(engine)
        p = line.power_W[1:]
        ax.plot(line.speed_rad_s[1:] * RPM, p / line.speed_rad_s[1:], "g-", lw=2.0,
                label="optimal operating line")  # fmt: skip
        ax.axvspan(1000, 2000, color="0.93", zorder=-1, label="machine speed range")
        if name == "after":
            for label, table in reference_tables.items():
                part = table[~table["stalled"]].iloc[::20]
                ax.scatter(part["speed_rad_s"] * RPM, part["torque_ice_Nm"], s=4, alpha=0.4,
                           label=f"{label}, reference-3")  # fmt: skip
        ax.set_title(
            "before: source speed axis, polynomial part load"
            if name == "before"
            else "after: rated at 2000 rpm, Willans part load"
        )
        ax.set_xlabel("engine speed [rpm]")
        ax.set_ylabel("engine torque [N·m]")
        ax.set_ylim(0, 1800)
        ax.legend(loc="upper right", fontsize=7)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120)


# -- part 1 ------------------------------------------------------------------------------------
def threshold_part(thresholds: tuple[float, ...] = (0.0, 0.3, 0.5, 0.6, 0.7, 0.8, 0.9)) -> dict:
    session = operating_session(3600.0, seed=1)
    cut = int(len(session) * 2 / 3)
    train = session.iloc[:cut].reset_index(drop=True)
    score = session.iloc[cut:].reset_index(drop=True)
    load = score["load_power_W"].to_numpy()
    horizon = 25
    onset = np.zeros(load.size, bool)
    onset[:-horizon] = load[horizon:] - load[:-horizon] > 40e3

    def rmse(z: np.ndarray) -> dict:
        out = {}
        for h in (5, 15, 25):
            err = z[: load.size - h, h - 1] - load[h:]
            out[str(h)] = float(np.sqrt(np.mean(err[onset[: load.size - h]] ** 2)))
        return out

    rows = {"persistence": rmse(np.repeat(load[:, None], horizon, axis=1))}
    for thr in thresholds:
        lp = BayesianLoadPredictor(min_confidence=thr).fit(train)
        rows[f"{thr:.1f}"] = {**rmse(lp.predict(score)), "trusted": float(lp.trusted(score).mean())}
    return rows


# -- parts 2 and 3 -----------------------------------------------------------------------------
def _strategy(name: str, plant: Any, predictor: BayesianLoadPredictor | None) -> Any:
    if name == "conventional":
        return ConventionalStrategy()
    if name == "ecms":
        return EcmsStrategy(ecms=EcmsParameters())
    if name == "hybrid-rule":
        return HybridRuleStrategy(load_predictor=predictor)
    return HybridMpcStrategy(
        forecaster=CycleDetector(),
        master=MasterMpcParameters.from_config(plant.config),
        load_predictor=predictor,
    )


def _run(cycle: pd.DataFrame, name: str, repeat: int, predictor: Any = None) -> tuple[dict, Any]:
    hybrid = ParallelHybridPlant()
    plant = ConventionalPlant(engine=hybrid.engine) if name == "conventional" else hybrid
    result = simulate(cycle, _strategy(name, plant, predictor), plant, n_repeats=repeat)
    s = result.summary
    running = result.table[~result.table["stalled"]]
    d_soc = float(s.get("total_delta_soc") or 0.0) / repeat
    d_soc = d_soc if math.isfinite(d_soc) else 0.0  # the conventional machine has no battery
    row = {
        "mean_speed_rpm": float(s["mean_speed_rpm"]),
        "min_speed_rpm": float(running["speed_rad_s"].min() * RPM),
        "fuel_g": float(s["fuel_g"]),
        "delta_soc": d_soc,
        "fuel_corrected_g": float(s["fuel_g"]) - SOC_VALUE_G * d_soc,
        "nox_g": float(s["nox_g"]),
        "soot_g": float(s["soot_g"]),
        "stalled": bool(s["stalled"]),
        "time_below_min_s": float(s["time_speed_below_min_s"]) / repeat,
    }
    return row, result.table


def reference_part(repeat: int) -> tuple[dict, dict[str, pd.DataFrame]]:
    out: dict = {}
    tables: dict[str, pd.DataFrame] = {}
    for number in REFERENCE_CYCLES:
        cycle = reference_cycle(number)
        out[str(number)] = {}
        for name in STRATEGIES:
            print(f"reference-{number} {name}", flush=True)
            out[str(number)][name], table = _run(cycle, name, repeat)
            if number == 3 and name in ("conventional", "hybrid-mpc"):
                tables[name] = table
    return out, tables


def lp_part(repeat: int, reference: dict) -> dict:
    predictor = BayesianLoadPredictor().fit(operating_session(3600.0, seed=1))
    cycles = {f"reference-{n}": reference_cycle(n) for n in REFERENCE_CYCLES}
    for kind, seed in GENERATED:
        cycles[f"{kind} (seed {seed})"] = generate_cycle(kind, GENERATED_S, seed=seed)
    out: dict = {}
    for label, cycle in cycles.items():
        out[label] = {}
        for name in ("hybrid-rule", "hybrid-mpc"):
            print(f"{label} {name} LP off/on", flush=True)
            number = label.removeprefix("reference-")
            if label.startswith("reference-") and number in reference:
                off = reference[number][name]
            else:
                off, _ = _run(cycle, name, repeat)
            on, _ = _run(cycle, name, repeat, predictor)
            out[label][name] = {"off": off, "on": on}
    return out


# -- page --------------------------------------------------------------------------------------
def _f(x: float, digits: int = 1) -> str:
    return "—" if not math.isfinite(x) else f"{x:.{digits}f}"


def markdown(data: dict) -> str:
    b = data["bsfc"]
    rows = [
        [
            f"{p} kW",
            _f(b["before"]["best_speed_rpm_bsfc"][p][0], 0),
            _f(b["after"]["best_speed_rpm_bsfc"][p][0], 0),
            _f(b["before"]["ool_speed_rpm"][p], 0),
            _f(b["after"]["ool_speed_rpm"][p], 0),
            _f(b["before"]["best_speed_rpm_bsfc"][p][1]),
            _f(b["after"]["best_speed_rpm_bsfc"][p][1]),
        ]
        for p in ("60", "100", "140")
    ]
    text = [
        "## Engine map before and after\n",
        "![BSFC maps with the optimal operating line](img/engine_bsfc.png)\n",
        markdown_table(
            [
                "power",
                "best-BSFC speed before [rpm]",
                "after [rpm]",
                "operating line before",
                "after",
                "best BSFC before [g/kWh]",
                "after",
            ],
            rows,
        ),
        "",
        "## Load-prediction confidence threshold (training-session split)\n",
        markdown_table(
            ["min_confidence", "onset RMSE h=5 [kW]", "h=15", "h=25", "trusted share"],
            [
                [
                    k,
                    _f(v["5"] / 1e3),
                    _f(v["15"] / 1e3),
                    _f(v["25"] / 1e3),
                    _f(v.get("trusted", math.nan), 3),
                ]
                for k, v in data["lp_threshold"].items()
            ],
        ),
        "",
        f"## Reference cycles ({data['repeat']} repetition(s) each)\n",
        "SoC-corrected fuel: fuel − λ ΔSoC with λ = 1175 g per unit SoC.\n",
    ]
    ref_rows = []
    for number, by in data["reference"].items():
        for name, r in by.items():
            ref_rows.append(
                [
                    f"reference-{number}",
                    name,
                    _f(r["mean_speed_rpm"], 0),
                    _f(r["fuel_g"]),
                    _f(r["fuel_g"] if name == "conventional" else r["fuel_corrected_g"]),
                    "—" if name == "conventional" else f"{r['delta_soc']:+.4f}",
                    _f(r["nox_g"], 2),
                    _f(r["soot_g"], 3),
                    _f(r["time_below_min_s"], 2),
                ]
            )
    text.append(
        markdown_table(
            [
                "cycle",
                "strategy",
                "mean speed [rpm]",
                "fuel [g]",
                "fuel SoC-corr. [g]",
                "ΔSoC",
                "NOx [g]",
                "soot [g]",
                "below ω_min [s]",
            ],
            ref_rows,
        )
    )
    text += ["", "## Load prediction on whole cycles (Fig. 5.3 analog)\n"]
    lp_rows = []
    for label, by in data["lp"].items():
        for name, r in by.items():
            off, on = r["off"], r["on"]
            lp_rows.append(
                [
                    label,
                    name,
                    f"{off['stalled']} / {on['stalled']}",
                    f"{_f(off['time_below_min_s'], 2)} / {_f(on['time_below_min_s'], 2)}",
                    f"{_f(off['min_speed_rpm'], 0)} / {_f(on['min_speed_rpm'], 0)}",
                    f"{_f(off['fuel_corrected_g'])} / {_f(on['fuel_corrected_g'])}",
                ]
            )
    text.append(
        markdown_table(
            [
                "cycle",
                "strategy",
                "stalled off / on",
                "below ω_min [s] off / on",
                "min speed [rpm] off / on",
                "fuel SoC-corr. [g] off / on",
            ],
            lp_rows,
        )
    )
    return "\n".join(text)


def main() -> int:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--repeat", type=int, default=1)
    parser.add_argument("--force", action="store_true")
    args = parser.parse_args()
    OUT.mkdir(parents=True, exist_ok=True)
    folder, config = OUT / "engine", {"repeat": args.repeat}

    stored: list[dict] = []

    def stage(name: str, compute) -> dict:
        print(f"part {name}", flush=True)
        stored.append(cached_json(folder, name, args.force, compute, {"stage": name, **config}))
        return stored[-1]

    data = {"repeat": args.repeat}
    data["bsfc"] = stage("bsfc", lambda: {"rows": bsfc_part()})["rows"]
    data["lp_threshold"] = stage("lp_threshold", lambda: {"rows": threshold_part()})["rows"]

    def reference() -> dict:
        rows, tables = reference_part(args.repeat)
        for name, table in tables.items():
            table.to_parquet(OUT / f"engine_ref3_{name}.parquet", index=False)
        return {"rows": rows}

    data["reference"] = stage("reference", reference)["rows"]
    data["lp"] = stage("lp", lambda: {"rows": lp_part(args.repeat, data["reference"])})["rows"]
    tables = {
        name: pd.read_parquet(OUT / f"engine_ref3_{name}.parquet")
        for name in ("conventional", "hybrid-mpc")
    }
    plot_bsfc(tables, OUT / "engine_bsfc.png")
    body = markdown(data)
    command = f"python experiments/exp_engine.py --repeat {data['repeat']}"
    write_results_page("engine", "Representative engine and load prediction", body, command,
                       [OUT / "engine_bsfc.png"], commits_of(stored))  # fmt: skip
    print(body)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
