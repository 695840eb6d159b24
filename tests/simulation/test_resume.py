"""An interrupted multi-repetition run keeps its finished repetitions; resuming gives the run an
uninterrupted one gives (runner and ``nrmm simulate``)."""

import argparse
import json
from dataclasses import replace

import pandas as pd
import pytest

from nrmm.cli import simulate_cmd
from nrmm.cli.repetitions import RepetitionStore
from nrmm.control import make_strategy
from nrmm.cycles import reference_cycle
from nrmm.powertrain import ParallelHybridPlant, PowertrainConfig
from nrmm.simulation import FaultEpisodes, FaultPlan, simulate
from tests.conftest import ecm_plant

pytestmark = pytest.mark.slow

# quantities of the physics (timings and wall clock differ from run to run)
_DETERMINISTIC = ("fuel_g", "nox_g", "soot_g", "delta_soc", "mean_speed_rad_s", "eec_share",
                  "fault_steps", "fallback_steps_shifted_plan", "flagged_steps_observation_frozen",
                  "time_at_limit_s", "total_delta_soc")  # fmt: skip

PLAN = FaultPlan(
    seed=5,
    qp_failure=FaultEpisodes(900.0, 0.1),
    observation_frozen=FaultEpisodes(900.0, 0.5),
    observation_nonfinite=FaultEpisodes(900.0, 0.05),
    plant_limit=FaultEpisodes(300.0, 1.0),
)


class Interrupt:
    """Keeps each finished repetition, then interrupts (Ctrl-C) after the first ``after``."""

    def __init__(self, after):
        self.after, self.records = after, []

    def __call__(self, record):
        self.records.append(record)
        if len(self.records) == self.after:
            raise KeyboardInterrupt


def _lmn_plant():
    config = PowertrainConfig()
    return ParallelHybridPlant(replace(config, battery=replace(config.battery, pack_model="lmn")))


@pytest.mark.parametrize("pack", ["ecm", "lmn"])
def test_a_resumed_run_repeats_the_uninterrupted_one_exactly(pack):
    # the LMN pack's cells carry low passes and hysteresis beyond the mean SoC: the record
    # keeps them, so the resumed plant continues from the same cells
    plant = ecm_plant() if pack == "ecm" else _lmn_plant()
    cycle = reference_cycle(1).iloc[:600]
    whole = simulate(cycle, make_strategy("hybrid-rule"), plant, n_repeats=3, faults=PLAN)
    stop = Interrupt(after=1)
    with pytest.raises(KeyboardInterrupt):
        simulate(cycle, make_strategy("hybrid-rule"), plant, 3, faults=PLAN, on_repetition=stop)
    assert len(stop.records) == 1
    resumed = simulate(
        cycle, make_strategy("hybrid-rule"), plant, 3, faults=PLAN, finished=stop.records
    )
    # the controller was brought to its state by the recorded observations: same trajectory
    pd.testing.assert_frame_equal(resumed.table, whole.table)
    for key in _DETERMINISTIC:
        assert resumed.summary[key] == pytest.approx(whole.summary[key], rel=0, abs=0), key


def test_records_of_lmn_cells_are_refused_by_a_plant_without_them():
    cycle = reference_cycle(1).iloc[:200]
    stop = Interrupt(after=1)
    with pytest.raises(KeyboardInterrupt):
        simulate(cycle, make_strategy("hybrid-rule"), _lmn_plant(), 2, on_repetition=stop)
    assert stop.records[0].end_pack is not None  # the LMN cells were recorded
    with pytest.raises(ValueError, match=r"recorded the cells of an LMN pack; this plant"):
        simulate(cycle, make_strategy("hybrid-rule"), ecm_plant(), 2, finished=stop.records)


def _run(argv):
    parser = argparse.ArgumentParser(prog="nrmm")
    sub = parser.add_subparsers(dest="command")
    simulate_cmd.add_parser(sub)
    args = parser.parse_args(argv)
    return args.func(args)


@pytest.mark.parametrize("pack", ["ecm", "lmn"])
def test_ctrl_c_keeps_finished_repetitions_and_the_same_command_resumes(
    pack, tmp_path, monkeypatch, capsys
):
    cycle = tmp_path / "cycle.csv"
    reference_cycle(2).iloc[:500][["time_s", "load_power_W", "accelerator"]].to_csv(
        cycle, index=False
    )
    faults = tmp_path / "faults.toml"
    faults.write_text(
        "[faults]\nseed = 2\nqp_failure = { rate_per_h = 900, duration_s = 0.1 }\n"
        "observation_nonfinite = { rate_per_h = 900, duration_s = 0.05 }\n"
    )
    argv = ["simulate", "--cycle", str(cycle), "--strategy", "ecms", "--repeat", "3",
            "--faults", str(faults), "--pack", pack, "--json"]  # fmt: skip
    if pack == "ecm":  # the shipped BMS's fuzzy observer needs the LMN pack's cell model
        argv += ["--soc-source", "ekf"]
    reference = tmp_path / "whole"
    assert _run([*argv, "--out", str(reference)]) == 0
    capsys.readouterr()

    write = RepetitionStore.write

    def write_then_interrupt(self, record):
        write(self, record)
        if record.index == 0:
            raise KeyboardInterrupt

    out = tmp_path / "run"
    monkeypatch.setattr(RepetitionStore, "write", write_then_interrupt)
    assert _run([*argv, "--out", str(out)]) == 130
    assert "1 of 3 repetitions are kept" in capsys.readouterr().err
    assert (out / "repetitions" / "rep-00000.json").is_file()
    assert not (out / "summary.json").exists()
    monkeypatch.setattr(RepetitionStore, "write", write)

    assert _run([*argv, "--out", str(out)]) == 0
    capsys.readouterr()
    got = json.loads((out / "summary.json").read_text())
    want = json.loads((reference / "summary.json").read_text())
    assert got["resumed_repetitions"] == 1 and want["resumed_repetitions"] == 0
    for key in _DETERMINISTIC:
        assert got[key] == want[key], key
    pd.testing.assert_frame_equal(
        pd.read_parquet(out / "results.parquet"), pd.read_parquet(reference / "results.parquet")
    )
    assert not (out / "repetitions").exists()  # assembled into results.parquet
    # a third time: the finished run is found, nothing is redone
    assert _run([*argv, "--out", str(out)]) == 0
    assert json.loads(capsys.readouterr().out.strip().splitlines()[-1])["resumed"] is True
