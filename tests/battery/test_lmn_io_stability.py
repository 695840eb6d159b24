"""Model files of version 2: old LMN files refused (refit), the stability bound stored, a file that
violates it warns on load, and `battery validate` reports the margin."""

from __future__ import annotations

import json

import numpy as np
import pandas as pd
import pytest

from nrmm.battery.models.cell import LmnCellModel
from nrmm.battery.models.io import VERSION, load_model, model_to_dict, save_model
from nrmm.battery.models.lmn import InputTerm, LocalModelNetwork
from nrmm.battery.models.structures import LmnStructure, PartitionTerm
from nrmm.cli.main import main

STRUCTURE = LmnStructure(
    "tiny",
    inputs=(InputTerm("soc_counted", 0), InputTerm("current_A", 1)),
    partitions=(PartitionTerm("soc_counted", 0.6),),
    output_order=2,
    n_local_models=2,
)


def _model(theta, bound=0.99):
    net = LocalModelNetwork(
        STRUCTURE.inputs,
        ["soc_counted"],
        [0.6],
        2,
        {"voltage_V": (3.0, 4.2), "soc_counted": (0.0, 1.0), "current_A": (-5.0, 5.0)},
        np.array([[0.0], [0.5]]),
        np.array([[0.5], [1.0]]),
        np.asarray(theta, float),
        0.1,
    )
    return LmnCellModel.from_parts(
        net, STRUCTURE, 2.0, None, 0.99, extra={"stability_bound": bound}
    )


STABLE = [[0.5, 0.3, 0.1, 0.02, -0.01, 0.05], [0.4, -0.2, 0.2, 0.01, 0.0, 0.1]]


def test_round_trip_keeps_the_bound_and_the_outputs(tmp_path):
    model = _model(STABLE)
    path = save_model(model, tmp_path / "m.json")
    data = json.loads(path.read_text())
    assert data["version"] == VERSION == 2
    loaded = load_model(path)
    assert loaded.stability_bound_ == 0.99
    frame = pd.DataFrame(
        {
            "time_s": np.arange(200) * 0.1,
            "current_A": np.sin(np.arange(200) / 7.0),
            "voltage_V": np.full(200, 3.7),
            "soc": np.full(200, 0.5),
        }
    )
    np.testing.assert_array_equal(loaded.simulate(frame), model.simulate(frame))


def test_version_1_lmn_file_is_refused_with_refit(tmp_path):
    data = model_to_dict(_model(STABLE))
    data["version"] = 1
    path = tmp_path / "old.json"
    path.write_text(json.dumps(data))
    with pytest.raises(
        ValueError, match=r"version 1.*refit the model with `nrmm battery identify`"
    ):
        load_model(path)


def test_loading_a_file_that_violates_its_bound_warns(tmp_path):
    unstable = [row[:] for row in STABLE]
    unstable[1][0] = 0.95  # Σ|a| = 1.15 > 0.99
    path = save_model(_model(unstable), tmp_path / "bad.json")
    with pytest.warns(UserWarning, match=r"violates the stored stability bound.*by 0\.16"):
        load_model(path)


def test_validate_reports_the_bound_margin(tmp_path, capsys):
    model_path = save_model(_model(STABLE), tmp_path / "m.json")
    n = 300
    table = pd.DataFrame(
        {
            "time_s": np.arange(n) * 0.1,
            "current_A": np.where(np.arange(n) % 50 < 25, -1.0, 0.5),
            "voltage_V": 3.7 + 0.01 * np.sin(np.arange(n) / 9.0),
            "temperature_degC": np.full(n, 25.0),
            "soc": np.full(n, 0.5),
        }
    )
    data_path = tmp_path / "check.csv"
    table.to_csv(data_path, index=False)
    status = main(
        ["battery", "validate", "--model", str(model_path), "--data", str(data_path), "--json"]
    )
    out = capsys.readouterr().out
    assert status == 0, out
    payload = json.loads(out.strip().splitlines()[-1])
    # largest Σ|a| is 0.8 (first local model): margin 0.99 - 0.8
    assert payload["stability"]["max_l1"] == pytest.approx(0.8)
    assert payload["stability"]["margin"] == pytest.approx(0.19)
    assert main(["battery", "validate", "--model", str(model_path), "--data", str(data_path)]) == 0
    assert "stability bound Σ|a| <= 0.99: margin 0.19" in capsys.readouterr().out
