"""The plant's pack as an option: ``[battery] pack_model``, ``nrmm simulate --pack``, and the
controllers reading ``plant.pack_model`` (the LMN's extracted tables) instead of the plant."""

from __future__ import annotations

import argparse
import json
from dataclasses import replace

import numpy as np
import pandas as pd
import pytest

from nrmm.cli import simulate_cmd
from nrmm.cli.common import command
from nrmm.control.strategies.ecms import pack_v0_r
from nrmm.cycles import reference_cycle
from nrmm.powertrain import ParallelHybridPlant, load_powertrain_config
from nrmm.powertrain.lmn_pack import (
    DEFAULT_CELL_MODEL,
    CellClass,
    LmnPack,
    controller_tables,
    limit_crate,
    load_cell_model,
    pack_controller_tables,
)
from nrmm.powertrain.map_files import cell_tables_of, write_cell_table_files
from nrmm.powertrain.pack import LFP_CELL_TABLES, EquivalentCircuitPack, PackState
from nrmm.powertrain.parameters import BatteryParameters, PowertrainConfig, default_machine_text
from tests.conftest import ecm_machine_text


def _machine(tmp_path, old: str, new: str):
    text = default_machine_text()
    assert text.count(old) == 1, old
    path = tmp_path / "machine.toml"
    path.write_text(text.replace(old, new), encoding="utf-8")
    return path


def _lmn_config() -> PowertrainConfig:
    return PowertrainConfig()  # the shipped machine: the LMN pack


def test_the_shipped_machine_runs_the_lmn_pack_and_the_controllers_get_its_tables():
    config = load_powertrain_config()
    assert config.battery.pack_model == "lmn"
    plant = ParallelHybridPlant(config)
    assert isinstance(plant.pack, LmnPack)
    assert isinstance(plant.pack_model, EquivalentCircuitPack)
    expected = pack_controller_tables(
        plant.pack.cell_model, config.battery, config.battery.connection_resistance_ohm
    )
    assert plant.pack_model.cell == expected == cell_tables_of(config.battery)
    # what an energy manager reads is the table model: V0 + R I, not the plant's dynamics
    v0, r = pack_v0_r(plant.pack_model, 0.5, 25.0)
    state = PackState(0.5, 25.0)
    assert plant.pack_model.voltage_V(state, -50.0) == pytest.approx(v0 - 50.0 * r)


def test_the_tables_chord_is_taken_at_the_cells_share_of_the_current_limit():
    battery = BatteryParameters()
    model = load_cell_model(DEFAULT_CELL_MODEL)
    crate = limit_crate(battery, model)
    assert crate * model.capacity_Ah_ * battery.n_parallel == pytest.approx(200.0)
    tables = pack_controller_tables(model, battery, 0.0)
    assert tables == controller_tables(model, ocv_temperature_degC=25.0, resistance_crate=crate)
    # a pack limited to half the current gets the chord to half the current: a larger R, as
    # the Butler-Volmer term's chord falls with the current
    half = replace(battery, current_min_A=-100.0, current_max_A=100.0)
    assert np.all(
        np.asarray(pack_controller_tables(model, half, 0.0).resistance_ohm)
        > np.asarray(tables.resistance_ohm)
    )


def test_an_ecm_machine_gives_the_controllers_its_own_pack(tmp_path):
    path = tmp_path / "machine.toml"
    path.write_text(ecm_machine_text())
    plant = ParallelHybridPlant(load_powertrain_config(path))
    assert plant.pack_model is plant.pack and isinstance(plant.pack, EquivalentCircuitPack)


