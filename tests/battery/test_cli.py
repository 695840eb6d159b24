"""``nrmm battery identify`` and ``nrmm battery validate`` on a synthetic table and a .mat file."""

from __future__ import annotations

import json

import pytest

from nrmm.cli.main import main
from nrmm.signals import write_parquet

from ..conftest import PANASONIC_EXCERPTS
from .conftest import synthetic_cell


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    root = tmp_path_factory.mktemp("battery-cli")
    train, check = root / "train.parquet", root / "check.parquet"
    write_parquet(synthetic_cell(duration_s=3000.0), train)
    write_parquet(synthetic_cell(duration_s=1500.0, seed=4), check)
    return root, train, check


def _last_json(capsys):
    return json.loads(capsys.readouterr().out.strip().splitlines()[-1])


@pytest.mark.slow
@pytest.mark.parametrize("structure", ["gamma5", "ecm2rc"])
def test_identify_then_validate(files, capsys, structure):
    root, train, check = files
    out = root / f"{structure}.json"
    args = [
        "battery",
        "identify",
        "--structure",
        structure,
        "--data",
        str(train),
        "--out",
        str(out),
        "--json",
    ]
    if structure == "gamma5":
        args += ["--n-local-models", "8", "--relaxation-time-constant", "10"]
    assert main(args) == 0
    summary = _last_json(capsys)
    assert summary["ok"] and summary["kind"] in ("lmn", "ecm2rc")
    assert summary["capacity_Ah"] == 2.0 and summary["dt_s"] == 0.1
    plot = root / f"{structure}.png"
    assert (
        main(
            [
                "battery",
                "validate",
                "--model",
                str(out),
                "--data",
                str(check),
                "--plot",
                str(plot),
                "--json",
            ]
        )
        == 0
    )
    result = _last_json(capsys)
    (row,) = result["files"]
    assert set(row) >= {"mse", "nrmse", "max_abs", "mean_abs"}
    assert row["mean_abs"] < 0.02
    assert plot.stat().st_size > 0


@pytest.mark.slow
def test_identify_reads_panasonic_mat(tmp_path, capsys):
    mat = PANASONIC_EXCERPTS / "25degC_NN_head.mat"
    out = tmp_path / "pan.json"
    assert (
        main(
            [
                "battery",
                "identify",
                "--structure",
                "ecm2rc",
                "--data",
                str(mat),
                "--out",
                str(out),
                "--capacity-Ah",
                "2.79",
                "--current-delay",
                "1",
                "--json",
            ]
        )
        == 0
    )
    summary = _last_json(capsys)
    assert summary["files"][0]["resampled_to_dt_s"] == 0.1
    assert main(["battery", "validate", "--model", str(out), "--data", str(mat)]) == 0
    assert "NRMSE" in capsys.readouterr().out


def test_bad_input_fails_with_a_message(files, tmp_path, capsys):
    _, train, _ = files
    bad = tmp_path / "bad.json"
    bad.write_text("{}")
    assert main(["battery", "validate", "--model", str(bad), "--data", str(train), "--json"]) == 2
    assert "expected format" in _last_json(capsys)["error"]
    assert (
        main(
            [
                "battery",
                "identify",
                "--structure",
                "gamma4",
                "--data",
                str(train),
                "--out",
                str(tmp_path / "m.json"),
                "--current-delay",
                "1",
            ]
        )
        == 2
    )


@pytest.mark.slow
def test_identify_refuses_a_negative_rest_keep(files, capsys):
    root, train, _ = files
    args = ["battery", "identify", "--structure", "gamma5", "--data", str(train)]
    args += ["--out", str(root / "never.json"), "--rest-keep", "-5", "--json"]
    assert main(args) != 0
    summary = _last_json(capsys)
    assert not summary["ok"] and "--rest-keep" in summary["error"]
    assert not (root / "never.json").exists()


@pytest.mark.slow
def test_identify_takes_an_ocv_curve_file_for_a_structure_that_reads_one(files, capsys):
    from nrmm.battery.models.io import load_model
    from nrmm.battery.models.ocv_curve import write_ocv_curve

    root, train, _ = files
    curve = root / "curve.csv"
    write_ocv_curve(curve, ((0.0, 0.5, 1.0), (3.0, 3.5, 4.1)), source="a test curve")
    base = ["battery", "identify", "--data", str(train), "--n-local-models", "4", "--json"]
    out = root / "on_curve.json"
    args = [*base, "--structure", "panasonic18650pf", "--ocv-curve", str(curve), "--out", str(out)]
    assert main(args) == 0
    assert load_model(out).structure_.ocv_curve == ((0.0, 0.5, 1.0), (3.0, 3.5, 4.1))
    refused = [*base, "--structure", "gamma5", "--ocv-curve", str(curve), "--out", str(out)]
    assert main(refused) == 2
    assert "--ocv-curve: structure gamma5 does not read an OCV curve" in _last_json(capsys)["error"]
