"""``nrmm machine``: the machine file, written out for editing (``default``) and checked
(``check``)."""

from __future__ import annotations

import argparse
from typing import Any

from nrmm.cli.common import command, emit
from nrmm.cli.errors import CliError
from nrmm.cli.outputs import guard_output_file

__all__ = ["add_parser", "run_check", "run_default"]


def add_parser(subparsers: Any) -> argparse.ArgumentParser:
    """Add ``machine`` with its ``default`` and ``check`` subcommands."""
    parser = subparsers.add_parser(
        "machine", help="the machine file: write the shipped wheel loader, check a file"
    )
    sub = parser.add_subparsers(dest="machine_command", metavar="SUBCOMMAND")
    default = sub.add_parser(
        "default",
        help="write the shipped wheel-loader machine file for editing",
        description=(
            "Write the shipped machine file (the wheel loader of Table 5.1) with a comment on "
            "every field giving its unit and source. Edit it and pass it to nrmm simulate "
            "--machine FILE or nrmm demo --machine FILE."
        ),
    )
    default.add_argument("--out", required=True, help="the machine file to write (.toml)")
    default.add_argument(
        "--overwrite", action="store_true", help="replace an existing file (default: refuse)"
    )
    default.add_argument("--json", action="store_true", help="print one JSON summary line last")
    default.set_defaults(func=run_default)
    check = sub.add_parser(
        "check",
        help="check a machine file and its map files without running anything",
        description=(
            "Load a machine file as nrmm simulate would: every field checked (units, ranges, "
            "unknown keys), the ISG's voltage window against the pack's, the pack's OCV "
            "against its voltage window, every map file against its schema. Exit 0 if usable, "
            "2 with one line naming the file and field if not."
        ),
    )
    check.add_argument("file", metavar="FILE", help="the machine file (.toml)")
    check.add_argument("--json", action="store_true", help="print one JSON summary line last")
    check.set_defaults(func=run_check)
    parser.set_defaults(func=lambda args: (parser.print_help(), 2)[1])
    return parser


@command
def run_default(args: argparse.Namespace) -> int:
    """Write the shipped machine file to ``--out``."""
    from nrmm.powertrain.parameters import default_machine_text
    from nrmm.signals.io import atomic_write_text

    path = guard_output_file(args.out, [], (".toml",))
    if path.exists() and not args.overwrite:
        raise CliError(f"--out {args.out}", "exists", "expected a new file, or --overwrite")
    atomic_write_text(default_machine_text(), path)
    emit({"ok": True, "out": str(path)}, args.json, f"wrote the wheel-loader machine file {path}")
    return 0


@command
def run_check(args: argparse.Namespace) -> int:
    """Load and check a machine file; print what it describes."""
    from nrmm.cli.run_outputs import read_machine_file

    config = read_machine_file(args.file)
    b, e, g = config.battery, config.engine, config.isg
    info = {
        "ok": True,
        "file": args.file,
        "engine_rated_power_W": e.rated_power_W,
        "isg_peak_power_W": g.peak_power_W,
        "pack": f"{b.n_series}S{b.n_parallel}P",
        "pack_capacity_Ah": b.capacity_Ah,
        "pack_model": b.pack_model,
        "soc_source": config.bms.soc_source,
    }
    text = (
        f"{args.file}: usable; engine {e.rated_power_W / 1e3:.0f} kW (max "
        f"{e.max_power_W / 1e3:.0f} kW), ISG {g.peak_power_W / 1e3:.0f} kW, pack "
        f"{info['pack']} {b.capacity_Ah:g} Ah ({b.pack_model}), SoC source "
        f"{config.bms.soc_source}"
    )
    emit(info, args.json, text)
    return 0
