"""Experiment: the slave MPC and the load prediction (Fig. 5.3, Table 5.3, Fig. 4.4 ideas).

Parts (cached together in ``results/experiments/slave.json``, keyed by settings and code version;
rerun with ``--force``):

0. **Load prediction accuracy**: the Bayesian predictor trained on a generated 1 h operating
   session (seed 1), evaluated on a 30 min session of another seed (2): RMSE per horizon step
   against persistence, overall and at peak onsets (P(k+25) − P(k) > 40 kW).
1. **Fig. 5.3 analog**: ``--events`` seeded Y-cycle bucket-filling events (generator seeds
   1000+i, 3 s warm-up at the first sample's load, then 12 s with the peak), each run with load
   prediction off and on, in two scenarios: *nominal* (SoC 50 %, the generator's load
   transitions τ = 0.25 s) and *critical* (SoC at SoC_min = 20 %, so the structured SoC
   constraint forbids ISG motoring; no SoC correction; sharp load transitions τ = 0.05 s; the
   predictor trained on sessions rendered the same way): minimum speed, stalls, time below
   ω_min, fuel.
2. **Table 5.3 analog**: ``hybrid-rule`` (without prediction) vs conventional on the four
   reference cycles, ``--repeat`` times back to back.
3. **Fig. 4.4 analog**: the slave alone on the hybrid plant at 60 kW, ω_dmd = 150 rad/s, from
   initial speeds inside and outside the speed window: convergence and constraint violations.

Plots: ``slave_fig53.png`` (typical event), ``slave_min_speed.png`` (distributions),
``slave_convergence.png``, ``slave_lp_rmse.png``; tables and plots in the results page
``docs/results/slave.md``.

Run: ``python experiments/exp_slave.py [--events 40] [--repeat 10] [--force]``.
"""

from __future__ import annotations

import argparse
import dataclasses
import math
from pathlib import Path

import numpy as np
import pandas as pd
from _cache import cached_json, commits_of
from _results import write_results_page

from nrmm.control import BayesianLoadPredictor, make_strategy
from nrmm.control.mpc.constraints import LimitComponents, LimitMeasurement, structured_limits
from nrmm.control.mpc.slave import SlaveMpc
from nrmm.control.strategies.rule import RuleSupervisorParameters
from nrmm.cycles import REFERENCE_CYCLES, generate_cycle, operating_session, reference_cycle
from nrmm.cycles.phases import RenderSettings
from nrmm.powertrain import ConventionalPlant, ParallelHybridPlant, PlantState, PowertrainConfig
from nrmm.simulation import simulate

OUT = Path("results/experiments")
RPM = 60.0 / (2.0 * math.pi)
WARMUP_S = 3.0
LHV_J_G = 42780.0
CHAIN_EFFICIENCY = 0.36  # assumption: fuel -> shaft (~0.40) -> battery (~0.9), for ΔSoC credit


def _predictor(seconds: float = 3600.0, seed: int = 1) -> BayesianLoadPredictor:
    return BayesianLoadPredictor().fit(operating_session(seconds, seed=seed))


# -- part 0 ------------------------------------------------------------------------------------
def load_prediction_accuracy(lp: BayesianLoadPredictor) -> dict:
    test = operating_session(1800.0, seed=2)
    load = test["load_power_W"].to_numpy()
    n, horizon = len(load), lp.horizon
    out: dict = {
        "train": "operating_session(3600 s, seed=1)",
        "test": "operating_session(1800 s, seed=2)",
    }
    onset = np.zeros(n, bool)
    onset[: n - horizon] = load[horizon:] - load[: n - horizon] > 40e3
    out["onset_samples"] = int(onset.sum())
    for representative in ("max", "mean", "expected"):
        model = (
            lp
            if representative == lp.representative
            else BayesianLoadPredictor(representative=representative).fit(
                operating_session(3600.0, seed=1)
            )
        )
        z = model.predict(test)
        rmse, rmse_onset = [], []
        for h in range(1, horizon + 1):
            err = z[: n - h, h - 1] - load[h:]
            rmse.append(float(np.sqrt(np.mean(err**2))))
            rmse_onset.append(float(np.sqrt(np.mean(err[onset[: n - h]] ** 2))))
        out[representative] = {"rmse_W": rmse, "rmse_onset_W": rmse_onset}
    pers, pers_onset = [], []
    for h in range(1, horizon + 1):
        err = load[: n - h] - load[h:]
        pers.append(float(np.sqrt(np.mean(err**2))))
        pers_onset.append(float(np.sqrt(np.mean(err[onset[: n - h]] ** 2))))
    out["persistence"] = {"rmse_W": pers, "rmse_onset_W": pers_onset}
    return out


