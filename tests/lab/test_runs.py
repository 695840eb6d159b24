import numpy as np
import pandas as pd
import pytest

import nrmm.lab.runs as runs
from nrmm.lab import run_signal
from nrmm.lab.runs import RunCache, build_signal


@pytest.mark.slow
def test_runs_are_cached_and_reused(lab_cache, check, monkeypatch):
    first = run_signal("load-cycle", duration_s=5.0, cache_dir=lab_cache.root)
    monkeypatch.setattr(runs, "measure", lambda *a, **k: pytest.fail("not served from cache"))
    again = run_signal("load-cycle", duration_s=5.0, cache_dir=lab_cache.root)
    pd.testing.assert_frame_equal(first, again)
    assert again.attrs["capacity_Ah"] == check.capacity_Ah


@pytest.mark.slow
def test_a_failed_run_leaves_no_table_behind(lab_cache, check, monkeypatch):
    before = set(lab_cache.root.iterdir())

    def broken(*args, **kwargs):
        raise RuntimeError("solver crashed")

    monkeypatch.setattr(runs, "measure", broken)
    with pytest.raises(RuntimeError):
        run_signal("load-cycle", duration_s=3.0, seed=9, cache_dir=lab_cache.root)
    assert set(lab_cache.root.iterdir()) == before


def test_cache_key_changes_with_configuration():
    assert RunCache.key({"a": 1}) == RunCache.key({"a": 1})
    assert RunCache.key({"a": 1}) != RunCache.key({"a": 2})


def test_unknown_signal_and_bad_parameters():
    with pytest.raises(ValueError, match="signal: expected one of"):
        build_signal("sine", 4.4)
    with pytest.raises(ValueError, match="bad parameters"):
        build_signal("step", 4.4, nonsense=1)


@pytest.mark.slow
def test_truncation_keeps_the_start(lab_cache, check):
    table = run_signal("random", duration_s=2.0, seed=4, cache_dir=lab_cache.root)
    assert len(table) == 200
    assert np.diff(table.time_s).max() == pytest.approx(0.01)


@pytest.mark.slow
def test_the_same_current_from_another_start_is_another_run(lab_cache, check):
    from nrmm.lab import Signal

    current = np.full(100, -4.4)
    a = run_signal("file", signal=Signal("file", 0.01, current, 0.8), cache_dir=lab_cache.root)
    b = run_signal("file", signal=Signal("file", 0.01, current, 0.4), cache_dir=lab_cache.root)
    assert a.soc.iloc[0] == pytest.approx(0.8, abs=1e-3)
    assert b.soc.iloc[0] == pytest.approx(0.4, abs=1e-3)
    assert a.attrs["cache_key"] != b.attrs["cache_key"]
