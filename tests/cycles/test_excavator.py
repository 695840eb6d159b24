"""Excavator truck loading: its phase model, the generated table, the command and its help."""

from __future__ import annotations

import argparse
import json

import numpy as np
import pandas as pd
import pytest

from nrmm.cli import cycles_cmd
from nrmm.cycles import read_duty_cycle, validate_duty_cycle
from nrmm.cycles.excavator import (
    TRUCK_LOADING_PHASES,
    excavator_phases,
    generate_excavator_cycle,
)
from nrmm.cycles.schema import COLUMN_HELP, DUTY_CYCLE_COLUMNS, OPTIONAL_COLUMNS


def test_a_pass_digs_swings_dumps_and_swings_back_in_the_published_order():
    names = [p.name for p in TRUCK_LOADING_PHASES]
    assert names[:4] == ["dig", "swing loaded, boom up", "dump", "swing back, boom down"]
    pass_s = sum(p.duration_s for p in TRUCK_LOADING_PHASES)
    assert 15.0 <= pass_s <= 20.0  # a mid-size machine's 90° truck-loading pass
    mean_power = {p.name: p.load_W + p.peak_W / 2 for p in TRUCK_LOADING_PHASES}  # sin² mean
    assert max(mean_power, key=mean_power.get) == "dig"


def test_a_truck_load_is_five_varied_passes_and_a_wait():
    phases = excavator_phases(np.random.default_rng(0), spread=0.15)
    assert len(phases) == 5 * len(TRUCK_LOADING_PHASES) + 1
    assert phases[-1].name == "wait for the next truck"
    for p, nominal in zip(phases, TRUCK_LOADING_PHASES * 5, strict=False):
        assert 0.85 * nominal.duration_s <= p.duration_s <= 1.15 * nominal.duration_s
    assert excavator_phases(np.random.default_rng(0), spread=0.0)[:5] == list(TRUCK_LOADING_PHASES)


@pytest.mark.slow
def test_the_generated_table_is_a_valid_seeded_duty_cycle_of_the_requested_length():
    table = generate_excavator_cycle(600.0, seed=4)
    validate_duty_cycle(table)
    assert len(table) == 60_000
    pd.testing.assert_frame_equal(table, generate_excavator_cycle(600.0, seed=4))
    assert not table.equals(generate_excavator_cycle(600.0, seed=5))
    assert np.all(table["driving_speed_m_s"] == 0.0)  # the machine does not travel
    # a hydraulic machine: positive pump power apart from the load noise
    assert np.mean(table["load_power_W"] < 0.0) < 0.001
    # the throttle dial: held at its work mode most of the time
    assert np.mean(np.abs(table["accelerator"] - 0.85) < 0.01) > 0.8
    assert 70e3 < table["load_power_W"].mean() < 110e3


def _run(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(prog="nrmm")
    cycles_cmd.add_parser(parser.add_subparsers(dest="command"))
    args = parser.parse_args(argv)
    return args.func(args)


def test_cycles_generate_excavator_writes_the_table(tmp_path, capsys):
    out = tmp_path / "exc.csv"
    argv = ["cycles", "generate", "--type", "excavator", "--duration", "60", "--seed", "1"]
    assert _run([*argv, "--out", str(out), "--json"]) == 0
    payload = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert payload["type"] == "excavator" and payload["n_samples"] == 6000
    assert len(read_duty_cycle(out)) == 6000


def test_every_column_of_the_schema_is_explained_in_the_help(capsys):
    with pytest.raises(SystemExit):
        _run(["cycles", "generate", "--help"])
    text = " ".join(capsys.readouterr().out.split())
    for column in (*DUTY_CYCLE_COLUMNS, *OPTIONAL_COLUMNS):
        assert f"{column}:" in text and column in COLUMN_HELP
    assert "conventional baseline" in text  # what the accelerator does
