"""Experiment: reliability of the tools and of the closed loop (the reliability results page).

Three parts, each computed here (cached by settings and code version: rerun with ``--force``):

* **the hostile-input campaign**: the tests of ``tests/reliability/`` are run (pytest, as a
  subprocess) and their tally is read back: inputs tried, rejected cleanly, accepted as usable,
  tracebacks, data lost, and the test outcome;
* **fault injection**: per fault kind of :data:`nrmm.simulation.faults.FAULT_KINDS`, a closed
  loop on a generated operating session with only that kind injected (at ``--rate`` episodes
  per hour, the default plan's episode length), for ``hybrid-mpc`` and ``ecms``, and one run with
  every kind at once (the default plan): steps injected, steps flagged (the flags that answer
  that kind), steps under a fallback, non-finite set-points at the plant, stalls;
* **the soak**: the figures of ``results/bench/soak.json`` if ``make soak`` (or
  ``python benchmarks/soak.py``) has been run; otherwise the page says there is none.

Writes ``results/experiments/reliability.json`` and ``docs/results/reliability.md``.

Run: ``python experiments/exp_reliability.py [--session-s 300] [--rate 120] [--force]``.
"""

from __future__ import annotations

import argparse
import dataclasses
import hashlib
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path
from typing import Any

import numpy as np
from _cache import cached_json, commits_of
from _results import ROOT, markdown_table, write_results_page

from nrmm.control import make_strategy
from nrmm.control.flags import StepFlag
from nrmm.cycles import operating_session
from nrmm.powertrain import ParallelHybridPlant
from nrmm.simulation import FaultEpisodes, FaultPlan, default_fault_plan, simulate
from nrmm.simulation.faults import FAULT_KINDS

OUT = ROOT / "results" / "experiments"
SOAK = ROOT / "results" / "bench" / "soak.json"
STRATEGIES = ("hybrid-mpc", "ecms")
F = StepFlag
# the flags that answer each fault kind, and the fallbacks it calls for
ANSWERS = {
    "qp_failure": F.SLAVE_FALLBACK | F.MASTER_FALLBACK,
    "qp_exception": F.SLAVE_FALLBACK | F.MASTER_FALLBACK | F.CONTROLLER_ERROR,
    "observation_nonfinite": F.OBSERVATION_NONFINITE,
    "observation_frozen": F.OBSERVATION_FROZEN,
    "forecast_failure": F.FORECAST_FAILED,
    "forecast_stale": F.FORECAST_STALE,
    "plant_limit": F.SETPOINT_CLIPPED | F.LIMIT_COMPENSATED,
}
_MASTER_INTERVAL = 25  # a master decision (and its flags) holds for 25 samples


def campaign() -> dict[str, object]:
    """Run ``tests/reliability`` and return its tally and outcome."""
    with tempfile.TemporaryDirectory() as tmp:
        tally_path = Path(tmp) / "tally.json"
        env = {**os.environ, "NRMM_RELIABILITY_TALLY": str(tally_path)}
        env["PYTHONPATH"] = os.pathsep.join([str(ROOT / "src"), str(ROOT)])
        command = [
            sys.executable,
            "-m",
            "pytest",
            "-q",
            "-p",
            "no:cacheprovider",
            str(ROOT / "tests" / "reliability"),
        ]
        done = subprocess.run(command, cwd=ROOT, env=env, capture_output=True, text=True)
        tally = json.loads(tally_path.read_text()) if tally_path.exists() else {}
    summary_line = next(
        (ln for ln in reversed(done.stdout.splitlines()) if " in " in ln and "passed" in ln), ""
    )
    return {"tally": tally, "pytest_status": done.returncode, "pytest_summary": summary_line}


def _row(table: object, kind: str | None) -> dict[str, int]:
    """Counts of one run: injected, answered (flagged), under a fallback, at the plant."""
    injected_bits = table["faults_injected"].to_numpy()
    flags = table["step_flags"].to_numpy()
    level = table["fallback_level"].to_numpy()
    if kind is None:
        injected = injected_bits != 0
        answer = sum(ANSWERS.values(), start=F(0))
    else:
        injected = (injected_bits & (1 << FAULT_KINDS.index(kind))) != 0
        answer = ANSWERS[kind]
    # a fault is answered in its episode or within the master interval after it
    window = np.convolve(injected, np.ones(_MASTER_INTERVAL + 1), mode="full")[: len(injected)]
    near = window > 0
    flagged = ((flags & answer) != 0) & near
    fallback = ((level > 0) | ((flags & F.LIMIT_COMPENSATED) != 0)) & near
    applied = table[["torque_ice_set_Nm", "torque_isg_set_Nm"]].to_numpy()
    return {
        "injected_steps": int(injected.sum()),
        "flagged_steps": int(flagged.sum()),
        "fallback_steps": int(fallback.sum()),
        "nan_at_plant": int((~np.isfinite(applied)).any(axis=1).sum()),
    }


