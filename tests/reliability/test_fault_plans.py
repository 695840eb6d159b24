"""``nrmm simulate --faults``: hostile fault-plan files are refused with one line, inputs kept;
a valid plan runs and its counts land in the summary."""

from __future__ import annotations

import json

import pytest

from tests.reliability.harness import run_hostile

PLANS = {
    "random.toml": b"\x82\x00\xff" * 50,
    "utf16.toml": "[faults]\nseed = 1\n".encode("utf-16"),
    "no_table.toml": b"seed = 1\n",
    "not_a_table.toml": b"faults = 1\n",
    "unknown_key.toml": b"[faults]\nqp_fialure = { rate_per_h = 1 }\n",
    "negative_rate.toml": b"[faults]\nqp_failure = { rate_per_h = -5, duration_s = 1 }\n",
    "string_rate.toml": b"[faults]\nqp_failure = { rate_per_h = 'lots' }\n",
    "nan_duration.toml": b"[faults]\nqp_failure = { rate_per_h = 1, duration_s = nan }\n",
    "bad_signal.toml": b"[faults]\nsignals = ['voltage_V']\n",
    "factor_above_one.toml": b"[faults]\nplant_limit_factor = 2\n",
    "bool_seed.toml": b"[faults]\nseed = true\n",
    "huge.toml": b"[faults]\n" + b"# padding\n" * 8000,
    "broken.toml": b"[faults\nseed = 1\n",
}


@pytest.fixture(scope="module")
def plans(tmp_path_factory):
    root = tmp_path_factory.mktemp("plans")
    files = {}
    for name, data in PLANS.items():
        path = root / name
        path.write_bytes(data)
        files[name] = path
    return files


@pytest.mark.parametrize("name", sorted(PLANS))
def test_a_hostile_fault_plan_is_refused(tmp_path, valid_inputs, plans, name):
    plan = plans[name]
    argv = ["simulate", "--cycle", valid_inputs["cycle"], "--faults", plan,
            "--out", tmp_path / "run"]  # fmt: skip
    outcome = run_hostile(argv, [plan, valid_inputs["cycle"]])
    assert str(plan) in outcome.error_lines[0]
    assert not (tmp_path / "run").exists()


def test_a_missing_fault_plan_or_a_folder_is_refused(tmp_path, valid_inputs):
    folder = tmp_path / "a_folder"
    folder.mkdir()
    for target in (tmp_path / "missing.toml", folder):
        argv = ["simulate", "--cycle", valid_inputs["cycle"], "--faults", target,
                "--out", tmp_path / "run"]  # fmt: skip
        outcome = run_hostile(argv, [valid_inputs["cycle"]])
        assert "--faults" in outcome.error_lines[0]


def test_a_valid_plan_runs_and_is_counted(tmp_path, valid_inputs):
    plan = tmp_path / "plan.toml"
    plan.write_text(
        "[faults]\nseed = 4\nobservation_nonfinite = { rate_per_h = 3600, duration_s = 0.2 }\n"
        'signals = ["speed_rad_s", "load_power_W"]\n'  # the conventional machine has no SoC
    )
    out = tmp_path / "run"
    argv = ["simulate", "--cycle", valid_inputs["cycle"], "--faults", plan, "--out", out]
    run_hostile(argv, [plan, valid_inputs["cycle"]], allowed=(0,))
    summary = json.loads((out / "summary.json").read_text())
    assert summary["injected_steps_observation_nonfinite"] > 0
    assert (
        summary["flagged_steps_observation_nonfinite"]
        == (summary["injected_steps_observation_nonfinite"])
    )
    assert summary["nonfinite_setpoints"] == 0
    assert summary["fault_plan"]["seed"] == 4
