"""Named lab runs with an on-disk cache: what ``nrmm lab run`` and the experiments call.

A run is keyed by a hash of its full configuration (lab version, cell, sensors, procedure,
signal and its parameters, temperature, seed). A finished run is written atomically, so an
interrupted run leaves nothing half-written and a repeated experiment resumes from what is
cached. The capacity check is cached the same way, once per cell configuration.
"""

from __future__ import annotations

import hashlib
import json
import os
from collections.abc import Callable, Mapping
from pathlib import Path
from types import MappingProxyType
from typing import Any

import numpy as np
import pandas as pd

from nrmm.lab import excitation
from nrmm.lab.cell import LfpCellConfig
from nrmm.lab.excitation import Signal
from nrmm.lab.procedure import CapacityCheck, ProcedureConfig, capacity_check, measure
from nrmm.lab.sensors import SensorModel
from nrmm.lab.simulator import VirtualCell
from nrmm.signals.io import atomic_write_parquet

__all__ = [
    "LAB_VERSION",
    "SIGNALS",
    "RunCache",
    "build_signal",
    "cached_capacity_check",
    "default_cache_dir",
    "run_signal",
]

# Raise when a change of the lab alters its results: old cache entries then stop matching.
LAB_VERSION = 2  # 2: the key holds the signal's initial SoC and ambient profile

SIGNALS: Mapping[str, Callable[..., Signal]] = MappingProxyType(
    {
        "step": excitation.step_profile,
        "random": excitation.random_excitation,
        "soc-validation": excitation.soc_validation,
        "temperature-validation": excitation.temperature_validation,
        "load-cycle": excitation.load_cycle,
    }
)


def default_cache_dir() -> Path:
    """``$NRMM_CACHE`` or ``.cache/nrmm-lab`` under the working directory."""
    return Path(os.environ.get("NRMM_CACHE", ".cache/nrmm-lab"))


class RunCache:
    """Parquet tables and JSON records in a folder, keyed by configuration hashes."""

    def __init__(self, root: str | os.PathLike[str] | None = None) -> None:
        self.root = Path(root) if root is not None else default_cache_dir()

    @staticmethod
    def key(payload: dict[str, Any]) -> str:
        """A stable hash of a JSON-serialisable configuration."""
        text = json.dumps(payload, sort_keys=True, default=_jsonable)
        return hashlib.sha256(text.encode()).hexdigest()[:24]

    def table_path(self, key: str) -> Path:
        """Where the table of ``key`` lives."""
        return self.root / f"{key}.parquet"

    def load_table(self, key: str) -> pd.DataFrame | None:
        """The cached table, or ``None``."""
        path = self.table_path(key)
        return pd.read_parquet(path) if path.exists() else None

    def store_table(self, key: str, table: pd.DataFrame) -> None:
        """Write ``table`` atomically."""
        atomic_write_parquet(table, self.table_path(key))

    def load_record(self, key: str) -> dict[str, Any] | None:
        """The cached JSON record, or ``None``."""
        path = self.root / f"{key}.json"
        return json.loads(path.read_text()) if path.exists() else None

    def store_record(self, key: str, record: dict[str, Any]) -> None:
        """Write ``record`` atomically."""
        path = self.root / f"{key}.json"
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_suffix(".json.tmp")
        tmp.write_text(json.dumps(record, sort_keys=True, default=_jsonable))
        os.replace(tmp, path)


def build_signal(name: str, capacity_Ah: float, **kwargs: Any) -> Signal:
    """The named signal of :data:`SIGNALS` for a cell of ``capacity_Ah``."""
    if name not in SIGNALS:
        raise ValueError(f"signal: expected one of {sorted(SIGNALS)}, got {name!r}")
    try:
        return SIGNALS[name](capacity_Ah=capacity_Ah, **kwargs)
    except TypeError as err:
        raise ValueError(f"signal {name!r}: bad parameters {sorted(kwargs)} ({err})") from None


def cached_capacity_check(
    config: LfpCellConfig | None = None,
    cache: RunCache | None = None,
    procedure: ProcedureConfig | None = None,
) -> CapacityCheck:
    """The capacity check of the cell ``config`` at 25 °C, from the cache when it was run before."""
    config = LfpCellConfig() if config is None else config
    procedure = ProcedureConfig() if procedure is None else procedure
    cache = RunCache() if cache is None else cache
    key = cache.key(
        {
            "lab": LAB_VERSION,
            "run": "capacity-check",
            "cell": config.to_dict(),
            "procedure": _jsonable(procedure),
        }
    )
    record = cache.load_record(key)
    if record is None:
        result, _ = capacity_check(VirtualCell(config), procedure=procedure)
        record = result.to_dict()
        cache.store_record(key, record)
    return CapacityCheck(
        capacity_Ah=float(record["capacity_Ah"]),
        rates_C=tuple(record["rates_C"]),
        discharge_Ah=tuple(record["discharge_Ah"]),
        charge_efficiency=tuple(record["charge_efficiency"]),
    )