# -- part 1 ------------------------------------------------------------------------------------
def _event_cycle(seed: int, settings: RenderSettings) -> pd.DataFrame:
    window = generate_cycle("y", 12.0, seed=seed, settings=settings)
    warm = pd.DataFrame([window.iloc[0]] * int(WARMUP_S / 0.01)).reset_index(drop=True)
    table = pd.concat([warm, window], ignore_index=True)
    table["time_s"] = np.arange(len(table)) * 0.01
    return table


def _event(plant, cycle, lp, supervisor) -> tuple[dict, dict]:
    strategy = make_strategy("hybrid-rule", supervisor=supervisor, load_predictor=lp)
    result = simulate(cycle, strategy, plant)
    t = result.table
    k0 = int(WARMUP_S / 0.01)
    w = t["speed_rad_s"].to_numpy()[k0:]
    stalled = bool(t["stalled"].to_numpy()[k0:].any())
    w_min = plant.config.shaft.speed_min_rad_s
    demands = np.array(
        strategy.demands_ + [strategy.demands_[-1]] * (len(t) - len(strategy.demands_))
    )
    row = {
        "min_speed_rpm": float(w[w > 0].min() * RPM) if np.any(w > 0) else 0.0,
        "stalled": stalled,
        "time_below_min_s": float(np.sum((w < w_min) & (w > 0)) * 0.01),
        "fuel_g": float(t["fuel_g_s"].to_numpy()[k0:].sum() * 0.01),
        "soot_g": float(t["soot_g_s"].to_numpy()[k0:].sum() * 0.01),
        "fallbacks": int(result.summary["fallback_count"]),
    }
    series = {
        "time_s": t["time_s"].to_numpy()[k0:] - WARMUP_S,
        "speed_rpm": w * RPM,
        "speed_demand_rpm": demands[k0:, 0] * RPM,
        "torque_ice_Nm": t["torque_ice_Nm"].to_numpy()[k0:],
        "torque_isg_Nm": t["torque_isg_Nm"].to_numpy()[k0:],
        "load_kW": t["load_power_W"].to_numpy()[k0:] / 1e3,
    }
    return row, series


SCENARIOS = {
    # name: (initial SoC, load transition time constant s, SoC correction gain W)
    "nominal": (0.5, 0.25, RuleSupervisorParameters().soc_gain_W),
    "critical": (0.2, 0.05, 1.0),
}


def peak_events(lp_nominal: BayesianLoadPredictor, n_events: int) -> tuple[dict, dict]:
    out, typical = {}, {}
    for name, (soc, load_tau_s, soc_gain) in SCENARIOS.items():
        config = PowertrainConfig()
        battery = dataclasses.replace(config.battery, initial_soc=soc)
        plant = ParallelHybridPlant(dataclasses.replace(config, battery=battery))
        settings = RenderSettings(load_tau_s=load_tau_s)
        lp = (
            lp_nominal
            if name == "nominal"
            else BayesianLoadPredictor().fit(operating_session(3600.0, seed=1, settings=settings))
        )
        supervisor = RuleSupervisorParameters(soc_gain_W=soc_gain)
        rows: dict[str, list] = {"off": [], "on": []}
        series: dict[str, list] = {"off": [], "on": []}
        for i in range(n_events):
            cycle = _event_cycle(1000 + i, settings)
            for key, predictor in (("off", None), ("on", lp)):
                row, s = _event(plant, cycle, predictor, supervisor)
                rows[key].append(row)
                series[key].append(s)
        out[name] = rows
        # the typical event: the lowest minimum speed without prediction (the critical one)
        mins = [r["min_speed_rpm"] for r in rows["off"]]
        j = int(np.argmin(mins))
        typical[name] = {"event": 1000 + j, "off": series["off"][j], "on": series["on"][j]}
    return out, typical


