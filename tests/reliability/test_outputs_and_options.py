"""Outputs never destroy inputs; bad options and interrupts end in one line and a documented
exit status; outputs are readable and resumable."""

from __future__ import annotations

import json
import os
import re
import signal
import stat
import subprocess
import sys
import time
from pathlib import Path

import pytest

from nrmm.cli.main import build_parser
from tests.reliability import corpus
from tests.reliability.harness import run, run_hostile

SRC = Path(__file__).resolve().parents[2] / "src"


@pytest.fixture(scope="module")
def files(tmp_path_factory, valid_inputs):
    root = tmp_path_factory.mktemp("outputs")
    good = root / "good.csv"
    good.write_bytes(valid_inputs["good"].read_bytes())
    model = root / "model.json"
    model.write_bytes(valid_inputs["model"].read_bytes())
    cycle = root / "cycle.csv"
    cycle.write_bytes(valid_inputs["cycle"].read_bytes())
    run_folder = root / "run"
    assert run(["simulate", "--cycle", cycle, "--out", run_folder]).status == 0
    good_parquet = root / "good.parquet"
    corpus.cell_table().to_parquet(good_parquet)
    return {
        "root": root,
        "good": good,
        "model": model,
        "cycle": cycle,
        "run": run_folder,
        "good_parquet": good_parquet,
    }


def _output_onto_input_cases(f):
    root = f["root"]
    link = root / "link.json"
    if not link.exists():
        link.symlink_to(f["model"])
    hard = root / "hard.csv"
    if not hard.exists():
        os.link(f["good"], hard)
    dotted = root / "sub" / ".." / "good.csv"
    (root / "sub").mkdir(exist_ok=True)
    return {
        "identify onto its model input via a symlink": (
            ["battery", "identify", "--structure", "ecm2rc", "--data", f["model"], "--out", link],
            [f["model"]],
        ),
        "estimate onto its data": (
            [
                "battery",
                "estimate",
                "--model",
                f["model"],
                "--data",
                f["good"],
                "--method",
                "coulomb",
                "--out",
                f["good"],
            ],
            [f["good"], f["model"]],
        ),
        "estimate onto its data through '..'": (
            [
                "battery",
                "estimate",
                "--model",
                f["model"],
                "--data",
                f["good"],
                "--method",
                "coulomb",
                "--out",
                dotted,
            ],
            [f["good"]],
        ),
        "estimate onto a hard link of its data": (
            [
                "battery",
                "estimate",
                "--model",
                f["model"],
                "--data",
                f["good"],
                "--method",
                "coulomb",
                "--out",
                hard,
            ],
            [f["good"]],
        ),
        "estimate into a simulate folder": (
            [
                "battery",
                "estimate",
                "--model",
                f["model"],
                "--data",
                f["good"],
                "--method",
                "coulomb",
                "--out",
                f["run"] / "summary.csv",
            ],
            [f["run"]],
        ),
        "validate plot onto the model": (
            [
                "battery",
                "validate",
                "--model",
                f["model"],
                "--data",
                f["good"],
                "--plot",
                f["model"],
            ],
            [f["model"]],
        ),
        "report into the run it reads": (["report", f["run"], "--out", f["run"]], [f["run"]]),
        "report below the run it reads": (
            ["report", f["run"], "--out", f["run"] / "report"],
            [f["run"]],
        ),
        "simulate onto its cycle file": (
            ["simulate", "--cycle", f["cycle"], "--out", f["cycle"]],
            [f["cycle"]],
        ),
        "simulate into a folder of files nrmm did not write": (
            ["simulate", "--cycle", "reference-1", "--out", f["root"] / "sub" / ".."],
            [f["root"]],
        ),
        "lab run onto its signal file": (
            ["lab", "run", "--signal", f["good_parquet"], "--out", f["good_parquet"]],
            [f["good_parquet"]],
        ),
        "doe onto its load cycle": (
            [
                "battery",
                "doe",
                "--reference",
                f["model"],
                "--load-cycle",
                f["good_parquet"],
                "--soc-range",
                "0.2",
                "0.8",
                "--out",
                f["good_parquet"],
            ],
            [f["good_parquet"]],
        ),
        "cycles generate with a suffix its content does not have": (
            ["cycles", "generate", "--type", "y", "--duration", "10", "--out", root / "c.json"],
            [],
        ),
        "output below a file": (
            ["cycles", "generate", "--type", "y", "--duration", "10", "--out", f["good"] / "c.csv"],
            [f["good"]],
        ),
        "simulate below a file": (
            ["simulate", "--cycle", "reference-1", "--out", f["good"] / "run"],
            [f["good"]],
        ),
        "output on a read-only file system": (
            [
                "cycles",
                "generate",
                "--type",
                "y",
                "--duration",
                "10",
                "--out",
                "/proc/nrmm-test/c.csv",
            ],
            [],
        ),
    }


