"""The charge efficiency η of the models' coulomb counting: given, stated by the tables, or 0.99.

The synthetic cell of ``conftest`` counts its ``soc`` at η = 1 and holds exactly in the
one-local-model ``LOCAL_ECM`` network, so the counted SoC decides whether the free run is exact.
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from nrmm.battery.models.cell import LmnCellModel, record_coulombic_efficiency
from nrmm.battery.models.ecm import Ecm2RcModel
from nrmm.battery.models.io import load_model, save_model
from nrmm.cli.main import main
from nrmm.lab.procedure import CapacityCheck
from nrmm.signals import write_parquet

from .conftest import LOCAL_ECM, synthetic_cell


def _table(eta=None, seed=0):
    table = synthetic_cell(duration_s=500.0, seed=seed)
    if eta is not None:
        table.attrs["coulombic_efficiency"] = eta
    return table


def _fit(table, **kwargs):
    return LmnCellModel(LOCAL_ECM, refine_iterations=0, regularization=0.0, **kwargs).fit(table)


def test_the_stated_efficiency_is_used_and_makes_the_free_run_exact():
    stated = _table(eta=1.0)
    model = _fit(stated)
    assert model.coulombic_efficiency_ == 1.0
    exact = np.max(np.abs(model.simulate(stated) - stated["voltage_V"].to_numpy()))
    unstated = _table()
    default = _fit(unstated)
    assert default.coulombic_efficiency_ == 0.99  # eq. 4.19
    drifted = np.max(np.abs(default.simulate(unstated) - unstated["voltage_V"].to_numpy()))
    assert exact < 1e-7
    assert drifted > 100 * exact  # the counted SoC drifts from the cell's at 0.99


def test_a_given_efficiency_overrides_the_tables():
    assert _fit(_table(eta=1.0), coulombic_efficiency=0.98).coulombic_efficiency_ == 0.98


def test_the_efficiency_survives_the_model_file(tmp_path):
    model = _fit(_table(eta=1.0))
    path = save_model(model, tmp_path / "cell.json")
    assert json.loads(path.read_text())["model"]["coulombic_efficiency"] == 1.0
    assert load_model(path).coulombic_efficiency_ == 1.0


def test_the_ecm_reads_the_tables_too():
    ecm = Ecm2RcModel().fit(_table(eta=1.0))
    assert ecm.coulombic_efficiency_ == 1.0
    assert Ecm2RcModel.from_parameters(ecm.parameters()).coulombic_efficiency_ == 1.0


def test_tables_that_disagree_or_state_nonsense_are_refused():
    with pytest.raises(ValueError, match="different values"):
        record_coulombic_efficiency([_table(eta=1.0), _table(eta=0.99, seed=1)])
    with pytest.raises(ValueError, match="0 < η <= 1"):
        record_coulombic_efficiency([_table(eta=1.2)])
    assert record_coulombic_efficiency([_table()]) == 0.99


def test_the_capacity_check_states_at_most_one():
    check = CapacityCheck(4.3, (4.0, 1.0), (4.1, 4.3), (1.0000004, 0.9999998))
    assert check.coulombic_efficiency == 1.0
    check = CapacityCheck(4.3, (4.0, 1.0), (4.1, 4.3), (0.99, 0.98))
    assert check.coulombic_efficiency == pytest.approx(0.985)


def test_the_cli_refuses_an_efficiency_out_of_range(tmp_path, capsys):
    data = tmp_path / "train.parquet"
    write_parquet(_table(), data)
    args = ["battery", "identify", "--structure", "ecm2rc", "--data", str(data),
            "--out", str(tmp_path / "m.json"), "--coulombic-efficiency", "1.5"]  # fmt: skip
    assert main(args) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--coulombic-efficiency" in err[0] and "1.5" in err[0]
    assert not (tmp_path / "m.json").exists()
