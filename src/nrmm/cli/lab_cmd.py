"""``nrmm lab run``: run a test procedure or signal on a virtual cell, write a measurement table."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

import numpy as np

from nrmm.cli.common import command, emit, fail
from nrmm.cli.outputs import guard_output_file

__all__ = ["DEFAULT_INITIAL_SOC", "MAX_DURATION_S", "add_parser", "read_profile"]

MAX_DURATION_S = 7 * 86_400.0  # a week on the bench: longer is a slip
DEFAULT_INITIAL_SOC = 0.5  # a signal file without --initial-soc or a soc_planned column

NAMED = (
    "capacity-check",
    "step",
    "random",
    "soc-validation",
    "temperature-validation",
    "load-cycle",
)


def add_parser(subparsers: Any) -> None:
    """Register ``nrmm lab``."""
    lab = subparsers.add_parser("lab", help="the virtual battery test bench (PyBaMM)")
    lab_sub = lab.add_subparsers(dest="lab_command", metavar="SUBCOMMAND", required=True)
    run = lab_sub.add_parser(
        "run",
        help="measure a signal on the virtual cell through the procedure of section 3.1.1",
        description="Runs the capacity check (cached), full charge, discharge to the signal's "
        "initial SoC and the signal itself on the virtual LFP cell; writes the measurement table.",
    )
    run.add_argument(
        "--cell",
        choices=["lfp"],
        default="lfp",
        help="virtual cell (lfp: 4.4 Ah LFP power cell after Cell B)",
    )
    run.add_argument(
        "--signal",
        required=True,
        help=f"one of {', '.join(NAMED)}, or a CSV/Parquet file with time_s, current_A "
        "(A, positive charges) at a uniform step [and ambient_degC]",
    )
    run.add_argument("--temperature", type=float, default=25.0, help="chamber temperature in degC")
    run.add_argument(
        "--initial-soc",
        type=float,
        default=None,
        help="SoC before a signal FILE starts (default: the file's first soc_planned value, "
        f"as `nrmm battery doe` writes it, else {DEFAULT_INITIAL_SOC:g}; named signals bring "
        "their own)",
    )
    run.add_argument("--duration", type=float, default=None, help="cut the signal to S seconds")
    run.add_argument("--seed", type=int, default=0, help="seed of the signal and sensor noise")
    run.add_argument("--model", choices=["spme", "dfn"], default="spme", help="PyBaMM model")
    run.add_argument(
        "--ideal-sensors",
        action="store_true",
        help="no sensor noise, quantisation, offset or lag (default: a good tester)",
    )
    run.add_argument(
        "--current-offset",
        type=float,
        default=0.0,
        metavar="A",
        help="constant current-sensor offset in A",
    )
    run.add_argument(
        "--cache", default=None, help="cache folder (default $NRMM_CACHE or .cache/nrmm-lab)"
    )
    run.add_argument("--out", required=True, help="measurement table to write (.parquet)")
    run.add_argument(
        "--accept-implausible",
        action="store_true",
        help="run a temperature or duration the plausibility checks reject (recorded as a "
        "warning in the table's metadata)",
    )
    run.add_argument("--json", action="store_true", help="print one JSON object last")
    run.set_defaults(func=run_lab)


def read_profile(path: str, initial_soc: float | None = None) -> Any:
    """A current profile file as a :class:`nrmm.lab.Signal` (uniform sampling required).

    ``initial_soc`` None: the profile's planned SoC at its first sample (column
    ``soc_planned``, as ``nrmm battery doe`` writes it), else :data:`DEFAULT_INITIAL_SOC`.
    """
    import pandas as pd

    from nrmm.lab import Signal

    file = Path(path)
    if file.suffix.lower() not in (".csv", ".parquet"):
        raise ValueError(
            f"--signal {path!r}: expected one of {', '.join(NAMED)} "
            "or a .csv/.parquet current profile"
        )
    if not file.exists():
        raise ValueError(f"{path}: no such file")
    from nrmm.signals.io import check_csv_complete

    try:
        if file.suffix.lower() == ".csv":
            check_csv_complete(file)
        frame = pd.read_csv(file) if file.suffix.lower() == ".csv" else pd.read_parquet(file)
    except (pd.errors.ParserError, pd.errors.EmptyDataError, UnicodeDecodeError) as err:
        detail = " ".join(str(err).split())
        raise ValueError(
            f"{path}: cannot be read ({detail}); expected a CSV/Parquet table"
        ) from None
    except ValueError as err:  # pyarrow: not a Parquet file
        detail = " ".join(str(err).split())
        raise ValueError(f"{path}: cannot be read ({detail}); expected a Parquet table") from None
    for column in ("time_s", "current_A"):
        if column not in frame.columns:
            raise ValueError(f"{path}: missing column '{column}' (found {list(frame.columns)})")
    t = frame["time_s"].to_numpy(float)
    current = frame["current_A"].to_numpy(float)
    if not np.isfinite(current).all() or not np.isfinite(t).all():
        raise ValueError(f"{path}: columns time_s and current_A must be finite")
    dt = np.diff(t)
    if dt.size == 0 or dt.min() <= 0 or np.ptp(dt) > 1e-6 * max(dt.mean(), 1e-12) + 1e-9:
        raise ValueError(
            f"{path}: column 'time_s' must increase in uniform steps "
            "(resample it first: nrmm.signals.resample_uniform)"
        )
    if initial_soc is None:
        initial_soc = _planned_start_soc(frame, path)
    if not 0.0 <= initial_soc <= 1.0:
        raise ValueError(f"--initial-soc: expected 0..1, got {initial_soc}")
    ambient = frame["ambient_degC"].to_numpy(float) if "ambient_degC" in frame.columns else None
    return Signal(
        "file",
        float(dt.mean()),
        current,
        initial_soc,
        ambient,
        params={"file": str(file.resolve())},
    )


def _planned_start_soc(frame: Any, path: str) -> float:
    """The first ``soc_planned`` value of a profile, else :data:`DEFAULT_INITIAL_SOC`."""
    if "soc_planned" not in frame.columns:
        return DEFAULT_INITIAL_SOC
    first = float(frame["soc_planned"].iloc[0])
    if not 0.0 <= first <= 1.0:
        raise ValueError(
            f"{path}: column 'soc_planned' starts at {first:g}, expected 0..1 "
            "(or give --initial-soc)"
        )
    return first


@command
def run_lab(args: argparse.Namespace) -> int:
    """Run ``nrmm lab run``."""
    from nrmm.lab import LfpCellConfig, SensorModel, VoltageLimitError, run_signal
    from nrmm.lab.sensors import IDEAL_SENSORS
    from nrmm.signals import summarize
    from nrmm.signals.io import atomic_write_parquet
    from nrmm.signals.plausibility import (
        duration_findings,
        enforce,
        fraction_findings,
        temperature_findings,
    )

    inputs = [] if args.signal in NAMED else [args.signal]
    out = guard_output_file(args.out, inputs, (".parquet",))
    findings = temperature_findings(args.temperature, "--temperature")
    if args.duration is not None:
        findings += duration_findings(args.duration, "--duration", MAX_DURATION_S)
    if args.initial_soc is not None and fraction_findings(args.initial_soc, "--initial-soc"):
        return fail(fraction_findings(args.initial_soc, "--initial-soc")[0], args.json)
    try:
        warnings = enforce(findings, args.accept_implausible)
        signal = None if args.signal in NAMED else read_profile(args.signal, args.initial_soc)
        name = args.signal if signal is None else "file"
        sensors = IDEAL_SENSORS if args.ideal_sensors else SensorModel()
        if args.current_offset:
            sensors = SensorModel(**{**sensors.to_dict(), "current_offset_A": args.current_offset})
        table = run_signal(
            name,
            temperature_degC=args.temperature,
            seed=args.seed,
            duration_s=args.duration,
            cache_dir=args.cache,
            config=LfpCellConfig(model=args.model),
            sensors=sensors,
            signal=signal,
            progress=True,
        )
    except VoltageLimitError as err:
        return fail(f"the bench stopped the signal: {err}", args.json)
    except ValueError as err:
        return fail(str(err), args.json)
    if warnings:
        table.attrs["input_warnings"] = warnings
    atomic_write_parquet(table, out)
    attrs: dict[str, Any] = {str(k): v for k, v in table.attrs.items() if k != "cache_key"}
    summary = {**summarize(table), **attrs}
    text = (
        f"{args.out}: {summary['n_samples']} samples, {summary['duration_s']:.1f} s, "
        f"capacity {table.attrs.get('capacity_Ah', float('nan')):.4f} Ah"
    )
    emit({"ok": True, "out": args.out, **summary}, args.json, text)
    return 0
