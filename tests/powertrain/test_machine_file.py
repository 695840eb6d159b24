"""The machine file: the shipped default round-trips, map files by reference, bad files named."""

from __future__ import annotations

import argparse
import json
import re
import shutil
from dataclasses import replace
from importlib import resources
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from nrmm.cli import machine_cmd, simulate_cmd
from nrmm.cli.common import command
from nrmm.powertrain import Engine, load_powertrain_config
from nrmm.powertrain.map_files import cell_table_frames, cell_tables_of, write_cell_table_files
from nrmm.powertrain.pack import LFP_CELL_TABLES
from nrmm.powertrain.parameters import PowertrainConfig, default_machine_text
from tests.conftest import ecm_machine_text


def run(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(prog="nrmm")
    sub = parser.add_subparsers(dest="command")
    machine_cmd.add_parser(sub)
    simulate_cmd.add_parser(sub)
    args = parser.parse_args(argv)
    return command(args.func)(args)


def _package_file(name: str) -> Path:
    with resources.as_file(resources.files("nrmm") / "data" / name) as path:
        return Path(path)


def _edited(tmp_path: Path, old: str, new: str) -> Path:
    text = default_machine_text()
    assert text.count(old) == 1, old
    path = tmp_path / "machine.toml"
    path.write_text(text.replace(old, new), encoding="utf-8")
    return path


def test_the_shipped_file_is_the_built_in_default(tmp_path):
    path = tmp_path / "m.toml"
    assert run(["machine", "default", "--out", str(path)]) == 0
    assert load_powertrain_config(path) == PowertrainConfig() == load_powertrain_config(None)
    import re

    keys = [line for line in path.read_text().splitlines() if re.match(r"^\w+ = ", line)]
    assert len(keys) > 80
    assert [line for line in keys if "#" not in line] == []  # every field has its comment
    assert run(["machine", "default", "--out", str(path)]) == 2  # exists: refused


@pytest.mark.slow
def test_written_default_simulates_identically_to_the_built_in(tmp_path):
    machine = tmp_path / "m.toml"
    run(["machine", "default", "--out", str(machine)])
    cycle = tmp_path / "c.csv"
    from nrmm.cycles import reference_cycle

    reference_cycle(1).iloc[:1500].to_csv(cycle, index=False)
    tables = []
    for extra, out in (([], "a"), (["--machine", str(machine)], "b")):
        argv = ["simulate", "--cycle", str(cycle), "--strategy", "hybrid-rule", *extra]
        assert run([*argv, "--out", str(tmp_path / out)]) == 0
        tables.append(pd.read_parquet(tmp_path / out / "results.parquet"))
    pd.testing.assert_frame_equal(tables[0], tables[1])


@pytest.mark.slow
def test_relative_map_paths_start_at_the_machine_file(tmp_path):
    maps = tmp_path / "maps"
    maps.mkdir()
    shutil.copy(_package_file("engine/cat3126e_limits.csv"), maps / "full_load.csv")
    path = _edited(
        tmp_path,
        'limits_file = "nrmm:engine/cat3126e_limits.csv"',
        'limits_file = "maps/full_load.csv"',
    )
    config = load_powertrain_config(path)
    assert config.engine.limits_file == str(maps / "full_load.csv")
    engine, default = Engine(config.engine), Engine()
    assert list(engine.full_load_curve.y) == list(default.full_load_curve.y)


def test_a_map_without_its_full_load_curve_is_refused_naming_field_and_column(tmp_path, capsys):
    table = pd.read_csv(_package_file("engine/cat3126e_limits.csv"))
    table.drop(columns=["max_torque_Nm"]).to_csv(tmp_path / "limits.csv", index=False)
    path = _edited(
        tmp_path,
        'limits_file = "nrmm:engine/cat3126e_limits.csv"',
        'limits_file = "limits.csv"',
    )
    assert run(["machine", "check", str(path)]) == 2
    err = capsys.readouterr().err
    assert str(path) in err and "engine.limits_file" in err and "max_torque_Nm" in err


def test_a_map_grid_with_holes_is_refused(tmp_path):
    table = pd.read_csv(_package_file("isg/uqm_pm100_eff.csv")).iloc[:-1]
    table.to_csv(tmp_path / "eff.csv", index=False)
    path = _edited(
        tmp_path,
        'efficiency_file = "nrmm:isg/uqm_pm100_eff.csv"',
        'efficiency_file = "eff.csv"',
    )
    with pytest.raises(ValueError, match=r"isg\.efficiency_file.*exactly once"):
        load_powertrain_config(path)


def test_an_isg_window_that_misses_the_pack_is_refused_naming_the_field(tmp_path, capsys):
    path = _edited(tmp_path, "voltage_max_V = 750.0", "voltage_max_V = 650.0")
    out = tmp_path / "run"
    argv = ["simulate", "--cycle", "reference-1", "--machine", str(path), "--out", str(out)]
    assert run([*argv, "--json"]) == 2
    err = capsys.readouterr()
    assert "isg.voltage_min_V/voltage_max_V" in err.err and str(path) in err.err
    assert json.loads(err.out.strip().splitlines()[-1])["ok"] is False
    assert not (out / "results.parquet").exists()


def test_unknown_keys_and_a_pack_ocv_outside_its_window_are_refused(tmp_path):
    path = _edited(tmp_path, "tau_s = 0.1 ", "tau_ms = 100.0 ")
    with pytest.raises(ValueError, match=r"machine\.toml: \[engine\] tau_ms: unknown parameter"):
        load_powertrain_config(path)
    path = _edited(tmp_path, "n_series = 192 ", "n_series = 150 ")
    with pytest.raises(ValueError, match=r"cell_class_n_series: .*adding up to n_series = 150"):
        load_powertrain_config(path)  # the cell classes must follow the arrangement
    path.write_text(path.read_text().replace("[24, 24, 24, 24, 24, 24, 24, 24]", "[150] "))
    text = path.read_text()
    for key in ("capacity", "resistance"):
        name = f"cell_class_{key}_factors"
        text = re.sub(rf"^{name} = \[[^\]]*\]", f"{name} = [1.0]", text, flags=re.M)
    path.write_text(text)
    with pytest.raises(ValueError, match=r"battery\.voltage_min_V.*150 cells"):
        load_powertrain_config(path)


def test_cell_tables_from_csv_files_equal_the_tables_they_were_written_from(tmp_path):
    cell = LFP_CELL_TABLES
    write_cell_table_files(cell, tmp_path / "ocv.csv", tmp_path / "r.csv")
    ocv, _ = cell_table_frames(cell)  # the schema's columns, one row per SoC node
    assert list(ocv.columns) == ["soc", "ocv_V"] and len(ocv) == len(cell.soc)
    path = tmp_path / "machine.toml"
    path.write_text(
        ecm_machine_text()
        .replace('cell_ocv_file = ""', 'cell_ocv_file = "ocv.csv"')
        .replace('cell_resistance_file = ""', 'cell_resistance_file = "r.csv"')
    )
    battery = load_powertrain_config(path).battery
    no_connections = cell_tables_of(replace(battery, connection_resistance_ohm=0.0))
    assert (
        no_connections.ocv_V == cell.ocv_V and no_connections.resistance_ohm == cell.resistance_ohm
    )
    assert no_connections.resistance_temperature_degC == cell.resistance_temperature_degC
    # the pack's connection resistance (Σ2) is folded into R as its share per cell
    share = battery.connection_resistance_ohm * battery.n_parallel / battery.n_series
    assert share > 0.0
    tables = cell_tables_of(battery)
    assert np.asarray(tables.resistance_ohm) == pytest.approx(
        np.asarray(cell.resistance_ohm) + share, rel=1e-14
    )


def test_cell_tables_of_an_identified_lmn_run_the_ecm_pack_on_that_cell(tmp_path, capsys):
    from nrmm.battery.models.io import save_model
    from nrmm.powertrain.lmn_pack import (
        DEFAULT_CELL_MODEL,
        load_cell_model,
        pack_controller_tables,
    )

    model = load_cell_model(DEFAULT_CELL_MODEL)
    save_model(model, tmp_path / "cell.json")
    argv = ["machine", "cell-tables", "--model", str(tmp_path / "cell.json")]
    assert run([*argv, "--out", str(tmp_path / "tables"), "--json"]) == 0
    info = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    text = ecm_machine_text()
    for key in ("cell_ocv_file", "cell_resistance_file"):
        text = text.replace(f'{key} = ""', f'{key} = "{info[key]}"')
    machine = tmp_path / "machine.toml"
    machine.write_text(text)
    config = load_powertrain_config(machine)
    # what the LMN pack's controllers get is what the ECM pack of these files runs on
    lmn_tables = pack_controller_tables(
        model, config.battery, config.battery.connection_resistance_ohm
    )
    assert cell_tables_of(config.battery).resistance_ohm == lmn_tables.resistance_ohm
    assert cell_tables_of(config.battery).ocv_V == lmn_tables.ocv_V
    assert run([*argv, "--out", str(tmp_path / "tables")]) == 2  # nothing overwritten
    assert "cell_ocv.csv exists" in capsys.readouterr().err
    low, high = model.network_.scalers["temperature_degC"]
    hot = tmp_path / "hot"
    assert run([*argv, "--out", str(hot), "--temperature-degC", str(high + 5.0)]) == 2
    err = capsys.readouterr().err
    assert f"{low:.1f}..{high:.1f} °C" in err and not hot.exists()


def test_cell_tables_refuse_a_model_that_is_not_an_lmn(tmp_path, capsys):
    from nrmm.battery.models.io import save_model
    from nrmm.simulation.bms import ecm_from_cell_tables

    save_model(ecm_from_cell_tables(LFP_CELL_TABLES, 4.4, 0.99, 1.0), tmp_path / "ecm.json")
    out = tmp_path / "tables"
    assert run(["machine", "cell-tables", "--model", str(tmp_path / "ecm.json"),
                "--out", str(out)]) == 2  # fmt: skip
    err = capsys.readouterr().err
    assert "ecm.json" in err and "not a cell LMN" in err and not out.exists()
    assert run(["machine", "cell-tables", "--model", str(tmp_path / "no.json"),
                "--out", str(out)]) == 2  # fmt: skip
    assert "no such file" in capsys.readouterr().err
