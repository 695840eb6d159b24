"""Every command that reads a file, against damaged, slipped and foreign files.

Each case asserts a clean outcome (one ``nrmm:`` line and exit status 2, or for ``data check`` a
"NOT usable" verdict with status 1; status 0 only where the file is in fact usable) and that
every input file is byte-identical afterwards (:func:`tests.reliability.harness.run_hostile`).
"""

from __future__ import annotations

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from tests.reliability import corpus
from tests.reliability.harness import run_hostile

# files a careful reader can use as they are: a foreign export that is still a valid table
FIXTURE_OK = [HealthCheck.function_scoped_fixture]
USABLE = {"semicolon_decimal_comma.csv", "latin_degree.csv"}


@pytest.fixture(scope="module")
def workspace(tmp_path_factory, valid_inputs):
    root = tmp_path_factory.mktemp("hostile")
    return {
        "root": root,
        **valid_inputs,
        "measurements": corpus.measurement_files(root / "measurements"),
        "cycles": corpus.duty_cycle_files(root / "cycles"),
        "configs": corpus.config_files(root / "configs"),
        "models": corpus.model_files(root / "models", valid_inputs["model"]),
    }


MEASUREMENTS = sorted(
    corpus.measurement_files.__doc__
    and [
        "empty.csv",
        "header_only.csv",
        "one_row.csv",
        "truncated.csv",
        "nan.csv",
        "inf.csv",
        "voltage_mV.csv",
        "current_mA.csv",
        "temperature_K.csv",
        "soc_percent.csv",
        "duplicate_time.csv",
        "decreasing_time.csv",
        "huge.csv",
        "strings.csv",
        "sign_flipped.csv",
        "tester_names.csv",
        "utf16.csv",
        "latin_degree.csv",
        "semicolon_decimal_comma.csv",
        "random.parquet",
        "text.parquet",
        "truncated.parquet",
        "empty.mat",
        "random.mat",
        "text.mat",
        "no_meas.mat",
        "missing_fields.mat",
        "mismatched_lengths.mat",
        "strings_in_meas.mat",
        "truncated.mat",
    ]
)


@pytest.mark.parametrize("name", MEASUREMENTS)
def test_data_check(workspace, name):
    path = workspace["measurements"][name]
    outcome = run_hostile(
        ["data", "check", path, "--capacity-Ah", corpus.CAPACITY_AH],
        [path],
        allowed=(0, 1) if name in USABLE else (1,),
    )
    assert ("NOT usable" in outcome.stdout) == (outcome.status == 1)


@pytest.mark.parametrize("name", MEASUREMENTS)
def test_battery_validate(workspace, name):
    path = workspace["measurements"][name]
    argv = ["battery", "validate", "--model", workspace["model"], "--data", path]
    run_hostile(argv, [path, workspace["model"]], allowed=(0, 2) if name in USABLE else (2,))


@pytest.mark.parametrize("name", MEASUREMENTS)
def test_battery_estimate(workspace, name, tmp_path):
    path = workspace["measurements"][name]
    argv = [
        "battery",
        "estimate",
        "--model",
        workspace["model"],
        "--data",
        path,
        "--method",
        "coulomb",
        "--initial-soc",
        "0.8",
        "--out",
        tmp_path / "soc.csv",
    ]
    run_hostile(argv, [path, workspace["model"]], allowed=(0, 2) if name in USABLE else (2,))


@pytest.mark.parametrize(
    "name", [n for n in MEASUREMENTS if n not in USABLE and n != "tester_names.csv"]
)
def test_battery_identify(workspace, name, tmp_path):
    path = workspace["measurements"][name]
    argv = [
        "battery",
        "identify",
        "--structure",
        "ecm2rc",
        "--data",
        path,
        "--capacity-Ah",
        corpus.CAPACITY_AH,
        "--out",
        tmp_path / "m.json",
    ]
    run_hostile(argv, [path])
    assert not (tmp_path / "m.json").exists()


CYCLES = [
    "empty.csv",
    "random.csv",
    "truncated.csv",
    "nan.csv",
    "load_kW.csv",
    "load_mW.csv",
    "beyond_machine.csv",
    "huge.csv",
    "duplicate_time.csv",
    "wrong_step.csv",
    "strings.csv",
    "no_load_column.csv",
    "utf16.csv",
    "random.parquet",
]


@pytest.mark.parametrize("name", CYCLES)
def test_simulate_cycle(workspace, name, tmp_path):
    path = workspace["cycles"][name]
    run_hostile(["simulate", "--cycle", path, "--out", tmp_path / "run"], [path])
    assert not (tmp_path / "run").exists()


@pytest.mark.parametrize("name", CYCLES)
def test_data_check_duty_cycle(workspace, name):
    path = workspace["cycles"][name]
    outcome = run_hostile(["data", "check", path], [path], allowed=(1,))
    assert "NOT usable" in outcome.stdout


CONFIGS = [
    "random.toml",
    "empty_value.toml",
    "string_value.toml",
    "nan_value.toml",
    "negative_inertia.toml",
    "unknown_section.toml",
    "unknown_key.toml",
    "wrong_type_section.toml",
    "huge.toml",
    "initial_soc_5.toml",
    "utf16.toml",
]


@pytest.mark.parametrize("name", CONFIGS)
def test_simulate_config(workspace, name, tmp_path):
    path = workspace["configs"][name]
    argv = [
        "simulate",
        "--cycle",
        workspace["cycle"],
        "--config",
        path,
        "--strategy",
        "hybrid-rule",
        "--out",
        tmp_path / "run",
    ]
    run_hostile(argv, [path, workspace["cycle"]])


