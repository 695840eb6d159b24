"""Hostile inputs built from valid ones: damaged bytes, unit and sign slips, foreign exports.

Every builder returns ``{name: path}`` of files written into a folder; the names say what is
wrong. The valid originals are small synthetic tables (a 2 Ah cell, a 5 s duty cycle), so the
whole campaign stays fast.
"""

from __future__ import annotations

import json
import re
from pathlib import Path

import numpy as np
import pandas as pd

CAPACITY_AH = 2.0


def cell_table(n: int = 1200, dt_s: float = 0.1, seed: int = 0) -> pd.DataFrame:
    """A 2 Ah cell under random current pulses: linear OCV, R0 = 30 mOhm, one RC (tau 20 s)."""
    rng = np.random.default_rng(seed)
    t = np.arange(n) * dt_s
    current = np.repeat(rng.uniform(-4.0, 3.0, n // 50 + 1), 50)[:n]
    soc = 0.8 + np.concatenate([[0.0], np.cumsum(current[:-1] * dt_s)]) / (3600 * CAPACITY_AH)
    v_rc = np.zeros(n)
    a = np.exp(-dt_s / 20.0)
    for k in range(1, n):
        v_rc[k] = a * v_rc[k - 1] + (1 - a) * 0.02 * current[k - 1]
    voltage = 3.3 + 0.7 * soc + 0.03 * current + v_rc
    return pd.DataFrame(
        {
            "time_s": t,
            "current_A": current,
            "voltage_V": voltage,
            "temperature_degC": np.full(n, 25.0),
            "soc": soc,
        }
    )


def duty_cycle(seconds: float = 5.0) -> pd.DataFrame:
    t = np.arange(round(seconds / 0.01)) * 0.01
    return pd.DataFrame(
        {
            "time_s": t,
            "load_power_W": 60e3 + 40e3 * np.sin(t),
            "accelerator": np.full(t.size, 0.8),
        }
    )


def measurement_files(folder: Path) -> dict[str, Path]:
    """Damaged and slipped variants of :func:`cell_table` as CSV, Parquet and MATLAB files."""
    folder.mkdir(parents=True, exist_ok=True)
    good = cell_table()
    text = good.to_csv(index=False)
    files: dict[str, bytes | pd.DataFrame] = {
        "empty.csv": b"",
        "header_only.csv": text.splitlines()[0].encode() + b"\n",
        "one_row.csv": good.head(1),
        "truncated.csv": text.encode()[: len(text) // 3 + 7],
        "nan.csv": good.assign(voltage_V=good.voltage_V.where(good.index != 40)),
        "inf.csv": good.assign(current_A=good.current_A.where(good.index != 5, np.inf)),
        "voltage_mV.csv": good.assign(voltage_V=good.voltage_V * 1e3),
        "current_mA.csv": good.assign(current_A=good.current_A * 1e3),
        "temperature_K.csv": good.assign(temperature_degC=good.temperature_degC + 273.15),
        "soc_percent.csv": good.assign(soc=good.soc * 100),
        "duplicate_time.csv": good.assign(time_s=good.time_s.where(good.index != 10, 0.9)),
        "decreasing_time.csv": good.assign(time_s=good.time_s[::-1].to_numpy()),
        "huge.csv": good.assign(voltage_V=1e308),
        "strings.csv": good.astype({"voltage_V": object}).assign(
            voltage_V=lambda f: f.voltage_V.where(f.index != 3, "lots")
        ),
        "sign_flipped.csv": good.assign(current_A=-good.current_A),
        "tester_names.csv": good.rename(
            columns={
                "time_s": "Test_Time(s)",
                "current_A": "Current(A)",
                "voltage_V": "Voltage(V)",
                "temperature_degC": "Temperature(C)_1",
            }
        ).drop(columns="soc"),
        "utf16.csv": text.encode("utf-16"),
        "latin_degree.csv": good.assign(**{"Temp(\u00b0C)": 25.0})
        .to_csv(index=False)
        .encode("cp1252"),
        "semicolon_decimal_comma.csv": good.to_csv(index=False, sep=";", decimal=",").encode(),
        "random.parquet": np.random.default_rng(1).bytes(3000),
        "text.parquet": text.encode(),
        "empty.mat": b"",
        "random.mat": np.random.default_rng(2).bytes(3000),
        "text.mat": text.encode(),
    }
    paths = {}
    for name, content in files.items():
        path = folder / name
        if isinstance(content, pd.DataFrame):
            content.to_csv(path, index=False)
        else:
            path.write_bytes(content)
        paths[name] = path
    good.to_parquet(folder / "valid.parquet")
    raw = (folder / "valid.parquet").read_bytes()
    (folder / "truncated.parquet").write_bytes(raw[: len(raw) // 2])
    paths["truncated.parquet"] = folder / "truncated.parquet"
    paths.update(_mat_files(folder))
    return paths


def _mat_files(folder: Path) -> dict[str, Path]:
    from scipy.io import savemat

    n = 200
    fields = {
        "Time": np.arange(n) * 0.1,
        "Current": np.zeros(n),
        "Voltage": np.full(n, 3.7),
        "Battery_Temp_degC": np.full(n, 25.0),
        "Ah": np.zeros(n),
        "TimeStamp": np.array(["2017-01-01 00:00:00"] * n, dtype=object),
    }
    paths = {}
    for name, meas in {
        "no_meas.mat": None,
        "missing_fields.mat": {"Time": fields["Time"]},
        "mismatched_lengths.mat": {**fields, "Voltage": np.full(n // 2, 3.7)},
        "strings_in_meas.mat": {**fields, "Voltage": np.array(["x"] * n, dtype=object)},
    }.items():
        path = folder / name
        savemat(path, {"other": np.arange(3)} if meas is None else {"meas": meas})
        paths[name] = path
    valid = folder / "valid_meas.mat"
    savemat(valid, {"meas": fields})
    raw = valid.read_bytes()
    (folder / "truncated.mat").write_bytes(raw[: len(raw) // 2])
    paths["truncated.mat"] = folder / "truncated.mat"
    return paths


def duty_cycle_files(folder: Path) -> dict[str, Path]:
    """Damaged and slipped variants of :func:`duty_cycle`."""
    folder.mkdir(parents=True, exist_ok=True)
    good = duty_cycle()
    text = good.to_csv(index=False)
    files: dict[str, bytes | pd.DataFrame] = {
        "empty.csv": b"",
        "random.csv": np.random.default_rng(3).bytes(2000),
        "truncated.csv": text.encode()[: len(text) // 2],
        "nan.csv": good.assign(load_power_W=good.load_power_W.where(good.index != 7)),
        "load_kW.csv": good.assign(load_power_W=good.load_power_W / 1e3),
        "load_mW.csv": good.assign(load_power_W=good.load_power_W * 1e3),
        "beyond_machine.csv": good.assign(load_power_W=600e3),
        "huge.csv": good.assign(load_power_W=1e300),
        "duplicate_time.csv": good.assign(time_s=good.time_s.where(good.index != 4, 0.0)),
        "wrong_step.csv": good.assign(time_s=good.time_s * 10),
        "strings.csv": good.astype({"load_power_W": object}).assign(
            load_power_W=lambda f: f.load_power_W.where(f.index != 2, "lots")
        ),
        "no_load_column.csv": good.drop(columns="load_power_W"),
        "utf16.csv": text.encode("utf-16"),
        "random.parquet": np.random.default_rng(4).bytes(2000),
    }
    paths = {}
    for name, content in files.items():
        path = folder / name
        if isinstance(content, pd.DataFrame):
            content.to_csv(path, index=False)
        else:
            path.write_bytes(content)
        paths[name] = path
    return paths


def config_files(folder: Path) -> dict[str, Path]:
    """Damaged powertrain TOML files."""
    folder.mkdir(parents=True, exist_ok=True)
    files = {
        "random.toml": np.random.default_rng(5).bytes(500),
        "empty_value.toml": b"[engine]\nmax_power_kW =\n",
        "string_value.toml": b'[engine]\nfuel_density_g_l = "lots"\n',
        "nan_value.toml": b"[shaft]\ninertia_kg_m2 = nan\n",
        "negative_inertia.toml": b"[shaft]\ninertia_kg_m2 = -10.0\n",
        "unknown_section.toml": b"[turbo]\nboost = 2\n",
        "unknown_key.toml": b"[engine]\nmax_power_kw = 215.0\n",
        "wrong_type_section.toml": b"engine = 5\n",
        "huge.toml": b"# " + b"x" * (2 << 20) + b"\n",
        "initial_soc_5.toml": b"[battery]\ninitial_soc_percent = 500.0\n",
        "utf16.toml": "[engine]\nmax_power_kW = 215.0\n".encode("utf-16"),
    }
    paths = {}
    for name, content in files.items():
        (folder / name).write_bytes(content)
        paths[name] = folder / name
    return paths


def model_files(folder: Path, valid_model: Path) -> dict[str, Path]:
    """Damaged variants of a valid model file."""
    folder.mkdir(parents=True, exist_ok=True)
    text = valid_model.read_text()
    data = json.loads(text)
    missing_field = json.loads(text)
    missing_field["model"].pop(next(iter(missing_field["model"])))
    wrong_types = json.loads(text)
    wrong_types["model"] = {k: "lots" for k in wrong_types["model"]}
    files = {
        "empty.json": b"",
        "random.json": np.random.default_rng(6).bytes(800),
        "truncated.json": text.encode()[: len(text) // 2],
        "array.json": b"[1, 2, 3]",
        "other_format.json": json.dumps({"format": "something", "version": 1}).encode(),
        "future_version.json": json.dumps({**data, "version": 99}).encode(),
        "missing_field.json": json.dumps(missing_field).encode(),
        "wrong_types.json": json.dumps(wrong_types).encode(),
        "model_null.json": json.dumps({**data, "model": None}).encode(),
        "nan.json": re.sub(r'"dt_s": [0-9.eE+-]+', '"dt_s": NaN', text, count=1).encode(),
        "deeply_nested.json": b"[" * 100000 + b"]" * 100000,
    }
    paths = {}
    for name, content in files.items():
        (folder / name).write_bytes(content)
        paths[name] = folder / name
    return paths