CASES = sorted(
    [
        "identify onto its model input via a symlink",
        "estimate onto its data",
        "estimate onto its data through '..'",
        "estimate onto a hard link of its data",
        "estimate into a simulate folder",
        "validate plot onto the model",
        "report into the run it reads",
        "report below the run it reads",
        "simulate onto its cycle file",
        "simulate into a folder of files nrmm did not write",
        "lab run onto its signal file",
        "doe onto its load cycle",
        "cycles generate with a suffix its content does not have",
        "output below a file",
        "simulate below a file",
        "output on a read-only file system",
    ]
)


@pytest.mark.parametrize("case", CASES)
def test_output_onto_input_is_refused_before_any_work(files, case):
    argv, inputs = _output_onto_input_cases(files)[case]
    started = time.perf_counter()
    run_hostile(argv, [*inputs, files["run"]])
    assert time.perf_counter() - started < 5.0  # refused up front, not after the work


BAD_OPTIONS = {
    "repeat 0": ["simulate", "--cycle", "reference-1", "--repeat", "0", "--out", "{tmp}/r"],
    "repeat word": ["simulate", "--cycle", "reference-1", "--repeat", "x", "--out", "{tmp}/r"],
    "soot nan": ["simulate", "--cycle", "reference-1", "--soot-k-tr", "nan", "--out", "{tmp}/r"],
    "duration inf": [
        "cycles",
        "generate",
        "--type",
        "y",
        "--duration",
        "inf",
        "--out",
        "{tmp}/c.csv",
    ],
    "duration 1e9": [
        "cycles",
        "generate",
        "--type",
        "v",
        "--duration",
        "1e9",
        "--out",
        "{tmp}/c.csv",
    ],
    "duration negative": [
        "cycles",
        "generate",
        "--type",
        "session",
        "--duration",
        "-5",
        "--out",
        "{tmp}/c.csv",
    ],
    "unknown cycle type": ["cycles", "generate", "--type", "z", "--out", "{tmp}/c.csv"],
    "lab temperature in K": [
        "lab",
        "run",
        "--signal",
        "step",
        "--temperature",
        "298.15",
        "--out",
        "{tmp}/l.parquet",
    ],
    "lab initial SoC 5": [
        "lab",
        "run",
        "--signal",
        "{good_parquet}",
        "--initial-soc",
        "5",
        "--out",
        "{tmp}/l.parquet",
    ],
    "lab duration 1e12": [
        "lab",
        "run",
        "--signal",
        "step",
        "--duration",
        "1e12",
        "--out",
        "{tmp}/l.parquet",
    ],
    "estimate initial SoC in %": [
        "battery",
        "estimate",
        "--model",
        "{model}",
        "--data",
        "{good}",
        "--initial-soc",
        "80",
    ],
    "soc-start 2": [
        "battery",
        "validate",
        "--model",
        "{model}",
        "--data",
        "{good}",
        "--soc-start",
        "2",
    ],
    "capacity 0": [
        "battery",
        "identify",
        "--structure",
        "ecm2rc",
        "--data",
        "{good}",
        "--capacity-Ah",
        "0",
        "--out",
        "{tmp}/m.json",
    ],
    "capacity nan": [
        "battery",
        "identify",
        "--structure",
        "ecm2rc",
        "--data",
        "{good}",
        "--capacity-Ah",
        "nan",
        "--out",
        "{tmp}/m.json",
    ],
    "dt 0": [
        "battery",
        "identify",
        "--structure",
        "ecm2rc",
        "--data",
        "{good}",
        "--dt",
        "0",
        "--out",
        "{tmp}/m.json",
    ],
    "columns without =": ["data", "check", "{good}", "--columns", "time_s"],
    "columns unknown ours": ["data", "check", "{good}", "--columns", "volts=voltage_V"],
    "columns unknown theirs": [
        "battery",
        "validate",
        "--model",
        "{model}",
        "--data",
        "{good}",
        "--columns",
        "voltage_V=Volts",
    ],
    "scale wrong unit": [
        "battery",
        "validate",
        "--model",
        "{model}",
        "--data",
        "{good}",
        "--scale",
        "current_A=mV",
    ],
    "scale zero": [
        "battery",
        "validate",
        "--model",
        "{model}",
        "--data",
        "{good}",
        "--scale",
        "voltage_V=0",
    ],
    "scale kelvin": [
        "battery",
        "validate",
        "--model",
        "{model}",
        "--data",
        "{good}",
        "--scale",
        "temperature_degC=K",
    ],
    "doe soc range reversed": [
        "battery",
        "doe",
        "--reference",
        "{model}",
        "--load-cycle",
        "lab-load-cycle",
        "--soc-range",
        "0.8",
        "0.2",
        "--out",
        "{tmp}/d.parquet",
    ],
    "doe temperature 1e6": [
        "battery",
        "doe",
        "--reference",
        "{model}",
        "--load-cycle",
        "lab-load-cycle",
        "--soc-range",
        "0.2",
        "0.8",
        "--temperature",
        "1e6",
        "--out",
        "{tmp}/d.parquet",
    ],
    "no such command": ["frobnicate"],
    "missing required": ["simulate", "--cycle", "reference-1"],
    "no such cycle file": ["simulate", "--cycle", "{tmp}/absent.csv", "--out", "{tmp}/r"],
    "no such config": [
        "simulate",
        "--cycle",
        "reference-1",
        "--config",
        "{tmp}/a.toml",
        "--out",
        "{tmp}/r",
    ],
    "no such model": ["battery", "validate", "--model", "{tmp}/a.json", "--data", "{good}"],
    "data is a folder": ["battery", "validate", "--model", "{model}", "--data", "{tmp}"],
}


