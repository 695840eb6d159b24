"""``nrmm cycles generate`` through its parser."""

import argparse
import json

import pytest

from nrmm.cli import cycles_cmd
from nrmm.cycles import read_duty_cycle


def run(argv):
    parser = argparse.ArgumentParser(prog="nrmm")
    cycles_cmd.add_parser(parser.add_subparsers(dest="command"))
    args = parser.parse_args(argv)
    return args.func(args)


def test_generate_reference_cycle_json(tmp_path, capsys):
    out = tmp_path / "r1.parquet"
    assert run(["cycles", "generate", "--type", "reference-1", "--out", str(out), "--json"]) == 0
    payload = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert payload["ok"] and payload["duration_s"] == pytest.approx(38.48)
    assert payload["mean_load_power_W"] == pytest.approx(70.1e3)
    assert len(read_duty_cycle(out)) == 3848


@pytest.mark.slow
@pytest.mark.parametrize("kind", ["y", "v", "load-carry", "session"])
def test_generate_by_type_duration_seed(tmp_path, capsys, kind):
    out = tmp_path / f"{kind}.csv"
    argv = ["cycles", "generate", "--type", kind, "--duration", "120", "--seed", "4"]
    assert run([*argv, "--out", str(out)]) == 0
    assert "wrote" in capsys.readouterr().out
    assert len(read_duty_cycle(out)) == 12000


def test_generate_errors(tmp_path, capsys):
    assert (
        run(["cycles", "generate", "--type", "y", "--out", str(tmp_path / "a.csv"), "--json"]) == 2
    )
    assert json.loads(capsys.readouterr().out.strip())["ok"] is False
    argv = ["cycles", "generate", "--type", "reference-2", "--duration", "10"]
    assert run([*argv, "--out", str(tmp_path / "b.csv")]) == 2
    assert "fixed duration" in capsys.readouterr().err
    argv = ["cycles", "generate", "--type", "v", "--duration", "10"]
    assert run([*argv, "--out", str(tmp_path / "c.txt")]) == 2


def test_generate_varied_repetitions_of_a_reference_cycle(tmp_path, capsys):
    out = tmp_path / "r1x3.parquet"
    argv = ["cycles", "generate", "--type", "reference-1", "--vary-repetitions", "3"]
    assert run([*argv, "--seed", "7", "--out", str(out), "--json"]) == 0
    payload = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert payload["varied_repetitions"] == 3 and payload["seed"] == 7
    assert payload["n_work_cycles"] == 3
    table = read_duty_cycle(out)
    assert 3 * 0.9 * 3848 <= len(table) <= 3 * (1.1 * 3848 + 800)  # ±10 %, pauses <= 8 s
    argv = ["cycles", "generate", "--type", "reference-1", "--vary-repetitions", "0"]
    assert run([*argv, "--out", str(tmp_path / "bad.csv")]) == 2
    assert "repetitions" in capsys.readouterr().err
