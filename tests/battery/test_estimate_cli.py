"""``nrmm battery estimate`` through its parser (the hook into ``nrmm battery`` is one line)."""

from __future__ import annotations

import argparse
import json

import numpy as np
import pytest

from nrmm.battery.estimation.runs import estimate_records, make_estimator, soc_errors
from nrmm.battery.models.cell import LmnCellModel
from nrmm.battery.models.io import save_model
from nrmm.cli.battery_estimate import add_estimate_parser

from .conftest import synthetic_cell
from .test_observers import STRUCTURE


@pytest.fixture(scope="module")
def files(tmp_path_factory, cell_table):
    root = tmp_path_factory.mktemp("estimate")
    model = save_model(LmnCellModel(STRUCTURE).fit(cell_table), root / "cell.json")
    data = root / "check.csv"
    synthetic_cell(seed=2, duration_s=1500.0).to_csv(data, index=False)
    return model, data


def _run(argv):
    parser = argparse.ArgumentParser(prog="nrmm battery")
    add_estimate_parser(parser.add_subparsers(dest="cmd"))
    args = parser.parse_args(argv)
    return args.func(args)


@pytest.mark.slow
@pytest.mark.parametrize("method", ["fuzzy", "coulomb"])
def test_estimate_reports_json_with_errors(files, capsys, method, tmp_path):
    model, data = files
    out = tmp_path / "soc.csv"
    argv = ["estimate", "--model", str(model), "--data", str(data), "--initial-soc", "0.3"]
    status = _run([*argv, "--method", method, "--capacity-Ah", "2.0", "--out", str(out), "--json"])
    assert status == 0
    payload = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert payload["ok"] and payload["method"] == method and out.exists()
    if method == "fuzzy":
        assert payload["errors"]["converged"]
        assert payload["errors"]["max_abs_after_convergence"] < 0.02
    else:
        assert payload["errors"]["final_error"] == pytest.approx(-0.5, abs=0.01)


@pytest.mark.slow
def test_estimate_fails_cleanly_on_a_method_the_model_cannot_serve(files, capsys):
    model, data = files
    status = _run(["estimate", "--model", str(model), "--data", str(data), "--method", "ekf"])
    assert status == 2
    assert "ecm2rc" in capsys.readouterr().err


def test_soc_errors_convergence_time():
    import pandas as pd

    t = np.arange(100.0)
    ref = np.full(100, 0.5)
    est = np.where(t < 30, 0.0, 0.51)
    frame = pd.DataFrame({"time_s": t, "soc": est, "soc_reference": ref, "flags": 0})
    e = soc_errors(frame)
    assert e["convergence_time_s"] == 30.0
    assert e["max_abs_after_convergence"] == pytest.approx(0.01)
    with pytest.raises(ValueError, match="method"):
        make_estimator(None, "magic")
    with pytest.raises(ValueError, match="at least one record"):
        estimate_records(None, [], 0.5)


def test_estimate_is_a_subcommand_of_nrmm_battery(files, capsys):
    from nrmm.cli.main import main

    model, data = files
    status = main(["battery", "estimate", "--model", str(model), "--data", str(data),
                   "--method", "coulomb", "--initial-soc", "0.8", "--json"])  # fmt: skip
    assert status == 0
    assert json.loads(capsys.readouterr().out.strip().splitlines()[-1])["method"] == "coulomb"
