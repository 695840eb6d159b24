"""``nrmm sweep``: a study file -> one closed-loop run per task on Dask -> a results table."""

from __future__ import annotations

import argparse
from typing import Any

from nrmm.cli.common import command, emit, fail
from nrmm.cli.outputs import OutputFolder, file_digest

__all__ = ["add_parser", "run_sweep"]


def add_parser(subparsers: Any) -> None:
    """Register ``nrmm sweep``."""
    sweep = subparsers.add_parser(
        "sweep",
        help="a study (TOML: cycles, strategies, parameter grids) -> results table, on Dask",
        description=(
            "Run every combination of a study file's cycles, strategies and parameter values "
            "(grids, explicit points, random samples; parameters by their path in the "
            "powertrain file, e.g. controller.q_master, or strategy.NAME.PARAM). One task per "
            "run on a local Dask cluster (one worker per core) or --scheduler ADDRESS. Writes "
            "DIR/results.parquet as runs finish; a rerun skips the finished runs."
        ),
    )
    sweep.add_argument("study", metavar="STUDY.toml", help="the study file")
    sweep.add_argument("--out", required=True, help="study folder (resumed if it exists)")
    sweep.add_argument(
        "--scheduler",
        default=None,
        help="address of a running Dask scheduler (tcp://host:8786), or 'serial' to run in "
        "this process; default: a local cluster",
    )
    sweep.add_argument("--workers", type=int, default=None, help="local cluster: worker processes")
    sweep.add_argument(
        "--overwrite",
        action="store_true",
        help="continue in --out although the study file changed (its finished runs whose "
        "configuration is unchanged are still skipped)",
    )
    sweep.add_argument("--json", action="store_true", help="print one JSON object last")
    sweep.set_defaults(func=run_sweep)


@command
def run_sweep(args: argparse.Namespace) -> int:
    """Run ``nrmm sweep``."""
    from nrmm.studies import load_study, run_study

    if args.workers is not None and args.workers < 1:
        return fail(f"--workers: {args.workers}; expected an integer >= 1", args.json)
    spec = load_study(args.study)
    configuration = {"study_sha256": file_digest(args.study)}
    folder = OutputFolder(args.out, "sweep", configuration, [args.study], args.overwrite)
    try:
        with folder:
            outcome = run_study(spec, args.out, scheduler=args.scheduler, n_workers=args.workers)
            folder.finish(**outcome.as_dict())
    except KeyboardInterrupt:
        return fail(f"interrupted; the finished runs are kept in {args.out}", args.json, 130)
    text = (
        f"{outcome.done} run(s) done, {outcome.skipped} skipped (already finished), "
        f"{outcome.failed} failed; table {outcome.table_path}"
    )
    emit(outcome.as_dict(), args.json, text)
    return 1 if outcome.failed else 0