def test_pack_model_keys_are_checked_naming_the_field(tmp_path):
    with pytest.raises(ValueError, match=r"battery\.pack_model: expected one of \['ecm', 'lmn'\]"):
        BatteryParameters(pack_model="rc")
    with pytest.raises(ValueError, match=r"battery\.cell_ocv_file/cell_resistance_file: not used"):
        BatteryParameters(pack_model="lmn", cell_ocv_file="ocv.csv", cell_resistance_file="r.csv")
    with pytest.raises(ValueError, match=r"battery\.cell_model_file: used only with"):
        BatteryParameters(pack_model="ecm", cell_model_file="cell.json")
    path = _machine(tmp_path, 'cell_model_file = ""', 'cell_model_file = "missing.json"')
    with pytest.raises(
        ValueError, match=r"machine\.toml: battery\.cell_model_file .*missing\.json"
    ):
        load_powertrain_config(path)


def test_a_relative_cell_model_file_starts_at_the_machine_file(tmp_path):
    from nrmm.battery.models.io import save_model

    save_model(load_cell_model(DEFAULT_CELL_MODEL), tmp_path / "cell.json")
    path = _machine(tmp_path, 'cell_model_file = ""', 'cell_model_file = "cell.json"')
    config = load_powertrain_config(path)
    assert config.battery.cell_model_file == str(tmp_path / "cell.json")


def test_the_lmn_plant_steps_and_reports_the_networks_voltage():
    plant = ParallelHybridPlant(_lmn_config())
    state = plant.initial_state(140.0)
    # at rest the cells sit on the discharge branch they start on: the network's local
    # models at zero current (every low pass at zero), n_s cells in series
    coef = plant.pack.cell_step.blend(0.5, 25.0, -1.0)
    n_s = plant.config.battery.n_series
    assert state.voltage_V == pytest.approx(n_s * (coef[0] + coef[1] * 0.5), rel=1e-12)
    for _ in range(50):  # the ISG motoring: the pack discharges, its voltage sags below V0
        state, current, voltage, *_ = plant.step(state, 300.0, 200.0, 60e3)
    assert current < 0.0 and voltage < plant.pack.open_circuit_voltage_V(
        PackState(state.soc, state.battery_degC)
    )
    assert state.soc < 0.5


