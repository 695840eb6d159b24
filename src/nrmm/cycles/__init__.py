"""Duty cycles of non-road machines: wheel-loader phase models, reference cycles, readers.

Tables follow the duty-cycle schema ``time_s`` (s), ``load_power_W`` (W, at the shaft)
``[, accelerator (0-1), driving_speed_m_s (m/s)]`` at 0.01 s (:mod:`nrmm.cycles.schema`).

* ``reference_cycle``: reference cycle 1-4 of Table 5.2 (s, W, 0-1, m/s) at 0.01 s
* ``REFERENCE_CYCLES``: their specifications: cycle type, duration (s), mean load (W)
* ``generate_cycle``: a random wheel-loader cycle of a type, duration (s) and seed
* ``CYCLE_TYPES``: the cycle types ``"y"``, ``"v"``, ``"load-carry"``
* ``operating_session``: hours of operation (duration in s) of changing cycle types
* ``Phase``: one phase: duration (s), load (W), accelerator (0-1), speed (m/s)
* ``render_phases``: phases -> duty-cycle table at 0.01 s
* ``read_duty_cycle``: a CSV/Parquet duty-cycle file -> validated table
* ``write_duty_cycle``: a table -> CSV/Parquet file
* ``validate_duty_cycle``: check columns, units and the 0.01 s grid
* ``resample_duty_cycle``: a log at any rate -> the 0.01 s grid (load energy conserved, W)
* ``vary_repetitions``: k repetitions of a cycle, each varied (durations, amplitude, pauses,
  noise; seeded); ``RepetitionVariation``: how much
* ``DUTY_CYCLE_COLUMNS``: the required columns ``time_s`` (s), ``load_power_W`` (W)

>>> from nrmm.cycles import reference_cycle
>>> cycle = reference_cycle(1)
>>> list(cycle.columns[:2]), float(cycle["time_s"].iloc[1])  # s
(['time_s', 'load_power_W'], 0.01)
"""

from nrmm.cycles.phases import Phase, render_phases
from nrmm.cycles.reference import REFERENCE_CYCLES, reference_cycle
from nrmm.cycles.repetitions import RepetitionVariation, vary_repetitions
from nrmm.cycles.resample import resample_duty_cycle
from nrmm.cycles.schema import (
    DUTY_CYCLE_COLUMNS,
    read_duty_cycle,
    validate_duty_cycle,
    write_duty_cycle,
)
from nrmm.cycles.session import operating_session
from nrmm.cycles.wheel_loader import CYCLE_TYPES, generate_cycle

__all__ = [
    "CYCLE_TYPES",
    "DUTY_CYCLE_COLUMNS",
    "REFERENCE_CYCLES",
    "Phase",
    "RepetitionVariation",
    "generate_cycle",
    "operating_session",
    "read_duty_cycle",
    "reference_cycle",
    "render_phases",
    "resample_duty_cycle",
    "validate_duty_cycle",
    "vary_repetitions",
    "write_duty_cycle",
]
