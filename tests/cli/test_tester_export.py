"""Tester exports straight into the battery commands: column map, units, sign, start SoC."""

from __future__ import annotations

import json

import numpy as np
import pandas as pd
import pytest

from nrmm.cli.main import main
from tests.reliability import corpus
from tests.reliability.harness import run, run_hostile

COLUMNS = (
    "time_s=Test_Time(s),current_A=Current(mA),voltage_V=Voltage(V),"
    "temperature_degC=Temperature(C)_1"
)


@pytest.fixture
def exports(tmp_path):
    """The same measurement as our table (no soc column) and as a tester export: other
    column names, current in mA and positive on discharge, semicolons and decimal commas."""
    table = corpus.cell_table().drop(columns="soc")
    ours = tmp_path / "ours.csv"
    table.to_csv(ours, index=False)
    tester = table.rename(
        columns={
            "time_s": "Test_Time(s)",
            "current_A": "Current(mA)",
            "voltage_V": "Voltage(V)",
            "temperature_degC": "Temperature(C)_1",
        }
    )
    tester["Current(mA)"] = -1000.0 * tester["Current(mA)"]
    tester["Step_Index"] = 3
    theirs = tmp_path / "tester.csv"
    tester.to_csv(theirs, index=False, sep=";", decimal=",")
    return ours, theirs


def _identify(data, out, *extra):
    argv = [
        "battery",
        "identify",
        "--structure",
        "ecm2rc",
        "--data",
        data,
        "--capacity-Ah",
        corpus.CAPACITY_AH,
        "--soc-start",
        "0.8",
        "--out",
        out,
        *extra,
    ]
    outcome = run(argv)
    assert outcome.status == 0, outcome.stderr
    return json.loads(out.read_text())["model"]


def test_column_map_reproduces_the_converted_table(exports, tmp_path):
    ours, theirs = exports
    reference = _identify(ours, tmp_path / "a.json")
    mapped = _identify(
        theirs,
        tmp_path / "b.json",
        "--columns",
        COLUMNS,
        "--scale",
        "current_A=1e-3",
        "--current-sign",
        "discharge-positive",
    )
    # the files differ in the last bit of the current (x -1000 then x 1e-3): the fits agree to
    # the optimiser's tolerance; a wrong sign or unit would change them by orders of magnitude
    assert mapped["tau1_s"] == pytest.approx(reference["tau1_s"], rel=1e-4)
    assert mapped["tau2_s"] == pytest.approx(reference["tau2_s"], rel=1e-4)
    assert np.ravel(mapped["ocv_V"]) == pytest.approx(np.ravel(reference["ocv_V"]), rel=1e-6)
    # the same through validate and estimate: the errors of the model on both files agree
    out_a, out_b = (
        run(
            [
                "battery",
                "validate",
                "--model",
                tmp_path / "a.json",
                "--data",
                f,
                "--json",
                "--soc-start",
                "0.8",
                *x,
            ]
        )
        for f, x in [
            (ours, []),
            (
                theirs,
                [
                    "--columns",
                    COLUMNS,
                    "--scale",
                    "current_A=mA",
                    "--current-sign",
                    "discharge-positive",
                ],
            ),
        ]
    )
    err_a = json.loads(out_a.stdout.splitlines()[-1])["files"][0]["nrmse"]
    err_b = json.loads(out_b.stdout.splitlines()[-1])["files"][0]["nrmse"]
    assert err_b == pytest.approx(err_a, rel=1e-6)


def test_the_export_without_the_map_names_what_it_found(exports):
    _, theirs = exports
    outcome = run_hostile(["battery", "validate", "--model", "x.json", "--data", theirs], [theirs])
    assert "--model x.json: no such file" in outcome.stderr
    argv = ["data", "check", theirs]
    out = run_hostile(argv, [theirs], allowed=(1,)).stdout
    assert "found ['Test_Time(s)', 'Current(mA)', 'Voltage(V)', 'Temperature(C)_1'" in out
    assert "--columns" in out


def test_a_wrong_sign_or_unit_is_caught_and_named(exports, tmp_path):
    _, theirs = exports
    base = [
        "battery",
        "identify",
        "--structure",
        "ecm2rc",
        "--data",
        theirs,
        "--capacity-Ah",
        "2",
        "--soc-start",
        "0.8",
        "--out",
        tmp_path / "m.json",
        "--columns",
        COLUMNS,
    ]
    no_scale = run_hostile(base, [theirs]).stderr
    assert "current_A" in no_scale and "mA" in no_scale
    no_sign = run_hostile([*base, "--scale", "current_A=mA"], [theirs]).stderr
    assert "--current-sign discharge-positive" in no_sign
    accepted = run([*base, "--scale", "current_A=mA", "--accept-implausible"])
    assert accepted.status == 0
    warnings = json.loads((tmp_path / "m.json").read_text())["input_warnings"]
    assert any("voltage falls when the current rises" in w for w in warnings)


