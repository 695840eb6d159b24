"""Experiment: the conventional baseline on the four reference cycles (Table 5.2 analog).

Writes to ``results/experiments/`` (cached by settings and code version: rerun with ``--force``):

* ``conventional.json``: every figure below, with the settings and commit that produced it;
* ``docs/results/conventional.md``: the results page (Table 5.2 analog, fuel and emissions per
  cycle, soot sensitivity to the transient gain k_tr = 0 / 0.5 / 1 / 2, ISG current-fit errors);
* ``conventional_bsfc.png``: the operating points on the BSFC map (Fig. 5.2 style).

Run: ``python experiments/exp_conventional.py [--repeat 10] [--force]``.
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path

import numpy as np
from _cache import cached_json, commits_of
from _results import write_results_page

from nrmm.control import make_strategy
from nrmm.cycles import REFERENCE_CYCLES, reference_cycle
from nrmm.powertrain import ConventionalPlant, Isg
from nrmm.powertrain.current_fit import CurrentSurfaceFit
from nrmm.reporting.plant_plots import plot_bsfc_operating_points
from nrmm.simulation import simulate

OUT = Path("results/experiments")
K_TR = (0.0, 0.5, 1.0, 2.0)
RPM = 60.0 / (2.0 * math.pi)


def _soot_per_cycle(plant, table, k_tr, n_repeats):
    torque = table["torque_ice_Nm"].to_numpy()
    rate = np.diff(torque, prepend=torque[0]) / 0.01
    rates = plant.engine.emission_rates(table["speed_rad_s"].to_numpy(), torque, rate, k_tr)
    soot = np.where(table["stalled"].to_numpy(), 0.0, rates["soot_g_s"])
    return float(np.sum(soot) * 0.01 / n_repeats)


def run(n_repeats: int) -> tuple[dict, dict]:
    plant = ConventionalPlant()
    cycles, tables = {}, {}
    for number, spec in REFERENCE_CYCLES.items():
        result = simulate(reference_cycle(number), make_strategy("conventional"), plant, n_repeats)
        s = result.summary
        work_kWh = s["engine_work_J"] / 3.6e6
        cycles[number] = {
            "duration_s": s["duration_s"],
            "target_duration_s": spec.duration_s,
            "mean_load_kW": s["mean_load_power_W"] / 1e3,
            "target_mean_load_kW": spec.mean_load_W / 1e3,
            "mean_speed_rpm": s["mean_speed_rpm"],
            "target_mean_speed_rpm": spec.mean_speed_rad_s * RPM,
            "fuel_g": s["fuel_g"],
            "fuel_l": s["fuel_l"],
            "bsfc_g_kWh": s["fuel_g"] / work_kWh,
            "co_g": s["co_g"],
            "hc_g": s["hc_g"],
            "nox_g": s["nox_g"],
            "soot_g": s["soot_g"],
            "soot_g_by_k_tr": {
                str(k): _soot_per_cycle(plant, result.table, k, n_repeats) for k in K_TR
            },
            "stalled": s["stalled"],
            "time_speed_below_1000rpm_s": s["time_speed_below_min_s"],
            "realtime_factor": s["realtime_factor"],
            "fuel_g_spread_over_repetitions": float(
                result.per_repetition["fuel_g"].max() - result.per_repetition["fuel_g"].min()
            ),
        }
        tables[f"reference-{number}"] = result.table
    fit = CurrentSurfaceFit().fit(Isg())
    payload = {
        "settings": {"n_repeats": n_repeats, "strategy": "conventional", "k_tr_default": 1.0},
        "cycles": {str(k): v for k, v in cycles.items()},
        "isg_current_fit": fit.fit_error_,
    }
    return payload, tables


def markdown(payload: dict) -> str:
    cyc = payload["cycles"]
    n = payload["settings"]["n_repeats"]
    lines = [
        f"Table 5.2 analog (conventional machine, mean of {n} repetitions; target in brackets)",
        "",
        "| cycle | duration s | mean load kW | mean speed rpm | Δ speed |",
        "|---|---|---|---|---|",
    ]
    for k, c in cyc.items():
        dev = c["mean_speed_rpm"] / c["target_mean_speed_rpm"] - 1
        lines.append(
            f"| {k} | {c['duration_s']:.2f} ({c['target_duration_s']:.2f}) | "
            f"{c['mean_load_kW']:.1f} ({c['target_mean_load_kW']:.1f}) | "
            f"{c['mean_speed_rpm']:.0f} ({c['target_mean_speed_rpm']:.0f}) | {100 * dev:+.1f} % |"
        )
    lines += [
        "",
        f"Conventional fuel and raw emissions per cycle (mean of {n} repetitions, k_tr = 1)",
        "",
        "| cycle | fuel g | fuel l | BSFC g/kWh | CO g | HC g | NOx g | soot g | stalled |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for k, c in cyc.items():
        lines.append(
            f"| {k} | {c['fuel_g']:.1f} | {c['fuel_l']:.3f} | {c['bsfc_g_kWh']:.0f} | "
            f"{c['co_g']:.2f} | {c['hc_g']:.2f} | {c['nox_g']:.1f} | {c['soot_g']:.3f} | "
            f"{'yes' if c['stalled'] else 'no'} |"
        )
    lines += [
        "",
        "Soot per cycle for the transient gain k_tr (0 = quasi-static map only), "
        "change against k_tr = 1",
        "",
        "| cycle | " + " | ".join(f"k_tr = {k}" for k in K_TR) + " |",
        "|---|" + "---|" * len(K_TR),
    ]
    for k, c in cyc.items():
        ref = c["soot_g_by_k_tr"]["1.0"]
        soot = [c["soot_g_by_k_tr"][str(x)] for x in K_TR]
        cells = [f"{g:.3f} g ({100 * (g / ref - 1):+.0f} %)" for g in soot]
        lines.append(f"| {k} | " + " | ".join(cells) + " |")
    lines += [
        "",
        "ISG battery-current fit of eq. 4.14 per voltage level (1000..2000 rpm, full torque range)",
        "",
        "| voltage V | RMSE A | max abs error A | current range A |",
        "|---|---|---|---|",
    ]
    for e in payload["isg_current_fit"]:
        lo, hi = e["current_range_A"]
        lines.append(
            f"| {e['voltage_V']:.0f} | {e['rmse_A']:.2f} | {e['max_abs_error_A']:.2f} | "
            f"{lo:.0f} .. {hi:.0f} |"
        )
    return "\n".join(lines) + "\n"


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--repeat", type=int, default=10)
    parser.add_argument("--force", action="store_true", help="recompute even if cached")
    parser.add_argument("--out", default=str(OUT))
    args = parser.parse_args()
    out = Path(args.out)
    figure = out / "conventional_bsfc.png"

    def compute() -> dict:
        payload, tables = run(args.repeat)
        out.mkdir(parents=True, exist_ok=True)
        first = {k: t[t["repetition"] == 0] for k, t in tables.items()}
        plot_bsfc_operating_points(
            ConventionalPlant().engine,
            first,
            figure,
            title="Conventional machine, reference cycles 1-4",
        )
        return payload

    config = {"stage": "conventional", "n_repeats": args.repeat, "k_tr": K_TR}
    payload = cached_json(out, "conventional", args.force or not figure.exists(), compute, config)
    text = markdown(payload)
    (out / "conventional.md").write_text(text)
    page = write_results_page(
        "conventional",
        "Conventional baseline on the reference cycles",
        text + "\n![Operating points of the conventional machine on the BSFC map, reference "
        "cycles 1-4](img/conventional_bsfc.png)\n",
        f"python experiments/exp_conventional.py --repeat {args.repeat}",
        figures=[figure],
        computed_at=commits_of(payload),
    )
    print(text)
    print(f"wrote {out / 'conventional.json'}, {page}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
