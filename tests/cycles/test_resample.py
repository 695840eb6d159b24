"""Resampling a logged duty cycle: energy conserved, uniform 10 ms grid, clear refusals."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from nrmm.cycles import validate_duty_cycle
from nrmm.cycles.resample import resample_duty_cycle


def _log(dt_s: float = 0.1, duration_s: float = 30.0, seed: int = 0) -> pd.DataFrame:
    rng = np.random.default_rng(seed)
    t = np.arange(0.0, duration_s + 1e-9, dt_s) + 1.7  # a logger's clock does not start at 0
    return pd.DataFrame({
        "time_s": t,
        "load_power_W": rng.uniform(0.0, 150e3, t.size),
        "accelerator": rng.uniform(0.0, 1.0, t.size),
    })  # fmt: skip


def test_a_10_hz_log_becomes_a_valid_10_ms_cycle_with_its_load_energy():
    log = _log()
    out = resample_duty_cycle(log)
    validate_duty_cycle(out)  # the closed loop's own check
    assert out["time_s"].iloc[0] == 0.0 and out["time_s"].iloc[-1] == pytest.approx(30.0)
    # energy of the log under zero-order hold over (t0, t_end] vs the resampled one
    t, p = log["time_s"].to_numpy(), log["load_power_W"].to_numpy()
    logged = float(np.sum(p[1:] * np.diff(t)))
    resampled = float(out["load_power_W"].to_numpy()[1:].sum() * 0.01)
    assert resampled == pytest.approx(logged, rel=1e-9)
    # the accelerator is interpolated linearly: at a logged instant it equals the log
    k = 57
    row = out.index[np.isclose(out["time_s"], t[k] - t[0])][0]
    assert out.loc[row, "accelerator"] == pytest.approx(log["accelerator"].iloc[k])


def test_irregular_logs_and_labels():
    log = _log(dt_s=0.2).drop(index=[5, 6, 40]).reset_index(drop=True)
    log["cycle_index"] = np.arange(len(log)) // 20
    out = resample_duty_cycle(log)
    assert set(out["cycle_index"]) == set(log["cycle_index"])
    assert np.all(np.diff(out["cycle_index"]) >= 0)


@pytest.mark.parametrize(
    ("change", "message"),
    [
        (lambda f: f.drop(columns="load_power_W"), "load_power_W"),
        (lambda f: f.assign(time_s=f["time_s"][::-1].to_numpy()), "time_s"),
        (
            lambda f: f.assign(time_s=np.where(f.index > 50, f["time_s"] + 100, f["time_s"])),
            "gap",
        ),
    ],
)
def test_bad_logs_are_refused_naming_the_column(change, message):
    with pytest.raises(ValueError, match=message):
        resample_duty_cycle(change(_log()), source="log.csv")
    with pytest.raises(ValueError, match="dt_s"):
        resample_duty_cycle(_log(), dt_s=0.0)
    with pytest.raises(ValueError, match="max_gap_s"):
        resample_duty_cycle(_log(), max_gap_s=-1.0)


@pytest.mark.slow
def test_cli_resample_and_simulate_resample_agree(tmp_path, capsys):
    import json

    from nrmm.cli.main import main

    log = _log(duration_s=8.0)
    log["load_power_W"] = np.clip(log["load_power_W"], 0.0, 90e3)
    src = tmp_path / "log_10hz.csv"
    log.to_csv(src, index=False)
    before = src.read_bytes()
    out = tmp_path / "cycle.parquet"
    assert main(["cycles", "resample", str(src), "--out", str(out), "--json"]) == 0
    assert json.loads(capsys.readouterr().out.splitlines()[-1])["n_samples"] == 801
    assert src.read_bytes() == before
    # simulate refuses the raw log, takes it with --resample, and equals the resampled file
    assert main(["simulate", "--cycle", str(src), "--out", str(tmp_path / "raw")]) == 2
    capsys.readouterr()
    fuel = []
    for cycle, extra in ((src, ["--resample"]), (out, [])):
        folder = tmp_path / f"run_{cycle.stem}"
        args = ["simulate", "--cycle", str(cycle), "--out", str(folder), "--json", *extra]
        assert main(args) == 0
        fuel.append(json.loads(capsys.readouterr().out.splitlines()[-1])["fuel_g"])
    assert fuel[0] == pytest.approx(fuel[1], rel=1e-12)