# -- part 2 ------------------------------------------------------------------------------------
def reference_comparison(n_repeats: int) -> dict:
    hybrid = ParallelHybridPlant()
    conventional = ConventionalPlant(engine=hybrid.engine)
    e_batt_J = hybrid.config.battery.capacity_Ah * 3600.0 * 630.0  # per unit SoC, nominal 630 V
    out = {}
    for number in REFERENCE_CYCLES:
        cycle = reference_cycle(number)
        c = simulate(cycle, make_strategy("conventional"), conventional, n_repeats).summary
        h = simulate(cycle, make_strategy("hybrid-rule"), hybrid, n_repeats).summary
        credit = h["total_delta_soc"] * e_batt_J / (LHV_J_G * CHAIN_EFFICIENCY) / n_repeats
        out[number] = {
            "conventional": {
                k: c[k]
                for k in ("fuel_g", "co_g", "hc_g", "nox_g", "soot_g", "mean_speed_rpm", "stalled")
            },
            "hybrid": {
                k: h[k]
                for k in (
                    "fuel_g",
                    "co_g",
                    "hc_g",
                    "nox_g",
                    "soot_g",
                    "mean_speed_rpm",
                    "stalled",
                    "eec_share",
                    "total_delta_soc",
                    "fallback_count",
                    "controller_step_ms_p50",
                    "controller_step_ms_p99",
                    "slave_step_ms_p50",
                    "slave_step_ms_p99",
                    "time_speed_below_min_s",
                    "realtime_factor",
                )
            },
            "hybrid_fuel_soc_corrected_g": h["fuel_g"] + credit,
        }
    return out


# -- part 3 ------------------------------------------------------------------------------------
def convergence() -> dict:
    plant = ParallelHybridPlant()
    c = plant.config
    load, w_dmd = 60e3, 150.0
    out = {}
    cases = {
        "inside (1150 rpm)": 120.0,
        "inside (1720 rpm)": 180.0,
        "outside, below (860 rpm)": 90.0,
        "outside, above (2200 rpm)": 230.0,
    }
    for name, w0 in cases.items():
        mpc = SlaveMpc(config=c)
        pack = plant.pack.initial_state()
        t_ice0 = load / w0
        state = PlantState(
            w0,
            t_ice0,
            0.0,
            pack.soc,
            pack.temperature_degC,
            c.isg.initial_degC,
            plant.pack.open_circuit_voltage_V(pack),
            False,
        )
        mpc.reset(np.array([w0, t_ice0, 0.0]), load / w0)
        mpc.state_ = mpc.state_._replace(u_prev=np.array([t_ice0, 0.0]))
        traj, violations = [], 0
        for _ in range(1500):
            w = state.speed_rad_s
            measured = LimitMeasurement(
                w, w_dmd, load, 0.3, state.soc, state.voltage_V, state.battery_degC, state.isg_degC
            )
            lim = structured_limits(
                LimitComponents.from_plant(plant, mpc.params.constraints), measured
            )
            t_ice_dmd = load / w_dmd
            u_prev = mpc.state_.u_prev.copy()
            u = mpc.step(
                np.array([w, state.torque_ice_Nm, state.torque_isg_Nm]),
                load / w,
                None,
                (w_dmd, t_ice_dmd, load / w_dmd - t_ice_dmd),
                lim,
            )
            du = u - u_prev
            rate = mpc.last_status_.rate_max_Nm_s * 0.01
            violations += int(
                du[0] > rate + 1e-6 or du[0] < -50.0 - 1e-6 or abs(du[1]) > 200 + 1e-6
            )
            traj.append((w, state.torque_ice_Nm, state.torque_isg_Nm))
            state, *_ = plant.step(state, u[0], u[1], load)
        arr = np.array(traj)
        err = np.abs(arr[:, 0] - w_dmd)
        settled = np.flatnonzero(err > 1.0)
        inside = (arr[:, 0] >= c.shaft.speed_min_rad_s - 1e-6) & (
            arr[:, 0] <= c.shaft.speed_max_rad_s + 1e-6
        )
        out[name] = {
            "initial_speed_rad_s": w0,
            "settling_time_1rad_s": float((settled[-1] + 1) * 0.01) if settled.size else 0.0,
            "final_error_rad_s": float(err[-1]),
            "time_to_window_s": float(np.argmax(inside) * 0.01),
            "leaves_window_after_entering": bool(not inside[np.argmax(inside) :].all()),
            "rate_violations": violations,
            "fallbacks": int(mpc.fallback_count_),
            "trajectory": arr[::5].tolist(),
        }
    return out