def fault_injection(session_s: float, rate_per_h: float, seed: int) -> dict[str, object]:
    """Each fault kind alone, then all together, on one generated session per strategy."""
    plant = ParallelHybridPlant()
    cycle = operating_session(session_s, seed=seed)
    base = default_fault_plan(seed)
    runs: dict[str, object] = {}
    for name in STRATEGIES:
        rows = {}
        for kind in (*FAULT_KINDS, None):
            if kind is None:
                plan = base
            else:
                episodes = FaultEpisodes(rate_per_h, getattr(base, kind).duration_s)
                plan = FaultPlan(seed=seed, **{kind: episodes})
            result = simulate(cycle, make_strategy(name), plant, faults=plan)
            row = _row(result.table, kind)
            row["stalled"] = bool(result.summary["stalled"])
            row["fuel_g"] = float(result.summary["fuel_g"])
            rows[kind or "all (default plan)"] = row
            print(f"{name} {kind or 'all'}: {row}", flush=True)
        clean = simulate(cycle, make_strategy(name), plant)
        rows["none"] = {
            "fuel_g": float(clean.summary["fuel_g"]),
            "stalled": clean.summary["stalled"],
            **_row(clean.table, None),
        }
        runs[name] = rows
    plan = dataclasses.asdict(base)
    return {"runs": runs, "default_plan": plan}


def _pack_note(soak: dict[str, object]) -> str:
    return f", {str(soak['pack_model']).upper()} pack" if "pack_model" in soak else ""


def _drift_rows(drift: Any) -> list[list[Any]]:
    """The soak's SoC-estimate rows: the BMS's error over the shift (percentage points)."""
    if not isinstance(drift, dict):  # no BMS in the loop: the reason
        return [["SoC-estimate drift", drift]]
    per = drift["per_segment_pct"]
    return [
        ["BMS SoC estimator (never reset in the shift)", drift["soc_source"]],
        [
            "SoC error at the end of the first / last segment",
            f"{drift['final_error_first_segment_pct']:+.2f} / "
            f"{drift['final_error_last_segment_pct']:+.2f} %-points",
        ],
        ["largest SoC error over the shift", f"{drift['max_error_pct']:.2f} %-points"],
        ["SoC RMSE per segment (%-points)", ", ".join(f"{v:.2f}" for v in per["rmse"])],
    ]


