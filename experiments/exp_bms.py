"""Experiment: the onboard BMS in the loop on the reference cycles and two held-out cycles.

For each reference cycle (``nrmm.cycles.reference_cycle(1..4)``, one pass each), two held-out
generated cycles that no setting was chosen on (``load-carry`` and ``excavator`` truck loading,
200 s, seeds 101 and 103; label ``TYPE-DURATIONs-seedSEED``) and each strategy in
``--strategies`` (default ``hybrid-mpc`` with its default cycle-detection forecast,
``hybrid-rule`` and ``ecms``), the same run on the shipped machine file:

- the EMS on the plant's **true** SoC;
- the EMS on the SoC of each onboard estimator (``--estimators``, default ``ekf`` and
  ``ekf-uncalibrated``: the EKF on the pack's own cell tables at cell level) fed by the pack's
  *measured* current, voltage and temperature, with the machine file's default sensor errors
  (current offset 0.5 % of the 200 A full scale = 1 A, 1 A and 1 V white noise, seed 1). ``ekf``
  is the shipped BMS, which calibrates the current sensor's zero for 2 s at key-on;
  ``ekf-uncalibrated`` the same without that calibration (the full 1 A offset in the loop).

Reported per run: the SoC estimation RMSE and largest error (%-points, against the plant's
SoC), the change of fuel, SoC-corrected fuel (``m − λ ΔSoC`` with the *true* ΔSoC of each run,
λ = 1175 g per unit SoC), NOx and soot against the true-SoC run, and the time outside the SoC
window (20-80 %) the estimate added. Targets (the issue's): RMSE ≤ 2 %, fuel within 0.5 %.

Two plant packs (``--packs``, default both):

- ``ecm``: the shipped series-resistance pack; the EKF runs on its own tables (no plant-model
  mismatch): the error comes from the sensors alone. Estimators ``ekf``, ``ekf-uncalibrated``;
  strategies ``hybrid-mpc``, ``hybrid-rule``, ``ecms``.
- ``lmn``: the LMN cell pack (``[battery] pack_model = "lmn"``, the shipped cell model) with the
  controllers on the tables extracted from it; the BMS's models are the plant's cell model
  (``ekf``: the EKF on the LMN, ``fuzzy``: the fuzzy observer on it, both with the model's
  4.31 Ah; the fuzzy observer's ``[bms] fuzzy_measurement_noise`` was chosen on generated
  cycles of other seeds, not on these). Strategies ``hybrid-mpc``, ``hybrid-rule``.

``--estimators`` and ``--strategies`` given explicitly apply to every pack.

Results are cached per (pack, cycle, strategy, SoC source) under ``results/experiments/bms/``;
the table goes into ``docs/results/bms.md``.

The BMS settings (2 s calibration, 2 % start uncertainty) were chosen looking at reference
cycle 1; the generated cycles are the held-out check.

Run: ``python experiments/exp_bms.py [--packs ecm lmn] [--cycles 1 2 3 4
load-carry-200s-seed101 excavator-200s-seed103] [--strategies hybrid-mpc hybrid-rule ecms]
[--estimators ekf ekf-uncalibrated fuzzy] [--force]``.
"""

from __future__ import annotations

import argparse
from dataclasses import replace
from pathlib import Path

from _cache import cached_json, commits_of
from _results import markdown_table, write_results_page

from nrmm.control import make_strategy
from nrmm.cycles import generate_cycle, reference_cycle
from nrmm.cycles.excavator import generate_excavator_cycle
from nrmm.powertrain import ParallelHybridPlant, load_powertrain_config
from nrmm.simulation import simulate
from nrmm.simulation.bms import make_bms
from nrmm.simulation.soc_source_comparison import compare_soc_sources

OUT = Path("results/experiments/bms")
KEYS = (
    "fuel_g", "co_g", "hc_g", "nox_g", "soot_g", "delta_soc", "engine_work_J",
    "time_soc_outside_s", "time_current_outside_s", "time_voltage_outside_s",
    "time_speed_below_min_s", "time_speed_above_max_s", "realtime_factor", "stalled",
)  # fmt: skip
ESTIMATION_KEYS = (
    "soc_estimation_rmse", "soc_estimation_max_error", "soc_estimation_final_error",
    "sensor_dropouts",
)  # fmt: skip


