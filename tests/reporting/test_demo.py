import json

import pytest

from nrmm.reporting.demo import run_demo_report


@pytest.mark.slow
def test_demo_writes_a_complete_report(tmp_path, lab_cache, check, monkeypatch):
    monkeypatch.setenv("NRMM_CACHE", str(lab_cache.root))
    summary = run_demo_report(tmp_path / "demo", lab_seconds=5.0)
    folder = tmp_path / "demo"
    for name in (
        "index.html",
        "summary.json",
        "lab_soc_validation.png",
        "machine_bsfc.png",
        "lab_soc_validation.parquet",
    ):
        assert (folder / name).stat().st_size > 0, name
    assert json.loads((folder / "summary.json").read_text()) == json.loads(json.dumps(summary))
    assert summary["lab"]["capacity_Ah"] == check.capacity_Ah
    assert summary["machine"]["stalled"] is False
    assert "lab_soc_validation.png" in (folder / "index.html").read_text()
