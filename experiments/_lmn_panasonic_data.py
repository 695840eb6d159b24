"""The Panasonic 18650PF data of ``exp_lmn.py``'s Panasonic stage, and the helpers every part
of it shares: records, training sets (with record weights), the models' constructors, errors.

Records are the files split at hidden pauses and resampled to 0.1 s
(:func:`nrmm.battery.models.cell.prepare_records`); the HPPC test of a temperature splits at
the unlogged hour between its SoC levels, one record per level.
"""

from __future__ import annotations

import functools
from pathlib import Path
from typing import Any

import numpy as np
from _cache import cached_json

from nrmm.battery.models.cell import LmnCellModel, prepare_records
from nrmm.battery.models.ecm import Ecm2RcModel
from nrmm.signals import c20_ocv_branches, error_metrics, read_measurement

OUT = Path("results/experiments/lmn")
PANASONIC = Path(__file__).resolve().parents[2] / "shared" / "data" / "cells" / "panasonic-18650pf"
PAN_DT = 0.1
PAN_TEMPS = ("25degC", "10degC", "0degC")
REST_KEEP_S = 900.0  # LmnCellModel's default; the ECM baseline with pulses gets the same pieces
FINAL = 4  # the drive cycles Cycle_1..FINAL are the training data
C20_FILE = (
    "25degC",
    "C20 OCV and 1C discharge tests_start_of_tests",
    "05-08-17_13.26 C20 OCV Test_C20_25dC.mat",
)
OCV_CURVE_SOC = np.round(np.linspace(0.0, 1.0, 101), 2)  # the C/20 OCV curve's SoC points


def cached(name: str, force: bool, compute, config: dict[str, Any] | None = None) -> dict[str, Any]:
    return cached_json(OUT, name, force, compute, config)


def errors(model, records) -> dict[str, float]:
    warm = model.warmup_samples
    y = np.concatenate([r["voltage_V"].to_numpy(float)[warm:] for r in records])
    y_hat = np.concatenate([model.simulate(r)[warm:] for r in records])
    return error_metrics(y, y_hat)


@functools.cache
def c20_ocv_curve() -> tuple[tuple[float, ...], tuple[float, ...]]:
    """The mean of the 25 °C C/20 test's discharge and charge branches at ``OCV_CURVE_SOC``
    (a structure's ``ocv_curve``; not a training or validation file of the drive cycles)."""
    table = read_measurement(PANASONIC.joinpath(*C20_FILE))
    mean = c20_ocv_branches(table, OCV_CURVE_SOC)["mean_V"]
    return tuple(OCV_CURVE_SOC.tolist()), tuple(np.round(mean, 5).tolist())


def pan_file(temp: str, name: str) -> Path:
    hits = sorted(PANASONIC.glob(f"{temp}/*/*{temp}_{name}_*.mat"))
    if len(hits) != 1:
        raise FileNotFoundError(f"Panasonic file {temp} {name}: found {hits}")
    return hits[0]


def hppc_file(temp: str) -> Path:
    (path,) = sorted(PANASONIC.glob(f"{temp}/5*/*HPPC*.mat"))
    return path


def pan_records(path: Path, capacity_Ah: float) -> list:
    table = read_measurement(path, capacity_Ah=capacity_Ah)
    return prepare_records(table, PAN_DT, max_gap_s=120.0)


@functools.cache  # read once per parity, used by every candidate and fold (only read)
def _hppc_records(temp: str, cap: float) -> tuple:
    return tuple(pan_records(hppc_file(temp), cap))


@functools.cache
def file_records(temp: str, name: str, cap: float) -> tuple:
    """The records of one drive-cycle file (cached: the records are only read)."""
    return tuple(pan_records(pan_file(temp, name), cap))


def hppc_levels(temp: str, cap: float, parity: int | None) -> list:
    """The HPPC records (one per SoC level) of even (``parity`` 0) or odd (1) index, or all
    (``None``)."""
    records = _hppc_records(temp, cap)
    return [r for k, r in enumerate(records) if parity is None or k % 2 == parity]


def cycle_records(cycles: tuple[str, ...], cap: float) -> list:
    """The drive cycles ``cycles`` at every temperature."""
    return [r for t in PAN_TEMPS for n in cycles for r in file_records(t, n, cap)]


def training_records(cycles: tuple[str, ...], pulses: int | bool | None, cap: float) -> list:
    """Drive cycles ``cycles`` at every temperature, plus HPPC levels of parity ``pulses``
    (``None``: all levels; ``False``: none)."""
    out = cycle_records(cycles, cap)
    if pulses is not False:
        out += [r for t in PAN_TEMPS for r in hppc_levels(t, cap, pulses)]
    return out


def weighted_training(
    cycles: tuple[str, ...], parity: int | None, pulse_weight: float, cap: float
) -> tuple[list, list[float]]:
    """The drive cycles (weight 1) and the HPPC levels of ``parity`` (weight ``pulse_weight``;
    0: none) and each record's weight."""
    drive = cycle_records(cycles, cap)
    pulses = [] if pulse_weight == 0.0 else training_records((), parity, cap)
    return drive + pulses, [1.0] * len(drive) + [float(pulse_weight)] * len(pulses)


def all_cycles() -> tuple[str, ...]:
    return tuple(f"Cycle_{k}" for k in range(1, FINAL + 1))


def make_lmn(structure, cap: float, tau: float, **settings) -> LmnCellModel:
    return LmnCellModel(
        structure, dt_s=PAN_DT, capacity_Ah=cap, relaxation_time_constant_s=tau, **settings
    )


def make_ecm(cap: float) -> Ecm2RcModel:
    """The ecm2rc baseline (current dead time 1, nodes 0/10/25 °C)."""
    return Ecm2RcModel(
        dt_s=PAN_DT, capacity_Ah=cap, current_delay=1, temperature_nodes=(0.0, 10.0, 25.0)
    )


def slug(name: str) -> str:
    return "".join(c if c.isalnum() else "-" for c in name.lower()).strip("-")