DEFAULT_CYCLES = ["1", "2", "3", "4", "load-carry-200s-seed101", "excavator-200s-seed103"]
DEFAULT_PACKS = ["ecm", "lmn"]
PACK_STRATEGIES = {
    "ecm": ["hybrid-mpc", "hybrid-rule", "ecms"],
    "lmn": ["hybrid-mpc", "hybrid-rule"],
}
PACK_ESTIMATORS = {"ecm": ["ekf", "ekf-uncalibrated"], "lmn": ["ekf", "fuzzy"]}


def cycle_of(label: str):
    """Reference cycle ``"1"`` .. ``"4"``, or a generated ``TYPE-DURATIONs-seedSEED``."""
    if label.isdigit():
        return reference_cycle(int(label))
    kind, duration, seed = label.rsplit("-", 2)
    duration_s, seed_value = float(duration.removesuffix("s")), int(seed.removeprefix("seed"))
    if kind == "excavator":
        return generate_excavator_cycle(duration_s, seed=seed_value)
    return generate_cycle(kind, duration_s, seed=seed_value)


def run(label: str, strategy: str, soc_source: str, pack: str = "ecm") -> dict:
    """One strategy on one cycle and plant pack with the EMS's SoC from ``soc_source``."""
    config = load_powertrain_config(None)
    if pack != config.battery.pack_model:
        config = replace(config, battery=config.battery.with_pack_model(pack))
    cycle = cycle_of(label)
    plant = ParallelHybridPlant(config)
    params = {"cycle": cycle} if strategy == "hybrid-mpc" else {}
    bms_params = config.bms
    if soc_source.endswith("-uncalibrated"):
        soc_source = soc_source.removesuffix("-uncalibrated")
        bms_params = replace(bms_params, current_zero_calibration_s=0.0)
    bms = (
        None
        if soc_source == "true"
        else make_bms(bms_params, config.battery, plant.pack_model.cell, config.dt_s, soc_source)
    )
    result = simulate(cycle, make_strategy(strategy, **params), plant, bms=bms)
    s = result.summary
    return {k: s[k] for k in (*KEYS, *ESTIMATION_KEYS) if k in s}


def _rows(results: dict, plan: dict[str, tuple[list[str], list[str]]]) -> list[list[str]]:
    rows = []
    for pack, (strategies, estimators) in plan.items():
        for number in results[pack]:
            for strategy in strategies:
                true = results[pack][number][(strategy, "true")]
                for source in estimators:
                    est = results[pack][number][(strategy, source)]
                    c = compare_soc_sources(est, true)
                    rows.append(
                        [
                            pack, str(number), strategy, source,
                            f"{100 * est['soc_estimation_rmse']:.2f}",
                            f"{100 * est['soc_estimation_max_error']:.2f}",
                            f"{100 * c['fuel_change']:+.2f}",
                            f"{100 * c['fuel_corrected_change']:+.2f}",
                            f"{100 * true['delta_soc']:+.2f} / {100 * est['delta_soc']:+.2f}",
                            f"{100 * c['nox_change']:+.2f}",
                            f"{100 * c['soot_change']:+.2f}",
                            f"{c['estimate_added_time_soc_outside_s']:.1f}",
                        ]
                    )  # fmt: skip
    return rows