@pytest.mark.parametrize(
    ("extra", "message"),
    [
        (["--columns", "time_s=Test_Time(s),current_A=Amps"], "names column(s) ['Amps']"),
        (["--columns", "time=Test_Time(s)"], "--columns: unknown column 'time'"),
        (["--columns", COLUMNS, "--scale", "current_A=mV"], "'mV' is not a unit of current_A"),
        (["--columns", COLUMNS, "--scale", "current_A=lots"], "neither a number nor a unit"),
    ],
)
def test_a_bad_map_is_one_clear_line(exports, tmp_path, extra, message):
    _, theirs = exports
    argv = [
        "battery",
        "identify",
        "--structure",
        "ecm2rc",
        "--data",
        theirs,
        "--capacity-Ah",
        "2",
        "--soc-start",
        "0.8",
        "--out",
        tmp_path / "m.json",
        *extra,
    ]
    assert message in run_hostile(argv, [theirs]).stderr


def test_missing_start_soc_and_capacity_name_their_options(exports, tmp_path, capsys):
    ours, _ = exports
    out = str(tmp_path / "m.json")
    base = ["battery", "identify", "--structure", "ecm2rc", "--data", str(ours), "--out", out]
    assert main(base) == 2
    assert "pass --capacity-Ah" in capsys.readouterr().err
    assert main([*base, "--capacity-Ah", "2"]) == 2
    assert "pass --soc-start" in capsys.readouterr().err
    with_soc = tmp_path / "with_soc.csv"
    corpus.cell_table().to_csv(with_soc, index=False)
    argv = [
        "battery",
        "identify",
        "--structure",
        "ecm2rc",
        "--data",
        str(with_soc),
        "--out",
        out,
        "--capacity-Ah",
        "2",
        "--soc-start",
        "0.5",
    ]
    assert main(argv) == 2
    assert "has a 'soc' column" in capsys.readouterr().err


def _small_cell(soc_start, n=6000, rest_s=30.0, seed=1):
    """A 0.1 Ah cell (linear OCV 3.3 + 0.7 SoC, R0 = 30 mOhm, one RC): pulses that sweep a
    wide SoC range in 10 minutes, after a rest of ``rest_s``."""
    rng = np.random.default_rng(seed)
    dt, capacity = 0.1, 0.1
    t = np.arange(n) * dt
    current = np.repeat(rng.uniform(-1.1, 0.2, n // 50 + 1), 50)[:n]
    current[t < rest_s] = 0.0
    soc = soc_start + np.concatenate([[0.0], np.cumsum(current[:-1] * dt)]) / (3600 * capacity)
    v_rc, a = np.zeros(n), np.exp(-dt / 20.0)
    for k in range(1, n):
        v_rc[k] = a * v_rc[k - 1] + (1 - a) * 0.02 * current[k - 1]
    voltage = 3.3 + 0.7 * soc + 0.03 * current + v_rc
    return pd.DataFrame(
        {
            "time_s": t,
            "current_A": current,
            "voltage_V": voltage,
            "temperature_degC": 25.0,
            "soc": soc,
        }
    )


def test_start_soc_from_the_rest_voltage(tmp_path):
    """A file that begins with a rest: its SoC read from the model's OCV matches the true one."""
    train = _small_cell(0.95)
    assert train.soc.min() < 0.4
    train.to_csv(tmp_path / "train.csv", index=False)
    model = tmp_path / "m.json"
    assert (
        run(
            [
                "battery",
                "identify",
                "--structure",
                "ecm2rc",
                "--data",
                tmp_path / "train.csv",
                "--capacity-Ah",
                "0.1",
                "--out",
                model,
            ]
        ).status
        == 0
    )
    later = _small_cell(0.6, n=1500, seed=2).drop(columns="soc")
    path = tmp_path / "later.csv"
    later.to_csv(path, index=False)
    outcome = run(
        [
            "battery",
            "estimate",
            "--model",
            model,
            "--data",
            path,
            "--method",
            "coulomb",
            "--initial-soc",
            "0.6",
            "--soc-start",
            "rest",
            "--json",
        ]
    )
    assert outcome.status == 0, outcome.stderr
    note = json.loads(outcome.stdout.splitlines()[-1])["file"]
    assert note["soc_start"] == pytest.approx(0.6, abs=0.02)
    _small_cell(0.6, n=1500, rest_s=0.0).drop(columns="soc").to_csv(path, index=False)
    refused = run_hostile(
        ["battery", "validate", "--model", model, "--data", path, "--soc-start", "rest"], [path]
    )
    assert "does not begin with a rest" in refused.stderr
    no_model = run_hostile(
        [
            "battery",
            "identify",
            "--structure",
            "ecm2rc",
            "--data",
            path,
            "--capacity-Ah",
            "0.1",
            "--soc-start",
            "rest",
            "--out",
            tmp_path / "x.json",
        ],
        [path],
    )
    assert "needs a model" in no_model.stderr
