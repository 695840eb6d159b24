"""``nrmm battery``: cell models from measurement tables (identify) and their errors (validate).

``identify`` reads measurement files (our Parquet/CSV tables or the Panasonic 18650PF ``.mat``
files), splits them at gaps longer than ``--max-gap`` and resamples each contiguous record to
the model's ``--dt`` (an explicit, reported step), fits an LMN structure (Γ1..Γ5, a preset) or
the ``ecm2rc`` baseline and writes the model as JSON. ``validate`` simulates a model (free run)
on measurement files and reports MSE, NRMSE, maximum and mean absolute error per file.
(Later subcommands of this group: ``doe``, ``estimate``.)
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from nrmm.cli.battery_doe import add_doe_parser
from nrmm.cli.battery_estimate import add_estimate_parser
from nrmm.cli.common import command, emit, fail
from nrmm.cli.measurements import (
    MeasurementOptions,
    add_measurement_options,
    explain_model_error,
    read_table,
    table_findings,
)
from nrmm.cli.model_files import read_model, write_model
from nrmm.cli.outputs import guard_output_file

__all__ = ["STRUCTURE_CHOICES", "add_parser", "load_records", "run_identify", "run_validate"]

PANASONIC_DT_S = 0.1
STRUCTURE_CHOICES = (
    "gamma1", "gamma2", "gamma3", "gamma4", "gamma5", "gamma5-bv", "gamma5-lowpass",
    "panasonic18650pf", "panasonic18650pf-soc", "ecm2rc",
)  # fmt: skip


def add_parser(subparsers: Any) -> argparse.ArgumentParser:
    """Add ``battery`` with its ``identify`` and ``validate`` subcommands."""
    parser = subparsers.add_parser(
        "battery", help="battery cell models: identify from data, validate against data"
    )
    sub = parser.add_subparsers(dest="battery_command", metavar="SUBCOMMAND")
    ident = sub.add_parser(
        "identify",
        help="measurement tables -> fitted cell model (JSON)",
        description=(
            "Fit a local model network (LOLIMOT, structure gamma1..gamma5 of Tables 3.1/3.2 or "
            "the Panasonic preset) or the 2-RC equivalent-circuit baseline ecm2rc to measurement "
            "files (.parquet, .csv, Panasonic .mat) and save it as JSON."
        ),
    )
    ident.add_argument("--structure", required=True, choices=STRUCTURE_CHOICES)
    ident.add_argument("--data", required=True, nargs="+", help="training files")
    ident.add_argument("--out", required=True, help="model file to write (.json)")
    ident.add_argument(
        "--dt",
        type=float,
        default=None,
        help="model sampling interval in s "
        "(default: the median step of the first file; 0.1 for .mat files)",
    )
    ident.add_argument(
        "--capacity-Ah",
        type=float,
        default=None,
        dest="capacity_Ah",
        help="capacity for coulomb counting (default: stated by the tables)",
    )
    ident.add_argument(
        "--coulombic-efficiency",
        type=float,
        default=None,
        dest="coulombic_efficiency",
        help="charge efficiency η for coulomb counting, 0 < η <= 1 (eq. 4.19; default: stated "
        "by the tables, as the virtual lab's are, else 0.99)",
    )
    ident.add_argument(
        "--max-gap",
        type=float,
        default=120.0,
        dest="max_gap_s",
        help="split records at time steps longer than this, s (default 120)",
    )
    ident.add_argument("--n-local-models", type=int, default=None, help="override M")
    ident.add_argument(
        "--relaxation-time-constant",
        type=float,
        default=None,
        dest="tau_s",
        help="τ of the relaxation input in s (default: estimated from rests)",
    )
    ident.add_argument("--selection", choices=("one-step", "free-run"), default="one-step")
    ident.add_argument(
        "--stability-bound",
        type=float,
        default=None,
        dest="stability_bound",
        help="LMN: bound ρ_max < 1 on Σ_j|a_ij| of every local model (default: the pole of a "
        "100 s lag at --dt)",
    )
    ident.add_argument(
        "--no-stability-bound",
        action="store_true",
        help="LMN: estimate without the stability bound",
    )
    ident.add_argument(
        "--refine-iterations",
        type=int,
        default=20,
        help="LMN: most output-error refinement iterations after LOLIMOT (0: none; default 20)",
    )
    ident.add_argument(
        "--rest-keep",
        type=float,
        default=900.0,
        dest="rest_keep_s",
        help="LMN: a training rest longer than this keeps its first SECONDS and last 10 s "
        "(default 900; 0: keep every rest whole)",
        metavar="SECONDS",
    )
    ident.add_argument(
        "--ocv-curve",
        default=None,
        metavar="CSV",
        help="LMN: the OCV curve (columns soc, ocv_V) of a structure that reads one "
        "(panasonic18650pf; default: its shipped C/20 curve of the Panasonic 18650PF)",
    )
    ident.add_argument(
        "--current-delay",
        type=int,
        default=None,
        help="ecm2rc: current dead time in samples (default 0)",
    )
    add_measurement_options(ident)
    ident.add_argument("--json", action="store_true", help="print one JSON summary line last")
    ident.set_defaults(func=run_identify)

    val = sub.add_parser(
        "validate",
        help="model + measurement tables -> MSE, NRMSE, max and mean error per file",
        description="Simulate a saved model (free run) on measurement files; report the errors.",
    )
    val.add_argument("--model", required=True, help="model file (.json)")
    val.add_argument("--data", required=True, nargs="+", help="validation files")
    val.add_argument("--plot", default=None, help="write a plot of measured vs simulated (.png)")
    val.add_argument("--max-gap", type=float, default=120.0, dest="max_gap_s")
    val.add_argument(
        "--capacity-Ah",
        type=float,
        default=None,
        dest="capacity_Ah",
        help="capacity for the reference SoC of .mat files (default: the model's)",
    )
    add_measurement_options(val)
    val.add_argument("--json", action="store_true", help="print one JSON summary line last")
    val.set_defaults(func=run_validate)
    add_doe_parser(sub)
    add_estimate_parser(sub)
    parser.set_defaults(func=lambda args: (parser.print_help(), 2)[1])
    return parser


def load_records(
    path: str | Path,
    dt_s: float | None,
    max_gap_s: float,
    capacity_Ah: float | None,
    options: MeasurementOptions | None = None,
    model: Any = None,
) -> tuple[list[Any], float, dict[str, Any]]:
    """Read one file and cut it into uniform records at ``dt_s``; return them, dt and notes.

    The table passes the plausibility checks (current limit, counted SoC) or, with
    ``options.accept_implausible``, the notes carry the findings as ``warnings``.
    """
    import numpy as np

    from nrmm.battery.models.cell import prepare_records
    from nrmm.signals.plausibility import enforce

    options = options or MeasurementOptions()
    path = Path(path)
    table = read_table(path, options, capacity_Ah, model)
    stated = table.attrs.get("capacity_Ah")
    warnings = enforce(
        table_findings(table, str(path), None if stated is None else float(stated)),
        options.accept_implausible,
    )
    steps = np.diff(table["time_s"].to_numpy(float))
    if dt_s is None:
        # Panasonic 18650PF drive cycles are logged at a nominal 0.1 s (the logger clock runs
        # 1 % fast or slow in some files); other tables: their median step
        dt_s = PANASONIC_DT_S if path.suffix.lower() == ".mat" else float(f"{np.median(steps):.4g}")
    if not dt_s > 0:
        raise ValueError(f"--dt: expected a positive interval in s, got {dt_s:g}")
    uniform = bool(np.all(np.abs(steps - dt_s) <= 1e-3 * dt_s))
    records = prepare_records(table, dt_s, max_gap_s=max_gap_s)
    notes = {
        "file": str(path),
        "n_samples": len(table),
        "n_records": len(records),
        "resampled_to_dt_s": None if uniform else dt_s,
        "warnings": warnings,
    }
    if table.attrs.get("soc_start_from"):
        notes["soc_start"] = table.attrs["soc_start"]
    return records, dt_s, notes


def _chosen_refinement(history: list[dict[str, Any]]) -> dict[str, Any] | None:
    """The refinement step the model keeps (the lowest held-out error), with the step count."""
    if not history:
        return None
    checked = [h for h in history if h.get("check_rmse_V") is not None]
    chosen = min(checked, key=lambda h: h["check_rmse_V"]) if checked else history[-1]
    return {**chosen, "accepted_steps": len(history) - 1}


@command
def run_identify(args: argparse.Namespace) -> int:
    """Fit and save a model; return the exit status."""
    from nrmm.battery.models.ecm import Ecm2RcModel

    options = MeasurementOptions.from_args(args)
    out = guard_output_file(args.out, args.data, (".json",))
    try:
        records, notes, dt_s = [], [], args.dt
        for path in args.data:
            recs, dt_s, note = load_records(path, dt_s, args.max_gap_s, args.capacity_Ah, options)
            records += recs
            notes.append(note)
        _require_capacity(args.capacity_Ah, records, args.data)
        eta = args.coulombic_efficiency
        if eta is not None and not 0.0 < eta <= 1.0:
            return fail(f"--coulombic-efficiency: expected 0 < η <= 1, got {eta:g}", args.json)
        if args.structure == "ecm2rc":
            model: Any = Ecm2RcModel(
                dt_s=dt_s,
                capacity_Ah=args.capacity_Ah,
                current_delay=args.current_delay or 0,
                coulombic_efficiency=eta,
            ).fit(records)
            train_rmse = model.fit_info_["rmse_V"]
            summary = {"tau1_s": model.tau1_s_, "tau2_s": model.tau2_s_}
        else:
            from nrmm.battery.models.cell import LmnCellModel

            if args.current_delay is not None:
                return fail(
                    "--current-delay applies to ecm2rc only (an LMN structure sets its dead times)",
                    args.json,
                )
            if not args.rest_keep_s >= 0.0:
                return fail(
                    f"--rest-keep: expected seconds >= 0, got {args.rest_keep_s}", args.json
                )
            model = LmnCellModel(
                _structure_with_curve(args.structure, args.ocv_curve),
                dt_s=dt_s,
                capacity_Ah=args.capacity_Ah,
                coulombic_efficiency=eta,
                relaxation_time_constant_s=args.tau_s,
                n_local_models=args.n_local_models,
                selection=args.selection,
                stability_bound=None
                if args.no_stability_bound
                else (args.stability_bound if args.stability_bound is not None else "auto"),
                refine_iterations=args.refine_iterations,
                rest_keep_s=args.rest_keep_s if args.rest_keep_s > 0.0 else None,
            ).fit(records)
            chosen = _chosen_refinement(model.refinement_)
            train_rmse = chosen["train_rmse_V"] if chosen else model.history_[-1]["free_run_rmse_V"]
            summary = {
                "n_local_models": model.network_.n_local_models,
                "relaxation_time_constant_s": model.relaxation_time_constant_s_,
                "one_step_rmse_V": model.history_[-1]["one_step_rmse_V"],
                "stability_bound": model.stability_bound_,
                "refinement": chosen,
            }
        path = write_model(model, out, [w for n in notes for w in n["warnings"]])
    except (ValueError, TypeError) as exc:
        return fail(str(explain_model_error(exc)), args.json)
    payload = {
        "ok": True,
        "model": str(path),
        "kind": model.kind,
        "structure": args.structure,
        "dt_s": dt_s,
        "capacity_Ah": model.capacity_Ah_,
        "coulombic_efficiency": float(model.coulombic_efficiency_),
        "n_training_samples": int(sum(len(r) for r in records)),
        "training_free_run_rmse_V": train_rmse,
        "files": notes,
        **summary,
    }
    resampled = [n["file"] for n in notes if n["resampled_to_dt_s"]]
    text = (
        f"{args.structure}: {payload['n_training_samples']} samples at dt {dt_s:g} s from "
        f"{len(notes)} file(s) ({sum(n['n_records'] for n in notes)} records"
        f"{'; resampled: ' + ', '.join(Path(r).name for r in resampled) if resampled else ''}); "
        f"training free-run RMSE {1e3 * train_rmse:.2f} mV -> {path}"
    )
    emit(payload, args.json, "" if args.json else text)
    return 0


def _structure_with_curve(name: str, ocv_curve: str | None) -> Any:
    """The structure ``name``, with the OCV curve of the file ``ocv_curve`` if one is given."""
    from nrmm.battery.models.features import OCV_COLUMN
    from nrmm.battery.models.ocv_curve import read_ocv_curve
    from nrmm.battery.models.structures import get_structure

    structure = get_structure(name)
    if ocv_curve is None:
        return structure
    if OCV_COLUMN not in {t.column for t in structure.inputs}:
        raise ValueError(f"--ocv-curve: structure {name} does not read an OCV curve")
    return structure.with_changes(ocv_curve=read_ocv_curve(ocv_curve))


@command
def run_validate(args: argparse.Namespace) -> int:
    """Simulate a saved model on files and report the errors; return the exit status."""
    import numpy as np

    from nrmm.signals import error_metrics

    options = MeasurementOptions.from_args(args)
    if args.plot:
        guard_output_file(args.plot, [args.model, *args.data], (".png",), "--plot")
    try:
        model = read_model(args.model)
        capacity = args.capacity_Ah if args.capacity_Ah is not None else model.capacity_Ah_
        per_file, traces = [], []
        for path in args.data:
            records, _, note = load_records(
                path, model.dt_s_, args.max_gap_s, capacity, options, model
            )
            warm = model.warmup_samples
            y = np.concatenate([r["voltage_V"].to_numpy(float)[warm:] for r in records])
            y_hat = np.concatenate([model.simulate(r)[warm:] for r in records])
            t = np.concatenate([r["time_s"].to_numpy(float)[warm:] for r in records])
            metrics = error_metrics(y, y_hat)
            per_file.append({**note, **metrics})
            traces.append(
                {"name": Path(path).name, "time_s": t, "measured_V": y, "simulated_V": y_hat}
            )
        if args.plot:
            from nrmm.reporting.battery_plots import plot_validation

            plot_validation(traces, args.plot)
    except (ValueError, TypeError) as exc:
        return fail(str(explain_model_error(exc)), args.json)
    lines = [f"{'file':40s} {'MSE V²':>10s} {'NRMSE %':>8s} {'max mV':>8s} {'mean mV':>8s}"]
    for row in per_file:
        lines.append(
            f"{Path(row['file']).name[:40]:40s} {row['mse']:10.3e} {100 * row['nrmse']:8.3f} "
            f"{1e3 * row['max_abs']:8.1f} {1e3 * row['mean_abs']:8.2f}"
        )
    stability = _stability_summary(model)
    if stability is not None:
        lines.append(
            f"stability bound Σ|a| <= {stability['bound']:.6g}: margin {stability['margin']:.3g}"
            if stability["bound"] is not None
            else f"no stability bound; largest Σ|a| of a local model {stability['max_l1']:.6g}"
        )
    payload = {
        "ok": True,
        "model": args.model,
        "kind": model.kind,
        "files": per_file,
        "plot": args.plot,
        "stability": stability,
    }
    emit(payload, args.json, "" if args.json else "\n".join(lines))
    return 0


def _require_capacity(capacity_Ah: float | None, records: list[Any], files: list[str]) -> None:
    if capacity_Ah is not None:
        if not capacity_Ah > 0:
            raise ValueError(
                f"--capacity-Ah: expected a positive capacity in Ah, got {capacity_Ah:g}"
            )
        return
    if not any("capacity_Ah" in r.attrs for r in records):
        raise ValueError(
            f"capacity_Ah: not given and {', '.join(files)} state(s) none; pass --capacity-Ah "
            "(the cell's capacity in Ah)"
        )


def _stability_summary(model: Any) -> dict[str, Any] | None:
    """The stability bound of an LMN, its largest Σ|a| and the margin (None for the ECM)."""
    if model.kind != "lmn":
        return None
    max_l1 = float(model.network_.output_coefficient_l1().max())
    bound = getattr(model, "stability_bound_", None)
    return {
        "bound": bound,
        "max_l1": max_l1,
        "margin": None if bound is None else float(bound) - max_l1,
    }