def run(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(prog="nrmm")
    sub = parser.add_subparsers(dest="command")
    simulate_cmd.add_parser(sub)
    args = parser.parse_args(argv)
    return command(args.func)(args)


@pytest.mark.slow
def test_simulate_pack_option_runs_the_lmn_plant_and_says_so(tmp_path, capsys):
    cycle = tmp_path / "short.csv"
    reference_cycle(1).iloc[:800].to_csv(cycle, index=False)
    summaries = {}
    for pack in ("ecm", "lmn"):
        out = tmp_path / pack
        argv = ["simulate", "--cycle", str(cycle), "--strategy", "hybrid-rule", "--pack", pack,
                "--soc-source", "true"]  # fmt: skip
        assert run([*argv, "--out", str(out), "--json"]) == 0
        summaries[pack] = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
        assert summaries[pack]["pack_model"] == pack
    table = pd.read_parquet(tmp_path / "lmn" / "results.parquet")
    assert table["voltage_V"].notna().all()
    assert summaries["lmn"]["fuel_g"] != summaries["ecm"]["fuel_g"]  # another plant
    # a machine with its own cell tables cannot take --pack lmn
    write_cell_table_files(LFP_CELL_TABLES, tmp_path / "ocv.csv", tmp_path / "r.csv")
    path = tmp_path / "machine.toml"
    path.write_text(
        ecm_machine_text()
        .replace('cell_ocv_file = ""', 'cell_ocv_file = "ocv.csv"')
        .replace('cell_resistance_file = ""', 'cell_resistance_file = "r.csv"')
    )
    argv = ["simulate", "--cycle", str(cycle), "--strategy", "hybrid-rule", "--pack", "lmn"]
    assert run([*argv, "--machine", str(path), "--out", str(tmp_path / "x")]) == 2
    assert "--pack lmn" in capsys.readouterr().err


def test_cell_classes_and_connection_resistance_come_from_the_machine_file(tmp_path):
    text = ecm_machine_text().replace('pack_model = "ecm"', 'pack_model = "lmn"')
    for old, new in (
        ("cell_class_n_series = []", "cell_class_n_series = [180, 12]"),
        ("cell_class_capacity_factors = []", "cell_class_capacity_factors = [1.0, 0.95]"),
        ("cell_class_resistance_factors = []", "cell_class_resistance_factors = [1.0, 1.2]"),
        ("connection_resistance_ohm = 0.04", "connection_resistance_ohm = 0.02"),
    ):
        assert text.count(old) == 1, old
        text = text.replace(old, new)
    path = tmp_path / "machine.toml"
    path.write_text(text)
    plant = ParallelHybridPlant(load_powertrain_config(path))
    assert plant.pack.cell_classes == (CellClass(180), CellClass(12, 0.95, 1.2))
    assert plant.pack.connection_resistance_ohm == 0.02


def test_cell_classes_are_checked_naming_the_field():
    with pytest.raises(ValueError, match=r"used only with pack_model = 'lmn'"):
        BatteryParameters(pack_model="ecm", cell_class_n_series=(192.0,),
                          cell_class_capacity_factors=(1.0,),
                          cell_class_resistance_factors=(1.0,))  # fmt: skip
    lmn = {"pack_model": "lmn"}
    with pytest.raises(ValueError, match=r"expected lists of one length, got 2, 1, 2"):
        BatteryParameters(**lmn, cell_class_n_series=(96.0, 96.0),
                          cell_class_capacity_factors=(1.0,),
                          cell_class_resistance_factors=(1.0, 1.0))  # fmt: skip
    with pytest.raises(ValueError, match=r"adding up to n_series = 192, got \[96\.0, 95\.0\]"):
        BatteryParameters(**lmn, cell_class_n_series=(96.0, 95.0),
                          cell_class_capacity_factors=(1.0, 1.0),
                          cell_class_resistance_factors=(1.0, 1.0))  # fmt: skip
    with pytest.raises(ValueError, match=r"battery\.connection_resistance_ohm: expected >= 0"):
        BatteryParameters(**lmn, connection_resistance_ohm=-0.1)


def test_the_shipped_cell_classes_are_the_lab_modules_spread():
    from nrmm.lab.module import ModuleConfig, pack_cell_classes

    battery, classes = BatteryParameters(), pack_cell_classes()
    assert battery.cell_class_n_series == tuple(float(n) for n, _, _ in classes)
    assert battery.cell_class_capacity_factors == pytest.approx(
        [c for _, c, _ in classes], abs=5e-5
    )
    assert battery.cell_class_resistance_factors == pytest.approx(
        [r for _, _, r in classes], abs=5e-5
    )
    # binned by capacity: the factors rise class by class; without a spread every factor is 1
    assert np.all(np.diff(battery.cell_class_capacity_factors) > 0)
    flat = pack_cell_classes(ModuleConfig(capacity_sd=0.0, resistance_sd=0.0))
    assert [(c, r) for _, c, r in flat] == [(1.0, 1.0)] * len(flat)
    assert sum(n for n, _, _ in flat) == battery.n_series


def test_cell_classes_not_given_are_the_packs_default(tmp_path):
    shipped = BatteryParameters()
    ecm = BatteryParameters(pack_model="ecm")
    assert ecm.cell_class_n_series == () and shipped.cell_class_n_series != ()
    assert ecm.with_pack_model("lmn") == shipped and shipped.with_pack_model("ecm") == ecm
    # a partial machine file naming the ECM pack needs no class lists
    path = tmp_path / "ecm.toml"
    path.write_text('[battery]\npack_model = "ecm"\n')
    assert load_powertrain_config(path).battery == ecm
    # another arrangement without its own classes: identical cells (the spread is for 192S)
    other = BatteryParameters(n_series=180, voltage_min_V=520.0, voltage_max_V=660.0)
    assert other.cell_class_n_series == ()