# -- report ------------------------------------------------------------------------------------
def _stats(rows: list[dict]) -> dict:
    mins = np.array([r["min_speed_rpm"] for r in rows])
    return {
        "n": len(rows),
        "min_speed_rpm_p5": float(np.percentile(mins, 5)),
        "min_speed_rpm_median": float(np.median(mins)),
        "min_speed_rpm_min": float(mins.min()),
        "stalls": int(sum(r["stalled"] for r in rows)),
        "undershoots": int(sum(r["time_below_min_s"] > 0 for r in rows)),
        "time_below_min_s_mean": float(np.mean([r["time_below_min_s"] for r in rows])),
        "fuel_g_mean": float(np.mean([r["fuel_g"] for r in rows])),
        "soot_g_mean": float(np.mean([r["soot_g"] for r in rows])),
        "fallbacks": int(sum(r["fallbacks"] for r in rows)),
    }


def markdown(data: dict) -> str:
    lines = [
        "### Load prediction (part 0)",
        "",
        "| h (10 ms) | persistence kW | max kW | mean kW | expected kW | onset: persistence | onset: max | onset: expected |",  # noqa: E501
        "|---|---|---|---|---|---|---|---|",
    ]
    lp = data["load_prediction"]
    for h in (1, 5, 10, 15, 20, 25):
        i = h - 1
        lines.append(
            f"| {h} | {lp['persistence']['rmse_W'][i] / 1e3:.2f} | {lp['max']['rmse_W'][i] / 1e3:.2f} | "  # noqa: E501
            f"{lp['mean']['rmse_W'][i] / 1e3:.2f} | {lp['expected']['rmse_W'][i] / 1e3:.2f} | "
            f"{lp['persistence']['rmse_onset_W'][i] / 1e3:.1f} | {lp['max']['rmse_onset_W'][i] / 1e3:.1f} | "  # noqa: E501
            f"{lp['expected']['rmse_onset_W'][i] / 1e3:.1f} |"
        )
    lines += [
        "",
        f"({lp['onset_samples']} onset samples in the test session)",
        "",
        "### Peak events (part 1)",
        "",
        "| scenario | prediction | events | min speed p5 / median / min rpm | stalls | undershoots < 1000 rpm | mean time below s | fuel g | soot g | fallbacks |",  # noqa: E501
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for name, rows in data["peak_events"].items():
        for key in ("off", "on"):
            s = _stats(rows[key])
            lines.append(
                f"| {name} | {key} | {s['n']} | {s['min_speed_rpm_p5']:.0f} / {s['min_speed_rpm_median']:.0f} / "  # noqa: E501
                f"{s['min_speed_rpm_min']:.0f} | {s['stalls']} | {s['undershoots']} | "
                f"{s['time_below_min_s_mean']:.3f} | {s['fuel_g_mean']:.2f} | {s['soot_g_mean']:.4f} | {s['fallbacks']} |"  # noqa: E501
            )
    lines += [
        "",
        f"### Reference cycles, {data['n_repeats']}x (part 2)",
        "",
        "| cycle | fuel g conv → hybrid (Δ) | SoC-corrected Δ fuel | CO Δ | HC Δ | NOx Δ | soot Δ | mean speed rpm conv / hybrid | ΔSoC total | EEC share | fallbacks |",  # noqa: E501
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for number, r in data["reference"].items():
        c, h = r["conventional"], r["hybrid"]

        def d(k: str, h: dict = h, c: dict = c) -> float:
            return 100.0 * (h[k] / c[k] - 1.0)

        corr = 100.0 * (r["hybrid_fuel_soc_corrected_g"] / c["fuel_g"] - 1.0)
        lines.append(
            f"| {number} | {c['fuel_g']:.1f} → {h['fuel_g']:.1f} ({d('fuel_g'):+.1f} %) | {corr:+.1f} % | "  # noqa: E501
            f"{d('co_g'):+.0f} % | {d('hc_g'):+.0f} % | {d('nox_g'):+.0f} % | {d('soot_g'):+.0f} % | "  # noqa: E501
            f"{c['mean_speed_rpm']:.0f} / {h['mean_speed_rpm']:.0f} | {h['total_delta_soc']:+.4f} | "  # noqa: E501
            f"{h['eec_share']:.2f} | {h['fallback_count']} |"
        )
    lines += [
        "",
        "### Convergence (part 3)",
        "",
        "| initial state | time to enter the speed window s | settles to ±1 rad/s after s | final error rad/s | leaves window again | rate violations | fallbacks |",  # noqa: E501
        "|---|---|---|---|---|---|---|",
    ]
    for name, r in data["convergence"].items():
        lines.append(
            f"| {name} | {r['time_to_window_s']:.2f} | {r['settling_time_1rad_s']:.2f} | "
            f"{r['final_error_rad_s']:.3f} | {'yes' if r['leaves_window_after_entering'] else 'no'} | "  # noqa: E501
            f"{r['rate_violations']} | {r['fallbacks']} |"
        )
    return "\n".join(lines) + "\n"


def _jsonable(obj):
    if isinstance(obj, dict):
        return {str(k): _jsonable(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [_jsonable(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, np.generic):
        return obj.item()
    return obj


def main() -> int:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--events", type=int, default=40)
    parser.add_argument("--repeat", type=int, default=10)
    parser.add_argument("--force", action="store_true")
    args = parser.parse_args()
    OUT.mkdir(parents=True, exist_ok=True)

    def compute() -> dict:
        lp = _predictor()
        print("part 0: load prediction accuracy", flush=True)
        data = {
            "settings": {
                "events": args.events,
                "seed_train": 1,
                "seed_test": 2,
                "event_seeds": [1000, 1000 + args.events - 1],
            },
            "n_repeats": args.repeat,
            "load_prediction": load_prediction_accuracy(lp),
        }
        print("part 1: peak events", flush=True)
        data["peak_events"], typical = peak_events(lp, args.events)
        print("part 2: reference cycles", flush=True)
        data["reference"] = reference_comparison(args.repeat)
        print("part 3: convergence", flush=True)
        data["convergence"] = convergence()
        data["typical_event"] = typical
        return _jsonable(data)

    config = {"stage": "slave", "events": args.events, "n_repeats": args.repeat}
    data = cached_json(OUT, "slave", args.force, compute, config)
    from nrmm.reporting.control_plots import (
        plot_convergence,
        plot_load_prediction_rmse,
        plot_min_speed_distribution,
        plot_peak_event,
    )

    plot_peak_event(data["typical_event"], OUT / "slave_fig53.png")
    plot_min_speed_distribution(data["peak_events"], OUT / "slave_min_speed.png")
    plot_convergence(data["convergence"], OUT / "slave_convergence.png")
    plot_load_prediction_rmse(data["load_prediction"], OUT / "slave_lp_rmse.png")
    text = markdown(data)
    (OUT / "slave.md").write_text(text)
    figures = {
        "slave_fig53.png": "A typical Y-cycle bucket-filling event, load prediction off and on",
        "slave_min_speed.png": "Minimum engine speed over the peak events",
        "slave_convergence.png": "The slave alone from speeds inside and outside the window",
        "slave_lp_rmse.png": "Load prediction RMSE per horizon step against persistence",
    }
    body = text + "\n" + "".join(f"![{c}](img/{f})\n\n" for f, c in figures.items())
    page = write_results_page(
        "slave",
        "Slave MPC and short-term load prediction",
        body,
        f"python experiments/exp_slave.py --events {args.events} --repeat {args.repeat}",
        figures=[OUT / f for f in figures],
        computed_at=commits_of(data),
    )
    print(text)
    print(f"wrote {page}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
