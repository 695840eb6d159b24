"""Soak: hours of machine operation in one process, with faults injected, memory and step time
watched (``make soak``; not part of ``make bench`` or ``make test``).

The session is a chain of segments (default 10 min each) of mixed generated work cycles
(:func:`nrmm.cycles.operating_session`, a new seed per segment); the energy manager alternates
between ``hybrid-mpc`` (master on the cycle-detection forecast) and ``ecms`` from segment to
segment, and the plant's state (speed, torques, SoC, temperatures) carries over from one segment
to the next, as in one long shift. Every segment runs with the default fault plan
(:func:`nrmm.simulation.default_fault_plan`, seeded per segment). Each segment's time series is
streamed to ``timeseries.parquet`` (one row group per segment) and dropped, so memory must not
grow with the length of the run.

Reported (printed, and written to ``results/bench/soak.json``):

* resident memory (RSS) at the start, after the first segment (the warmed-up process: numba,
  the QP workspaces, the first time series) and at the end; the growth from after the first
  segment to the end against the margin (``--rss-margin-mb``, default 50 MB): the run passes
  when it stays within it;
* controller step time p50/p99 (ms, wall clock, the strategy's own timing of each 10 ms step)
  in the first and in the last hour of operation (the same hour in a run of one hour), and the
  p99 of every segment;
* fault, flag and fallback counts over the run, segments that stalled, steps with a non-finite
  set-point at the plant (must be 0);
* the onboard BMS's SoC estimate (``--soc-source``, default the fuzzy observer, on the plant's
  ``--pack``, default the LMN pack): it runs on the pack's measured signals with the machine
  file's sensor errors and carries its estimate from segment to segment (it is never told the
  truth again); reported per segment (RMSE, largest and final error against the true SoC) and
  as the drift, the final error of the first and of the last segment and the largest over the
  shift. ``--soc-source true``: no BMS, the controllers read the plant's SoC.

Run: ``python benchmarks/soak.py [--hours 8] [--segment-min 10] [--seed 1] [--out results/soak]
[--pack lmn|ecm] [--soc-source fuzzy|ekf|coulomb|true]``.
"""

from __future__ import annotations

import argparse
import json
import platform
import sys
import time
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
import psutil
import pyarrow as pa
import pyarrow.parquet as pq

from nrmm.control import make_strategy
from nrmm.cycles import operating_session
from nrmm.powertrain import ParallelHybridPlant, load_powertrain_config
from nrmm.simulation import RepetitionRecord, default_fault_plan, simulate
from nrmm.simulation.bms import make_bms
from nrmm.simulation.results import COUNT_KEYS

ROOT = Path(__file__).resolve().parents[1]
STRATEGIES = ("hybrid-mpc", "ecms")


def _rss_mb() -> float:
    return psutil.Process().memory_info().rss / 2**20


def _percentiles_ms(times_s: list[np.ndarray]) -> dict[str, float]:
    if not times_s:
        return {"p50": float("nan"), "p99": float("nan"), "n": 0}
    t = np.concatenate(times_s) * 1e3
    return {"p50": float(np.percentile(t, 50)), "p99": float(np.percentile(t, 99)), "n": len(t)}


def _by_strategy(times: list[tuple[str, np.ndarray]]) -> dict[str, dict[str, float]]:
    out = {"all": _percentiles_ms([t for _, t in times])}
    for name in STRATEGIES:
        out[name] = _percentiles_ms([t for n, t in times if n == name])
    return out


class _Writer:
    """``timeseries.parquet``, one row group per segment."""

    def __init__(self, path: Path) -> None:
        self.path, self.writer = path, None

    def write(self, table: object) -> None:
        arrow = pa.Table.from_pandas(table, preserve_index=False)
        if self.writer is None:
            self.writer = pq.ParquetWriter(self.path, arrow.schema)
        self.writer.write_table(arrow)

    def close(self) -> None:
        if self.writer is not None:
            self.writer.close()


def _machine(pack: str, soc_source: str) -> tuple[ParallelHybridPlant, Any]:
    """The hybrid plant with the ``pack`` model and its onboard BMS (None for the true SoC)."""
    config = load_powertrain_config()
    config = replace(config, battery=config.battery.with_pack_model(pack))
    plant = ParallelHybridPlant(config)
    bms = make_bms(config.bms, config.battery, plant.pack_model.cell, config.dt_s, soc_source)
    return plant, bms


def _estimation(summaries: list[dict[str, Any]]) -> dict[str, Any] | str:
    """The BMS's estimate over the shift: per segment and its drift (percentage points)."""
    if not summaries:
        return "absent: the controllers read the plant's SoC (--soc-source true)"
    per = {k: [100.0 * s[f"soc_estimation_{k}"] for s in summaries]
           for k in ("rmse", "max_error", "final_error")}  # fmt: skip
    return {
        "soc_source": summaries[0]["soc_source"],
        "per_segment_pct": per,
        "final_error_first_segment_pct": per["final_error"][0],
        "final_error_last_segment_pct": per["final_error"][-1],
        "max_error_pct": max(per["max_error"]),
    }


