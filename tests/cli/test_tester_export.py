"""Tester exports straight into the battery commands: column map, units, sign, start SoC."""

from __future__ import annotations

import json

import numpy as np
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