MODELS = [
    "empty.json",
    "random.json",
    "truncated.json",
    "array.json",
    "other_format.json",
    "future_version.json",
    "missing_field.json",
    "wrong_types.json",
    "model_null.json",
    "nan.json",
    "deeply_nested.json",
]


@pytest.mark.parametrize("name", MODELS)
@pytest.mark.parametrize("command", ["validate", "estimate", "doe"])
def test_model_files(workspace, name, command, tmp_path):
    path = workspace["models"][name]
    good = workspace["good"]
    argv = {
        "validate": ["battery", "validate", "--model", path, "--data", good],
        "estimate": ["battery", "estimate", "--model", path, "--data", good, "--method", "coulomb"],
        "doe": [
            "battery",
            "doe",
            "--reference",
            path,
            "--load-cycle",
            "lab-load-cycle",
            "--soc-range",
            "0.2",
            "0.8",
            "--out",
            tmp_path / "x.parquet",
        ],
    }[command]
    run_hostile(argv, [path, good])


def test_report_on_damaged_folders(workspace, tmp_path):
    folders = {}
    for name, content in {
        "random": bytes(range(256)) * 4,
        "strings": b'{"fuel_g": "lots"}',
        "array": b"[1]",
        "truncated": b'{"fuel_g": 1.0, "fuel',
    }.items():
        folder = tmp_path / name
        folder.mkdir()
        (folder / "summary.json").write_bytes(content)
        folders[name] = folder
    good = tmp_path / "bad_parquet"
    good.mkdir()
    fields = {k: 1.0 for k in ("fuel_g", "fuel_l", "soot_g", "nox_g", "co_g", "hc_g")}
    (good / "summary.json").write_text(__import__("json").dumps(fields))
    (good / "results.parquet").write_bytes(b"PAR1 not really")
    folders["bad_parquet"] = good
    for folder in folders.values():
        run_hostile(["report", folder, "--out", tmp_path / "rep"], [folder])
    run_hostile(["report", tmp_path / "absent", "--out", tmp_path / "rep"], [])


@settings(
    max_examples=20, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(content=st.binary(max_size=3000), suffix=st.sampled_from([".csv", ".parquet", ".mat"]))
def test_random_bytes_as_a_measurement(workspace, content, suffix):
    path = workspace["root"] / f"fuzz{suffix}"
    path.write_bytes(content)
    run_hostile(
        ["battery", "validate", "--model", workspace["model"], "--data", path],
        [path, workspace["model"]],
        allowed=(0, 2),
    )


@settings(
    max_examples=20, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(content=st.binary(max_size=2000))
def test_random_bytes_as_a_model_or_config(workspace, content):
    model = workspace["root"] / "fuzz.json"
    model.write_bytes(content)
    run_hostile(
        [
            "battery",
            "estimate",
            "--model",
            model,
            "--data",
            workspace["good"],
            "--method",
            "coulomb",
        ],
        [model, workspace["good"]],
    )
    config = workspace["root"] / "fuzz.toml"
    config.write_bytes(content)
    run_hostile(
        [
            "simulate",
            "--cycle",
            workspace["cycle"],
            "--config",
            config,
            "--out",
            workspace["root"] / "fuzz-run",
        ],
        [config],
        allowed=(0, 2),
    )


@settings(
    max_examples=25, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(
    rows=st.lists(
        st.tuples(
            *[
                st.one_of(st.floats(allow_nan=True, allow_infinity=True), st.text(max_size=4))
                for _ in range(4)
            ]
        ),
        min_size=0,
        max_size=30,
    )
)
def test_random_tables(workspace, rows):
    import pandas as pd

    path = workspace["root"] / "fuzz_table.csv"
    pd.DataFrame(rows, columns=["time_s", "current_A", "voltage_V", "temperature_degC"]).to_csv(
        path, index=False
    )
    run_hostile(
        [
            "battery",
            "estimate",
            "--model",
            workspace["model"],
            "--data",
            path,
            "--method",
            "coulomb",
            "--soc-start",
            "0.5",
        ],
        [path],
        allowed=(0, 2),
    )


# signal files the bench must refuse before it starts PyBaMM
SIGNALS = [
    "empty.csv",
    "header_only.csv",
    "one_row.csv",
    "truncated.csv",
    "inf.csv",
    "decreasing_time.csv",
    "utf16.csv",
    "random.parquet",
    "text.parquet",
    "truncated.parquet",
    "random.mat",
]


@pytest.mark.parametrize("name", SIGNALS)
def test_lab_run_signal_file(workspace, name, tmp_path):
    path = workspace["measurements"][name]
    argv = ["lab", "run", "--signal", path, "--out", tmp_path / "m.parquet"]
    run_hostile(argv, [path])
    assert not (tmp_path / "m.parquet").exists()


def test_the_installed_entry_point_reports_one_line(workspace):
    """Through a real process: the same one line and status as in-process."""
    import os
    import subprocess
    import sys
    from pathlib import Path

    src = Path(__file__).resolve().parents[2] / "src"
    path = workspace["measurements"]["random.mat"]
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "nrmm.cli.main",
            "battery",
            "validate",
            "--model",
            str(workspace["model"]),
            "--data",
            str(path),
        ],
        capture_output=True,
        text=True,
        env={**os.environ, "PYTHONPATH": str(src)},
        timeout=120,
    )
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"nrmm: {path}: cannot be read as a MATLAB")
