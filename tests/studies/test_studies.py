"""Studies: expansion and checks of a study file, resumable execution, Dask = serial, Pareto."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pandas as pd
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from nrmm.cli.main import main
from nrmm.studies import load_study, pareto_mask, parse_study, read_rows, run_one, run_study

TINY = {
    "study": {"strategies": ["conventional", "ecms"]},
    "cycle": [{"type": "v", "duration_s": 4, "seeds": [3]}],
    "grid": {"strategy.ecms.s0": [2.4, 2.8], "shaft.inertia_kg_m2": [9.0, 11.0]},
}
TIMING = {
    "wall_s", "cpu_s", "wall_clock_s", "realtime_factor", "started_at_unix_s", "worker_pid"
}  # fmt: skip


def _is_timing(column: str) -> bool:
    return column in TIMING or "_ms_" in column


def test_runs_are_the_product_without_duplicates_for_strategies_that_ignore_a_parameter():
    spec = parse_study(TINY, "tiny")
    runs = spec.runs()
    # conventional ignores strategy.ecms.s0: 2 inertias; ecms: 2 x 2
    assert sorted(r.strategy for r in runs) == ["conventional"] * 2 + ["ecms"] * 4
    assert len({r.run_id for r in runs}) == 6
    ecms = [r for r in runs if r.strategy == "ecms"]
    assert {(r.strategy_parameters["s0"], r.machine_overrides["shaft"]["inertia_kg_m2"])
            for r in ecms} == set(itertools.product([2.4, 2.8], [9.0, 11.0]))  # fmt: skip


def test_random_draws_are_seeded_and_within_their_range():
    raw = {**TINY, "random": {"n": 5, "seed": 7, "battery.n_parallel": {"low": 1, "high": 3,
           "integer": True}}}  # fmt: skip
    a, b = parse_study(raw, "r").parameter_sets, parse_study(raw, "r").parameter_sets
    assert a == b and len(a) == 4 * 5
    assert {s["battery.n_parallel"] for s in a} <= {1, 2, 3}


@pytest.mark.parametrize(
    ("change", "message"),
    [
        ({"grid": {"engine.no_such_key": [1.0]}}, "no_such_key"),
        ({"grid": {"gearbox.ratio": [1.0]}}, "unknown parameter path"),
        ({"grid": {"battery.soc_min_percent": [150.0]}}, "soc_min"),
        ({"grid": {"shaft.inertia_kg_m2": ["heavy"]}}, "inertia"),
        ({"grid": {"shaft.inertia_kg_m2": []}}, "non-empty list"),
        ({"grid": {"strategy.ecms.no_such": [1.0]}}, "unknown parameter"),
        ({"grid": {"strategy.dp.step_s": [1.0]}}, "not in study.strategies"),
        ({"study": {"strategies": ["magic"]}}, "unknown strategy"),
        ({"cycle": []}, "at least one"),
        ({"cycle": [{"type": "v", "duration_s": float("inf")}]}, "duration_s"),
    ],
)
def test_bad_studies_are_refused_before_any_run_naming_the_entry(change, message):
    with pytest.raises(ValueError, match=message):
        parse_study({**TINY, **change}, "bad.toml")


@pytest.mark.slow
def test_a_failing_run_is_recorded_and_the_others_complete(tmp_path):
    raw = {**TINY, "grid": {"strategy.ecms.s0": [2.6, -1.0]}}
    outcome = run_study(parse_study(raw, "f"), tmp_path, scheduler="serial", progress=False)
    assert (outcome.done, outcome.failed, outcome.skipped) == (2, 1, 0)
    table = pd.read_parquet(outcome.table_path)
    bad = table[table["error"] != ""]
    assert len(bad) == 1 and "s0" in bad["error"].iloc[0]
    assert table.loc[table["error"] == "", "fuel_g"].gt(0).all()


def test_an_interrupted_study_resumes_with_exactly_the_unfinished_runs(tmp_path):
    spec = parse_study(TINY, "tiny")
    calls: list[str] = []

    def interrupted(run):
        if len(calls) == 3:
            raise KeyboardInterrupt
        calls.append(run.run_id)
        return {"run_id": run.run_id, "strategy": run.strategy, "cycle": run.cycle.label,
                "error": "", "fuel_g": 1.0}  # fmt: skip

    with pytest.raises(KeyboardInterrupt):
        run_study(spec, tmp_path, scheduler="serial", progress=False, task=interrupted)
    finished = set(read_rows(tmp_path))
    assert finished == set(calls)
    assert len(pd.read_parquet(tmp_path / "results.parquet")) == 3  # consistent table
    rerun: list[str] = []

    def counting(run):
        rerun.append(run.run_id)
        return {"run_id": run.run_id, "error": ""}

    outcome = run_study(spec, tmp_path, scheduler="serial", progress=False, task=counting)
    assert outcome.skipped == 3 and outcome.done == 3
    assert set(rerun) == {r.run_id for r in spec.runs()} - finished


@pytest.mark.slow
def test_a_local_dask_cluster_gives_the_rows_of_the_serial_runs(tmp_path):
    spec = parse_study(TINY, "tiny")
    dask = run_study(spec, tmp_path / "dask", n_workers=2, progress=False)
    assert (dask.done, dask.failed) == (6, 0)
    parallel = pd.read_parquet(dask.table_path).set_index("run_id").sort_index()
    serial = pd.DataFrame([run_one(r) for r in spec.runs()]).set_index("run_id").sort_index()
    columns = sorted(c for c in serial.columns if not _is_timing(c))
    parallel, serial = (
        f[columns].astype(object).where(f[columns].notna(), None) for f in (parallel, serial)
    )  # Parquet's None = the rows' NaN
    pd.testing.assert_frame_equal(parallel, serial, check_dtype=False)


@pytest.mark.slow
def test_cli_sweep_resumes_and_reports(tmp_path, capsys):
    study = tmp_path / "study.toml"
    study.write_text(
        '[study]\nstrategies = ["conventional"]\n[[cycle]]\ntype = "y"\nduration_s = 3\n'
        '[grid]\n"shaft.inertia_kg_m2" = [9.0, 10.0]\n'
    )
    out = tmp_path / "out"
    assert main(["sweep", str(study), "--out", str(out), "--scheduler", "serial", "--json"]) == 0
    assert '"done": 2' in capsys.readouterr().out
    assert main(["sweep", str(study), "--out", str(out), "--scheduler", "serial", "--json"]) == 0
    assert '"skipped": 2' in capsys.readouterr().out
    assert main(["report", str(out), "--out", str(tmp_path / "report")]) == 0
    assert (tmp_path / "report" / "pareto.png").is_file()
    assert (tmp_path / "report" / "sensitivity.png").is_file()


@pytest.mark.slow
def test_cli_sweep_refuses_bad_input_with_one_line_and_status_2(tmp_path, capsys):
    study = tmp_path / "bad.toml"
    study.write_text('[study]\nstrategies = ["ecms"]\n[[cycle]]\nreference = "reference-9"\n')
    assert main(["sweep", str(study), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "bad.toml" in err[0] and "reference" in err[0]
    good = tmp_path / "good.toml"
    good.write_text('[study]\nstrategies = ["conventional"]\n[[cycle]]\ntype = "y"\n'
                    'duration_s = 3\n')  # fmt: skip
    status = main(["sweep", str(good), "--out", str(tmp_path / "o2"),
                   "--scheduler", "tcp://127.0.0.1:9"])  # fmt: skip
    assert status == 2 and "cannot connect" in capsys.readouterr().err


def test_example_study_is_valid():
    from pathlib import Path

    spec = load_study(Path(__file__).parents[2] / "examples" / "study-small.toml")
    assert len(spec.runs()) >= 4


def _dominated_brute_force(values: np.ndarray) -> np.ndarray:
    n = len(values)
    on = np.ones(n, dtype=bool)
    for a in range(n):
        for b in range(n):
            if all(values[b] <= values[a]) and any(values[b] < values[a]):
                on[a] = False
    return on


@settings(max_examples=60, deadline=None)
@given(st.lists(st.tuples(st.integers(0, 6), st.integers(0, 6), st.integers(0, 6)), min_size=1,
                max_size=25))  # fmt: skip
def test_pareto_front_is_the_set_of_non_dominated_rows(points):
    table = pd.DataFrame(points, columns=["fuel", "nox", "soot"]).astype(float)
    mask = pareto_mask(table, ["fuel", "nox", "soot"])
    np.testing.assert_array_equal(mask, _dominated_brute_force(table.to_numpy()))


def test_pareto_ignores_non_finite_rows():
    table = pd.DataFrame({"a": [1.0, math.nan, 0.5], "b": [1.0, 0.0, 2.0]})
    assert pareto_mask(table, ["a", "b"]).tolist() == [True, False, True]


@pytest.mark.slow
def test_the_offline_optimum_emission_weights_are_study_parameters():
    from nrmm.control import make_strategy
    from nrmm.control.strategies.dp import DpGrid
    from nrmm.powertrain import ParallelHybridPlant, load_powertrain_config

    grid = {"strategy.dp.nox_weight": [0.0, 5.0], "strategy.dp.soot_weight": [0.0]}
    raw = {**TINY, "study": {"strategies": ["dp"]}, "grid": grid}
    assert len(parse_study(raw, "pareto").runs()) == 2
    plant = ParallelHybridPlant(load_powertrain_config())
    with pytest.raises(ValueError, match="not both"):
        make_strategy("dp", plant=plant, grid=DpGrid(), nox_weight=1.0)


def _dies_once(run, markers):
    """A task whose first attempt at every ecms run kills its worker process outright."""
    import os as _os

    marker = markers / f"{run.run_id}.died"
    if run.strategy == "ecms" and not marker.exists():
        marker.touch()
        _os._exit(1)
    return {"run_id": run.run_id, "strategy": run.strategy, "error": ""}


def _always_dies(run):
    import os as _os

    if run.strategy == "ecms":
        _os._exit(1)
    return {"run_id": run.run_id, "strategy": run.strategy, "error": ""}


@pytest.fixture
def workers_unpickle_this_module():
    """Dask's worker processes get the test's task functions by value (they cannot import the
    test module)."""
    import sys

    import cloudpickle

    module = sys.modules[__name__]
    cloudpickle.register_pickle_by_value(module)
    yield
    cloudpickle.unregister_pickle_by_value(module)


@pytest.mark.slow
def test_a_killed_worker_costs_only_a_retry(tmp_path, workers_unpickle_this_module):
    import functools

    spec = parse_study(TINY, "tiny")
    markers = tmp_path / "markers"
    markers.mkdir()
    task = functools.partial(_dies_once, markers=markers)
    outcome = run_study(spec, tmp_path / "out", n_workers=2, progress=False, task=task)
    ecms = {r.run_id for r in spec.runs() if r.strategy == "ecms"}
    assert {p.stem.removesuffix(".died") for p in markers.iterdir()} == ecms  # each one died
    assert (outcome.done, outcome.failed) == (len(spec.runs()), 0)  # ... and was run again
    assert set(read_rows(tmp_path / "out")) == {r.run_id for r in spec.runs()}


@pytest.mark.slow
def test_a_run_that_always_kills_its_worker_is_recorded_and_the_study_goes_on(
    tmp_path, workers_unpickle_this_module
):
    spec = parse_study(TINY, "tiny")
    outcome = run_study(spec, tmp_path, n_workers=2, progress=False, task=_always_dies)
    n_ecms = sum(r.strategy == "ecms" for r in spec.runs())
    assert (outcome.done, outcome.failed) == (len(spec.runs()) - n_ecms, n_ecms)
    table = pd.read_parquet(outcome.table_path)
    failed = table[table["error"] != ""]
    assert set(failed["strategy"]) == {"ecms"}
    assert failed["error"].str.startswith("KilledWorker").all()
    assert failed.filter(like="param:").notna().all().all()  # the parameters stay readable


def _machine_file(folder, inertia):
    """The shipped machine file with another shaft inertia (the rest, maps included, shipped)."""
    from nrmm.powertrain.parameters import default_machine_text

    text = default_machine_text()
    lines = [
        f"inertia_kg_m2 = {inertia}" if line.startswith("inertia_kg_m2") else line
        for line in text.splitlines()
    ]
    assert lines != text.splitlines()  # the key is there to change
    path = folder / f"loader-{inertia:g}.toml"
    path.write_text("\n".join(lines) + "\n")
    return path


def test_machines_multiply_the_runs_and_each_run_uses_its_own_file(tmp_path):
    from nrmm.studies.spec import machine_mapping

    a, b = _machine_file(tmp_path, 7.0), _machine_file(tmp_path, 13.0)
    raw = {**TINY, "study": {**TINY["study"], "machines": [a.name, b.name]}}
    spec = parse_study(raw, "m.toml", base=tmp_path)
    runs = spec.runs()
    assert len(runs) == 2 * len(parse_study(TINY, "tiny").runs())
    inertia = {r.machine.label: set() for r in runs}
    for r in runs:  # the grid's inertia overrides the file's, per run
        inertia[r.machine.label].add(machine_mapping(r)["shaft"]["inertia_kg_m2"])
    assert inertia == {a.name: {9.0, 11.0}, b.name: {9.0, 11.0}}
    # without the grid each machine keeps its own value
    plain = parse_study({**raw, "grid": {}}, "m.toml", base=tmp_path).runs()
    assert {machine_mapping(r)["shaft"]["inertia_kg_m2"] for r in plain} == {7.0, 13.0}
    # an edited machine file is a new configuration: its runs get new ids
    before = {r.run_id for r in runs if r.machine.label == a.name}
    _machine_file(tmp_path, 7.0).write_text(a.read_text() + "\n# edited\n")
    after = {r.run_id for r in parse_study(raw, "m.toml", base=tmp_path).runs()
             if r.machine.label == a.name}  # fmt: skip
    assert before.isdisjoint(after)


def test_the_shipped_machine_keeps_the_run_ids_it_had():
    """Study folders written before machine files existed still resume: a run on the shipped
    machine hashes exactly its cycle, strategy, parameters and repetitions."""
    import hashlib
    import json

    for r in parse_study(TINY, "tiny").runs():
        c = r.cycle
        key = {"cycle": [c.kind, c.name, c.duration_s, c.seed, c.digest], "strategy": r.strategy,
               "parameters": r.parameters, "repetitions": r.repetitions}  # fmt: skip
        expected = hashlib.sha256(json.dumps(key, sort_keys=True).encode()).hexdigest()[:16]
        assert r.machine.path is None and r.run_id == expected


@pytest.mark.parametrize(
    ("machines", "message"),
    [(["missing.toml"], "missing.toml: no such file"), ([], "non-empty list"),
     ("one.toml", "non-empty list"), (["bad.toml"], "study.machines")],
)  # fmt: skip
def test_bad_machine_entries_are_refused_naming_them(tmp_path, machines, message):
    (tmp_path / "bad.toml").write_text("[shaft]\ninertia_kg_m2 = -1.0\n")
    raw = {**TINY, "study": {**TINY["study"], "machines": machines}}
    with pytest.raises(ValueError, match=message):
        parse_study(raw, "m.toml", base=tmp_path)


@pytest.mark.slow
def test_a_run_on_a_machine_file_simulates_that_machine(tmp_path):
    light, heavy = _machine_file(tmp_path, 5.0), _machine_file(tmp_path, 20.0)
    raw = {"study": {"strategies": ["conventional"], "machines": [light.name, heavy.name]},
           "cycle": [{"type": "v", "duration_s": 4, "seeds": [3]}]}  # fmt: skip
    spec = parse_study(raw, "m.toml", base=tmp_path)
    rows = {r.machine.label: run_one(r) for r in spec.runs()}
    assert rows[light.name]["error"] == "" and rows[heavy.name]["error"] == ""
    assert rows[light.name]["machine"] == light.name
    assert rows[light.name]["fuel_g"] != rows[heavy.name]["fuel_g"]  # the inertia acts


def _warm(run):
    """Whether the worker had a strategy's modules loaded when this run started."""
    import sys

    return {"run_id": run.run_id, "warm": "nrmm.control.registry" in sys.modules}


