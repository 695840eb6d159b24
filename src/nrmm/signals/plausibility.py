"""Plausibility checks run before fitting or simulating: unit slips, sign slips, impossible values.

The schema (:mod:`nrmm.signals.schema`) rejects what cannot be a measurement at all; these checks
reject what can be one but, with the capacity, the machine or the stated start SoC, cannot be
*this* one: a current logged in mA or with the tester's sign, a load in kW in a W column, a load
the machine cannot carry, a duration or temperature no test has. Each ``*_findings`` function
returns a list of findings (one sentence each, naming its subject, the value found and what was
expected; empty when plausible), so callers can collect them from several inputs and then
:func:`enforce` them: refuse with every reason, or accept them as warnings to record in the
output's metadata (``--accept-implausible`` on the command line).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

__all__ = [
    "COUNTED_SOC_BOUNDS",
    "DEFAULT_MAX_C_RATE",
    "ImplausibleInputError",
    "bridge_energy_J",
    "counted_soc",
    "counted_soc_findings",
    "current_findings",
    "current_sign_findings",
    "duration_findings",
    "enforce",
    "fraction_findings",
    "load_capacity_findings",
    "load_unit_findings",
    "temperature_findings",
]

COUNTED_SOC_BOUNDS = (-0.25, 1.25)
DEFAULT_MAX_C_RATE = 40.0  # generous: power cells are rated for 10-30C pulses
# a load stated in kW but read as W: its peak is this fraction of the machine's power or less
_KW_AS_W_FRACTION = 2e-3


class ImplausibleInputError(ValueError):
    """Input that is readable but implausible; ``findings`` holds one sentence per reason."""

    def __init__(self, findings: Sequence[str]) -> None:
        self.findings = list(findings)
        super().__init__("; ".join(self.findings) + " (pass --accept-implausible to use it anyway)")


def enforce(findings: Sequence[str], accept: bool) -> list[str]:
    """Raise :class:`ImplausibleInputError` for ``findings`` unless ``accept``; then return them
    (the warnings to record in the output's metadata)."""
    if findings and not accept:
        raise ImplausibleInputError(findings)
    return list(findings)


def counted_soc(
    time_s: np.ndarray,
    current_A: np.ndarray,
    capacity_Ah: float,
    soc_start: float,
    max_step_s: float = 60.0,
) -> np.ndarray:
    """SoC counted from ``soc_start`` by integrating the current (positive charges), Ah-based.

    The current of a sample is held until the next one (left rectangle rule), as a tester logs;
    a step longer than ``max_step_s`` is a gap in the log (a pause, an unlogged rest) and counts
    no charge: holding the sample before it over hours would invent charge.
    """
    t = np.asarray(time_s, dtype=float)
    i = np.asarray(current_A, dtype=float)
    steps = np.diff(t)
    held = np.where(steps <= max_step_s, steps, 0.0)
    charge_As = np.concatenate([[0.0], np.cumsum(i[:-1] * held)])
    return soc_start + charge_As / (3600.0 * capacity_Ah)


def counted_soc_findings(
    time_s: np.ndarray,
    current_A: np.ndarray,
    capacity_Ah: float,
    soc_start: float,
    source: str,
    bounds: tuple[float, float] = COUNTED_SOC_BOUNDS,
) -> list[str]:
    """The counted SoC must stay within ``bounds``; a finding says which slip would explain it."""
    low, high = bounds
    soc = counted_soc(time_s, current_A, capacity_Ah, soc_start)
    if soc.min() >= low and soc.max() <= high:
        return []
    hints = []
    flipped = counted_soc(time_s, -np.asarray(current_A, float), capacity_Ah, soc_start)
    if flipped.min() >= low and flipped.max() <= high:
        hints.append("the tester counts discharge positive (--current-sign discharge-positive)")
    milli = counted_soc(time_s, 1e-3 * np.asarray(current_A, float), capacity_Ah, soc_start)
    if milli.min() >= low and milli.max() <= high:
        hints.append("the current is in mA (--scale current_A=1e-3)")
    hints.append("or the capacity (--capacity-Ah) or start SoC (--soc-start) is wrong")
    return [
        f"{source}: the SoC counted from {soc_start:g} with {capacity_Ah:g} Ah spans "
        f"{soc.min():.3g}..{soc.max():.3g}, expected within [{low:g}, {high:g}]; perhaps "
        + ", ".join(hints)
    ]


def current_findings(
    current_A: np.ndarray,
    capacity_Ah: float,
    source: str,
    max_current_A: float | None = None,
    max_c_rate: float = DEFAULT_MAX_C_RATE,
) -> list[str]:
    """``|current|`` must not exceed ``max_current_A`` (default: ``max_c_rate`` x capacity)."""
    limit = max_current_A if max_current_A is not None else max_c_rate * capacity_Ah
    peak = float(np.max(np.abs(current_A)))
    if peak <= limit:
        return []
    basis = "" if max_current_A is not None else f" ({max_c_rate:g}C of {capacity_Ah:g} Ah)"
    return [
        f"{source}: column 'current_A' reaches {peak:.4g} A, expected at most {limit:.4g} A"
        f"{basis}; a current in mA reads 1000x too high (--scale current_A=1e-3)"
    ]


def current_sign_findings(
    current_A: np.ndarray, voltage_V: np.ndarray, source: str, min_correlation: float = 0.3
) -> list[str]:
    """With current positive on charge, a step up in current steps the voltage up (the ohmic
    resistance is positive). A clearly negative relation of the steps means the tester counts
    discharge positive."""
    d_i = np.diff(np.asarray(current_A, dtype=float))
    d_v = np.diff(np.asarray(voltage_V, dtype=float))
    steps = np.abs(d_i) > 0.05 * np.max(np.abs(d_i), initial=0.0)
    if np.count_nonzero(steps) < 10:
        return []  # too few current steps to tell
    d_i, d_v = d_i[steps], d_v[steps]
    norm = float(np.sqrt(np.sum(d_i**2) * np.sum(d_v**2)))
    correlation = float(np.sum(d_i * d_v)) / norm if norm > 0 else 0.0
    if correlation >= -min_correlation:
        return []
    return [
        f"{source}: the voltage falls when the current rises (correlation of their steps "
        f"{correlation:.2f}); expected current positive on charge (--current-sign "
        "discharge-positive for a tester that counts discharge positive)"
    ]


def load_unit_findings(load_W: np.ndarray, machine_power_W: float, source: str) -> list[str]:
    """A load whose peak is a tiny fraction of the machine's power was most likely given in kW."""
    peak = float(np.max(np.abs(load_W)))
    if peak == 0.0 or peak > _KW_AS_W_FRACTION * machine_power_W:
        return []
    return [
        f"{source}: column 'load_power_W' peaks at {peak:.4g} W, {peak / machine_power_W:.2g} of "
        f"the machine's {machine_power_W / 1e3:.0f} kW; expected watts (a column in kW reads "
        "1000x too low)"
    ]


def bridge_energy_J(inertia_kg_m2: float, speed_high_rad_s: float, speed_low_rad_s: float) -> float:
    """Kinetic energy the shaft gives off slowing from ``speed_high`` to ``speed_low``."""
    return 0.5 * inertia_kg_m2 * (speed_high_rad_s**2 - speed_low_rad_s**2)


def load_capacity_findings(
    time_s: np.ndarray,
    load_W: np.ndarray,
    max_power_W: float,
    bridge_J: float,
    source: str,
) -> list[str]:
    """The load must not need more than the machine's ``max_power_W`` for longer than the shaft's
    stored energy ``bridge_J`` can bridge.

    The energy deficit is the Lindley recursion ``D_k = max(0, D_{k-1} + (P_k - P_max) dt)``: it
    grows while the load exceeds the machine and is repaid with every watt of spare power (the
    most generous recovery). A momentary peak above ``max_power_W`` passes; a load the machine
    cannot carry fails before the engine stalls in the simulation.
    """
    t = np.asarray(time_s, dtype=float)
    p = np.asarray(load_W, dtype=float)
    if t.size < 2:
        return []
    dt = np.diff(t, append=t[-1] + (t[-1] - t[-2]))
    excess = np.concatenate([[0.0], np.cumsum((p - max_power_W) * dt)])
    deficit = excess - np.minimum.accumulate(excess)  # closed form of the Lindley recursion
    over = np.flatnonzero(deficit > bridge_J)
    if over.size == 0:
        return []
    at = t[min(int(over[0]), t.size - 1)]
    return [
        f"{source}: column 'load_power_W' needs {deficit.max() / 1e3:.4g} kJ more than the "
        f"machine's {max_power_W / 1e3:.0f} kW can deliver, beyond the shaft's reserve from t = "
        f"{at:.4g} s (peak load {p.max() / 1e3:.4g} "
        f"kW); expected at most the {bridge_J / 1e3:.4g} kJ the shaft inertia can bridge (a load "
        "in the wrong unit, or beyond this machine)"
    ]


def duration_findings(duration_s: float, subject: str, max_s: float) -> list[str]:
    """A duration must be finite, positive and at most ``max_s``."""
    if math.isfinite(duration_s) and 0.0 < duration_s <= max_s:
        return []
    return [f"{subject}: {duration_s:g} s, expected a finite duration in (0, {max_s:g}] s"]


def temperature_findings(
    value_degC: float, subject: str, low_degC: float = -40.0, high_degC: float = 85.0
) -> list[str]:
    """A temperature must be finite and within ``[low, high]`` (default the automotive range)."""
    if math.isfinite(value_degC) and low_degC <= value_degC <= high_degC:
        return []
    return [
        f"{subject}: {value_degC:g} degC, expected a temperature within [{low_degC:g}, "
        f"{high_degC:g}] degC (kelvin reads about +273)"
    ]


def fraction_findings(value: float, subject: str) -> list[str]:
    """A state of charge given as a number must be a fraction in [0, 1]."""
    if math.isfinite(value) and 0.0 <= value <= 1.0:
        return []
    return [f"{subject}: {value:g}, expected a fraction in [0, 1] (a value in % reads 100x high)"]
