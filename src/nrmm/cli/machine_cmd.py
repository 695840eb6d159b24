"""``nrmm machine``: the machine file, written out for editing (``default``), checked
(``check``), and the cell tables of an identified cell model for its ECM pack (``cell-tables``)."""

from __future__ import annotations

import argparse
import math
from typing import Any

from nrmm.cli.common import command, emit
from nrmm.cli.errors import CliError
from nrmm.cli.outputs import guard_output_file

__all__ = ["add_parser", "run_cell_tables", "run_check", "run_default"]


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
    _add_cell_tables_parser(sub)
    parser.set_defaults(func=lambda args: (parser.print_help(), 2)[1])
    return parser


def _add_cell_tables_parser(sub: Any) -> None:
    tables = sub.add_parser(
        "cell-tables",
        help="an identified cell LMN -> the V0/R cell tables (CSV) of the machine's ECM pack",
        description=(
            "Extract V0(SoC) and R_int(SoC, T) from a cell LMN (nrmm battery identify) as the "
            "controllers of the LMN pack get them (section 2.4: V0 the mean of both hysteresis "
            "branches, R_int the steady-state chord to the cell's share of the pack's current "
            "limit, --resistance-crate) and write them as the machine "
            'file\'s cell_ocv_file and cell_resistance_file. With pack_model = "ecm" the plant '
            'then runs the series-resistance pack of your cell; with pack_model = "lmn" name '
            "the model file itself as cell_model_file instead."
        ),
    )
    tables.add_argument("--model", required=True, help="a cell LMN model file (.json)")
    tables.add_argument(
        "--out", required=True, help="folder for cell_ocv.csv and cell_resistance.csv"
    )
    tables.add_argument(
        "--temperature-degC",
        type=float,
        default=25.0,
        help="the temperature of the V0 table (R_int spans the model's training range); default 25",
    )
    tables.add_argument(
        "--resistance-crate",
        type=float,
        default=None,
        help="C-rate of the R_int chord (default: the shipped pack's current limit per cell, "
        "200 A / n_p / the model's capacity)",
    )
    tables.add_argument(
        "--overwrite", action="store_true", help="replace existing files (default: refuse)"
    )
    tables.add_argument("--json", action="store_true", help="print one JSON summary line last")
    tables.set_defaults(func=run_cell_tables)


@command
def run_cell_tables(args: argparse.Namespace) -> int:
    """Write the cell tables of an LMN model file into ``--out``."""
    from pathlib import Path

    from nrmm.battery.models.cell import LmnCellModel
    from nrmm.cli.model_files import read_model
    from nrmm.powertrain.lmn_pack import controller_tables
    from nrmm.powertrain.map_files import write_cell_table_files

    folder = Path(args.out)
    paths = [guard_output_file(folder / name, [args.model], (".csv",)) for name in _TABLE_NAMES]
    for path in paths:
        if path.exists() and not args.overwrite:
            raise CliError(f"--out {args.out}", f"{path.name} exists", "expected --overwrite")
    model = read_model(args.model)
    if not isinstance(model, LmnCellModel):
        raise CliError(
            f"--model {args.model}",
            f"is a {type(model).__name__}, not a cell LMN",
            "expected a model of an LMN structure (nrmm battery identify --structure gamma*, "
            "panasonic18650pf*)",
        )
    _check_temperature(model, args.temperature_degC, args.model)
    if args.resistance_crate is not None and not args.resistance_crate > 0.0:
        raise CliError(
            f"--resistance-crate {args.resistance_crate:g}", "is not a C-rate", "expected > 0"
        )
    try:
        cell = controller_tables(  # no --resistance-crate: the shipped pack's limit chord
            model,
            ocv_temperature_degC=args.temperature_degC,
            resistance_crate=args.resistance_crate,
        )
    except ValueError as err:
        raise CliError(
            f"--model {args.model}", str(err), "expected a model fitted over SoC"
        ) from None
    folder.mkdir(parents=True, exist_ok=True)
    write_cell_table_files(cell, *paths)
    ocv, resistance = (str(p) for p in paths)
    info = {"ok": True, "cell_ocv_file": ocv, "cell_resistance_file": resistance}
    text = (
        f"wrote {ocv} and {resistance}; in the machine file's [battery]:\n"
        f'pack_model = "ecm"\ncell_ocv_file = "{ocv}"\ncell_resistance_file = "{resistance}"'
    )
    emit(info, args.json, text)
    return 0


_TABLE_NAMES = ("cell_ocv.csv", "cell_resistance.csv")


def _check_temperature(model: Any, temperature_degC: float, reference: str) -> None:
    """The V0 table's temperature inside the model's training range (outside it the network
    extrapolates)."""
    low, high = model.network_.scalers.get("temperature_degC", (-math.inf, math.inf))
    if not low <= temperature_degC <= high:
        raise CliError(
            f"--temperature-degC {temperature_degC:g}",
            f"outside the training temperature range of {reference} ({low:.1f}..{high:.1f} °C)",
            "expected a temperature the model was fitted at",
        )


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