def test_the_warm_up_is_one_short_run_per_strategy_on_the_study_machine():
    from nrmm.studies.runner import WARM_UP_CYCLE_S, warm_up_runs

    runs = parse_study(TINY, "tiny").runs()
    warm = warm_up_runs(runs)
    assert [w.strategy for w in warm] == ["conventional", "ecms"]  # each once, in study order
    assert all(w.machine == runs[0].machine and w.parameters == {} for w in warm)
    assert all(w.cycle.duration_s == WARM_UP_CYCLE_S for w in warm)
    assert warm_up_runs([]) == []


@pytest.mark.slow
@pytest.mark.parametrize("warm_up", [False, True])
def test_every_worker_is_warmed_up_before_its_first_run(warm_up, workers_unpickle_this_module):
    from nrmm.studies.execute import _Executor
    from nrmm.studies.runner import warm_up_runs

    runs = parse_study(TINY, "tiny").runs()
    with _Executor(None, 2, warm_up_runs(runs) if warm_up else []) as executor:
        rows = list(executor.map(_warm, runs))
    assert len(rows) == len(runs)
    assert {row["warm"] for row in rows} == ({True} if warm_up else {False})


def test_runs_are_submitted_longest_first_with_files_of_unknown_length_ahead(tmp_path):
    cycle_file = tmp_path / "logged.csv"
    cycle_file.write_text("placeholder\n")  # only hashed when the study is parsed
    study = {
        "study": {"strategies": ["ecms"]},
        "cycle": [{"type": "v", "duration_s": 20, "seeds": [1]}, {"reference": "reference-3"},
                  {"reference": "reference-1"}, {"file": str(cycle_file)}],
    }  # fmt: skip
    order: list[str] = []

    def record(run):
        order.append(run.cycle.label)
        return {"run_id": run.run_id, "error": ""}

    run_study(parse_study(study, "s"), tmp_path / "out", scheduler="serial", progress=False,
              task=record)  # fmt: skip
    assert order == ["logged.csv", "reference-3", "reference-1", "v:20s:seed1"]  # 190, 38, 20 s


def _plugin_names(dask_worker):
    return sorted(dask_worker.plugins)


@pytest.mark.slow
def test_a_study_on_an_existing_cluster_warms_its_workers_and_leaves_no_plugin(
    tmp_path, workers_unpickle_this_module
):
    from distributed import Client, LocalCluster

    spec = parse_study(TINY, "tiny")
    with LocalCluster(n_workers=1, threads_per_worker=1, processes=True, host="127.0.0.1",
                      dashboard_address=None) as cluster:  # fmt: skip
        outcome = run_study(spec, tmp_path, scheduler=cluster.scheduler_address, progress=False)
        assert (outcome.done, outcome.failed) == (len(spec.runs()), 0)
        with Client(cluster) as client:
            names = next(iter(client.run(_plugin_names).values()))
    assert "nrmm-warm-up" not in names  # the cluster outlives the study, its warm-up does not
