"""The cell classes of the plant pack (``[battery] cell_class_*``): their defaults and checks.

A class is a number of series positions whose cells share a capacity factor and a resistance
factor (:class:`nrmm.powertrain.lmn_pack.CellClass`). Only the LMN pack has them; the ECM pack
has identical cells.
"""

from __future__ import annotations

import math
from typing import Any

__all__ = ["SHIPPED_CELL_CLASSES", "check_cell_classes", "resolve_cell_classes"]

# The shipped LMN pack's cell classes (series positions, capacity factors, resistance factors):
# the lab's virtual module's spread of new cells binned into 8 classes, rounded to 4 digits
# (nrmm.lab.module.pack_cell_classes(), a test checks them); for n_series = 192.
SHIPPED_CELL_CLASSES: tuple[tuple[float, ...], ...] = (
    (24.0,) * 8,
    (0.9754, 0.9861, 0.9920, 0.9973, 1.0013, 1.0062, 1.0131, 1.0234),
    (1.0146, 0.9858, 0.9943, 0.9882, 1.0015, 0.9927, 0.9849, 0.9942),
)
_SHIPPED_N_SERIES = 192
_FIELDS = ("cell_class_n_series", "cell_class_capacity_factors", "cell_class_resistance_factors")


def resolve_cell_classes(battery: Any) -> None:
    """Cell classes not given (None) become the pack's default: :data:`SHIPPED_CELL_CLASSES`
    on the LMN pack of 192 series positions, identical cells (empty lists) otherwise. Called
    by the frozen ``BatteryParameters`` before any check, so each field is set once."""
    shipped = battery.pack_model == "lmn" and battery.n_series == _SHIPPED_N_SERIES
    for name, default in zip(_FIELDS, SHIPPED_CELL_CLASSES, strict=True):
        if getattr(battery, name) is None:
            object.__setattr__(battery, name, default if shipped else ())


def check_cell_classes(battery: Any) -> None:
    """Raise ValueError naming the field when the classes do not fit the pack."""
    counts = battery.cell_class_n_series or ()
    capacity = battery.cell_class_capacity_factors or ()
    resistance = battery.cell_class_resistance_factors or ()
    lengths = {len(counts), len(capacity), len(resistance)}
    if (bool(counts) or lengths != {0}) and battery.pack_model != "lmn":
        raise ValueError(
            "battery.cell_class_*: used only with pack_model = 'lmn' (the ECM pack has "
            "identical cells)"
        )
    if len(lengths) != 1:
        raise ValueError(
            "battery.cell_class_n_series/cell_class_capacity_factors/"
            "cell_class_resistance_factors: expected lists of one length, got "
            f"{len(counts)}, {len(capacity)}, {len(resistance)}"
        )
    if any(n != int(n) or n < 1 for n in counts) or (counts and sum(counts) != battery.n_series):
        raise ValueError(
            f"battery.cell_class_n_series: expected whole numbers >= 1 adding up to "
            f"n_series = {battery.n_series}, got {list(counts)}"
        )
    for name, factors in (
        ("cell_class_capacity_factors", capacity),
        ("cell_class_resistance_factors", resistance),
    ):
        if any(not (math.isfinite(v) and v > 0.0) for v in factors):
            raise ValueError(f"battery.{name}: expected positive factors")
