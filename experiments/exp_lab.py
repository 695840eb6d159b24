"""The virtual lab's figures: capacity check, rate capability, 20C pulses, signals at 25 °C.

    python experiments/exp_lab.py [--force]
    # lab runs cached in $NRMM_CACHE (default .cache/nrmm-lab); the figures in
    # results/experiments/lab.json (keyed by settings and code version) and the results page
    # docs/results/lab.md

Every lab run goes through :func:`nrmm.lab.run_signal` and its cache, so an interrupted run
resumes and the LMN experiments reuse the same measurements.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

from _cache import cached_json, commits_of
from _results import write_results_page

from nrmm.lab import ProcedureConfig, VirtualCell, run_signal
from nrmm.lab.cell import LfpCellConfig
from nrmm.lab.procedure import full_charge_steps
from nrmm.lab.runs import cached_capacity_check

OUT = Path("results/experiments")
SIGNALS = (
    ("step", None),
    ("random", 3600.0),
    ("soc-validation", None),
    ("temperature-validation", None),
)


def rate_capability(rates=(1.0, 5.0, 10.0, 20.0)) -> list[dict[str, float]]:
    rows = []
    for rate in rates:
        cell = VirtualCell(initial_soc=0.5)
        cell.run_protocol(full_charge_steps(LfpCellConfig(), ProcedureConfig()))
        frame = cell.run_protocol([f"Discharge at {rate}C until 2.0 V"])
        rows.append(
            {
                "rate_C": rate,
                "capacity_Ah": -frame.attrs["step_charge_As"][0] / 3600.0,
                "max_temperature_degC": float(frame.temperature_degC.max()),
            }
        )
    for row in rows:
        row["share_of_1C"] = row["capacity_Ah"] / rows[0]["capacity_Ah"]
    return rows


def pulses(socs=(0.8, 0.5, 0.2), crate=20.0, seconds=3.0) -> list[dict[str, float]]:
    rows = []
    for soc in socs:
        cell = VirtualCell(initial_soc=soc)
        cell.run_protocol(["Rest for 600 seconds"])
        dis = cell.run_protocol(
            [f"Discharge at {crate}C for {seconds} seconds", "Rest for 60 seconds"], period_s=0.01
        )
        ch = cell.run_protocol(
            [f"Charge at {crate}C for {seconds} seconds", "Rest for 60 seconds"], period_s=0.01
        )
        rows.append(
            {
                "soc": soc,
                "min_voltage_V": float(dis.voltage_V.min()),
                "max_voltage_V": float(ch.voltage_V.max()),
            }
        )
    return rows


def signals() -> list[dict[str, float | str]]:
    rows = []
    for name, duration in SIGNALS:
        start = time.perf_counter()
        table = run_signal(name, temperature_degC=25.0, duration_s=duration, progress=True)
        wall = time.perf_counter() - start
        rows.append(
            {
                "signal": name,
                "duration_h": float(table.time_s.iloc[-1]) / 3600.0,
                "n_samples": len(table),
                "interpolation": table.attrs["interpolation"],
                "charge_error_mAh": 1e3 * table.attrs["charge_error_Ah"],
                "temperature_rise_K": table.attrs["temperature_rise_K"],
                "voltage_min_V": float(table.voltage_V.min()),
                "voltage_max_V": float(table.voltage_V.max()),
                "current_min_A": float(table.current_A.min()),
                "current_max_A": float(table.current_A.max()),
                "soc_min": float(table.soc.min()),
                "soc_max": float(table.soc.max()),
                "wall_s_this_run": wall,
            }
        )
        print(rows[-1], flush=True)
    return rows


def markdown(result: dict) -> str:
    c = result["capacity_check"]
    lines = [
        f"Capacity check (8 cycles 4C->1C at 25 °C): **{c['capacity_Ah']:.4f} Ah** at 1C; "
        f"coulombic efficiency {min(c['charge_efficiency']):.5f}.."
        f"{max(c['charge_efficiency']):.5f}",
        "",
        "| rate | capacity (Ah) | share of 1C | max cell temperature (°C) |",
        "|---|---|---|---|",
    ]
    lines += [
        f"| {r['rate_C']:g}C | {r['capacity_Ah']:.3f} | {100 * r['share_of_1C']:.1f} % | "
        f"{r['max_temperature_degC']:.1f} |"
        for r in result["rate_capability"]
    ]
    lines += ["", "| SoC | 3 s 20C discharge: min V | 3 s 20C charge: max V |", "|---|---|---|"]
    lines += [
        f"| {r['soc']:.1f} | {r['min_voltage_V']:.3f} | {r['max_voltage_V']:.3f} |"
        for r in result["pulses"]
    ]
    lines += [
        "",
        "| signal (25 °C) | duration (h) | samples | interpolation | charge error (mAh) | "
        "temperature rise (K) | voltage (V) | current (A) | SoC |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    lines += [
        f"| {r['signal']} | {r['duration_h']:.2f} | {r['n_samples']} | {r['interpolation']} | "
        f"{r['charge_error_mAh']:.3f} | {r['temperature_rise_K']:.2f} | "
        f"{r['voltage_min_V']:.3f}..{r['voltage_max_V']:.3f} | "
        f"{r['current_min_A']:.0f}..{r['current_max_A']:.0f} | "
        f"{r['soc_min']:.2f}..{r['soc_max']:.2f} |"
        for r in result["signals"]
    ]
    return "\n".join(lines) + "\n"


def compute() -> dict:
    result = {
        "capacity_check": cached_capacity_check().to_dict(),
        "rate_capability": rate_capability(),
        "pulses": pulses(),
    }
    print(json.dumps(result, indent=1), flush=True)
    result["signals"] = signals()
    return result


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--force", action="store_true", help="recompute even if cached")
    args = parser.parse_args()
    config = {"stage": "lab", "signals": SIGNALS, "temperature_degC": 25.0}
    result = cached_json(OUT, "lab", args.force, compute, config)
    text = markdown(result)
    (OUT / "lab.md").write_text(text)
    page = write_results_page(
        "lab",
        "The virtual cell on the test bench",
        text,
        "python experiments/exp_lab.py",
        computed_at=commits_of(result),
    )
    print(text)
    print(f"wrote {page}")


if __name__ == "__main__":
    main()
