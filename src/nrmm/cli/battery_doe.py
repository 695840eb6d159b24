"""``nrmm battery doe``: a reference model + a load cycle -> an optimal excitation signal.

The load cycle is the ``current_A`` column of a measurement table or of a simulation result
(``.parquet``/``.csv``; ``--current-scale`` maps a pack current to the cell, e.g. 0.5 for the
192S2P module), or ``lab-load-cycle`` for the lab's synthetic wheel-loader cycle. The output is a
current profile (``time_s, current_A`` plus the bounds and the planned SoC) that
``nrmm lab run --signal FILE --initial-soc X`` measures like every other signal.
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

import numpy as np

from nrmm.cli.common import command, emit, fail
from nrmm.cli.model_files import read_model
from nrmm.cli.outputs import guard_output_file

__all__ = ["add_doe_parser", "run_doe"]

LAB_CYCLE = "lab-load-cycle"


def add_doe_parser(battery_subparsers: Any) -> argparse.ArgumentParser:
    """Add ``doe`` to the ``nrmm battery`` subcommands."""
    doe = battery_subparsers.add_parser(
        "doe",
        help="reference model + load cycle -> D-optimal excitation signal",
        description=(
            "Optimal model-based design of experiments (section 2.3): D-optimal current "
            "sequences under the load-cycle histogram bounds and the SoC limitation ratio, at "
            "evenly spread SoC levels, joined by constant-current pulses with 8x rests."
        ),
    )
    doe.add_argument("--reference", required=True, help="reference LMN model (.json)")
    doe.add_argument(
        "--load-cycle",
        required=True,
        help=f"table with current_A (.parquet/.csv), or '{LAB_CYCLE}'",
    )
    doe.add_argument("--soc-range", type=float, nargs=2, required=True, metavar=("LOW", "HIGH"))
    doe.add_argument("--out", required=True, help="excitation profile to write (.parquet)")
    doe.add_argument("--levels", type=int, default=3, help="SoC levels (default 3)")
    doe.add_argument(
        "--sequence", type=float, default=60.0, help="optimised seconds per level (default 60)"
    )
    doe.add_argument("--intervals", type=int, default=6, help="histogram intervals (default 6)")
    doe.add_argument(
        "--current-scale", type=float, default=1.0, help="factor on the load current (default 1)"
    )
    doe.add_argument("--pulse-crate", type=float, default=5.0, help="pulse C-rate (default 5)")
    doe.add_argument("--temperature", type=float, default=22.5, help="degC (default 22.5)")
    doe.add_argument("--max-iter", type=int, default=200, help="gradient steps per level")
    doe.add_argument("--seed", type=int, default=0, help="seed of the random starts")
    doe.add_argument(
        "--charge-neutral",
        action="store_true",
        help="keep each optimised sequence's net charge at zero (stays at its SoC level)",
    )
    doe.add_argument(
        "--random-control",
        metavar="FILE",
        help=(
            "also write the design's equal-budget random control (.parquet): the same pulses, "
            "rests and bounds, uniform draws within them in place of the optimised current "
            "(needs --charge-neutral)"
        ),
    )
    doe.add_argument("--json", action="store_true", help="print one JSON summary line last")
    doe.set_defaults(func=run_doe)
    return doe


def _load_current(spec: str, dt_s: float, capacity_Ah: float, scale: float) -> np.ndarray:
    if spec == LAB_CYCLE:
        from nrmm.lab import load_cycle

        return load_cycle(capacity_Ah, dt_s).current_A * scale
    import pandas as pd

    path = Path(spec)
    if path.suffix.lower() not in (".parquet", ".csv"):
        raise ValueError(
            f"--load-cycle: expected a .parquet/.csv file or '{LAB_CYCLE}', got {spec}"
        )
    if not path.exists():
        raise ValueError(f"--load-cycle: no such file {spec}")
    try:
        frame = pd.read_parquet(path) if path.suffix.lower() == ".parquet" else pd.read_csv(path)
    except (ValueError, pd.errors.ParserError) as err:  # includes EmptyDataError, bad bytes
        detail = " ".join(str(err).split())
        raise ValueError(
            f"{spec}: cannot be read ({detail}); expected a table with current_A"
        ) from None
    if "current_A" not in frame.columns:
        raise ValueError(f"{spec}: expected a column 'current_A', found {list(frame.columns)}")
    current = frame["current_A"].to_numpy(float) * scale
    if not np.isfinite(current).all():
        raise ValueError(f"{spec}: column current_A must be finite")
    return current


@command
def run_doe(args: argparse.Namespace) -> int:
    """Design, write and summarise the excitation."""
    from nrmm.battery.doe.constraints import design_excitation
    from nrmm.battery.models.cell import LmnCellModel
    from nrmm.lab.excitation import limitation_ratio
    from nrmm.signals.io import atomic_write_parquet
    from nrmm.signals.plausibility import fraction_findings, temperature_findings

    inputs = [args.reference] + ([] if args.load_cycle == LAB_CYCLE else [args.load_cycle])
    out = guard_output_file(args.out, inputs, (".parquet",))
    control_out = None
    if args.random_control is not None:
        if not args.charge_neutral:
            return fail("--random-control: needs --charge-neutral (a drifting design has none)",
                        args.json)  # fmt: skip
        control_out = guard_output_file(
            args.random_control, [*inputs, args.out], (".parquet",), "--random-control"
        )
    low, high = args.soc_range
    problems = [
        *fraction_findings(low, "--soc-range LOW"),
        *fraction_findings(high, "--soc-range HIGH"),
        *temperature_findings(args.temperature, "--temperature"),
    ]
    if not problems and not low < high:
        problems.append(f"--soc-range: {low:g} {high:g}, expected LOW < HIGH")
    for name in ("levels", "intervals", "max_iter"):
        if getattr(args, name) < 1:
            problems.append(f"--{name.replace('_', '-')}: {getattr(args, name)}, expected >= 1")
    if not args.sequence > 0:
        problems.append(f"--sequence: {args.sequence:g} s, expected a positive duration")
    if problems:
        return fail(problems[0], args.json)
    try:
        model = read_model(args.reference, "--reference")
        if not isinstance(model, LmnCellModel):
            raise ValueError(f"--reference: expected an LMN model, got {model.kind}")
        load = _load_current(args.load_cycle, model.dt_s_, model.capacity_Ah_, args.current_scale)
        design = design_excitation(
            model,
            load,
            tuple(args.soc_range),
            limitation_ratio,
            n_levels=args.levels,
            sequence_s=args.sequence,
            n_intervals=args.intervals,
            pulse_crate=args.pulse_crate,
            temperature_degC=args.temperature,
            max_iter=args.max_iter,
            seed=args.seed,
            charge_neutral=args.charge_neutral,
        )
        atomic_write_parquet(design.to_frame(), out)
        if control_out is not None:
            from nrmm.battery.doe.random_control import random_control

            control = random_control(design, seed=args.seed)
            atomic_write_parquet(control.to_frame(), control_out)
    except (ValueError, TypeError) as err:
        return fail(str(err), args.json)
    soc = design.soc()
    payload = {
        "ok": True,
        "out": str(args.out),
        "duration_s": design.current_A.size * design.dt_s,
        "initial_soc": design.initial_soc,
        "soc_min": float(soc.min()),
        "soc_max": float(soc.max()),
        "current_min_A": float(design.current_A.min()),
        "current_max_A": float(design.current_A.max()),
        "levels": design.levels,
        "random_control": None if control_out is None else str(args.random_control),
    }
    text = "\n".join(
        [
            f"wrote {args.out}: {payload['duration_s']:.0f} s, "
            f"SoC {soc.min():.3f}..{soc.max():.3f}",
            *(
                f"  level {lv['level']:.3f}: log det I {lv['log_det_start']:.2f} -> "
                f"{lv['log_det']:.2f} ({lv['n_iter']} steps)"
                for lv in design.levels
            ),
            f"measure it: nrmm lab run --signal {args.out} --temperature {args.temperature:g} "
            "--out measured.parquet (it starts at the planned SoC "
            f"{design.initial_soc:g})",
            *(
                [f"wrote {args.random_control}: its random control (same pulses, rests, bounds)"]
                if control_out is not None
                else []
            ),
        ]
    )
    emit(payload, args.json, "" if args.json else text)
    return 0
