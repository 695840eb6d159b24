import json

import numpy as np
import pandas as pd
import pytest

from nrmm.cli.main import main
from nrmm.signals.io import read_parquet_table


@pytest.mark.slow
def test_lab_run_applies_a_profile_file(tmp_path, lab_cache, check, capsys):
    profile = tmp_path / "profile.csv"
    pd.DataFrame(
        {"time_s": 0.01 * np.arange(300), "current_A": np.repeat([0.0, -20.0, 10.0], 100)}
    ).to_csv(profile, index=False)
    out = tmp_path / "meas.parquet"
    status = main(
        [
            "lab",
            "run",
            "--signal",
            str(profile),
            "--initial-soc",
            "0.6",
            "--cache",
            str(lab_cache.root),
            "--out",
            str(out),
            "--json",
        ]
    )
    payload = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert status == 0 and payload["ok"]
    table = read_parquet_table(out)
    assert len(table) == 300 and table.soc.iloc[0] == pytest.approx(0.6, abs=1e-3)
    assert table.current_A.iloc[150] == pytest.approx(-20.0, abs=0.2)


def test_lab_run_refuses_a_non_uniform_profile(tmp_path, capsys):
    profile = tmp_path / "bad.csv"
    pd.DataFrame({"time_s": [0.0, 0.01, 0.03], "current_A": [0.0, 1.0, 2.0]}).to_csv(
        profile, index=False
    )
    status = main(["lab", "run", "--signal", str(profile), "--out", str(tmp_path / "x.parquet")])
    assert status == 2
    assert "uniform steps" in capsys.readouterr().err
    assert not (tmp_path / "x.parquet").exists()


def _profile(path, **columns):
    frame = pd.DataFrame({"time_s": 0.01 * np.arange(4), "current_A": [0.0, -1.0, -1.0, 0.0]})
    frame.assign(**columns).to_csv(path, index=False)
    return str(path)


def test_a_profile_starts_at_its_planned_soc_unless_told_otherwise(tmp_path):
    from nrmm.cli.lab_cmd import DEFAULT_INITIAL_SOC, read_profile

    planned = _profile(tmp_path / "planned.csv", soc_planned=[0.3, 0.3, 0.29, 0.29])
    assert read_profile(planned).initial_soc == 0.3
    assert read_profile(planned, 0.7).initial_soc == 0.7  # --initial-soc wins
    plain = _profile(tmp_path / "plain.csv")
    assert read_profile(plain).initial_soc == DEFAULT_INITIAL_SOC


def test_a_planned_soc_outside_0_1_names_the_file_and_column(tmp_path):
    from nrmm.cli.lab_cmd import read_profile

    bad = _profile(tmp_path / "bad.csv", soc_planned=[1.4, 1.4, 1.4, 1.4])
    with pytest.raises(ValueError, match=r"bad\.csv: column 'soc_planned' starts at 1\.4"):
        read_profile(bad)
