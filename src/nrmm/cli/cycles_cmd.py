"""``nrmm cycles generate``: synthetic duty cycles -> a duty-cycle table (CSV or Parquet)."""

from __future__ import annotations

import argparse
import textwrap
from typing import Any

from nrmm.cli.common import command, emit, fail
from nrmm.cli.outputs import guard_output_file

__all__ = ["CYCLE_CHOICES", "MAX_DURATION_S", "add_parser", "run_generate", "run_resample"]

# a day of machine operation at 10 ms is 8.6 M rows (about 0.5 GB in memory): the bound keeps
# a slip like --duration 1e9 from filling the memory silently
MAX_DURATION_S = 86_400.0

CYCLE_CHOICES = (
    "y",
    "v",
    "load-carry",
    "excavator",
    "session",
    "reference-1",
    "reference-2",
    "reference-3",
    "reference-4",
)


def columns_epilog() -> str:
    """The duty-cycle columns and what each means (``nrmm.cycles.schema.COLUMN_HELP``)."""
    from nrmm.cycles.schema import COLUMN_HELP

    lines = ["duty-cycle columns:"]
    for name, text in COLUMN_HELP.items():
        lines += textwrap.wrap(f"{name}: {text}", 78, initial_indent="  ", subsequent_indent="    ")
    return "\n".join(lines)


def wrapped(text: str) -> str:
    """``text`` filled to 78 columns (for parsers that print their texts as they are)."""
    return textwrap.fill(text, 78)