def markdown(results: dict, plan: dict[str, tuple[list[str], list[str]]], cmd: str) -> str:
    header = [
        "pack", "cycle", "strategy", "SoC source", "SoC RMSE %", "SoC max error %", "fuel",
        "fuel SoC-corr.", "ΔSoC % true / est. run", "NOx", "soot",
        "SoC-window time added s",
    ]  # fmt: skip
    rows = _rows(results, plan)
    text = (
        "Each run against the same run on the true SoC (changes in %, one pass of the cycle; "
        "cycles 1-4 the reference cycles, the generated ones held out; "
        f"`{cmd}`). Sensor errors: the machine file's defaults (current offset 1 A = 0.5 % of "
        "200 A, 1 A and 1 V white noise). Pack `ecm`: the shipped series-resistance pack, "
        "`ekf` the shipped BMS, EKF on the pack's cell tables after a 2 s zero calibration of "
        "the current sensor at key-on; `ekf-uncalibrated`: without the calibration. Pack `lmn`: "
        "the LMN cell pack (the shipped cell model, 4.31 Ah) with the controllers on the tables "
        "extracted from it; `ekf` the EKF on the plant's cell model, `fuzzy` the fuzzy "
        "observer on it (both after the 2 s calibration). ΔSoC is the plant's (true) SoC "
        "change of each run; the SoC-corrected fuel uses it with λ = 1175 g per unit SoC.\n\n"
        + markdown_table(header, rows)
        + "\n\nAgainst the targets (SoC RMSE ≤ 2 %, |SoC-corrected fuel change| ≤ 0.5 %):\n\n"
    )
    for pack, (_, estimators) in plan.items():
        for source in estimators:
            mine = [r for r in rows if r[0] == pack and r[3] == source]
            rmse = max(float(r[4]) for r in mine)
            fuel = max(abs(float(r[7])) for r in mine)
            met = sum(float(r[4]) <= 2.0 and abs(float(r[7])) <= 0.5 for r in mine)
            text += (
                f"- `{pack}`, `{source}`: largest RMSE {rmse:.2f} %, largest |fuel change| "
                f"{fuel:.2f} %; both targets met in {met} of {len(mine)} runs\n"
            )
    return text


def _cache_name(pack: str, number: str, strategy: str, source: str) -> str:
    suffix = "" if pack == "ecm" else f"_{pack}"
    return f"cycle{number}_{strategy}_{source}{suffix}"


def main() -> int:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--packs", nargs="+", choices=DEFAULT_PACKS, default=DEFAULT_PACKS)
    parser.add_argument("--cycles", nargs="+", default=DEFAULT_CYCLES)
    parser.add_argument("--strategies", nargs="+", default=None)
    parser.add_argument("--estimators", nargs="+", default=None)
    parser.add_argument("--force", action="store_true")
    args = parser.parse_args()
    plan = {
        pack: (args.strategies or PACK_STRATEGIES[pack], args.estimators or PACK_ESTIMATORS[pack])
        for pack in args.packs
    }
    results: dict[str, dict] = {}
    for pack, (strategies, estimators) in plan.items():
        results[pack] = {}
        for number in args.cycles:
            results[pack][number] = {}
            for strategy in strategies:
                for source in ("true", *estimators):
                    print(f"pack {pack}, cycle {number}: {strategy}, SoC {source}", flush=True)
                    config = {"cycle": number, "strategy": strategy, "soc_source": source}
                    if pack != "ecm":
                        config["pack"] = pack
                    results[pack][number][(strategy, source)] = cached_json(
                        OUT,
                        _cache_name(pack, number, strategy, source),
                        args.force,
                        lambda n=number, s=strategy, e=source, p=pack: run(n, s, e, p),
                        config,
                    )
    cmd = "python experiments/exp_bms.py"
    default = (
        args.packs == DEFAULT_PACKS
        and args.cycles == DEFAULT_CYCLES
        and args.strategies is None
        and args.estimators is None
    )
    if not default:
        cmd += " --packs " + " ".join(args.packs) + " --cycles " + " ".join(args.cycles)
        if args.strategies:
            cmd += " --strategies " + " ".join(args.strategies)
        if args.estimators:
            cmd += " --estimators " + " ".join(args.estimators)
    text = markdown(results, plan, cmd)
    labels = [*args.packs, *args.cycles, *(args.estimators or [])]
    slug = "bms" if default else "bms-" + "-".join(labels)
    computed = commits_of(
        [r for cycles in results.values() for rows in cycles.values() for r in rows.values()]
    )
    page = write_results_page(
        slug, "The onboard BMS in the loop: estimated against true SoC", text, cmd,
        computed_at=computed,
    )  # fmt: skip
    print(text)
    print(f"wrote {page}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
