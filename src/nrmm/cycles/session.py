"""A long operating session: a cycle type repeats a few times, then the operation changes.

Section 1.2: "Typical loading cycles - such as V or Y-cycles - are repeated periodically for a few
times and thereafter the operation is changed to another cycle." A session is a seeded sequence of
blocks; each block picks a cycle type different from the previous one, an operator/material
factor (load x U(0.85, 1.15), tempo x U(0.9, 1.1)) and a repeat count (3..8 cycles), and blocks
are separated by a transfer (idle or repositioning, 10..60 s). The labels ``cycle_type``
(``"y"``, ``"v"``, ``"load-carry"``, ``"transfer"``) and ``cycle_index`` (running number of the work
cycle, -1 during transfers) make it training data for load prediction and cycle detection.
"""

from __future__ import annotations

import numpy as np
import pandas as pd

from nrmm.cycles.phases import Phase, RenderSettings, render_phases
from nrmm.cycles.wheel_loader import CYCLE_TYPES, cycle_phases

__all__ = ["operating_session"]


def _transfer(rng: np.random.Generator) -> list[Phase]:
    duration = rng.uniform(10.0, 60.0)
    if rng.uniform() < 0.5:
        return [Phase("transfer: idle", duration, 20e3 * rng.uniform(0.8, 1.2), 0.05, 0.0)]
    drive = 0.8 * duration
    return [
        Phase("transfer: drive", drive, 45e3 * rng.uniform(0.8, 1.2), 0.6, 5.0),
        Phase("transfer: brake", 0.2 * duration, -25e3, 0.1, 0.5),
    ]


def operating_session(
    duration_s: float,
    seed: int | None = None,
    settings: RenderSettings | None = None,
    repeats: tuple[int, int] = (3, 8),
) -> pd.DataFrame:
    """Generate a session of ``duration_s`` seconds (hours are fine: 360 000 rows per hour).

    Parameters
    ----------
    duration_s : float
    seed : int, optional
        Same seed, same session.
    settings : RenderSettings, optional
    repeats : (int, int)
        Inclusive range of work cycles per block.

    Returns
    -------
    DataFrame
        Duty-cycle table with the label columns ``cycle_type`` and ``cycle_index``.
    """
    s = settings if settings is not None else RenderSettings()
    if not duration_s >= 2 * s.dt_s:
        raise ValueError(f"duration_s: expected at least {2 * s.dt_s} s, got {duration_s!r}")
    if not 1 <= repeats[0] <= repeats[1]:
        raise ValueError(f"repeats: expected 1 <= low <= high, got {repeats!r}")
    rng = np.random.default_rng(seed)
    phases: list[Phase] = []
    labels: list[tuple[str, int]] = []
    previous, index, total = "", 0, 0.0
    while total < duration_s:
        kind = str(rng.choice([t for t in CYCLE_TYPES if t != previous]))
        load_scale, tempo = rng.uniform(0.85, 1.15), rng.uniform(0.9, 1.1)
        for _ in range(int(rng.integers(repeats[0], repeats[1] + 1))):
            cycle = cycle_phases(kind, rng, load_scale=load_scale, tempo=tempo)
            phases.extend(cycle)
            labels.extend([(kind, index)] * len(cycle))
            index += 1
        transfer = _transfer(rng)
        phases.extend(transfer)
        labels.extend([("transfer", -1)] * len(transfer))
        total = sum(p.duration_s for p in phases)
        previous = kind
    n_total = round(total / s.dt_s)
    table = render_phases(phases, settings=s, n_samples=n_total, rng=rng)
    ends = np.cumsum([p.duration_s for p in phases])
    bounds = np.round(ends / ends[-1] * n_total).astype(int)
    phase_of_sample = np.searchsorted(bounds, np.arange(n_total), side="right")
    kinds = np.array([k for k, _ in labels])
    numbers = np.array([i for _, i in labels])
    table["cycle_type"] = kinds[phase_of_sample]
    table["cycle_index"] = numbers[phase_of_sample]
    n = round(duration_s / s.dt_s)
    return table.iloc[:n].reset_index(drop=True)
