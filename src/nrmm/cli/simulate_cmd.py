"""``nrmm simulate``: a duty cycle + strategy -> results table + summary in an output folder."""

from __future__ import annotations

import argparse
import json
import math
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

from nrmm.cli.common import emit, fail

__all__ = ["STRATEGIES", "add_parser", "run_simulate"]

STRATEGIES = ("conventional", "hybrid-rule", "hybrid-mpc", "ecms", "dp")
_PROGRESS_STEPS = 20_000  # runs longer than 200 s simulated show a progress bar


def add_parser(subparsers: Any) -> argparse.ArgumentParser:
    """Add ``simulate``."""
    parser = subparsers.add_parser(
        "simulate",
        help="a duty cycle + strategy -> results table + summary",
        description=(
            "Run the 10 ms closed loop on a reference cycle of Table 5.2 or a duty-cycle file "
            "(CSV/Parquet: time_s, load_power_W, accelerator[, driving_speed_m_s]). Writes "
            "results.parquet (one row per step), per_repetition.csv and summary.json to --out."
        ),
    )
    parser.add_argument(
        "--cycle", required=True, help="reference-1 .. reference-4, or a duty-cycle file"
    )
    parser.add_argument("--strategy", default="conventional", choices=STRATEGIES)
    parser.add_argument(
        "--repeat", type=int, default=1, help="run the cycle N times back to back (paper: 10)"
    )
    parser.add_argument("--config", default=None, help="powertrain TOML (default: Table 5.1)")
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
        "--ecms-s0", type=float, default=2.3, help="ecms: equivalence factor at the SoC target"
    )
    parser.add_argument(
        "--ecms-kp", type=float, default=20.0, help="ecms: SoC feedback gain per unit SoC"
    )
    parser.add_argument(
        "--dp-reference",
        default="ecms",
        choices=("ecms", "hybrid-rule"),
        help="dp: the run whose speed trajectory the DP keeps (default ecms)",
    )
    parser.add_argument("--dp-step", type=float, default=0.5, help="dp: DP time step in s")
    parser.add_argument("--out", required=True, help="output folder")
    parser.add_argument("--json", action="store_true", help="print one JSON summary line last")
    parser.set_defaults(func=run_simulate)
    return parser


def _load_cycle(name: str) -> Any:
    from nrmm.cycles import read_duty_cycle, reference_cycle

    if name.startswith("reference-"):
        return reference_cycle(name)
    return read_duty_cycle(name)


def _plant_and_strategy(args: argparse.Namespace, config: Any, cycle: Any) -> tuple[Any, Any]:
    from nrmm.powertrain import ConventionalPlant, ParallelHybridPlant
    from nrmm.simulation import ConventionalStrategy

    if args.strategy == "conventional":
        return ConventionalPlant(config), ConventionalStrategy()
    from nrmm.control import EcmsParameters, EcmsStrategy

    if args.strategy in ("ecms", "dp"):  # dp: ECMS is the default reference run (_dp_strategy)
        ecms = EcmsParameters(s0=args.ecms_s0, kp=args.ecms_kp)
        return ParallelHybridPlant(config), EcmsStrategy(ecms=ecms, backend=args.qp_backend)
    from nrmm.control import BayesianLoadPredictor, HybridRuleStrategy
    from nrmm.cycles import operating_session

    predictor = None
    if args.load_prediction:
        session = operating_session(args.lp_train_s, seed=args.lp_seed)
        predictor = BayesianLoadPredictor(dt_s=config.dt_s).fit(session)
    if args.strategy == "hybrid-mpc":
        return ParallelHybridPlant(config), _mpc_strategy(args, config, cycle, predictor)
    strategy = HybridRuleStrategy(backend=args.qp_backend, load_predictor=predictor)
    return ParallelHybridPlant(config), strategy


