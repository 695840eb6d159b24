"""Benchmark: the whole ``hybrid-mpc`` loop and the master MPC step (section 4.3.5).

The main case is the strategy as shipped: ``hybrid-mpc`` with the economic master cost and the
cycle-detection forecast, on reference cycle 3 (189.84 s, 18 984 samples of 10 ms, 760 master
steps), controller and the shipped plant (the LMN pack) together, on the true SoC. Two figures
are checked against targets:

* the **real-time factor** in simulated seconds per second of *process CPU time*
  (``time.process_time`` around :func:`nrmm.simulation.simulate`, the controller's start-up
  and the results included, the plant's maps read before; CPU time, not wall time, so that a
  shared machine's preemption does not count) — target >= 50;
* the master's **CPU p99** per step (thread CPU time, ``master_cpu_ms_p99``) — target <= 15 ms
  (the budget is t_s,m = 250 ms; the dissertation's dSpace platform ran 3 FMPC iterations per
  master step).

Each is printed with PASS/FAIL. A second case, with its own verdict against the same real-time
target (the target of the machine as shipped), runs the loop as ``nrmm simulate --strategy
hybrid-mpc`` builds it by default: the LMN plant pack (cells of the shipped virtual-cell model, the
controllers on the V0/R tables extracted from it) and the onboard BMS with the fuzzy SoC
observer between plant and controller (only this run is timed, not the CLI's true-SoC
comparison run). CPU time still depends on what else runs on the machine (caches,
memory bandwidth), so the load average is recorded with the figures; best of ``--repeats``
within a process, and the whole in ``--processes`` fresh processes (default 3), the verdicts on
their median: the speed of a process here varies by about ±25 % from one to the next.
With ``--tracking`` the tracking master (eq. 4.50) with known and persistence forecasts at
Q_m = 10 and 0.1 is timed too (wall and CPU per master step), as before the economic cost was
the default.

One master step = the forecast over the N_p = 100 instants, up to 3 outer iterations of (inner
voltage relaxation, QP set-up and DAQP solve).

Prints a table and writes ``results/bench/master.json``. Run:
``python benchmarks/bench_master.py [--repeats 2] [--cycle 3] [--tracking] [--processes 3]``.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import tempfile
import time
import warnings
from dataclasses import replace
from pathlib import Path

import numpy as np

from nrmm.control import make_strategy
from nrmm.cycles import reference_cycle
from nrmm.powertrain import ParallelHybridPlant, load_powertrain_config
from nrmm.simulation import simulate
from nrmm.simulation.bms import make_bms

REALTIME_TARGET = 50.0  # simulated s per process-CPU s
MASTER_CPU_P99_TARGET_MS = 15.0

FIELDS = (
    "master_step_ms_p50",
    "master_step_ms_p99",
    "master_step_ms_max",
    "master_cpu_ms_p50",
    "master_cpu_ms_p99",
    "master_cpu_ms_max",
    "master_steps",
    "master_outer_iterations_mean",
    "master_outer_converged_share",
    "master_fallback_count",
    "slave_step_ms_p50",
    "controller_step_ms_p99",
    "fuel_g",
    "total_delta_soc",
)


def _run(duty_cycle, lmn_fuzzy: bool = False, **strategy_params) -> dict:
    """One closed-loop run: the summary fields and the real-time factor in CPU time; with
    ``lmn_fuzzy`` on the LMN plant pack with the fuzzy observer's SoC (module docstring)."""
    duration_s = float(duty_cycle["time_s"].iloc[-1] - duty_cycle["time_s"].iloc[0]) + 0.01
    bms = None
    if lmn_fuzzy:
        strategy, plant, bms = _lmn_fuzzy_loop(duty_cycle)
    else:
        strategy, plant = make_strategy("hybrid-mpc", **strategy_params), ParallelHybridPlant()
    start = time.process_time()
    s = simulate(duty_cycle, strategy, plant, bms=bms)  # start-up and summary included
    cpu_s = time.process_time() - start
    row = {k: s.summary[k] for k in FIELDS}
    row["process_cpu_s"] = cpu_s
    row["simulated_s"] = duration_s
    row["realtime_factor_cpu"] = duration_s / cpu_s
    row["realtime_factor_wall"] = s.summary["realtime_factor"]
    return row


