"""Reader of the Panasonic 18650PF cell data (P. Kollmeyer, University of Wisconsin-Madison).

Kollmeyer, P. (2018). Panasonic 18650PF Li-ion Battery Data. Mendeley Data, V1,
doi:10.17632/wykht8y7tg.1. Each MATLAB file holds a struct ``meas`` with the fields
``TimeStamp, Voltage, Current, Ah, Wh, Power, Battery_Temp_degC, Time, Chamber_Temp_degC``.

What the reader does with the data's known quirks, so that no consumer has to:

* ``Current`` is already negative on discharge (our sign convention): taken as it is.
* Hidden pauses: in some files ``TimeStamp`` jumps by hours while ``Time`` runs on (the test
  was stopped and resumed). The reader compares both clocks and inserts every pause longer
  than ``pause_threshold_s`` into ``time_s``, so the rest appears as what it was: a gap.
  :func:`nrmm.signals.timing.split_at_gaps` then separates the contiguous records, and a
  dynamic model never carries its states across it. The pauses found are listed in
  ``table.attrs["pauses"]`` as ``(time_s, duration_s)`` pairs.
* Repeated time stamps (the logger wrote a row twice) are dropped, the last row kept;
  their count is in ``table.attrs["dropped_repeats"]``.
* Rests and charges are logged at a coarser rate than the 0.1 s of the drive cycles: the
  table keeps the native, non-uniform sampling; resampling is explicit
  (:func:`nrmm.signals.resample.resample_uniform`).
* The voltage responds one 0.1 s sample after the logged current
  (:func:`nrmm.signals.timing.estimate_response_lag` finds lag 1): kept as measured; models
  account for it with their dead time.
* Reference SoC: ``Ah`` is reset at the start of each test, and the drive cycles start from
  the 1C/4.2 V/50 mA CC-CV full charge, so ``soc = soc_start + Ah / capacity_Ah``. The
  capacity is a parameter (default the rated 2.9 Ah; the offset-corrected C/20 test gives
  about 2.8 Ah, see :func:`c20_capacity_Ah`) and is stated in ``table.attrs["capacity_Ah"]``.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pandas as pd

from nrmm.signals.schema import validate_measurement

__all__ = [
    "PANASONIC_CITATION",
    "PANASONIC_FIELDS",
    "RATED_CAPACITY_AH",
    "c20_capacity_Ah",
    "c20_ocv_branches",
    "read_panasonic_mat",
]

PANASONIC_FIELDS = ("TimeStamp", "Voltage", "Current", "Ah", "Battery_Temp_degC", "Time")
RATED_CAPACITY_AH = 2.9
PANASONIC_CITATION = (
    "Kollmeyer, P. (2018). Panasonic 18650PF Li-ion Battery Data. Mendeley Data, V1, "
    "doi:10.17632/wykht8y7tg.1"
)


def read_panasonic_mat(
    path: str | os.PathLike[str],
    capacity_Ah: float = RATED_CAPACITY_AH,
    soc_start: float = 1.0,
    pause_threshold_s: float = 60.0,
) -> pd.DataFrame:
    """Read one Panasonic 18650PF ``.mat`` file into a measurement table.

    Parameters
    ----------
    path
        The ``.mat`` file (struct ``meas``).
    capacity_Ah
        Capacity used for the reference ``soc`` column.
    soc_start
        SoC at the start of the file (1.0: the tests start from a full charge).
    pause_threshold_s
        A difference between the ``TimeStamp`` and ``Time`` clocks growing by more than
        this is a hidden pause and is inserted into ``time_s``.

    Returns
    -------
    pandas.DataFrame
        Columns ``time_s, current_A, voltage_V, temperature_degC, ambient_degC, soc``;
        (``ambient_degC`` only where the chamber temperature was logged); ``attrs`` carry
        ``source, capacity_Ah, soc_start, pauses, dropped_repeats, citation, notes``.
    """
    path = Path(path)
    if not capacity_Ah > 0.0:
        raise ValueError(f"capacity_Ah: expected a positive capacity, got {capacity_Ah}")
    meas = _load_meas(path)
    time_s = _column(meas, "Time", path)
    pauses = _hidden_pauses(meas, time_s, path, pause_threshold_s)
    for start, duration in pauses:
        time_s = np.where(time_s >= start, time_s + duration, time_s)
    columns = {
        "time_s": time_s,
        "current_A": _column(meas, "Current", path),
        "voltage_V": _column(meas, "Voltage", path),
        "temperature_degC": _column(meas, "Battery_Temp_degC", path),
        "soc": _column(meas, "Ah", path),
    }
    lengths = {name: len(values) for name, values in columns.items()}
    if len(set(lengths.values())) > 1:
        raise ValueError(
            f"{path}: the fields of struct 'meas' have different lengths {lengths}; expected one "
            "value per sample in each"
        )
    ah = columns.pop("soc")
    table = pd.DataFrame(columns)
    notes = []
    if hasattr(meas, "Chamber_Temp_degC"):
        chamber = _column(meas, "Chamber_Temp_degC", path)
        if len(chamber) == len(table) and np.isfinite(chamber).all():
            table["ambient_degC"] = chamber
        else:
            # The 0 and 10 degC files log no chamber temperature at all (NaN throughout):
            # the optional column is left out rather than invented.
            notes.append(f"ambient_degC left out: {np.count_nonzero(~np.isfinite(chamber))} NaN")
    table["soc"] = soc_start + ah / capacity_Ah
    n_before = len(table)
    table = table.drop_duplicates(subset="time_s", keep="last").reset_index(drop=True)
    table.attrs.update(
        source=str(path),
        capacity_Ah=float(capacity_Ah),
        soc_start=float(soc_start),
        pauses=[(float(s), float(d)) for s, d in pauses],
        dropped_repeats=n_before - len(table),
        citation=PANASONIC_CITATION,
        notes=notes,
    )
    return validate_measurement(table, source=str(path))


def c20_capacity_Ah(table: pd.DataFrame, threshold_A: float = 0.05) -> dict[str, float]:
    """Capacity from a C/20 discharge + charge test, corrected for a constant current offset.

    A constant sensor offset ``δ`` makes the discharge read ``Q_true - δ t_dis`` and the
    charge ``Q_true + δ t_ch``; requiring both to be the same true charge gives
    ``δ = (Q_ch - Q_dis) / (t_ch + t_dis)`` and ``Q_true = Q_dis + δ t_dis``.

    Returns
    -------
    dict
        ``capacity_Ah``, ``offset_A``, ``discharge_Ah``, ``charge_Ah`` (as logged).
    """
    t = table["time_s"].to_numpy(float)
    i = table["current_A"].to_numpy(float)
    dt = np.diff(t)
    i_held = i[1:]  # the logger reports the current over the interval that ends at the sample
    dis = i_held < -threshold_A
    ch = i_held > threshold_A
    if not dis.any() or not ch.any():
        raise ValueError("c20_capacity_Ah: expected both a discharge and a charge phase")
    q_dis = float(-np.sum(i_held[dis] * dt[dis]) / 3600.0)
    q_ch = float(np.sum(i_held[ch] * dt[ch]) / 3600.0)
    t_dis, t_ch = float(np.sum(dt[dis]) / 3600.0), float(np.sum(dt[ch]) / 3600.0)
    offset = (q_ch - q_dis) / (t_ch + t_dis)
    return {
        "capacity_Ah": q_dis + offset * t_dis,
        "offset_A": offset,
        "discharge_Ah": q_dis,
        "charge_Ah": q_ch,
    }


def c20_ocv_branches(
    table: pd.DataFrame, soc: np.ndarray, threshold_A: float = 0.05
) -> dict[str, np.ndarray]:
    """The discharge and charge voltage of a C/20 discharge + charge test at the SoC points
    ``soc``, the SoC counted from full with the offset-corrected current
    (:func:`c20_capacity_Ah`). Their mean cancels the IR drop at C/20 and the mean hysteresis:
    the cell's OCV, measured independently of any model (``discharge_V``, ``charge_V``,
    ``mean_V``)."""
    c20 = c20_capacity_Ah(table, threshold_A)
    t, i = table["time_s"].to_numpy(float), table["current_A"].to_numpy(float)
    v = table["voltage_V"].to_numpy(float)
    charge = np.cumsum((i - c20["offset_A"]) * np.diff(t, prepend=t[0])) / 3600.0
    dis, ch = i < -threshold_A, i > threshold_A
    counted = 1.0 + (charge - charge[np.argmax(dis)]) / c20["capacity_Ah"]
    v_dis = np.interp(soc, counted[dis][::-1], v[dis][::-1])
    v_ch = np.interp(soc, counted[ch], v[ch])
    return {"discharge_V": v_dis, "charge_V": v_ch, "mean_V": 0.5 * (v_dis + v_ch)}


def _load_meas(path: Path) -> object:
    from scipy.io import loadmat

    if not path.exists():
        raise ValueError(f"{path}: no such file")
    try:
        content = loadmat(path, squeeze_me=True, struct_as_record=False)
    except OSError:
        raise
    except Exception as err:
        # scipy's MATLAB parser reports a damaged or foreign file with whatever its internals
        # hit (MatReadError, IndexError, struct.error, zlib.error, EOFError, ...); every one of
        # them means the same thing here
        detail = " ".join(str(err).split()) or type(err).__name__
        raise ValueError(
            f"{path}: cannot be read as a MATLAB file ({detail}); expected a Panasonic 18650PF "
            ".mat file"
        ) from None
    if "meas" not in content:
        found = [k for k in content if not k.startswith("__")]
        raise ValueError(f"{path}: expected a struct 'meas' (Panasonic 18650PF), found {found}")
    meas = content["meas"]
    missing = [f for f in PANASONIC_FIELDS if not hasattr(meas, f)]
    if missing:
        raise ValueError(f"{path}: struct 'meas' lacks field(s) {missing}")
    return meas


def _column(meas: object, field: str, path: Path) -> np.ndarray:
    values = np.atleast_1d(np.asarray(getattr(meas, field)))
    try:
        return values.astype(float)
    except ValueError:
        raise ValueError(f"{path}: field 'meas.{field}' is not numeric") from None


def _hidden_pauses(
    meas: object, time_s: np.ndarray, path: Path, threshold_s: float
) -> list[tuple[float, float]]:
    raw = np.atleast_1d(np.asarray(meas.TimeStamp)).astype(str)  # type: ignore[attr-defined]
    # At midnight the logger writes the date alone ("3/19/2017"): that is 12:00:00 AM.
    has_time = np.char.find(raw, ":") >= 0
    stamps = pd.Series(np.where(has_time, raw, np.char.add(raw, " 12:00:00 AM")))
    try:
        clock = pd.to_datetime(stamps, format="%m/%d/%Y %I:%M:%S %p")
    except ValueError as err:
        raise ValueError(
            f"{path}: field 'meas.TimeStamp' is not M/D/YYYY h:mm:ss AM ({err})"
        ) from None
    wall_s = (clock - clock.iloc[0]).dt.total_seconds().to_numpy()
    growth = np.diff(wall_s - time_s)
    rows = np.flatnonzero(growth > threshold_s)
    return [(float(time_s[r + 1]), float(growth[r])) for r in rows]