def _mpc_strategy(args: argparse.Namespace, config: Any, cycle: Any, predictor: Any) -> Any:
    """The cascaded MPC: master (0.25 s, Z_CD from ``--forecast``) over the slave (10 ms)."""
    from nrmm.control import (
        CycleDetector,
        HybridMpcStrategy,
        KnownCycleForecaster,
        MasterMpcParameters,
        PersistenceForecaster,
    )

    forecasters: dict[str, Callable[[], Any]] = {
        "cycle-detection": CycleDetector,
        "persistence": PersistenceForecaster,
        "known": lambda: KnownCycleForecaster(cycle, periodic=True),
    }
    overrides = {} if args.q_m is None else {"q_m": args.q_m}
    return HybridMpcStrategy(
        forecaster=forecasters[args.forecast](),
        master=MasterMpcParameters.from_config(config, **overrides),
        backend=args.qp_backend,
        load_predictor=predictor,
    )


def _dp_strategy(
    args: argparse.Namespace, cycle: Any, plant: Any, reference_strategy: Any
) -> tuple[Any, dict[str, Any]]:
    """``--strategy dp``: run the reference strategy, solve the DP at its speed trajectory
    (:func:`nrmm.control.solve_dp`), return the replay strategy and what the DP reports."""
    from nrmm.control import (
        DpGrid,
        DpReplayStrategy,
        HybridRuleStrategy,
        dp_problem_from_run,
        solve_dp,
    )
    from nrmm.simulation import simulate

    if args.dp_reference == "hybrid-rule":
        reference_strategy = HybridRuleStrategy(backend=args.qp_backend)
    print(f"dp: reference run ({args.dp_reference}) ...", file=sys.stderr, flush=True)
    reference = simulate(cycle, reference_strategy, plant, n_repeats=args.repeat)
    print("dp: solving ...", file=sys.stderr, flush=True)
    problem = dp_problem_from_run(reference.table, plant)
    solution = solve_dp(problem, plant, plant.pack.initial_state().soc, grid=DpGrid(args.dp_step))
    info = {
        "dp_reference": args.dp_reference,
        "dp_model_fuel_g_total": solution.fuel_g,
        "dp_soc_value_g": solution.soc_value_g,
        "dp_solve_time_s": solution.solve_time_s,
        "dp_step_s": args.dp_step,
    }
    return DpReplayStrategy(solution=solution, backend=args.qp_backend), info


def run_simulate(args: argparse.Namespace) -> int:
    """Run the simulation, write the outputs; return the exit status."""
    from nrmm.powertrain import load_powertrain_config
    from nrmm.simulation import simulate

    try:
        config = load_powertrain_config(args.config)
        cycle = _load_cycle(args.cycle)
        if args.repeat < 1:
            raise ValueError(f"--repeat: expected an integer >= 1, got {args.repeat}")
        plant, strategy = _plant_and_strategy(args, config, cycle)
        dp_info: dict[str, Any] = {}
        if args.strategy == "dp":
            strategy, dp_info = _dp_strategy(args, cycle, plant, strategy)
        progress = len(cycle) * args.repeat > _PROGRESS_STEPS
        result = simulate(
            cycle,
            strategy,
            plant,
            n_repeats=args.repeat,
            progress=progress,
            soot_transient_gain=args.soot_k_tr,
        )
    except (ValueError, TypeError) as exc:
        return fail(str(exc), args.json)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    result.table.to_parquet(out / "results.parquet", index=False)
    result.per_repetition.to_csv(out / "per_repetition.csv", index=False)
    summary = dict(result.summary)
    summary["cycle"] = args.cycle
    summary["n_repeats"] = args.repeat
    summary.update(dp_info)
    clean = {
        k: (None if isinstance(v, float) and not math.isfinite(v) else v)
        for k, v in summary.items()
    }
    (out / "summary.json").write_text(json.dumps(clean, indent=2, sort_keys=True) + "\n")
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
    if "master_step_ms_p50" in s:
        text += (
            f"\nmaster MPC step p50 {s['master_step_ms_p50']:.1f} ms, p99 "
            f"{s['master_step_ms_p99']:.1f} ms (CPU p99 {s['master_cpu_ms_p99']:.1f} ms), "
            f"{s['master_steps']} steps, fallbacks {s['master_fallback_count']}, "
            f"forecaster {s['forecaster']}"
        )
    emit({"ok": True, **summary, "out": str(out)}, args.json, text)
    return 0
