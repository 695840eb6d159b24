"""One section of a machine file (TOML) into its parameter dataclass: the keys people write
(rpm, kW, %) converted to the SI fields of :mod:`nrmm.powertrain.parameters`."""

from __future__ import annotations

import math
from dataclasses import fields
from pathlib import Path
from typing import Any

__all__ = ["section_from_mapping"]

_RPM_TO_RAD_S = 2.0 * math.pi / 60.0  # as parameters.RPM_TO_RAD_S (which imports this module)

# TOML key -> (dataclass field, factor to SI)
_CONVERSIONS: dict[str, tuple[str, float]] = {
    "speed_min_rpm": ("speed_min_rad_s", _RPM_TO_RAD_S),
    "speed_max_rpm": ("speed_max_rad_s", _RPM_TO_RAD_S),
    "stall_speed_rpm": ("stall_speed_rad_s", _RPM_TO_RAD_S),
    "rated_speed_rpm": ("rated_speed_rad_s", _RPM_TO_RAD_S),
    "source_rated_speed_rpm": ("source_rated_speed_rad_s", _RPM_TO_RAD_S),
    "idle_speed_rpm": ("idle_speed_rad_s", _RPM_TO_RAD_S),
    "max_speed_rpm": ("max_speed_rad_s", _RPM_TO_RAD_S),
    "rated_power_kW": ("rated_power_W", 1e3),
    "source_rated_power_kW": ("source_rated_power_W", 1e3),
    "max_power_kW": ("max_power_W", 1e3),
    "peak_power_kW": ("peak_power_W", 1e3),
    "source_peak_power_kW": ("source_peak_power_W", 1e3),
    "soc_min_percent": ("soc_min", 0.01),
    "soc_max_percent": ("soc_max", 0.01),
    "initial_soc_percent": ("initial_soc", 0.01),
}


def section_from_mapping(cls: type, name: str, raw: dict[str, Any], base_dir: Path | None) -> Any:
    """The dataclass ``cls`` of the machine file's section ``[name]``: each TOML key converted
    to its SI field, a ``*_file`` reference resolved from ``base_dir``; an error names the
    section and key."""
    from nrmm.powertrain.map_files import resolve_reference

    if not isinstance(raw, dict):
        raise ValueError(f"[{name}]: expected a section with its keys, got {raw!r}")
    allowed = {f.name for f in fields(cls)}
    kwargs: dict[str, Any] = {}
    for key, value in raw.items():
        field_name, factor = _CONVERSIONS.get(key, (key, 1.0))
        if field_name not in allowed:
            raise ValueError(
                f"[{name}] {key}: unknown parameter; expected one of "
                f"{sorted(allowed | {k for k, (f, _) in _CONVERSIONS.items() if f in allowed})}"
            )
        if isinstance(value, list):
            value = tuple(float(v) for v in value)
        elif isinstance(value, str) and field_name.endswith("_file"):
            value = resolve_reference(value, base_dir)
        elif factor != 1.0:
            value = float(value) * factor
        kwargs[field_name] = value
    try:
        return cls(**kwargs)
    except ValueError as err:  # name the file's key beside the SI field it became
        text = str(err)
        for key in raw:
            field_name = _CONVERSIONS.get(key, (key, 1.0))[0]
            if field_name != key:
                text = text.replace(f"{name}.{field_name}", f"[{name}] {key} ({field_name})")
        raise ValueError(text) from None
