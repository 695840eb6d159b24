"""What the BMS's estimate costs: a run on the estimated SoC against the same run on the truth.

Both runs have the same cycle, strategy and plant; the only difference is where the EMS's SoC
comes from. Compared per cycle (averages over the repetitions):

* fuel as measured and **SoC-corrected** fuel ``m − λ ΔSoC`` (the studies' correction,
  :func:`nrmm.studies.runner.soc_corrected_fuel_g`), where ΔSoC is always the *true* SoC change
  of each run (the plant's ``soc`` column), never the estimate;
* the emissions CO, HC, NOx and soot;
* the time outside each limit (SoC window, current, voltage, speed range): the part of it that
  the run on the estimate adds over the run on the truth is what the estimate's error made the
  controllers violate (``estimate_added_<limit>_s``).
"""

from __future__ import annotations

import math
from typing import Any

__all__ = ["DEFAULT_SOC_VALUE_G", "compare_soc_sources"]

DEFAULT_SOC_VALUE_G = 1175.0  # g of fuel per unit SoC, the studies' default λ
_SPECIES = ("fuel_g", "co_g", "hc_g", "nox_g", "soot_g")
_LIMITS = (
    "time_soc_outside_s",
    "time_current_outside_s",
    "time_voltage_outside_s",
    "time_speed_below_min_s",
    "time_speed_above_max_s",
)


def _relative(new: float, base: float) -> float:
    return (new / base - 1.0) if base != 0.0 and math.isfinite(base) else math.nan


def compare_soc_sources(
    estimated: dict[str, Any], true: dict[str, Any], soc_value_g: float = DEFAULT_SOC_VALUE_G
) -> dict[str, Any]:
    """Differences of the summary ``estimated`` (EMS on the BMS's estimate) against ``true``.

    Returns keys ``true_soc_<quantity>`` (the reference run's values), ``<quantity>_change``
    (relative, fraction), ``fuel_corrected_g`` / ``true_soc_fuel_corrected_g`` and
    ``estimate_added_<limit>_s``.
    """
    from nrmm.studies.runner import soc_corrected_fuel_g

    out: dict[str, Any] = {"soc_value_g": soc_value_g}
    for key in _SPECIES:
        out[f"true_soc_{key}"] = true[key]
        out[f"{key.removesuffix('_g')}_change"] = _relative(estimated[key], true[key])
    corrected = soc_corrected_fuel_g(estimated["fuel_g"], estimated["delta_soc"], soc_value_g)
    reference = soc_corrected_fuel_g(true["fuel_g"], true["delta_soc"], soc_value_g)
    out["fuel_corrected_g"] = corrected
    out["true_soc_fuel_corrected_g"] = reference
    out["fuel_corrected_change"] = _relative(corrected, reference)
    out["true_soc_delta_soc"] = true["delta_soc"]
    for key in _LIMITS:
        out[f"true_soc_{key}"] = true[key]
        out[f"estimate_added_{key}"] = max(0.0, estimated[key] - true[key])
    return out
