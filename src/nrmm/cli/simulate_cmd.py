"""``nrmm simulate``: a duty cycle + strategy -> results table + summary in an output folder."""

from __future__ import annotations

import argparse
import sys
from typing import Any

from nrmm.cli.common import command, emit, fail
from nrmm.cli.errors import EXIT_INTERRUPTED, CliError
from nrmm.cli.repetitions import RepetitionStore
from nrmm.cli.run_outputs import (
    add_output_options,
    check_load,
    open_run_folder,
    read_cycle,
    read_fault_plan,
    read_machine_file,
    warn_stall,
    write_run,
)

__all__ = ["SOC_SOURCES", "STRATEGIES", "add_parser", "run_simulate"]

# nrmm.control.STRATEGY_NAMES, spelled out so that building the parser imports no numerics
STRATEGIES = ("conventional", "hybrid-rule", "hybrid-mpc", "ecms", "dp")
SOC_SOURCES = ("true", "ekf", "coulomb", "fuzzy")  # nrmm.powertrain.bms_parameters.SOC_SOURCES
_PROGRESS_STEPS = 20_000  # runs longer than 200 s simulated show a progress bar


def _columns_epilog() -> str:
    from nrmm.cli.cycles_cmd import columns_epilog

    return columns_epilog()


def _wrapped(text: str) -> str:
    from nrmm.cli.cycles_cmd import wrapped

    return wrapped(text)