@pytest.mark.parametrize("name", sorted(BAD_OPTIONS))
def test_bad_options_give_one_line_and_status_2(files, name, tmp_path):
    values = {"tmp": tmp_path, **{k: v for k, v in files.items()}}
    argv = [a.format(**values) for a in BAD_OPTIONS[name]]
    outcome = run_hostile(argv, [files["good"], files["model"], files["good_parquet"]])
    assert "np.float64" not in outcome.stderr


def test_no_help_text_shows_a_doubled_percent(capsys):
    def parsers(parser):
        yield parser
        for action in parser._actions:
            if hasattr(action, "choices") and isinstance(action.choices, dict):
                for sub in action.choices.values():
                    yield from parsers(sub)

    for parser in parsers(build_parser()):
        text = parser.format_help()
        assert "%%" not in text, parser.prog


def test_outputs_are_readable_by_others(files, tmp_path):
    old = os.umask(0o022)
    try:
        out = tmp_path / "c.csv"
        assert (
            run(["cycles", "generate", "--type", "y", "--duration", "5", "--out", out]).status == 0
        )
        model = tmp_path / "m.json"
        assert (
            run(
                [
                    "battery",
                    "identify",
                    "--structure",
                    "ecm2rc",
                    "--data",
                    files["good"],
                    "--capacity-Ah",
                    "2",
                    "--out",
                    model,
                ]
            ).status
            == 0
        )
        for path in [out, model, *files["run"].iterdir()]:
            assert stat.S_IMODE(path.stat().st_mode) == 0o644, path
    finally:
        os.umask(old)
    assert not list(tmp_path.glob(".*.tmp*"))  # no temporary file left behind


