"""The four reference cycles of Table 5.2, synthesised to the table's statistics.

The dissertation's four cycles are field measurements that are not public. Their synthetic
analogs here are phase-model cycles (:mod:`nrmm.cycles.wheel_loader`) with a fixed seed each,
made to match Table 5.2:

* **duration**: the phases of the cycle(s) are stretched by one factor to the exact duration;
* **mean load**: the load is scaled by one factor to the exact mean;
* **mean engine speed on the conventional machine**: the accelerator is reshaped as
  ``α' = α^γ`` (monotone, keeps 0..1) with γ found by bisection so that the governor's speed
  demand (idle + α' (max − idle), section 5.2.3) averages ``mean_speed_rad_s`` plus a fixed
  ``speed_offset_rad_s``: the governed machine runs slightly above its demand on average
  (it overruns the demand drops of the braking phases). The offsets were set once from
  conventional runs; ``tests/cycles`` checks every cycle within 5 % of Table 5.2 on the
  conventional machine.

=====  ===========  ========  =========  ==========
cycle  type         duration  mean load  mean speed
=====  ===========  ========  =========  ==========
1      Y            38.48 s   70.1 kW    1236 rpm
2      V            54.15 s   61.3 kW    1215 rpm
3      load-carry   189.84 s  58.4 kW    1360 rpm
4      2 x Y        90.44 s   66.5 kW    1277 rpm
=====  ===========  ========  =========  ==========
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from types import MappingProxyType

import numpy as np
import pandas as pd

from nrmm.cycles.phases import RenderSettings, render_phases, scale_durations
from nrmm.cycles.wheel_loader import cycle_phases
from nrmm.powertrain.parameters import GovernorParameters, rpm_to_rad_s

__all__ = [
    "REFERENCE_CYCLES",
    "ReferenceCycleSpec",
    "fit_accelerator_to_speed",
    "reference_cycle",
]


@dataclass(frozen=True)
class ReferenceCycleSpec:
    """Targets of one reference cycle (Table 5.2) and how it is synthesised."""

    number: int
    cycle_type: str
    n_cycles: int
    duration_s: float
    mean_load_W: float
    mean_speed_rad_s: float
    seed: int
    speed_offset_rad_s: float = 0.0


REFERENCE_CYCLES: Mapping[int, ReferenceCycleSpec] = MappingProxyType(
    {
        1: ReferenceCycleSpec(1, "y", 1, 38.48, 70.1e3, rpm_to_rad_s(1236.0), 501, -3.25),
        2: ReferenceCycleSpec(2, "v", 1, 54.15, 61.3e3, rpm_to_rad_s(1215.0), 502, -3.71),
        3: ReferenceCycleSpec(3, "load-carry", 1, 189.84, 58.4e3, rpm_to_rad_s(1360.0), 503, -2.68),
        4: ReferenceCycleSpec(4, "y", 2, 90.44, 66.5e3, rpm_to_rad_s(1277.0), 504, -4.23),
    }
)


def fit_accelerator_to_speed(
    accelerator: np.ndarray, mean_demand_rad_s: float, governor: GovernorParameters
) -> np.ndarray:
    """Reshape ``α' = α^γ`` so the governor's mean speed demand equals ``mean_demand_rad_s``."""
    lo_w, hi_w = governor.idle_speed_rad_s, governor.max_speed_rad_s
    target = (mean_demand_rad_s - lo_w) / (hi_w - lo_w)
    a = np.clip(np.asarray(accelerator, float), 0.0, 1.0)
    if not 0.0 < target < 1.0 or not np.any((a > 0) & (a < 1)):
        raise ValueError(
            f"mean_demand_rad_s: expected a speed strictly between idle ({lo_w:.1f}) and max "
            f"({hi_w:.1f}) rad/s reachable by the accelerator, got {mean_demand_rad_s!r}"
        )
    lo, hi = -6.0, 6.0  # log γ; mean(α^γ) decreases in γ
    for _ in range(80):
        mid = 0.5 * (lo + hi)
        if np.mean(a ** np.exp(mid)) > target:
            lo = mid
        else:
            hi = mid
    return a ** np.exp(0.5 * (lo + hi))


def reference_cycle(
    number: int | str,
    governor: GovernorParameters | None = None,
    settings: RenderSettings | None = None,
) -> pd.DataFrame:
    """The synthetic analog of reference cycle ``number`` (1..4) of Table 5.2.

    Parameters
    ----------
    number : int or str
        1..4, or ``"reference-1"`` .. ``"reference-4"``.
    governor : GovernorParameters, optional
        The conventional machine's accelerator-to-speed map used to place the mean speed.
    settings : RenderSettings, optional

    Returns
    -------
    DataFrame
        Duty-cycle table at 0.01 s with accelerator and driving speed.
    """
    if isinstance(number, str):
        number = number.removeprefix("reference-")
        if not number.isdigit():
            raise ValueError(
                f"number: expected 1..4 or 'reference-1'..'reference-4', got {number!r}"
            )
        number = int(number)
    if number not in REFERENCE_CYCLES:
        raise ValueError(f"number: expected one of {sorted(REFERENCE_CYCLES)}, got {number!r}")
    spec = REFERENCE_CYCLES[number]
    gov = governor if governor is not None else GovernorParameters()
    s = settings if settings is not None else RenderSettings()
    rng = np.random.default_rng(spec.seed)
    phases = []
    for _ in range(spec.n_cycles):
        phases.extend(cycle_phases(spec.cycle_type, rng))
    phases = scale_durations(phases, spec.duration_s)
    table = render_phases(phases, settings=s, n_samples=round(spec.duration_s / s.dt_s), rng=rng)
    table["load_power_W"] *= spec.mean_load_W / table["load_power_W"].mean()
    table["accelerator"] = fit_accelerator_to_speed(
        table["accelerator"].to_numpy(), spec.mean_speed_rad_s + spec.speed_offset_rad_s, gov
    )
    return table
