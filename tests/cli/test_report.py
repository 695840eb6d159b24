"""``nrmm report``: the comparison table against the summaries it reads, and its error paths."""

import json

import pandas as pd
import pytest

from nrmm.cli.main import main
from nrmm.reporting.report import COMPARED, build_report


def _folder(path, **values):
    path.mkdir()
    summary = {k: 1.0 for k in COMPARED} | {"strategy": "x", "delta_soc": 0.0} | values
    (path / "summary.json").write_text(json.dumps(summary))
    return path


def test_changes_are_relative_to_the_first_folder(tmp_path):
    a = _folder(tmp_path / "a", fuel_g=200.0, soot_g=0.4)
    b = _folder(tmp_path / "b", fuel_g=150.0, soot_g=0.5, delta_soc=-0.01)
    out = build_report([a, b], tmp_path / "report", labels=["conv", "hyb"])
    rows = {r["label"]: r for r in out["runs"]}
    assert rows["conv"]["fuel_g_change"] == 0.0
    assert rows["hyb"]["fuel_g_change"] == pytest.approx(150 / 200 - 1)
    assert rows["hyb"]["soot_g_change"] == pytest.approx(0.5 / 0.4 - 1)
    assert out["without_trajectory"] == ["conv", "hyb"] and out["figures"] == []
    csv = pd.read_csv(tmp_path / "report" / "comparison.csv")
    assert list(csv["fuel_g"]) == [200.0, 150.0]
    page = (tmp_path / "report" / "index.html").read_text()
    assert "-25.0 %" in page and "+25.0 %" in page


@pytest.mark.slow
def test_end_to_end_on_two_simulations(tmp_path, capsys):
    """Two conventional runs that differ only in the soot transient gain: fuel is the same,
    soot differs, and the report's numbers are the runs' own summaries."""
    runs = []
    for k_tr in ("1", "2"):
        out = tmp_path / f"k{k_tr}"
        argv = ["simulate", "--cycle", "reference-1", "--soot-k-tr", k_tr, "--out", str(out)]
        assert main(argv) == 0
        runs.append(out)
    capsys.readouterr()
    assert main(["report", *map(str, runs), "--out", str(tmp_path / "rep"), "--json"]) == 0
    payload = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    second = json.loads((runs[1] / "summary.json").read_text())
    row = payload["runs"][1]
    assert row["fuel_g"] == pytest.approx(second["fuel_g"])
    assert row["fuel_g_change"] == pytest.approx(0.0, abs=1e-12)
    assert row["soot_g_change"] > 0.0
    for name in ("index.html", "time_series.png", "bsfc.png"):
        assert (tmp_path / "rep" / name).stat().st_size > 0


def test_errors_name_the_file(tmp_path, capsys):
    assert main(["report", str(tmp_path / "none"), "--out", str(tmp_path / "r")]) == 2
    assert "none/summary.json: missing" in capsys.readouterr().err
    bad = tmp_path / "bad"
    bad.mkdir()
    (bad / "summary.json").write_text('{"fuel_g": "lots"}')
    assert main(["report", str(bad), "--out", str(tmp_path / "r")]) == 2
    assert "bad/summary.json: fields ['fuel_g', 'fuel_l'" in capsys.readouterr().err
    a = _folder(tmp_path / "a")
    with pytest.raises(ValueError, match="labels: expected 1"):
        build_report([a], tmp_path / "r", labels=["x", "y"])
    with pytest.raises(ValueError, match="distinct labels"):
        build_report([a, a], tmp_path / "r")


def test_a_stalled_run_is_marked_and_never_a_saving(tmp_path, capsys):
    base = _folder(tmp_path / "base", fuel_g=200.0)
    stalled = _folder(tmp_path / "stalled", fuel_g=6.0, stalled=True, stall_time_s=0.9)
    out = build_report([base, stalled], tmp_path / "rep")
    row = {r["label"]: r for r in out["runs"]}["stalled"]
    assert row["stalled"] is True and row["fuel_g_change"] is None
    assert out["stalled"] == ["stalled"]
    csv = pd.read_csv(tmp_path / "rep" / "comparison.csv")
    assert csv["fuel_g_change"].isna().tolist() == [False, True]
    page = (tmp_path / "rep" / "index.html").read_text()
    assert "Stalled: stalled" in page and "-97.0 %" not in page
    assert main(["report", str(base), str(stalled), "--out", str(tmp_path / "rep2")]) == 0
    text = capsys.readouterr().out
    assert "stalled: STALLED (engine died at t = 0.90 s)" in text and "-97" not in text
