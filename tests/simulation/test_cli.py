"""``nrmm simulate`` through its parser."""

import argparse
import json

import pandas as pd
import pytest

from nrmm.cli import cycles_cmd, simulate_cmd


def run(argv):
    parser = argparse.ArgumentParser(prog="nrmm")
    sub = parser.add_subparsers(dest="command")
    cycles_cmd.add_parser(sub)
    simulate_cmd.add_parser(sub)
    args = parser.parse_args(argv)
    return args.func(args)


@pytest.mark.slow
def test_simulate_reference_cycle_writes_table_and_summary(tmp_path, capsys):
    out = tmp_path / "run"
    argv = ["simulate", "--cycle", "reference-1", "--strategy", "conventional", "--repeat", "2"]
    assert run([*argv, "--out", str(out), "--json"]) == 0
    payload = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert payload["ok"] and payload["n_repetitions"] == 2 and payload["stalled"] is False
    assert payload["delta_soc"] is None  # no battery on the conventional machine
    table = pd.read_parquet(out / "results.parquet")
    assert len(table) == 2 * 3848
    for column in ("speed_rad_s", "torque_ice_Nm", "fuel_g_s", "soot_g_s", "soc", "voltage_V"):
        assert column in table.columns
    summary = json.loads((out / "summary.json").read_text())
    assert summary["fuel_g"] == pytest.approx(payload["fuel_g"])
    assert len(pd.read_csv(out / "per_repetition.csv")) == 2


@pytest.mark.slow
def test_simulate_a_generated_file(tmp_path, capsys):
    cycle = tmp_path / "y.csv"
    assert run(["cycles", "generate", "--type", "y", "--duration", "30", "--out", str(cycle)]) == 0
    assert run(["simulate", "--cycle", str(cycle), "--out", str(tmp_path / "o")]) == 0
    assert "stalled: no" in capsys.readouterr().out


def test_simulate_errors(tmp_path, capsys):
    assert run(["simulate", "--cycle", "missing.csv", "--out", str(tmp_path), "--json"]) == 2
    assert "no such" in json.loads(capsys.readouterr().out.strip())["error"]
    assert run(["simulate", "--cycle", "reference-1", "--repeat", "0", "--out", str(tmp_path)]) == 2


@pytest.mark.slow
def test_simulate_dp_beats_its_ecms_reference_at_equal_charge(tmp_path, capsys):
    """--strategy dp replays the optimum at the ECMS run's speed: corrected to equal SoC with
    the DP's own marginal value of charge, it burns less fuel than that ECMS run, on the ECM
    pack whose model the DP solves on (on the LMN pack it is the optimum of the controllers'
    tables: docs/baselines.md)."""
    out = {}
    for strategy in ("ecms", "dp"):
        argv = ["simulate", "--cycle", "reference-1", "--strategy", strategy, "--pack", "ecm",
                "--soc-source", "true"]  # fmt: skip
        assert run([*argv, "--out", str(tmp_path / strategy), "--json"]) == 0
        out[strategy] = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    dp, ecms = out["dp"], out["ecms"]
    assert dp["strategy"] == "dp-replay" and dp["dp_reference"] == "ecms"
    assert ecms["strategy"] == "ecms" and not dp["stalled"] and not ecms["stalled"]
    value = dp["dp_soc_value_g"]  # g per unit SoC: charge left at the end is a credit
    assert value > 0
    corrected = {k: v["fuel_g"] - value * v["delta_soc"] for k, v in out.items()}
    assert corrected["dp"] < corrected["ecms"]


@pytest.mark.slow
def test_simulate_hybrid_mpc_runs_the_master_every_quarter_second(tmp_path, capsys):
    argv = ["simulate", "--cycle", "reference-1", "--strategy", "hybrid-mpc", "--forecast"]
    assert run([*argv, "known", "--out", str(tmp_path / "mpc"), "--json"]) == 0
    payload = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert payload["strategy"] == "hybrid-mpc" and not payload["stalled"]
    assert payload["forecaster"] == "KnownCycleForecaster"
    # one master step per 25 plant samples of the 3848-sample cycle
    assert payload["master_steps"] == -(-3848 // 25)
    assert payload["master_fallback_count"] == 0
    assert abs(payload["delta_soc"]) < 0.02  # the master holds SoC_dmd over a cycle


def test_simulate_refuses_a_bad_master_cost(tmp_path, capsys):
    argv = ["simulate", "--cycle", "reference-1", "--strategy", "hybrid-mpc"]
    with pytest.raises(SystemExit) as exc:
        run([*argv, "--master-cost", "cheapest", "--out", str(tmp_path / "a")])
    assert exc.value.code == 2
    assert "--master-cost" in capsys.readouterr().err


def test_simulate_refuses_a_negative_charge_value(tmp_path, capsys):
    argv = ["simulate", "--cycle", "reference-1", "--strategy", "hybrid-mpc"]
    code = run([*argv, "--master-cost", "economic", "--charge-value-g", "-5", "--json",
                "--out", str(tmp_path / "b")])  # fmt: skip
    assert code == 2
    assert "master.charge_value_g" in json.loads(capsys.readouterr().out.strip())["error"]