def add_parser(subparsers: Any) -> argparse.ArgumentParser:
    """Add ``simulate``."""
    parser = subparsers.add_parser(
        "simulate",
        help="a duty cycle + strategy -> results table + summary",
        description=_wrapped(
            "Run the 10 ms closed loop on a reference cycle of Table 5.2 or a duty-cycle file "
            "(CSV/Parquet: time_s, load_power_W, accelerator[, driving_speed_m_s]). Writes "
            "results.parquet (one row per step), per_repetition.csv and summary.json to --out. "
            "Each finished repetition is written as it finishes; an interrupted run keeps them "
            "and the same command resumes after them."
        ),
        epilog=_columns_epilog(),
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument(
        "--cycle", required=True, help="reference-1 .. reference-4, or a duty-cycle file"
    )
    parser.add_argument("--strategy", default="conventional", choices=STRATEGIES)
    parser.add_argument(
        "--repeat", type=int, default=1, help="run the cycle N times back to back (paper: 10)"
    )
    parser.add_argument(
        "--machine",
        default=None,
        metavar="FILE",
        help="machine file (TOML: maps, limits, pack, BMS, tunings; default the shipped wheel "
        "loader of Table 5.1; nrmm machine default --out FILE writes it for editing)",
    )
    parser.add_argument(
        "--config", dest="machine", help=argparse.SUPPRESS
    )  # deprecated alias of --machine
    parser.add_argument(
        "--soc-source",
        default=None,
        choices=SOC_SOURCES,
        help="where the energy manager's SoC comes from: true (the plant's SoC) or an onboard "
        "estimator on the pack's measured current, voltage and temperature with the machine "
        "file's sensor errors (ekf: on the [bms] model_file, else on the ECM pack's cell tables "
        "or the LMN pack's cell model; coulomb; fuzzy: on an LMN, the [bms] model_file or the "
        "LMN pack's cell model). Default: the machine file's [bms] soc_source, 'fuzzy' in the "
        "shipped one. With an estimator the true-SoC run is made too, for the comparison",
    )
    parser.add_argument(
        "--pack",
        default=None,
        choices=("ecm", "lmn"),
        help="the plant's battery pack: ecm (series resistance on the cell tables; the "
        "controllers use the same model) or lmn (cells of an identified LMN, the [battery] "
        "cell_model_file or the shipped virtual-cell model; the controllers get the V0/R "
        "tables extracted from it). Default: the machine file's [battery] pack_model, 'lmn' "
        "in the shipped one",
    )
    parser.add_argument(
        "--soot-k-tr", type=float, default=None, help="soot transient gain k_tr (default 1)"
    )
    parser.add_argument(
        "--qp-backend", default="daqp", help="hybrid strategies: QP solver of the slave MPC"
    )
    parser.add_argument(
        "--load-prediction",
        action="store_true",
        help="hybrid-rule/-mpc: Bayesian short-term load prediction for the slave, trained on a "
        "generated session",
    )
    parser.add_argument(
        "--lp-train-s", type=float, default=3600.0, help="load prediction: training session s"
    )
    parser.add_argument("--lp-seed", type=int, default=1, help="load prediction: training seed")
    parser.add_argument(
        "--forecast",
        default="cycle-detection",
        choices=("cycle-detection", "persistence", "known"),
        help="hybrid-mpc: the master's load trajectory Z_CD (known: the cycle's exact future)",
    )
    parser.add_argument(
        "--q-m", type=float, default=None, help="hybrid-mpc: master SoC weight Q_m (Table 5.1)"
    )
    parser.add_argument(
        "--master-cost",
        default=None,
        choices=("tracking", "economic"),
        help="hybrid-mpc: the master's cost, tracking (eq. 4.50) or economic (fuel + value of "
        "charge; docs/cascaded-mpc.md); default: the machine file's controller.master_cost",
    )
    parser.add_argument(
        "--charge-value-g",
        type=float,
        default=None,
        help="hybrid-mpc economic: λ, g fuel per unit SoC (default: the machine file's, 1175)",
    )
    parser.add_argument(
        "--ecms-s0",
        type=float,
        default=None,
        help="ecms: equivalence factor at the SoC target (default: the machine file's, 2.3)",
    )
    parser.add_argument(
        "--ecms-kp",
        type=float,
        default=None,
        help="ecms: SoC feedback gain per unit SoC (default: the machine file's, 20)",
    )
    parser.add_argument(
        "--dp-reference",
        default="ecms",
        choices=("ecms", "hybrid-rule"),
        help="dp: the run whose speed trajectory the DP keeps (default ecms)",
    )
    parser.add_argument("--dp-step", type=float, default=0.5, help="dp: DP time step in s")
    parser.add_argument(
        "--faults",
        default=None,
        help="a TOML file whose [faults] table is a seeded fault plan to inject (QP failures, "
        "bad or frozen observations, forecast failures, ISG derating; nrmm.simulation.faults)",
    )
    parser.add_argument("--out", required=True, help="output folder")
    add_output_options(parser)
    parser.add_argument(
        "--resample",
        action="store_true",
        help="put a duty-cycle file logged at another rate onto the 0.01 s grid first (load "
        "energy conserved; see nrmm cycles resample)",
    )
    parser.add_argument("--json", action="store_true", help="print one JSON summary line last")
    parser.set_defaults(func=run_simulate)
    return parser


def _load_cycle(name: str, resample: bool = False) -> Any:
    from nrmm.cycles import reference_cycle

    if name.startswith("reference-"):
        return reference_cycle(name)
    return read_cycle(name, resample_dt_s=0.01 if resample else None)


def _strategy_params(
    args: argparse.Namespace, config: Any, cycle: Any, plant: Any
) -> dict[str, Any]:
    """The :func:`nrmm.control.make_strategy` parameters of the command line's options."""
    if args.strategy == "conventional":
        return {}
    s0 = args.ecms_s0 if args.ecms_s0 is not None else config.controller.ecms_s0
    kp = args.ecms_kp if args.ecms_kp is not None else config.controller.ecms_kp
    if args.strategy == "ecms":
        return {"s0": s0, "kp": kp, "backend": args.qp_backend}
    if args.strategy == "dp":
        from nrmm.control import make_strategy

        if args.dp_reference == "ecms":
            reference = make_strategy("ecms", s0=s0, kp=kp, backend=args.qp_backend)
        else:
            reference = make_strategy(args.dp_reference, backend=args.qp_backend)
        return {
            "plant": plant,
            "cycle": cycle,
            "n_repeats": args.repeat,
            "reference": reference,
            "step_s": args.dp_step,
            "backend": args.qp_backend,
        }
    params: dict[str, Any] = {"backend": args.qp_backend}
    if args.load_prediction:
        from nrmm.control import BayesianLoadPredictor
        from nrmm.cycles import operating_session

        session = operating_session(args.lp_train_s, seed=args.lp_seed)
        params["load_predictor"] = BayesianLoadPredictor(dt_s=config.dt_s).fit(session)
    if args.strategy == "hybrid-mpc":  # the master (0.25 s) with Z_CD from --forecast
        params.update(forecaster=args.forecast, cycle=cycle, config=config)
        if args.q_m is not None:
            params["q_m"] = args.q_m
        if args.master_cost is not None:
            params["cost"] = args.master_cost
        if args.charge_value_g is not None:
            params["charge_value_g"] = args.charge_value_g
    return params


def _plant_and_strategy(args: argparse.Namespace, config: Any, cycle: Any) -> tuple[Any, Any]:
    from nrmm.control import make_strategy
    from nrmm.powertrain import ConventionalPlant, ParallelHybridPlant

    plant = (
        ConventionalPlant(config)
        if args.strategy == "conventional"
        else ParallelHybridPlant(config)
    )
    if args.strategy == "dp":
        print(
            f"dp: reference run ({args.dp_reference}), solving the DP ...",
            file=sys.stderr,
            flush=True,
        )
    return plant, make_strategy(args.strategy, **_strategy_params(args, config, cycle, plant))


def _with_pack(args: argparse.Namespace, config: Any) -> Any:
    """The configuration with ``--pack`` as its ``[battery] pack_model``."""
    if args.pack is None or args.pack == config.battery.pack_model:
        return config
    from dataclasses import replace

    try:
        battery = config.battery.with_pack_model(args.pack)
        return replace(config, battery=battery)
    except ValueError as err:
        raise CliError(f"--pack {args.pack}", str(err)) from None


def _soc_source(args: argparse.Namespace, config: Any) -> str:
    """The run's SoC source: the option, else the machine file's; only online hybrids have one."""
    source = args.soc_source or config.bms.soc_source
    if source != "true" and args.strategy in ("conventional", "dp"):
        if args.soc_source is None:
            return "true"  # the machine file's BMS has nothing to feed
        raise CliError(
            f"--soc-source {source}",
            f"not with --strategy {args.strategy} (no online energy manager reads the SoC)",
            "expected --strategy hybrid-rule, hybrid-mpc or ecms",
        )
    return source


def _make_bms(config: Any, plant: Any, source: str) -> tuple[Any, list[str]]:
    """The onboard BMS (None for the true SoC) and its model-mismatch warnings (also printed)."""
    import warnings

    from nrmm.simulation.bms import BmsModelMismatchWarning, make_bms

    if source == "true":
        return None, []
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", BmsModelMismatchWarning)
        bms = make_bms(config.bms, config.battery, plant.pack_model.cell, config.dt_s, source)
    notes = [str(w.message) for w in caught if issubclass(w.category, BmsModelMismatchWarning)]
    for note in notes:
        print(f"warning: {note}", file=sys.stderr, flush=True)
    return bms, notes


def _dp_info(args: argparse.Namespace, strategy: Any) -> dict[str, Any]:
    """What ``--strategy dp`` reports of the DP besides the replay's summary."""
    solution = strategy.solution
    return {
        "dp_reference": args.dp_reference,
        "dp_model_fuel_g_total": solution.fuel_g,
        "dp_soc_value_g": solution.soc_value_g,
        "dp_solve_time_s": solution.solve_time_s,
        "dp_step_s": args.dp_step,
    }


@command
def run_simulate(args: argparse.Namespace) -> int:
    """Run the simulation, write the outputs; return the exit status."""
    from nrmm.simulation import simulate

    if args.repeat < 1:
        return fail(f"--repeat: {args.repeat}, expected an integer >= 1", args.json)
    folder = open_run_folder(args)
    if folder.complete:  # the same run is already in the folder: nothing to redo
        summary = folder.previous_summary()
        emit(
            {"ok": True, **summary, "out": str(folder.path), "resumed": True},
            args.json,
            f"{folder.path}/ already holds this run (same configuration); nothing to do",
        )
        return 0
    try:
        config = _with_pack(args, read_machine_file(args.machine))
        soc_source = _soc_source(args, config)
        faults = read_fault_plan(getattr(args, "faults", None))
        cycle = _load_cycle(args.cycle, args.resample)
        warnings = check_load(cycle, config, args.strategy, args.cycle, args.accept_implausible)
        plant, strategy = _plant_and_strategy(args, config, cycle)
        bms, bms_warnings = _make_bms(config, plant, soc_source)
        warnings = [*warnings, *bms_warnings]
        dp_info = _dp_info(args, strategy) if args.strategy == "dp" else {}
        progress = len(cycle) * args.repeat > _PROGRESS_STEPS
        run = {
            "n_repeats": args.repeat,
            "progress": progress,
            "soot_transient_gain": args.soot_k_tr,
            "faults": faults,
        }
        store = RepetitionStore(folder.path)
        if not folder.resumed:  # a replaced run's repetitions are not this run's
            store.remove()
        finished = store.finished(args.repeat)
        with folder:
            reference = None
            if bms is not None:  # the same run on the true SoC, for the comparison
                print("the reference run on the true SoC ...", file=sys.stderr, flush=True)
                true_plant, true_strategy = _plant_and_strategy(args, config, cycle)
                reference = simulate(cycle, true_strategy, true_plant, **run)
            try:
                result = simulate(
                    cycle,
                    strategy,
                    plant,
                    bms=bms,
                    on_repetition=store.write,
                    finished=finished,
                    keep_table=False,
                    **run,
                )
            except KeyboardInterrupt:
                kept = len(store.finished(args.repeat))
                if not kept:  # nothing finished: the folder goes (main reports the interrupt)
                    raise
                return fail(
                    f"interrupted; {kept} of {args.repeat} repetitions are kept in {folder.path}/ "
                    "(the same command resumes after them)",
                    args.json,
                    EXIT_INTERRUPTED,
                )
            summary = dict(result.summary)
            summary["soc_source"] = soc_source
            summary["pack_model"] = config.battery.pack_model
            if reference is not None:
                from nrmm.simulation.soc_source_comparison import compare_soc_sources

                summary.update(compare_soc_sources(result.summary, reference.summary))
            summary["cycle"] = args.cycle
            summary["n_repeats"] = args.repeat
            summary["resumed_repetitions"] = len(finished)
            summary.update(dp_info)
            summary["input_warnings"] = warnings
            write_run(folder, result, summary, store)
    except (ValueError, TypeError) as exc:
        return fail(str(exc), args.json)
    out = folder.path
    warn_stall(summary)
    s = summary
    text = (
        f"{args.cycle}, {args.strategy}, {args.repeat}x: per cycle fuel {s['fuel_g']:.1f} g "
        f"({s['fuel_l']:.3f} l), CO {s['co_g']:.2f} g, HC {s['hc_g']:.2f} g, "
        f"NOx {s['nox_g']:.2f} g, soot {s['soot_g']:.3f} g; mean speed "
        f"{s['mean_speed_rpm']:.0f} rpm, mean load {s['mean_load_power_W'] / 1e3:.1f} kW; "
        f"stalled: {'yes' if s['stalled'] else 'no'}; "
        f"{s['realtime_factor']:.0f}x real time; wrote {out}/"
    )
    if "controller_step_ms_p50" in s:
        text += (
            f"\ncontroller step p50 {s['controller_step_ms_p50']:.3f} ms, "
            f"p99 {s['controller_step_ms_p99']:.3f} ms, max {s['controller_step_ms_max']:.3f} ms "
            f"(slave MPC p50 {s['slave_step_ms_p50']:.3f} ms, {s['qp_backend']}); "
            f"fallback moves {s['fallback_count']}; SoC change {s['total_delta_soc']:+.4f}"
        )
    if s.get("fault_steps") or s.get("time_at_limit_s"):
        text += (
            f"\nfaults injected in {s['fault_steps']} steps; fallbacks: shifted plan "
            f"{s['fallback_steps_shifted_plan']}, rule {s['fallback_steps_rule']}, safe torque "
            f"{s['fallback_steps_safe_torque']} steps; at a limit {s['time_at_limit_s']:.2f} s "
            f"(battery power beyond the pack's {s['time_battery_power_limited_s']:.2f} s)"
        )
    if "master_step_ms_p50" in s:
        text += (
            f"\nmaster MPC step p50 {s['master_step_ms_p50']:.1f} ms, p99 "
            f"{s['master_step_ms_p99']:.1f} ms (CPU p99 {s['master_cpu_ms_p99']:.1f} ms), "
            f"{s['master_steps']} steps, fallbacks {s['master_fallback_count']}, "
            f"forecaster {s['forecaster']}"
        )
    if "soc_estimation_rmse" in s:
        text += (
            f"\nSoC source {s['soc_source']}: estimation RMSE {100 * s['soc_estimation_rmse']:.2f} "
            f"%, max {100 * s['soc_estimation_max_error']:.2f} %; against the true-SoC run: fuel "
            f"{100 * s['fuel_change']:+.2f} %, SoC-corrected fuel "
            f"{100 * s['fuel_corrected_change']:+.2f} %, NOx {100 * s['nox_change']:+.2f} %, soot "
            f"{100 * s['soot_change']:+.2f} %; time outside the SoC window added by the estimate "
            f"{s['estimate_added_time_soc_outside_s']:.1f} s"
        )
    emit({"ok": True, **summary, "out": str(out)}, args.json, text)
    return 0
