"""``nrmm battery estimate``: a model + a measurement file -> SoC trajectory and its error.

``--method fuzzy`` (the fuzzy observer of section 2.6.2 on an LMN model with the SoC, or an OCV
curve at the SoC without output feedback, in its input space), ``ekf`` (extended Kalman filter
on an ``ecm2rc`` model) or ``coulomb`` (coulomb counting with the model's capacity, optional
extra sensor offset). The file is split at gaps and resampled to the model's ``dt_s`` (as
``battery validate``); the SoC is carried across gaps.
With a reference SoC (lab tables, Panasonic files with the capacity) the errors are reported.
"""

from __future__ import annotations

import argparse
from typing import Any

from nrmm.cli.common import command, emit, fail
from nrmm.cli.measurements import MeasurementOptions, add_measurement_options, explain_model_error
from nrmm.cli.model_files import read_model
from nrmm.cli.outputs import guard_output_file

__all__ = ["add_estimate_parser", "run_estimate"]


def add_estimate_parser(battery_subparsers: Any) -> argparse.ArgumentParser:
    """Add ``estimate`` to the subparsers of ``nrmm battery``."""
    from nrmm.battery.estimation.runs import METHODS

    est = battery_subparsers.add_parser(
        "estimate",
        help="model + measurement table -> SoC trajectory and its error against the reference",
        description=(
            "Estimate the state of charge of a measurement file with the fuzzy observer (LMN "
            "model), an EKF (ecm2rc model) or coulomb counting; report RMSE, max error and the "
            "time to converge into the 2 % band when the file has a reference SoC."
        ),
    )
    est.add_argument("--model", required=True, help="model file (.json)")
    est.add_argument("--data", required=True, help="measurement file (.parquet, .csv, .mat)")
    est.add_argument("--initial-soc", type=float, default=0.0, dest="initial_soc")
    est.add_argument("--method", choices=METHODS, default="fuzzy")
    est.add_argument("--q", type=float, default=None, help="fuzzy: process noise Q (default 1)")
    est.add_argument("--r", type=float, default=None, help="fuzzy: measurement noise R (25000)")
    est.add_argument(
        "--current-offset-A",
        type=float,
        default=0.0,
        dest="current_offset_A",
        help="coulomb: extra current sensor offset",
    )
    est.add_argument("--out", default=None, help="write the trajectory (.csv or .parquet)")
    est.add_argument("--max-gap", type=float, default=120.0, dest="max_gap_s")
    est.add_argument("--capacity-Ah", type=float, default=None, dest="capacity_Ah")
    add_measurement_options(est)
    est.add_argument("--json", action="store_true", help="print one JSON summary line last")
    est.set_defaults(func=run_estimate)
    return est


@command
def run_estimate(args: argparse.Namespace) -> int:
    """Run the estimator and report; return the exit status."""
    from nrmm.battery.estimation.runs import estimate_records, make_estimator, soc_errors
    from nrmm.cli.battery_cmd import load_records
    from nrmm.signals.io import atomic_write_csv, atomic_write_parquet
    from nrmm.signals.plausibility import fraction_findings

    measurement = MeasurementOptions.from_args(args)
    out = None
    if args.out:
        out = guard_output_file(args.out, [args.model, args.data], (".csv", ".parquet"))
    if fraction_findings(args.initial_soc, "--initial-soc"):
        return fail(fraction_findings(args.initial_soc, "--initial-soc")[0], args.json)
    try:
        model = read_model(args.model)
        options: dict[str, Any] = {}
        if args.method == "fuzzy":
            if args.q is not None:
                options["process_noise"] = args.q
            if args.r is not None:
                options["measurement_noise"] = args.r
        elif args.q is not None or args.r is not None:
            raise ValueError("--q/--r tune the fuzzy observer only")
        if args.method == "coulomb":
            options["current_offset_A"] = args.current_offset_A
        elif args.current_offset_A:
            raise ValueError("--current-offset-A applies to --method coulomb only")
        estimator = make_estimator(model, args.method, **options)
        capacity = args.capacity_Ah if args.capacity_Ah is not None else model.capacity_Ah_
        records, _, note = load_records(
            args.data, model.dt_s_, args.max_gap_s, capacity, measurement, model
        )
        frame = estimate_records(estimator, records, args.initial_soc)
        errors = soc_errors(frame) if "soc_reference" in frame.columns else None
        if out is not None:
            frame.attrs["input_warnings"] = note["warnings"]
            if out.suffix.lower() == ".parquet":
                atomic_write_parquet(frame, out)
            else:
                atomic_write_csv(frame, out)
    except (ValueError, TypeError) as exc:
        return fail(str(explain_model_error(exc)), args.json)
    final = float(frame["soc"].iloc[-1])
    payload = {
        "ok": True,
        "model": args.model,
        "method": args.method,
        "initial_soc": args.initial_soc,
        "final_soc": final,
        "n_samples": len(frame),
        "n_flagged_samples": int((frame["flags"] > 0).sum()),
        "errors": errors,
        "file": note,
        "out": args.out,
    }
    text = f"{args.method}: {len(frame)} samples, final SoC {100 * final:.2f} %"
    if errors:
        conv = errors["convergence_time_s"]
        text += f"; RMSE {100 * errors['rmse']:.2f} %, max {100 * errors['max_abs']:.2f} %, " + (
            f"within 2 % after {conv:.0f} s (then RMSE "
            f"{100 * errors['rmse_after_convergence']:.2f} %, max "
            f"{100 * errors['max_abs_after_convergence']:.2f} %)"
            if conv is not None
            else "never within 2 % to the end"
        )
    emit(payload, args.json, "" if args.json else text)
    return 0