def markdown(payload: dict[str, object], soak: dict[str, object] | None) -> str:
    c = payload["campaign"]
    tally = c["tally"]
    keys = (
        "inputs tried",
        "rejected cleanly",
        "accepted (usable input)",
        "tracebacks or internal errors",
        "data lost",
    )
    parts = [
        "## Hostile inputs (the campaign of `tests/reliability/`)",
        "",
        "Every case feeds one command a damaged, slipped or foreign input (random bytes, "
        "truncated files, NaN/inf, unit and sign slips, duplicates, huge values, encodings, "
        "read-only targets, output onto input, symlinks) and checks a clean one-line error and "
        "byte-identical inputs afterwards.",
        "",
        markdown_table(["quantity", "count"], [[k, tally.get(k, 0)] for k in keys]),
        "",
        f"pytest: `{c['pytest_summary']}` (exit status {c['pytest_status']}).",
        "",
    ]
    fi = payload["faults"]
    s = payload["settings"]
    parts += [
        "## Faults in the closed loop",
        "",
        f"A generated operating session of {s['session_s']:.0f} s (seed {s['seed']}); each fault "
        f"kind alone at {s['rate_per_h']:.0f} episodes per hour with the default plan's episode "
        "length, then all kinds at once with the default plan "
        "(`nrmm.simulation.default_fault_plan`). *Flagged*: steps of an episode (or of the "
        "master interval after it) whose flags answer that kind; *fallback*: such steps run on a "
        "fallback (shifted MPC plan, persistence forecast, rule, safe torque, or the engine "
        "taking over a derated ISG's torque; for an observation fault, the value replaced by "
        "the shaft model, the shaft balance or the coulomb count); a master decision holds for "
        "25 steps, so a failed master step is answered in up to 25 steps after a one-step "
        "fault. *NaN at plant*: steps whose applied set-point was "
        "not finite. Forecast faults have no effect on `ecms` (it has no forecaster), and a "
        "frozen value that happens to agree with the physics is not flagged.",
        "",
    ]
    for name, rows in fi["runs"].items():
        parts += [f"### {name}", ""]
        table = []
        for kind, r in rows.items():
            table.append(
                [
                    kind,
                    r["injected_steps"],
                    r["flagged_steps"],
                    # an observation fault's answer is the replaced value itself
                    f"{r['flagged_steps']} (value replaced)"
                    if kind.startswith("observation")
                    else r["fallback_steps"],
                    r["nan_at_plant"],
                    "yes" if r["stalled"] else "no",
                    f"{r['fuel_g']:.1f}",
                ]
            )
        parts += [
            markdown_table(
                [
                    "fault kind",
                    "injected steps",
                    "flagged",
                    "fallback",
                    "NaN at plant",
                    "stalled",
                    "fuel g",
                ],
                table,
            ),
            "",
        ]
    parts += ["## Soak", ""]
    if soak is None:
        parts += ["No soak result: run `make soak` (or `python benchmarks/soak.py --hours 1`).", ""]
    else:
        first, last = soak["controller_step_ms_first_hour"], soak["controller_step_ms_last_hour"]
        counts = soak["counts"]
        rows = [
            [
                "operation",
                f"{soak['hours']:.2f} h ({soak['segments']} segments of "
                f"{soak['segment_min']:.0f} min, hybrid-mpc and ecms alternating"
                f"{_pack_note(soak)})",
            ],
            *(
                [["resident memory at the start", f"{soak['rss_start_MB']:.0f} MB"]]
                if "rss_start_MB" in soak
                else []
            ),
            [
                "resident memory after the first segment",
                f"{soak['rss_after_first_segment_MB']:.0f} MB",
            ],
            [
                "resident memory at the end",
                f"{soak['rss_end_MB']:.0f} MB (max {soak['rss_max_MB']:.0f} MB)",
            ],
            [
                "growth (margin)",
                f"{soak['rss_growth_MB']:+.0f} MB ({soak['rss_margin_MB']:.0f} MB): "
                f"{'flat' if soak['rss_flat'] else 'grows'}",
            ],
        ]
        for label, p in (("first", first), ("last", last)):
            for name in ("all", *STRATEGIES):
                rows.append(
                    [
                        f"controller step, {label} hour, {name}",
                        f"p50 {p[name]['p50']:.2f} ms, p99 {p[name]['p99']:.2f} ms",
                    ]
                )
        rows += [
            *(
                [
                    [
                        "controller step p99 per segment (ms)",
                        ", ".join(f"{v:.1f}" for v in soak["controller_step_ms_p99_per_segment"]),
                    ]
                ]
                if "controller_step_ms_p99_per_segment" in soak
                else []
            ),
            ["steps with a fault injected", counts["fault_steps"]],
            [
                "fallback steps: shifted plan / rule / safe torque",
                f"{counts['fallback_steps_shifted_plan']} / {counts['fallback_steps_rule']} / "
                f"{counts['fallback_steps_safe_torque']}",
            ],
            ["non-finite set-points at the plant", counts["nonfinite_setpoints"]],
            ["stalled segments", soak["stalled_segments"]],
            *_drift_rows(soak["soc_estimate_drift"]),
        ]
        parts += [
            markdown_table(["quantity", "value"], rows),
            "",
            f"Command: `{soak['command']}`; wall clock {soak['wall_clock_s'] / 60:.0f} min on a "
            "shared 2-core machine (the p99 includes the master MPC steps of hybrid-mpc every "
            "0.25 s, and the preemption by other jobs).",
            "",
        ]
    return "\n".join(parts)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--session-s", type=float, default=300.0)
    parser.add_argument("--rate", type=float, default=120.0, help="episodes per hour per kind")
    parser.add_argument("--seed", type=int, default=3)
    parser.add_argument("--force", action="store_true")
    args = parser.parse_args()
    settings = {"session_s": args.session_s, "rate_per_h": args.rate, "seed": args.seed}
    faults = cached_json(
        OUT,
        "reliability_faults",
        args.force,
        lambda: fault_injection(args.session_s, args.rate, args.seed),
        settings,
    )
    tests = sorted((ROOT / "tests" / "reliability").glob("*.py"))
    digest = hashlib.sha256(b"".join(p.read_bytes() for p in tests)).hexdigest()
    tally = cached_json(
        OUT, "reliability_campaign", args.force, campaign, {"stage": "campaign", "tests": digest}
    )
    payload = {"settings": settings, "faults": faults, "campaign": tally}
    soak = json.loads(SOAK.read_text()) if SOAK.exists() else None
    text = markdown(payload, soak)
    (OUT / "reliability.md").write_text(text)
    command = (
        f"python experiments/exp_reliability.py --session-s {args.session_s:g} "
        f"--rate {args.rate:g} --seed {args.seed}"
    )
    page = write_results_page(
        "reliability",
        "Reliability: hostile inputs, faults in the loop, soak",
        text,
        command,
        computed_at=commits_of([faults, tally]),
    )
    print(f"wrote {page}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
