"""Finished repetitions of ``nrmm simulate``, written as they finish and read back to resume.

Inside the run folder, ``repetitions/`` holds per repetition ``rep-NNNNN.parquet`` (its results
table) and then ``rep-NNNNN.json`` (its summary row, the plant state after it and the battery
current of its last step), each written atomically; a repetition counts as finished when its
JSON file exists. An interrupted run keeps them; the same command resumes after the last
finished one (:func:`nrmm.simulation.simulate` with ``finished``). When the run is complete,
``results.parquet`` is assembled from them one row group per repetition (no whole time series in
memory) and the folder ``repetitions/`` is removed.
"""

from __future__ import annotations

import json
import shutil
from pathlib import Path
from typing import Any

from nrmm.cli.errors import CliError

__all__ = ["RepetitionStore"]

_STATE_FIELDS = (
    "speed_rad_s",
    "torque_ice_Nm",
    "torque_isg_Nm",
    "soc",
    "battery_degC",
    "isg_degC",
    "voltage_V",
    "stalled",
    "battery_power_limited",
)


def _plain(value: Any) -> Any:
    if hasattr(value, "item"):  # numpy scalars
        return value.item()
    return value


class RepetitionStore:
    """The ``repetitions/`` folder of a run folder at ``path``."""

    def __init__(self, path: Path) -> None:
        self.folder = Path(path) / "repetitions"

    def _stem(self, index: int) -> Path:
        return self.folder / f"rep-{index:05d}"

    def write(self, record: Any) -> None:
        """Write a finished :class:`nrmm.simulation.runner.RepetitionRecord` (table first)."""
        from nrmm.signals.io import atomic_write_parquet, atomic_write_text

        stem = self._stem(record.index)
        atomic_write_parquet(record.table, stem.with_suffix(".parquet"))
        payload = {
            "repetition": record.index,
            "summary": {k: _plain(v) for k, v in record.summary.items()},
            "end_state": dict(zip(_STATE_FIELDS, map(_plain, record.end_state), strict=True)),
            "end_current_A": float(record.end_current_A),
            "end_pack": record.end_pack,
        }
        # NaN is kept as the JSON token NaN (Python's reader takes it back exactly)
        atomic_write_text(json.dumps(payload, sort_keys=True) + "\n", stem.with_suffix(".json"))

    def finished(self, n_repeats: int) -> list[Any]:
        """The records of repetitions 0, 1, ... that finished (stops at the first missing)."""
        import pandas as pd

        from nrmm.powertrain.plants import PlantState
        from nrmm.simulation.runner import RepetitionRecord

        records = []
        for index in range(n_repeats):
            stem = self._stem(index)
            meta, table_path = stem.with_suffix(".json"), stem.with_suffix(".parquet")
            if not (meta.is_file() and table_path.is_file()):
                break
            try:
                payload = json.loads(meta.read_text(encoding="utf-8"))
                state = PlantState(**{k: payload["end_state"][k] for k in _STATE_FIELDS})
                table = pd.read_parquet(table_path)
                record = RepetitionRecord(
                    index,
                    table,
                    payload["summary"],
                    state,
                    float(payload["end_current_A"]),
                    payload.get("end_pack"),
                )
            except (OSError, ValueError, KeyError, TypeError) as err:
                raise CliError(
                    str(meta),
                    f"cannot be read back ({type(err).__name__}: {err})",
                    "expected a repetition this command wrote; rerun with --overwrite",
                ) from None
            records.append(record)
        return records

    def assemble(self, n_repeats: int, target: Path) -> None:
        """``target`` (results.parquet) from the repetitions' tables, one row group each."""
        import pyarrow.parquet as pq

        from nrmm.signals.io import atomic_file

        with atomic_file(target) as tmp:
            writer = None
            try:
                for index in range(n_repeats):
                    table = pq.read_table(self._stem(index).with_suffix(".parquet"))
                    if writer is None:
                        writer = pq.ParquetWriter(tmp, table.schema)
                    writer.write_table(table)
            finally:
                if writer is not None:
                    writer.close()

    def remove(self) -> None:
        """Remove ``repetitions/`` (after the run is complete)."""
        shutil.rmtree(self.folder, ignore_errors=True)