def run_soak(
    hours: float, segment_min: float, seed: int, out: Path, pack: str, soc_source: str
) -> dict[str, Any]:
    """The soak (module docstring); returns the report."""
    out.mkdir(parents=True, exist_ok=True)
    plant, bms = _machine(pack, soc_source)
    estimates: list[dict[str, Any]] = []
    rss_start = _rss_mb()  # before any closed loop (libraries and plant maps loaded)
    segment_s = segment_min * 60.0
    n_segments = max(1, round(hours * 3600.0 / segment_s))
    per_hour = max(1, round(3600.0 / segment_s))
    writer = _Writer(out / "timeseries.parquet")
    counts = dict.fromkeys(COUNT_KEYS, 0)
    first_hour: list[tuple[str, np.ndarray]] = []
    last_hour: list[tuple[str, np.ndarray]] = []
    rss: list[float] = []
    p99_per_segment: list[float] = []
    stalled, start = 0, time.perf_counter()
    state: Any = None
    try:
        for i in range(n_segments):
            name = STRATEGIES[i % 2]
            cycle = operating_session(segment_s, seed=seed * 100_000 + i)
            strategy = make_strategy(name)
            ends: list[RepetitionRecord] = []
            result = simulate(
                cycle,
                strategy,
                plant,
                faults=default_fault_plan(seed * 100_000 + i),
                initial_state=state,
                on_repetition=ends.append,
                bms=bms,
                bms_resumes=state is not None,  # the BMS stays on through the shift
            )
            s = result.summary
            if bms is not None:
                estimates.append(s)
            for key in COUNT_KEYS:
                counts[key] += int(s.get(key, 0))
            stalled += bool(s["stalled"])
            state = None if s["stalled"] else ends[-1].end_state  # the shift goes on
            writer.write(result.table.assign(segment=i, strategy=name))
            times = (name, np.asarray(strategy.step_times_s_))
            p99_per_segment.append(float(np.percentile(times[1], 99) * 1e3))
            if i < per_hour:
                first_hour.append(times)
            last_hour = [*last_hour[-(per_hour - 1) :], times] if per_hour > 1 else [times]
            del result, strategy, cycle, ends
            rss.append(_rss_mb())
            elapsed = time.perf_counter() - start
            soc_note = ""
            if bms is not None:
                soc_note = f", SoC error {100 * s['soc_estimation_final_error']:+.2f} %-points"
            print(
                f"segment {i + 1}/{n_segments} {name}: RSS {rss[-1]:.0f} MB, "
                f"{(i + 1) * segment_s / 3600:.2f} h simulated in {elapsed / 60:.1f} min, "
                f"faults so far {counts['fault_steps']} steps{soc_note}",
                flush=True,
            )
    finally:
        writer.close()
    return {
        "hours": n_segments * segment_s / 3600.0,
        "segments": n_segments,
        "segment_min": segment_min,
        "seed": seed,
        "strategies": list(STRATEGIES),
        "pack_model": pack,
        "rss_start_MB": rss_start,
        "rss_after_first_segment_MB": rss[0],
        "rss_end_MB": rss[-1],
        "rss_max_MB": max(rss),
        "rss_per_segment_MB": rss,
        "controller_step_ms_first_hour": _by_strategy(first_hour),
        "controller_step_ms_last_hour": _by_strategy(last_hour),
        "controller_step_ms_p99_per_segment": p99_per_segment,
        "counts": counts,
        "stalled_segments": stalled,
        "soc_estimate_drift": _estimation(estimates),
        "wall_clock_s": time.perf_counter() - start,
        "machine": platform.platform(),
        "python": sys.version.split()[0],
    }


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--hours", type=float, default=8.0, help="hours of operation")
    parser.add_argument("--segment-min", type=float, default=10.0, help="minutes per segment")
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--out", default=str(ROOT / "results" / "soak"))
    parser.add_argument("--rss-margin-mb", type=float, default=50.0)
    parser.add_argument("--pack", choices=("lmn", "ecm"), default="lmn")
    parser.add_argument(
        "--soc-source", choices=("fuzzy", "ekf", "coulomb", "true"), default="fuzzy"
    )
    args = parser.parse_args()
    if not (args.hours > 0 and args.segment_min > 0):
        parser.error("--hours and --segment-min: expected numbers > 0")
    report = run_soak(
        args.hours, args.segment_min, args.seed, Path(args.out), args.pack, args.soc_source
    )
    growth = report["rss_end_MB"] - report["rss_after_first_segment_MB"]
    report["rss_growth_MB"] = growth
    report["rss_margin_MB"] = args.rss_margin_mb
    report["rss_flat"] = bool(growth <= args.rss_margin_mb)
    report["command"] = "python benchmarks/soak.py " + " ".join(sys.argv[1:])
    target = ROOT / "results" / "bench" / "soak.json"
    target.parent.mkdir(parents=True, exist_ok=True)
    target.write_text(json.dumps(report, indent=2) + "\n")
    first, last = report["controller_step_ms_first_hour"], report["controller_step_ms_last_hour"]
    c = report["counts"]
    print(
        f"soak {report['hours']:.2f} h: RSS {report['rss_after_first_segment_MB']:.0f} -> "
        f"{report['rss_end_MB']:.0f} MB (growth {growth:+.0f} MB, margin {args.rss_margin_mb:.0f}"
        f" MB: {'flat' if report['rss_flat'] else 'GROWS'}); controller step p99 first hour "
        f"{first['all']['p99']:.2f} ms, last hour {last['all']['p99']:.2f} ms; faults in "
        f"{c['fault_steps']} steps, fallbacks: shifted plan {c['fallback_steps_shifted_plan']}, "
        f"rule {c['fallback_steps_rule']}, safe torque {c['fallback_steps_safe_torque']}; "
        f"non-finite set-points {c['nonfinite_setpoints']}; stalled segments "
        f"{report['stalled_segments']}; wrote {target}"
    )
    return 0 if report["rss_flat"] and c["nonfinite_setpoints"] == 0 else 1


if __name__ == "__main__":
    raise SystemExit(main())
