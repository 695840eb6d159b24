"""``nrmm demo``: the report end to end on a shortened configuration, and its comparison rows."""

from __future__ import annotations

import argparse
import functools
import json
import math
from html.parser import HTMLParser
from types import SimpleNamespace

import pytest

from nrmm.reporting.demo_machine import comparison_rows

STRATEGIES = ["conventional", "hybrid-rule", "hybrid-mpc", "ecms", "dp"]


class _Page(HTMLParser):
    """The tables (rows of cell texts), the image sources and the table containers of a page."""

    def __init__(self) -> None:
        super().__init__()
        self.tables: list[list[list[str]]] = []
        self.images: list[str] = []
        self.unwrapped_tables = 0
        self._divs: list[str] = []
        self._cell: list[str] | None = None

    def handle_starttag(self, tag, attrs):
        a = dict(attrs)
        if tag == "div":
            self._divs.append(a.get("class") or "")
        elif tag == "table":
            self.tables.append([])
            if "table-wrap" not in self._divs:
                self.unwrapped_tables += 1
        elif tag == "tr":
            self.tables[-1].append([])
        elif tag in ("td", "th"):
            self._cell = []
        elif tag == "img":
            self.images.append(a["src"])

    def handle_endtag(self, tag):
        if tag == "div":
            self._divs.pop()
        elif tag in ("td", "th") and self._cell is not None:
            self.tables[-1][-1].append("".join(self._cell).strip())
            self._cell = None

    def handle_data(self, data):
        if self._cell is not None:
            self._cell.append(data)


def _run_cli(argv):
    from nrmm.cli import demo_cmd
    from nrmm.cli.common import command

    parser = argparse.ArgumentParser(prog="nrmm")
    demo_cmd.add_parser(parser.add_subparsers(dest="command"))
    args = parser.parse_args(argv)
    return command(args.func)(args)


@pytest.mark.slow
def test_demo_writes_a_complete_report(tmp_path, lab_cache, check, monkeypatch, capsys):
    import nrmm.reporting.demo as demo

    monkeypatch.setenv("NRMM_CACHE", str(lab_cache.root))
    short = functools.partial(
        demo.run_demo_report,
        train_seconds=60.0,
        validation_seconds=60.0,
        n_repeats=1,
        cycle_seconds=12.0,
    )
    monkeypatch.setattr(demo, "run_demo_report", short)
    folder = tmp_path / "demo"
    assert _run_cli(["demo", "--out", str(folder), "--json"]) == 0
    captured = capsys.readouterr()
    printed = json.loads(captured.out.strip().splitlines()[-1])
    summary = json.loads((folder / "summary.json").read_text())
    assert printed == summary
    for part in ("bench:", "cell models:", "SoC estimation", "machine:", "report written"):
        assert f"demo: {part}" in captured.err, part
    assert summary["cell"]["bench"]["capacity_Ah"] == check.capacity_Ah

    page = _Page()
    page.feed((folder / "index.html").read_text())
    assert page.unwrapped_tables == 0  # every table scrolls inside its container
    assert "img{max-width:100%" in (folder / "index.html").read_text()
    assert len(page.images) == 5
    for name in page.images:
        assert (folder / name).stat().st_size > 0, name

    # the comparison table: every strategy, SoC-corrected fuel = fuel - λ ΔSoC from its cells
    machine = summary["machine"]
    lam = machine["soc_value_g"]
    table = next(t for t in page.tables if t[0][0] == "strategy")
    header, rows = table[0], table[1:]
    assert [r[0] for r in rows] == STRATEGIES
    col = {name: header.index(name) for name in ("fuel g", "fuel at ΔSoC = 0 g", "ΔSoC %")}
    for row in rows:
        fuel, corrected = float(row[col["fuel g"]]), float(row[col["fuel at ΔSoC = 0 g"]])
        cell = row[col["ΔSoC %"]]
        delta = 0.0 if cell == "–" else float(cell) / 100.0
        # the cells are rounded: fuel to 0.01 g, ΔSoC to 0.001 %-points (λ · 1e-5 g)
        assert corrected == pytest.approx(fuel - lam * delta, abs=0.011 + lam * 1e-5), row[0]
    for row in machine["rows"]:
        delta = row["delta_soc"] or 0.0
        assert row["fuel_corrected_g"] == pytest.approx(row["fuel_g"] - lam * delta, rel=1e-12)
    # the hybrids with the shipped BMS (the fuzzy observer), the DP's offline plan without one
    assert [r["soc_source"] for r in machine["rows"]] == ["true", *["fuzzy"] * 3, "true"]
    assert not any(r["stalled"] for r in machine["rows"])

    models = summary["cell"]["models"]["validation"]
    assert set(models) == {"lmn", "ecm2rc"} and all(0 < m["nrmse"] < 1 for m in models.values())
    estimators = summary["cell"]["estimation"]["estimators"]
    assert set(estimators) == {"fuzzy", "ekf"}
    for result in estimators.values():  # the tuning is one of the candidates
        assert result["tuning"] in result["tuning_candidates"]


def _result(fuel_g, delta_soc, stalled=False, estimated=True):
    summary = {
        "fuel_g": fuel_g, "co_g": 1.0, "hc_g": 0.5, "nox_g": 20.0, "soot_g": 0.3,
        "mean_speed_rpm": 1200.0, "eec_share": 0.2, "delta_soc": delta_soc,
        "stalled": stalled, "realtime_factor": 50.0,
    }  # fmt: skip
    if estimated:  # what the runner adds with a BMS in the loop
        summary.update(soc_estimation_rmse=0.001, soc_source="fuzzy")
    return SimpleNamespace(summary=summary)


def test_comparison_rows_correct_fuel_to_equal_charge_and_compare_with_the_first():
    results = {
        "conventional": _result(200.0, math.nan, estimated=False),
        "hybrid": _result(180.0, -0.01),
        "dp": _result(170.0, 0.02, estimated=False),
    }
    rows = comparison_rows(results, soc_value_g=1000.0)
    assert [r["strategy"] for r in rows] == ["conventional", "hybrid", "dp"]
    assert rows[0]["fuel_corrected_g"] == 200.0 and rows[0]["delta_soc"] is None
    assert rows[1]["fuel_corrected_g"] == pytest.approx(190.0)  # 180 + 1000 · 0.01
    assert rows[2]["fuel_corrected_g"] == pytest.approx(150.0)
    assert rows[1]["fuel_corrected_g_change"] == pytest.approx(-0.05)
    assert rows[2]["fuel_g_change"] == pytest.approx(-0.15)
    assert [r["soc_source"] for r in rows] == ["true", "fuzzy", "true"]


def test_a_stalled_run_has_no_changes():
    results = {
        "conventional": _result(200.0, math.nan, estimated=False),
        "hybrid": _result(50.0, 0.0, stalled=True),
    }
    rows = comparison_rows(results, soc_value_g=1000.0)
    assert rows[1]["fuel_g_change"] is None and rows[1]["soot_g_change"] is None
    assert rows[0]["fuel_g_change"] == 0.0


def test_the_demo_refuses_bad_settings_before_any_work(tmp_path):
    from nrmm.reporting.demo import run_demo_report

    with pytest.raises(ValueError, match="train_seconds"):
        run_demo_report(tmp_path / "d", train_seconds=-1.0)
    with pytest.raises(ValueError, match="n_repeats"):
        run_demo_report(tmp_path / "d", n_repeats=0)
    assert not (tmp_path / "d").exists()