def _lmn_fuzzy_loop(duty_cycle):
    """Strategy, plant and BMS as ``nrmm simulate --strategy hybrid-mpc --pack lmn
    --soc-source fuzzy`` builds them (src/nrmm/cli/simulate_cmd.py)."""
    config = load_powertrain_config(None)
    battery = replace(config.battery, pack_model="lmn", cell_model_file="")
    config = replace(config, battery=battery)
    plant = ParallelHybridPlant(config)
    with warnings.catch_warnings():  # the model-mismatch notes the CLI prints
        warnings.simplefilter("ignore")
        bms = make_bms(config.bms, config.battery, plant.pack_model.cell, config.dt_s, "fuzzy")
    strategy = make_strategy(
        "hybrid-mpc", forecaster="cycle-detection", cycle=duty_cycle, config=config
    )
    return strategy, plant, bms


def _best(duty_cycle, repeats: int, **params) -> dict:
    rows = [_run(duty_cycle, **params) for _ in range(repeats)]
    return min(rows, key=lambda r: r["process_cpu_s"])


def _verdict(ok: bool) -> str:
    return "PASS" if ok else "FAIL"


def _across_processes(args: argparse.Namespace) -> int:
    """The benchmark in ``args.processes`` fresh processes, one after the other: on this shared
    machine a process's speed varies by about ±25 % from one process to the next (the same
    code, at the same load), so one process's best of repeats is not the code's speed. The
    verdicts use the median over the processes; every process's figures are kept."""
    runs = []
    with tempfile.TemporaryDirectory() as tmp:
        for n in range(args.processes):
            out = Path(tmp) / f"{n}.json"
            cmd = [sys.executable, __file__, "--processes", "1", "--repeats", str(args.repeats),
                   "--cycle", str(args.cycle), "--out", str(out)]  # fmt: skip
            subprocess.run([*cmd, *(["--tracking"] if args.tracking else [])], check=True,
                           stdout=subprocess.DEVNULL)  # fmt: skip
            runs.append(json.loads(out.read_text()))
            print(f"process {n + 1}/{args.processes}: " + ", ".join(
                f"{name} {case['realtime_factor_cpu']:.1f}x"
                for name, case in runs[-1]["cases"].items()), flush=True)  # fmt: skip
    factors = {
        name: sorted(r["cases"][name]["realtime_factor_cpu"] for r in runs)
        for name in runs[0]["cases"]
    }
    summary = {
        name: {"min": f[0], "median": float(np.median(f)), "max": f[-1]}
        for name, f in factors.items()
    }
    main_name, lmn_name = "hybrid-mpc economic cycle-detection", "hybrid-mpc LMN pack fuzzy SoC"
    p99 = float(np.median([r["cases"][main_name]["master_cpu_ms_p99"] for r in runs]))
    verdicts = {
        "realtime_factor_cpu": summary[main_name]["median"] >= REALTIME_TARGET,
        "master_cpu_ms_p99": p99 <= MASTER_CPU_P99_TARGET_MS,
        "lmn_fuzzy_realtime_factor_cpu": summary[lmn_name]["median"] >= REALTIME_TARGET,
    }
    print("| case | real time x (CPU), min | median | max |")
    print("|---|---|---|---|")
    for name, f in summary.items():
        print(f"| {name} | {f['min']:.1f} | {f['median']:.1f} | {f['max']:.1f} |")
    print(f"median over {args.processes} processes: real time x "
          f"{summary[main_name]['median']:.1f} (target >= {REALTIME_TARGET:g}) "
          f"{_verdict(verdicts['realtime_factor_cpu'])}; master CPU p99 {p99:.2f} ms "
          f"{_verdict(verdicts['master_cpu_ms_p99'])}; LMN pack + fuzzy observer "
          f"{summary[lmn_name]['median']:.1f} "
          f"{_verdict(verdicts['lmn_fuzzy_realtime_factor_cpu'])}")  # fmt: skip
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    payload = {"processes": args.processes, "realtime_factor_cpu": summary,
               "master_cpu_ms_p99_median": p99, "pass": verdicts, "runs": runs}  # fmt: skip
    out.write_text(json.dumps(payload, indent=2) + "\n")
    print(f"wrote {out}")
    return 0


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--repeats", type=int, default=2)
    parser.add_argument("--cycle", type=int, default=3)
    parser.add_argument("--tracking", action="store_true", help="time the tracking cases too")
    parser.add_argument(
        "--processes", type=int, default=3, help="fresh processes to run it in (median)"
    )
    parser.add_argument("--out", default="results/bench/master.json")
    args = parser.parse_args()
    if args.processes < 1:
        parser.error(f"--processes: {args.processes}, expected >= 1")
    if args.processes > 1:
        return _across_processes(args)
    cycle = reference_cycle(args.cycle)
    load_before = os.getloadavg()
    print("running hybrid-mpc (economic master, cycle detection) ...", flush=True)
    main_case = _best(cycle, args.repeats)
    rtf_ok = main_case["realtime_factor_cpu"] >= REALTIME_TARGET
    p99_ok = main_case["master_cpu_ms_p99"] <= MASTER_CPU_P99_TARGET_MS
    print(
        f"real time x (simulated s per process-CPU s): {main_case['realtime_factor_cpu']:.1f} "
        f"(target >= {REALTIME_TARGET:g}) {_verdict(rtf_ok)}"
    )
    print(
        f"master CPU p99: {main_case['master_cpu_ms_p99']:.2f} ms "
        f"(target <= {MASTER_CPU_P99_TARGET_MS:g} ms) {_verdict(p99_ok)}"
    )
    print(
        f"(process CPU {main_case['process_cpu_s']:.2f} s for {main_case['simulated_s']:.2f} s; "
        f"master CPU p50 {main_case['master_cpu_ms_p50']:.2f} ms, wall p99 "
        f"{main_case['master_step_ms_p99']:.2f} ms; load average {load_before[0]:.2f})"
    )
    cases = {"hybrid-mpc economic cycle-detection": main_case}
    print("running hybrid-mpc on the LMN pack with the fuzzy SoC observer ...", flush=True)
    lmn_case = _best(cycle, args.repeats, lmn_fuzzy=True)
    lmn_ok = lmn_case["realtime_factor_cpu"] >= REALTIME_TARGET
    print(
        f"LMN pack + fuzzy observer: real time x (CPU) {lmn_case['realtime_factor_cpu']:.1f} "
        f"(target >= {REALTIME_TARGET:g}) {_verdict(lmn_ok)}; process CPU "
        f"{lmn_case['process_cpu_s']:.2f} s, fuel {lmn_case['fuel_g']:.3f} g"
    )
    cases["hybrid-mpc LMN pack fuzzy SoC"] = lmn_case
    if args.tracking:
        for forecaster in ("known", "persistence"):
            for q_m in (10.0, 0.1):
                name = f"tracking {forecaster} Q_m={q_m:g}"
                print(f"running {name} ...", flush=True)
                cases[name] = _best(
                    cycle, args.repeats, forecaster=forecaster, cycle=cycle, q_m=q_m,
                    cost="tracking",
                )  # fmt: skip
    print(
        "| case | wall p50 ms | wall p99 ms | CPU p50 ms | CPU p99 ms | CPU max ms | outer it. "
        "| converged | fallbacks | real time x (CPU) |"
    )
    print("|" + "---|" * 10)
    for name, r in cases.items():
        print(
            f"| {name} | {r['master_step_ms_p50']:.2f} | {r['master_step_ms_p99']:.2f} | "
            f"{r['master_cpu_ms_p50']:.2f} | {r['master_cpu_ms_p99']:.2f} | "
            f"{r['master_cpu_ms_max']:.2f} | {r['master_outer_iterations_mean']:.2f} | "
            f"{r['master_outer_converged_share']:.2f} | {r['master_fallback_count']} | "
            f"{r['realtime_factor_cpu']:.1f} |"
        )
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    payload = {
        "cycle": args.cycle,
        "repeats": args.repeats,
        "targets": {
            "realtime_factor_cpu_min": REALTIME_TARGET,
            "master_cpu_ms_p99_max": MASTER_CPU_P99_TARGET_MS,
        },
        "pass": {
            "realtime_factor_cpu": rtf_ok,
            "master_cpu_ms_p99": p99_ok,
            "lmn_fuzzy_realtime_factor_cpu": lmn_ok,
        },
        "machine": {
            "platform": platform.platform(),
            "load_average_before": load_before,
            "load_average_after": os.getloadavg(),
        },
        "cases": cases,
    }
    out.write_text(json.dumps(payload, indent=2) + "\n")
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
