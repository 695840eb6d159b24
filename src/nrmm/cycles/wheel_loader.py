"""Wheel-loader work cycles from a phase model of real operation (Fig. 1.2; Filla 2009, 2013).

No public wheel-loader load traces exist, so the cycles are synthesised from the phases drivers
go through (section 1.2): the **Y-cycle** (fill the bucket in the pile with a tractive + hydraulic
peak, reverse out with a direction change, drive to the truck while lifting, dump, return), the
**V-cycle** (the same with the truck at a right angle: two longer legs, less lifting while
driving) and **load-and-carry** (fill, carry over a longer distance at higher speed, dump, drive
back). Decelerations before every direction change are regenerative braking phases (negative load:
the drivetrain returns power to the shaft).

The nominal phase values below are engineering estimates for a 20-25 t wheel loader with a
215 kW engine (peak ~180 kW while filling, ~20 kW auxiliaries and hydraulic standby). Driver
variability is seeded: every phase duration and every load level/peak is drawn uniformly within
``± spread`` around its nominal value, the load carries low-pass filtered noise.

References
----------
R. Filla, "Quantifying operability of working machines", PhD thesis, Linköping University, 2011;
R. Filla, "Study of a method for assessing operability of working machines in physical and
virtual testing", Int. J. Vehicle Systems Modelling and Testing 7(3), 2012.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pandas as pd

from nrmm.cycles.phases import Phase, RenderSettings, render_repeated

__all__ = ["CYCLE_TYPES", "cycle_phases", "generate_cycle", "nominal_phases"]

# name, duration s, load kW, peak kW, accelerator, driving speed m/s
_Y = (
    ("approach pile", 3.0, 55.0, 0.0, 0.55, 1.8),
    ("bucket filling", 5.0, 95.0, 85.0, 0.95, 0.5),
    ("brake (direction change)", 1.5, -30.0, 0.0, 0.1, 0.2),
    ("reverse", 4.0, 70.0, 0.0, 0.5, -2.5),
    ("brake (direction change)", 1.5, -25.0, 0.0, 0.1, -0.3),
    ("drive to truck, lifting", 6.0, 105.0, 35.0, 0.75, 2.5),
    ("dumping", 3.5, 30.0, 0.0, 0.3, 0.0),
    ("reverse from truck", 4.0, 60.0, 0.0, 0.5, -2.5),
    ("brake (direction change)", 1.5, -25.0, 0.0, 0.1, -0.3),
    ("return, lowering", 4.5, 45.0, 0.0, 0.45, 2.0),
    ("idle", 2.0, 20.0, 0.0, 0.05, 0.0),
)
_V = (
    ("approach pile", 4.0, 50.0, 0.0, 0.5, 2.0),
    ("bucket filling", 4.5, 85.0, 75.0, 0.9, 0.4),
    ("brake (direction change)", 1.5, -30.0, 0.0, 0.1, 0.2),
    ("reverse, turning", 7.0, 55.0, 0.0, 0.45, -3.0),
    ("brake (direction change)", 2.0, -25.0, 0.0, 0.1, -0.3),
    ("drive to truck", 8.0, 70.0, 20.0, 0.55, 3.0),
    ("lift and dump", 5.0, 60.0, 25.0, 0.4, 0.3),
    ("reverse from truck", 6.0, 50.0, 0.0, 0.45, -3.0),
    ("brake (direction change)", 2.0, -25.0, 0.0, 0.1, -0.3),
    ("return", 7.0, 45.0, 0.0, 0.4, 2.5),
    ("idle", 3.0, 20.0, 0.0, 0.05, 0.0),
)
_LOAD_CARRY = (
    ("approach pile", 5.0, 55.0, 0.0, 0.55, 2.0),
    ("bucket filling", 6.0, 95.0, 80.0, 0.95, 0.5),
    ("brake (direction change)", 2.0, -30.0, 0.0, 0.1, 0.2),
    ("reverse", 6.0, 60.0, 0.0, 0.5, -2.5),
    ("brake (direction change)", 2.0, -25.0, 0.0, 0.1, -0.3),
    ("accelerate, lifting", 8.0, 110.0, 30.0, 0.8, 4.0),
    ("carry", 45.0, 65.0, 0.0, 0.65, 5.5),
    ("brake before dump", 3.0, -35.0, 0.0, 0.1, 1.5),
    ("dump", 6.0, 45.0, 20.0, 0.35, 0.0),
    ("reverse from dump", 6.0, 55.0, 0.0, 0.5, -2.5),
    ("brake (direction change)", 2.0, -25.0, 0.0, 0.1, -0.3),
    ("drive back", 40.0, 50.0, 0.0, 0.6, 6.0),
    ("brake at pile", 3.0, -30.0, 0.0, 0.1, 1.0),
    ("idle", 4.0, 20.0, 0.0, 0.05, 0.0),
)
_TEMPLATES = {"y": _Y, "v": _V, "load-carry": _LOAD_CARRY}
CYCLE_TYPES = tuple(_TEMPLATES)


def nominal_phases(cycle_type: str) -> list[Phase]:
    """The nominal (variability-free) phases of ``"y"``, ``"v"`` or ``"load-carry"``."""
    try:
        template = _TEMPLATES[cycle_type]
    except KeyError:
        raise ValueError(
            f"cycle_type: expected one of {list(CYCLE_TYPES)}, got {cycle_type!r}"
        ) from None
    return [
        Phase(name, d, 1e3 * load, acc, v, peak_W=1e3 * peak)
        for name, d, load, peak, acc, v in template
    ]


def cycle_phases(
    cycle_type: str,
    rng: np.random.Generator,
    spread: float = 0.15,
    load_scale: float = 1.0,
    tempo: float = 1.0,
) -> list[Phase]:
    """One work cycle with seeded driver variability.

    Parameters
    ----------
    cycle_type : str
        ``"y"``, ``"v"`` or ``"load-carry"``.
    rng : numpy Generator
    spread : float
        Relative half-width of the uniform variation of durations, loads and peaks.
    load_scale, tempo : float
        Operator/material factors: loads are multiplied by ``load_scale``, durations divided
        by ``tempo``.
    """
    if not 0.0 <= spread < 1.0:
        raise ValueError(f"spread: expected 0 <= spread < 1, got {spread!r}")
    if not (load_scale > 0 and tempo > 0):
        raise ValueError(f"load_scale, tempo: expected > 0, got {load_scale!r}, {tempo!r}")
    out = []
    for p in nominal_phases(cycle_type):
        u = rng.uniform(1.0 - spread, 1.0 + spread, 3)
        out.append(
            replace(
                p,
                duration_s=p.duration_s * u[0] / tempo,
                load_W=p.load_W * u[1] * load_scale,
                peak_W=p.peak_W * u[2] * load_scale,
            )
        )
    return out


def generate_cycle(
    cycle_type: str,
    duration_s: float,
    seed: int | None = None,
    spread: float = 0.15,
    settings: RenderSettings | None = None,
    mean_load_W: float | None = None,
) -> pd.DataFrame:
    """Repeat work cycles of one type (each with fresh variability) for exactly ``duration_s``.

    Parameters
    ----------
    cycle_type : str
        ``"y"``, ``"v"`` or ``"load-carry"``.
    duration_s : float
        Length of the table (the last, partial cycle is cut).
    seed : int, optional
        Same seed, same table.
    spread : float
        Driver variability (see :func:`cycle_phases`).
    settings : RenderSettings, optional
    mean_load_W : float, optional
        If given, the load is scaled by one factor so its mean equals this value.

    Returns
    -------
    DataFrame
        The duty-cycle table at 0.01 s.
    """
    nominal_phases(cycle_type)  # an unknown type is refused before any work
    table = render_repeated(
        lambda rng: cycle_phases(cycle_type, rng, spread), duration_s, seed, settings
    )
    if mean_load_W is not None:
        table["load_power_W"] *= mean_load_W / table["load_power_W"].mean()
    return table
