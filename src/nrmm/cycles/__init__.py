"""Duty cycles of non-road machines: wheel-loader phase models, reference cycles, readers.

Tables follow the duty-cycle schema ``time_s, load_power_W[, accelerator, driving_speed_m_s]``
at 0.01 s (:mod:`nrmm.cycles.schema`).
"""

from nrmm.cycles.phases import Phase, RenderSettings, render_phases, scale_durations
from nrmm.cycles.reference import (
    REFERENCE_CYCLES,
    ReferenceCycleSpec,
    fit_accelerator_to_speed,
    reference_cycle,
)
from nrmm.cycles.schema import (
    DUTY_CYCLE_COLUMNS,
    LABEL_COLUMNS,
    OPTIONAL_COLUMNS,
    read_duty_cycle,
    validate_duty_cycle,
    write_duty_cycle,
)
from nrmm.cycles.session import operating_session
from nrmm.cycles.wheel_loader import CYCLE_TYPES, cycle_phases, generate_cycle, nominal_phases

__all__ = [
    "CYCLE_TYPES",
    "DUTY_CYCLE_COLUMNS",
    "LABEL_COLUMNS",
    "OPTIONAL_COLUMNS",
    "REFERENCE_CYCLES",
    "Phase",
    "ReferenceCycleSpec",
    "RenderSettings",
    "cycle_phases",
    "fit_accelerator_to_speed",
    "generate_cycle",
    "nominal_phases",
    "operating_session",
    "read_duty_cycle",
    "reference_cycle",
    "render_phases",
    "scale_durations",
    "validate_duty_cycle",
    "write_duty_cycle",
]