def run_signal(
    name: str,
    temperature_degC: float = 25.0,
    seed: int = 0,
    duration_s: float | None = None,
    cache_dir: str | os.PathLike[str] | None = None,
    config: LfpCellConfig | None = None,
    sensors: SensorModel | None = None,
    procedure: ProcedureConfig | None = None,
    signal_kwargs: dict[str, Any] | None = None,
    signal: Signal | None = None,
    progress: bool = False,
) -> pd.DataFrame:
    """Measure a named signal (or a given ``signal``) on the virtual cell; cached.

    ``duration_s`` cuts the signal to its first seconds (the random signal is generated at that
    length). ``seed`` drives both the signal and the sensor noise. ``name="capacity-check"``
    returns the capacity-check table itself (1 s sampling, no ``soc`` column).
    """
    config = LfpCellConfig() if config is None else config
    sensors = SensorModel() if sensors is None else sensors
    procedure = ProcedureConfig() if procedure is None else procedure
    cache = RunCache(cache_dir)
    if name == "capacity-check":
        return _capacity_check_table(config, cache, procedure)
    check = cached_capacity_check(config, cache, procedure)
    if signal is None:
        kwargs = dict(signal_kwargs or {})
        if name == "random" and duration_s is not None:
            kwargs["duration_s"] = duration_s
        if name not in ("load-cycle",):
            kwargs.setdefault("seed", seed)
        # C-rates and SoC walks refer to the capacity this cell showed in its capacity check
        signal = build_signal(name, check.capacity_Ah, **kwargs)
    if duration_s is not None and duration_s < signal.duration_s:
        signal = _truncate(signal, duration_s)
    key = cache.key(
        {
            "lab": LAB_VERSION,
            "run": "signal",
            "cell": config.to_dict(),
            "sensors": sensors.to_dict(),
            "procedure": _jsonable(procedure),
            "signal": signal.name,
            "params": signal.params,
            "current": _digest(signal.current_A),
            "initial_soc": signal.initial_soc,
            "ambient": None if signal.ambient_degC is None else _digest(signal.ambient_degC),
            "temperature_degC": temperature_degC,
            "seed": seed,
        }
    )
    table = cache.load_table(key)
    if table is None:
        table = measure(
            signal,
            check.capacity_Ah,
            temperature_degC,
            config,
            sensors,
            procedure,
            seed=seed,
            progress=progress,
        )
        table.attrs["cache_key"] = key
        cache.store_table(key, table)
    # what the check measured, for the models' coulomb counting (the ``soc`` column counts the
    # true current at 1); not part of the stored table, so older cache entries get it too
    table.attrs["coulombic_efficiency"] = check.coulombic_efficiency
    return table


def _capacity_check_table(
    config: LfpCellConfig, cache: RunCache, procedure: ProcedureConfig
) -> pd.DataFrame:
    key = cache.key(
        {
            "lab": LAB_VERSION,
            "run": "capacity-check-table",
            "cell": config.to_dict(),
            "procedure": _jsonable(procedure),
        }
    )
    table = cache.load_table(key)
    if table is None:
        result, frame = capacity_check(VirtualCell(config), procedure=procedure)
        table = frame.drop(columns="charge_As")
        table.attrs.update(result.to_dict())
        cache.store_table(key, table)
    return table


def _digest(values: np.ndarray) -> str:
    return hashlib.sha256(np.ascontiguousarray(values, dtype=float).tobytes()).hexdigest()


def _truncate(signal: Signal, duration_s: float) -> Signal:
    n = max(2, round(duration_s / signal.dt_s))
    ambient = None if signal.ambient_degC is None else signal.ambient_degC[:n]
    params = {**signal.params, "truncated_to_s": duration_s}
    return Signal(
        signal.name, signal.dt_s, signal.current_A[:n], signal.initial_soc, ambient, params
    )


def _jsonable(value: Any) -> Any:
    if hasattr(value, "__dataclass_fields__"):
        from dataclasses import asdict

        return asdict(value)
    if hasattr(value, "tolist"):
        return value.tolist()
    raise TypeError(f"not JSON-serialisable: {type(value).__name__}")
