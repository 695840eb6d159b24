import json

import pytest

from nrmm.cli.main import main
from tests.conftest import PANASONIC_EXCERPTS


@pytest.mark.slow
def test_data_check_usable_file_exits_zero_with_json_last(capsys):
    status = main(["data", "check", str(PANASONIC_EXCERPTS / "25degC_NN_head.mat"), "--json"])
    lines = capsys.readouterr().out.strip().splitlines()
    assert status == 0
    payload = json.loads(lines[-1])
    assert payload["ok"] is True
    (summary,) = payload["files"].values()
    assert summary["soc_span"][1] == 1.0 and summary["capacity_Ah"] == 2.9


def test_data_check_reports_the_error_and_exits_nonzero(tmp_path, simple_table, capsys):
    bad = tmp_path / "mv.csv"
    simple_table.assign(voltage_V=simple_table.voltage_V * 1000).to_csv(bad, index=False)
    good = tmp_path / "ok.csv"
    simple_table.to_csv(good, index=False)
    status = main(["data", "check", str(good), str(bad)])
    out = capsys.readouterr().out
    assert status == 1
    assert "ok.csv: usable" in out
    assert "mv.csv: NOT usable" in out and "column 'voltage_V' row 0" in out


def test_data_check_reads_a_duty_cycle(tmp_path, capsys):
    import numpy as np
    import pandas as pd

    path = tmp_path / "cycle.csv"
    t = 0.01 * np.arange(500)
    pd.DataFrame({"time_s": t, "load_power_W": 50e3 + 0.0 * t}).to_csv(path, index=False)
    status = main(["data", "check", str(path), "--json"])
    payload = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert status == 0
    assert payload["files"][str(path)]["kind"] == "duty-cycle"
    assert payload["files"][str(path)]["mean_load_power_W"] == 50e3
