"""Inputs and outputs of ``nrmm simulate``: the run folder, its configuration, load checks.

The run folder is an :class:`nrmm.cli.outputs.OutputFolder` of the command ``simulate``; its
configuration is every option that changes the result plus the SHA-256 of the cycle and
configuration files, so running the same command again finds the finished run and a changed
file or option is refused unless ``--overwrite``.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path
from typing import Any

from nrmm.cli.errors import CliError
from nrmm.cli.outputs import OutputFolder, file_digest
from nrmm.cli.repetitions import RepetitionStore

__all__ = [
    "MAX_CONFIG_BYTES",
    "RunFolder",
    "add_output_options",
    "check_load",
    "open_run_folder",
    "read_cycle",
    "read_fault_plan",
    "read_machine_file",
    "warn_stall",
    "write_run",
]

MAX_CONFIG_BYTES = 1 << 20  # the shipped machine file is 9 kB
# options that do not change the result
_NOT_CONFIGURATION = (
    "func",
    "out",
    "json",
    "overwrite",
    "accept_implausible",
    "command",
    "debug",
)


def add_output_options(parser: argparse.ArgumentParser) -> None:
    """``--overwrite`` and ``--accept-implausible`` for commands with a run folder."""
    parser.add_argument(
        "--overwrite",
        action="store_true",
        help="replace a run of a different configuration in --out (default: refuse)",
    )
    parser.add_argument(
        "--accept-implausible",
        action="store_true",
        help="run a load the plausibility checks reject; the findings go into summary.json",
    )


class RunFolder(OutputFolder):
    """The output folder of one ``nrmm simulate`` run."""

    def previous_summary(self) -> dict[str, Any]:
        """The ``summary.json`` of the finished run in the folder."""
        path = self.path / "summary.json"
        try:
            data = json.loads(path.read_text(encoding="utf-8"))
        except (OSError, ValueError) as err:
            raise CliError(
                str(path), f"cannot be read ({err})", "expected the summary of the finished run"
            ) from None
        if not isinstance(data, dict):
            raise CliError(str(path), "not a JSON object", "expected the summary of the run")
        return data


def open_run_folder(args: argparse.Namespace) -> RunFolder:
    """Check ``--out`` against the inputs and any run already in it (before any work)."""
    configuration = {k: v for k, v in sorted(vars(args).items()) if k not in _NOT_CONFIGURATION}
    inputs = []
    if not str(args.cycle).startswith("reference-"):
        inputs.append(args.cycle)
        configuration["cycle_sha256"] = file_digest(args.cycle)
    if args.machine is not None:
        inputs.append(args.machine)
        configuration["machine_sha256"] = file_digest(args.machine)
    if getattr(args, "faults", None) is not None:
        inputs.append(args.faults)
        configuration["faults_sha256"] = file_digest(args.faults)
    return RunFolder(args.out, "simulate", configuration, inputs, overwrite=args.overwrite)


def read_cycle(path: str, resample_dt_s: float | None = None) -> Any:
    """A duty-cycle file; every failure names the file. With ``resample_dt_s`` a log at any
    rate is put onto that grid first (:func:`nrmm.cycles.resample_duty_cycle`)."""
    from nrmm.cycles import read_duty_cycle, resample_duty_cycle

    file = Path(path)
    if not file.is_file():
        raise CliError(
            f"--cycle {path}",
            "no such file" if not file.exists() else "is not a file",
            "expected reference-1 .. reference-4 or a duty-cycle file (.csv, .parquet)",
        )
    from nrmm.signals.io import check_csv_complete

    try:
        if file.suffix.lower() == ".csv":
            check_csv_complete(file)
        if resample_dt_s is not None:
            return resample_duty_cycle(read_raw_table(file), resample_dt_s, source=path)
        return read_duty_cycle(file)
    except UnicodeDecodeError as err:
        raise CliError(
            path, f"not UTF-8 text (byte at position {err.start})", "expected a CSV duty cycle"
        ) from None
    except ValueError as err:
        text = " ".join(str(err).split())
        if path in text:
            raise
        raise CliError(path, text, "expected a duty-cycle table") from None


def read_raw_table(file: Path) -> Any:
    """A CSV or Parquet table as it is (no schema check), for explicit resampling."""
    import pandas as pd

    if file.suffix.lower() == ".parquet":
        return pd.read_parquet(file)
    if file.suffix.lower() == ".csv":
        return pd.read_csv(file)
    raise CliError(str(file), f"unknown file type {file.suffix!r}", "expected .csv or .parquet")


def read_machine_file(path: str | None) -> Any:
    """The machine file (default: the shipped wheel loader of Table 5.1), bounded in size,
    with its map files checked; every error names the file (and the field)."""
    from nrmm.powertrain import load_powertrain_config

    if path is None:
        return load_powertrain_config(None)
    file = Path(path)
    if not file.is_file():
        raise CliError(
            f"--machine {path}",
            "no such file",
            "expected a machine file (TOML; nrmm machine default --out FILE writes one)",
        )
    size = file.stat().st_size
    if size > MAX_CONFIG_BYTES:
        raise CliError(path, f"{size} bytes", f"expected a TOML file of at most {MAX_CONFIG_BYTES}")
    try:
        file.read_bytes().decode("utf-8")
    except UnicodeDecodeError as err:
        raise CliError(
            path,
            f"not UTF-8 text (byte 0x{err.object[err.start]:02x} at position {err.start})",
            "expected a machine file (TOML)",
        ) from None
    _check_sections(file)
    return load_powertrain_config(file)


def _check_sections(file: Path) -> None:
    """Every top-level key of the machine file is a section (a table)."""
    import tomllib

    try:
        raw = tomllib.loads(file.read_text(encoding="utf-8"))
    except tomllib.TOMLDecodeError:
        return  # the loader names the syntax error
    for key, value in raw.items():
        if not isinstance(value, dict):
            raise CliError(
                str(file),
                f"key '{key}' is {type(value).__name__} {value!r}",
                f"expected a section [{key}] with its keys",
            )


def check_load(cycle: Any, config: Any, strategy: str, source: str, accept: bool) -> list[str]:
    """Plausibility of the cycle's load for the machine: unit slip (kW in a W column) and a load
    beyond what engine (+ ISG) and the shaft's inertia can carry. Returns accepted warnings."""
    from nrmm.signals.plausibility import (
        bridge_energy_J,
        enforce,
        load_capacity_findings,
        load_unit_findings,
    )

    max_power = config.engine.max_power_W + (
        0.0 if strategy == "conventional" else config.isg.peak_power_W
    )
    speed_high = max(config.shaft.speed_max_rad_s, config.governor.max_speed_rad_s)
    bridge = bridge_energy_J(
        config.shaft.inertia_kg_m2, speed_high, config.engine.stall_speed_rad_s
    )
    t = cycle["time_s"].to_numpy(float)
    load = cycle["load_power_W"].to_numpy(float)
    findings = load_unit_findings(load, max_power, source)
    findings += load_capacity_findings(t, load, max_power, bridge, source)
    return enforce(findings, accept)