def add_parser(subparsers: Any) -> argparse.ArgumentParser:
    """Add ``cycles`` with its ``generate`` subcommand."""
    parser = subparsers.add_parser(
        "cycles", help="synthetic duty cycles (type, duration, seed) -> duty-cycle table"
    )
    sub = parser.add_subparsers(dest="cycles_command", metavar="SUBCOMMAND")
    gen = sub.add_parser(
        "generate",
        help="generate a wheel-loader or excavator duty cycle",
        description=wrapped(
            "Generate a duty cycle at 0.01 s from a phase model: wheel-loader Y, V or "
            "load-and-carry cycles, or excavator truck loading (dig, swing loaded, dump, swing "
            "back; 5 passes per truck, then a wait), repeated for --duration seconds; a "
            "wheel-loader operating session (cycle types changing after a few repetitions, "
            "labelled); or one of the four reference cycles of Table 5.2 (fixed duration and "
            "seed)."
        ),
        epilog=columns_epilog(),
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    gen.add_argument("--type", required=True, choices=CYCLE_CHOICES, dest="cycle_type")
    gen.add_argument(
        "--duration",
        type=float,
        default=None,
        help=f"seconds, at most {MAX_DURATION_S:.0f} (not for reference-N)",
    )
    gen.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    gen.add_argument(
        "--vary-repetitions",
        type=int,
        default=None,
        metavar="K",
        help=(
            "repeat the cycle K times, each repetition varied (durations ±10 %%, amplitude "
            "±15 %%, operator pauses, load noise; seeded by --seed; labelled cycle_index): "
            "what `--repeat K` of nrmm simulate repeats bit-identically"
        ),
    )
    gen.add_argument("--out", required=True, help="output file, .csv or .parquet")
    gen.add_argument("--json", action="store_true", help="print one JSON summary line last")
    gen.set_defaults(func=run_generate)
    res = sub.add_parser(
        "resample",
        help="a duty-cycle log at any rate -> the 0.01 s grid of the closed loop",
        description=wrapped(
            "Resample a logged duty cycle (CSV/Parquet with time_s, load_power_W and optional "
            "accelerator, driving_speed_m_s) onto a uniform grid: the load power as the mean "
            "over each new interval (its energy is kept), accelerator and speed interpolated "
            "linearly. The grid starts at 0 s; a logged gap longer than --max-gap is refused."
        ),
        epilog=columns_epilog(),
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    res.add_argument("input", metavar="IN", help="the logged duty cycle, .csv or .parquet")
    res.add_argument("--dt", type=float, default=0.01, help="new sampling interval in s")
    res.add_argument("--max-gap", type=float, default=10.0, help="longest logged gap in s")
    res.add_argument("--out", required=True, help="output file, .csv or .parquet")
    res.add_argument("--json", action="store_true", help="print one JSON summary line last")
    res.set_defaults(func=run_resample)
    parser.set_defaults(func=lambda args: (parser.print_help(), 2)[1])
    return parser


@command
def run_generate(args: argparse.Namespace) -> int:
    """Generate, write and summarise a duty cycle; return the exit status."""
    from nrmm.cycles import (
        REFERENCE_CYCLES,
        generate_cycle,
        operating_session,
        reference_cycle,
        write_duty_cycle,
    )
    from nrmm.signals.io import atomic_file
    from nrmm.signals.plausibility import duration_findings

    kind = args.cycle_type
    out = guard_output_file(args.out, [], (".csv", ".parquet"))
    if args.duration is not None and not kind.startswith("reference-"):
        problems = duration_findings(args.duration, "--duration", MAX_DURATION_S)
        if problems:
            return fail(problems[0], args.json)
    try:
        if kind.startswith("reference-"):
            spec = REFERENCE_CYCLES[int(kind.removeprefix("reference-"))]
            if args.duration is not None and abs(args.duration - spec.duration_s) > 1e-9:
                return fail(
                    f"--duration: {kind} has the fixed duration {spec.duration_s} s of Table 5.2, "
                    f"got {args.duration}",
                    args.json,
                )
            table = reference_cycle(kind)
        else:
            if args.duration is None:
                return fail(f"--duration: expected seconds for --type {kind}, got none", args.json)
            if kind == "session":
                table = operating_session(args.duration, seed=args.seed)
            elif kind == "excavator":
                from nrmm.cycles.excavator import generate_excavator_cycle

                table = generate_excavator_cycle(args.duration, seed=args.seed)
            else:
                table = generate_cycle(kind, args.duration, seed=args.seed)
        if args.vary_repetitions is not None:
            from nrmm.cycles.repetitions import vary_repetitions

            table = vary_repetitions(table, args.vary_repetitions, seed=args.seed)
        with atomic_file(out) as tmp:
            write_duty_cycle(table, tmp)
        path = out
    except ValueError as exc:
        return fail(str(exc), args.json)
    load = table["load_power_W"]
    payload = {
        "ok": True,
        "type": kind,
        "seed": (
            None if kind.startswith("reference-") and args.vary_repetitions is None else args.seed
        ),
        "varied_repetitions": args.vary_repetitions,
        "path": str(path),
        "n_samples": len(table),
        "duration_s": len(table) * 0.01,
        "mean_load_power_W": float(load.mean()),
        "max_load_power_W": float(load.max()),
        "min_load_power_W": float(load.min()),
        "mean_accelerator": float(table["accelerator"].mean()),
    }
    if "cycle_index" in table.columns:
        payload["n_work_cycles"] = int(table["cycle_index"].max() + 1)
    text = (
        f"wrote {path}: {kind}, {payload['duration_s']:.2f} s, "
        f"mean load {payload['mean_load_power_W'] / 1e3:.1f} kW "
        f"(min {payload['min_load_power_W'] / 1e3:.1f}, "
        f"max {payload['max_load_power_W'] / 1e3:.1f})"
    )
    emit(payload, args.json, text)
    return 0


@command
def run_resample(args: argparse.Namespace) -> int:
    """Resample a logged duty cycle onto a uniform grid and write it."""
    from pathlib import Path

    from nrmm.cli.run_outputs import read_raw_table
    from nrmm.cycles import resample_duty_cycle, write_duty_cycle
    from nrmm.signals.io import atomic_file

    source = Path(args.input)
    out = guard_output_file(args.out, [args.input], (".csv", ".parquet"))
    if not source.is_file():
        return fail(f"{args.input}: no such file; expected a duty-cycle log", args.json)
    table = resample_duty_cycle(
        read_raw_table(source), args.dt, source=args.input, max_gap_s=args.max_gap
    )
    with atomic_file(out) as tmp:
        write_duty_cycle(table, tmp)
    payload = {
        "ok": True,
        "path": str(out),
        "n_samples": len(table),
        "dt_s": args.dt,
        "duration_s": float(table["time_s"].iloc[-1]),
        "mean_load_power_W": float(table["load_power_W"].mean()),
    }
    text = (
        f"wrote {out}: {len(table)} samples at {args.dt:g} s, "
        f"{payload['duration_s']:.2f} s, mean load {payload['mean_load_power_W'] / 1e3:.1f} kW"
    )
    emit(payload, args.json, text)
    return 0