def test_simulate_resumes_the_same_run_and_refuses_a_different_one(files, tmp_path):
    out = tmp_path / "run"
    argv = ["simulate", "--cycle", files["cycle"], "--out", out]
    assert run(argv).status == 0
    before = {p.name: (p.read_bytes(), p.stat().st_mtime_ns) for p in out.iterdir()}
    again = run(argv)
    assert again.status == 0 and "nothing to do" in again.stdout
    assert {p.name: (p.read_bytes(), p.stat().st_mtime_ns) for p in out.iterdir()} == before
    changed = run_hostile([*argv, "--soot-k-tr", "2"], [out])
    assert "soot_k_tr" in changed.stderr
    assert run([*argv, "--soot-k-tr", "2", "--overwrite"]).status == 0
    summary = json.loads((out / "summary.json").read_text())
    assert summary["fuel_g"] > 0
    # a changed cycle file is a different configuration too
    cycle = tmp_path / "cycle.csv"
    corpus.duty_cycle(6.0).to_csv(cycle, index=False)
    other = ["simulate", "--cycle", cycle, "--out", out, "--soot-k-tr", "2"]
    assert "cycle_sha256" in run_hostile(other, [out]).stderr
    assert run([*other, "--overwrite"]).status == 0
    assert "nothing to do" in run(other).stdout
    corpus.duty_cycle(7.0).to_csv(cycle, index=False)
    assert "cycle_sha256" in run_hostile(other, [out]).stderr


def test_a_failed_demo_leaves_no_folder(tmp_path, monkeypatch):
    import nrmm.reporting.demo as demo

    def broken(out, lab_seconds=120.0, config=None):
        raise OSError(28, "No space left on device", str(out))

    monkeypatch.setattr(demo, "run_demo_report", broken)
    outcome = run_hostile(["demo", "--out", tmp_path / "demo"], [])
    assert "no space left on device" in outcome.stderr
    assert not (tmp_path / "demo").exists()


def test_an_interrupt_in_process_is_one_line_and_130(files, tmp_path, monkeypatch):
    import nrmm.simulation as simulation

    def interrupted(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(simulation, "simulate", interrupted)
    out = tmp_path / "run"
    outcome = run_hostile(
        ["simulate", "--cycle", files["cycle"], "--out", out], [files["cycle"]], allowed=(130,)
    )
    assert outcome.error_lines == [outcome.error_lines[0]]
    assert outcome.error_lines[0].startswith("nrmm: interrupted")
    assert not out.exists()  # nothing was finished: no empty folder


def test_debug_shows_the_traceback(files):
    from nrmm.cli.errors import CliError
    from nrmm.cli.main import main

    argv = [
        "cycles",
        "generate",
        "--type",
        "y",
        "--duration",
        "5",
        "--out",
        str(files["good"] / "c.csv"),
    ]
    assert run(argv).status == 2
    with pytest.raises(CliError, match="is a file"):
        main([*argv, "--debug"])


@pytest.mark.slow
def test_ctrl_c_on_a_running_simulation(tmp_path):
    """A real SIGINT: one line, the shell's interrupt status, no half-written folder."""
    env = {**os.environ, "PYTHONPATH": str(SRC)}
    out = tmp_path / "run"
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "nrmm.cli.main",
            "simulate",
            "--cycle",
            "reference-1",
            "--repeat",
            "200",
            "--out",
            str(out),
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=env,
        # a suite started in the background inherits SIGINT ignored; nrmm must see Ctrl-C
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),
    )
    deadline = time.time() + 60
    while not (out / ".nrmm-output.json").exists() and time.time() < deadline:
        time.sleep(0.1)
    time.sleep(0.5)
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=60)
    # 130 from nrmm; -SIGINT if Python re-raises the signal at exit (the shell shows 130 too)
    assert proc.returncode in (130, -signal.SIGINT), err
    # one message, at the start of a line: the progress bar ended (cleared) its line first
    messages = re.findall(r"(?:^|[\r\n])(nrmm: interrupted[^\r\n]*)", err)
    assert len(messages) == 1, err
    assert "Traceback" not in err
    if "repetitions are kept" in messages[0]:  # finished repetitions stay, to resume after
        assert sorted((out / "repetitions").glob("rep-*.parquet"))
    else:  # nothing finished: the folder goes
        assert messages[0] == (
            "nrmm: interrupted; finished outputs are kept, unfinished ones discarded"
        )
        assert not out.exists()