def write_run(
    folder: OutputFolder, result: Any, summary: dict[str, Any], store: RepetitionStore
) -> None:
    """Write the run's three files atomically (the results table assembled from the finished
    repetitions in ``store``), mark the folder finished, then drop the repetition files."""
    from nrmm.signals.io import atomic_write_csv, atomic_write_text

    store.assemble(int(summary["n_repetitions"]), folder.path / "results.parquet")
    atomic_write_csv(result.per_repetition, folder.path / "per_repetition.csv")
    clean = {k: _finite_or_none(v) for k, v in summary.items()}
    text = json.dumps(clean, indent=2, sort_keys=True, default=_json_default) + "\n"
    atomic_write_text(text, folder.path / "summary.json")
    folder.finish(stalled=bool(summary.get("stalled")))
    store.remove()


def read_fault_plan(path: str | None) -> Any:
    """The ``[faults]`` table of ``--faults`` (None without the option)."""
    if path is None:
        return None
    from nrmm.simulation.faults import load_fault_plan

    if not Path(path).is_file():
        raise CliError(f"--faults {path}", "no such file", "expected a TOML file with [faults]")
    return load_fault_plan(path)


def warn_stall(summary: dict[str, Any]) -> None:
    """A stalled engine is a failed run, not a saving: say so on standard error."""
    if summary.get("stalled"):
        at = summary.get("stall_time_s")
        when = f" at t = {at:.2f} s" if isinstance(at, float) and math.isfinite(at) else ""
        print(
            f"nrmm: warning: the engine stalled{when}; the load exceeded what the machine "
            "could carry, and fuel and emissions after the stall are zero: this run is not "
            "comparable ('nrmm report' marks it)",
            file=sys.stderr,
        )


def _finite_or_none(value: Any) -> Any:
    return None if isinstance(value, float) and not math.isfinite(value) else value


def _json_default(value: Any) -> Any:
    if hasattr(value, "item"):  # numpy scalars
        return value.item()
    return str(value)
