"""``nrmm simulate --soc-source`` and ``nrmm demo --machine`` through their parsers."""

from __future__ import annotations

import argparse
import json

import pandas as pd
import pytest

from nrmm.cli import demo_cmd, simulate_cmd
from nrmm.cli.common import command
from nrmm.cycles import reference_cycle


def run(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(prog="nrmm")
    sub = parser.add_subparsers(dest="command")
    simulate_cmd.add_parser(sub)
    demo_cmd.add_parser(sub)
    args = parser.parse_args(argv)
    return command(args.func)(args)


@pytest.fixture
def short_cycle(tmp_path):
    path = tmp_path / "short.csv"
    reference_cycle(1).iloc[:1000].to_csv(path, index=False)
    return path


@pytest.mark.slow
def test_an_estimated_soc_run_reports_its_error_and_the_true_soc_comparison(
    tmp_path, short_cycle, capsys
):
    out = tmp_path / "run"
    argv = ["simulate", "--cycle", str(short_cycle), "--strategy", "hybrid-rule"]
    assert run([*argv, "--soc-source", "coulomb", "--out", str(out), "--json"]) == 0
    payload = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert payload["soc_source"] == "coulomb"
    for key in (
        "soc_estimation_rmse", "soc_estimation_max_error", "fuel_change",
        "fuel_corrected_change", "nox_change", "true_soc_fuel_g",
        "estimate_added_time_soc_outside_s",
    ):  # fmt: skip
        assert key in payload, key
    assert payload["soc_estimation_max_error"] >= payload["soc_estimation_rmse"] >= 0.0
    table = pd.read_parquet(out / "results.parquet")
    assert {"soc", "soc_estimated", "current_measured_A", "voltage_measured_V"} <= set(table)
    # the summary's ΔSoC is the plant's, not the estimate's
    assert payload["delta_soc"] == pytest.approx(table["soc"].iloc[-1] - table["soc"].iloc[0])


def test_an_estimator_without_an_online_energy_manager_is_refused(tmp_path, short_cycle, capsys):
    argv = ["simulate", "--cycle", str(short_cycle), "--strategy", "conventional"]
    assert run([*argv, "--soc-source", "ekf", "--out", str(tmp_path / "r")]) == 2
    assert "--soc-source ekf" in capsys.readouterr().err


def test_fuzzy_in_the_loop_without_a_model_file_is_refused_before_the_run(
    tmp_path, short_cycle, capsys
):
    from tests.conftest import ecm_machine_text

    machine = tmp_path / "ecm.toml"  # the ECM pack: no LMN of the plant to fall back on
    machine.write_text(ecm_machine_text())
    out = tmp_path / "r"
    argv = ["simulate", "--cycle", str(short_cycle), "--strategy", "hybrid-rule"]
    assert run([*argv, "--machine", str(machine), "--out", str(out)]) == 2  # fuzzy: the default
    err = capsys.readouterr().err
    assert "bms.model_file" in err and "--soc-source" in err
    assert not (out / "results.parquet").exists()


def test_demo_refuses_a_bad_machine_file_before_any_work(tmp_path, capsys):
    machine = tmp_path / "m.toml"
    machine.write_text("[engine]\nrated_power_kW = -5.0\n")
    out = tmp_path / "demo"
    assert run(["demo", "--machine", str(machine), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert str(machine) in err and "[engine] rated_power_kW" in err
    assert not out.exists()
