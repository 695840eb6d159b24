"""Excitation and validation signals of chapter 3, as current profiles for the virtual bench.

All currents are in nrmm's sign (positive charges the cell) and scale with the cell's capacity
through C-rates, so the same signal fits Cell B (4.4 Ah) or any other cell. Each generator
returns a :class:`Signal`; randomness enters only through ``seed``.

* :func:`step_profile`: the conventional step profile (like Hu et al. 2011, Fig. 3.6).
* :func:`random_excitation`: a high-dynamic random multi-level signal within the current
  bounds and the SoC-dependent limitation ratio (Fig. 2.7c); training data until the optimal
  design of experiments replaces it.
* :func:`load_cycle`: a documented synthetic battery-current pattern of a wheel loader's work
  cycle (about 40 s), the "real load cycle" of the validation signals.
* :func:`soc_validation`: the load cycle repeated with alternately raised and lowered mean
  current so the SoC sweeps its range (section 3.4.1/3.4.2).
* :func:`temperature_validation`: the load cycle at several SoC levels while the chamber heats
  to 32 °C and cools to 18 °C (section 3.4.2).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
import pandas as pd

__all__ = [
    "LOAD_CYCLE_PHASES",
    "Signal",
    "limitation_ratio",
    "load_cycle",
    "random_excitation",
    "soc_validation",
    "step_profile",
    "temperature_validation",
]


@dataclass(frozen=True)
class Signal:
    """A current profile for the bench.

    Attributes
    ----------
    name
        Signal kind (``"step"``, ``"random"``, ...).
    dt_s
        Sampling interval; row ``k`` holds ``current_A[k]`` over the interval ending at ``k dt_s``.
    current_A
        Current samples (positive charges).
    initial_soc
        SoC the procedure discharges the cell to before the signal starts.
    ambient_degC
        Chamber temperature per sample, or ``None`` for the procedure's constant temperature.
    params
        The generator's arguments (part of the lab cache key).
    """

    name: str
    dt_s: float
    current_A: np.ndarray
    initial_soc: float
    ambient_degC: np.ndarray | None = None
    params: dict[str, Any] = field(default_factory=dict)

    @property
    def duration_s(self) -> float:
        """Length of the signal in s."""
        return float(self.current_A.size * self.dt_s)

    def soc_trajectory(self, capacity_Ah: float) -> np.ndarray:
        """SoC after each sample by coulomb counting from ``initial_soc``."""
        return self.initial_soc + np.cumsum(self.current_A) * self.dt_s / (3600.0 * capacity_Ah)

    def to_frame(self) -> pd.DataFrame:
        """``time_s, current_A`` (and ``ambient_degC``), as ``nrmm lab run --signal FILE`` reads."""
        frame = pd.DataFrame(
            {"time_s": self.dt_s * np.arange(self.current_A.size), "current_A": self.current_A}
        )
        if self.ambient_degC is not None:
            frame["ambient_degC"] = self.ambient_degC
        return frame


def limitation_ratio(
    soc: np.ndarray | float,
    soc_min: float = 0.05,
    soc_max: float = 0.95,
    band: float = 0.25,
    floor: float = 0.1,
) -> tuple[np.ndarray, np.ndarray]:
    """Fractions of the maximum discharge and charge current allowed at ``soc`` (Fig. 2.7c).

    Full current in the middle; towards ``soc_min`` the discharge current and towards
    ``soc_max`` the charge current fall linearly over ``band`` to ``floor``. This keeps the
    voltage within its limits indirectly, as in section 2.3.2.
    """
    soc = np.asarray(soc, dtype=float)
    discharge = np.clip((soc - soc_min) / band, floor, 1.0)
    charge = np.clip((soc_max - soc) / band, floor, 1.0)
    return discharge, charge


def step_profile(
    capacity_Ah: float = 4.4,
    dt_s: float = 0.01,
    soc_high: float = 0.9,
    soc_low: float = 0.1,
    crates: tuple[float, ...] = (0.5, 1.0, 1.5, 2.0, 2.5, 3.0),
    hold_s: tuple[float, float] = (10.0, 60.0),
    rest_s: float = 30.0,
    return_ratio: float = 0.4,
    seed: int = 0,
) -> Signal:
    """Alternating discharge and charge steps, each followed by a rest, walking the SoC down and up.

    Each step has a random rate from ``crates`` and a random hold in ``hold_s``. Walking down,
    every charge step returns ``return_ratio`` of the charge of the discharge step before it
    (its hold follows from its rate, clipped to ``hold_s``); walking up, the roles swap. The walk
    goes from ``soc_high`` to ``soc_low`` and back.
    """
    _check_capacity_dt(capacity_Ah, dt_s)
    if not 0.0 < soc_low < soc_high < 1.0:
        raise ValueError(f"expected 0 < soc_low < soc_high < 1, got {soc_low}, {soc_high}")
    rng = np.random.default_rng(seed)
    pieces: list[np.ndarray] = []
    soc = soc_high
    for direction in (-1.0, 1.0):
        target = soc_low if direction < 0 else soc_high
        while (soc - target) * direction < 0:
            rate_a, rate_b = rng.choice(crates, 2)
            hold_a = rng.uniform(*hold_s)
            hold_b = float(np.clip(return_ratio * rate_a * hold_a / rate_b, *hold_s))
            for sign, rate, hold in ((direction, rate_a, hold_a), (-direction, rate_b, hold_b)):
                pieces.append(_hold(sign * rate * capacity_Ah, hold, dt_s))
                pieces.append(_hold(0.0, rest_s, dt_s))
                soc += sign * rate * _round_hold(hold, dt_s) / 3600.0
    params = dict(
        capacity_Ah=capacity_Ah,
        dt_s=dt_s,
        soc_high=soc_high,
        soc_low=soc_low,
        crates=list(crates),
        hold_s=list(hold_s),
        rest_s=rest_s,
        return_ratio=return_ratio,
        seed=seed,
    )
    return Signal("step", dt_s, np.concatenate(pieces), soc_high, params=params)


def random_excitation(
    capacity_Ah: float = 4.4,
    dt_s: float = 0.01,
    duration_s: float = 3600.0,
    max_discharge_crate: float = 20.0,
    max_charge_crate: float = 10.0,
    hold_s: tuple[float, float] = (0.1, 2.0),
    soc_range: tuple[float, float] = (0.1, 0.9),
    initial_soc: float = 0.9,
    rest_probability: float = 0.1,
    seed: int = 0,
) -> Signal:
    """High-dynamic random multi-level current within the bounds and the limitation ratio.

    Levels are held for a random time in ``hold_s``; each level is a discharge with probability
    0.45 while the SoC walks down and 0.25 while it walks up (the walk turns at the ends of
    ``soc_range``), a rest with ``rest_probability``, and its magnitude is uniform up to the
    maximum current times the limitation ratio at the present SoC.
    """
    _check_capacity_dt(capacity_Ah, dt_s)
    low, high = soc_range
    if not 0.0 < low < high < 1.0 or not low <= initial_soc <= high:
        raise ValueError(
            f"expected 0 < soc_range[0] <= initial_soc <= soc_range[1] < 1, got "
            f"{soc_range}, {initial_soc}"
        )
    rng = np.random.default_rng(seed)
    n_total = round(duration_s / dt_s)
    pieces, n, soc, walking_down = [], 0, initial_soc, True
    while n < n_total:
        walking_down = (walking_down and soc > low) or (not walking_down and soc >= high)
        ratio_dis, ratio_ch = (float(r) for r in limitation_ratio(soc, low - 0.05, high + 0.05))
        draw = rng.uniform()
        if draw < rest_probability:
            level = 0.0
        elif draw < rest_probability + (0.45 if walking_down else 0.25):
            level = -rng.uniform(0.0, max_discharge_crate * ratio_dis) * capacity_Ah
        else:
            level = rng.uniform(0.0, max_charge_crate * ratio_ch) * capacity_Ah
        steps = min(max(1, round(rng.uniform(*hold_s) / dt_s)), n_total - n)
        pieces.append(np.full(steps, level))
        n += steps
        soc += level * steps * dt_s / (3600.0 * capacity_Ah)
    params = dict(
        capacity_Ah=capacity_Ah,
        dt_s=dt_s,
        duration_s=duration_s,
        max_discharge_crate=max_discharge_crate,
        max_charge_crate=max_charge_crate,
        hold_s=list(hold_s),
        soc_range=list(soc_range),
        initial_soc=initial_soc,
        rest_probability=rest_probability,
        seed=seed,
    )
    return Signal("random", dt_s, np.concatenate(pieces), initial_soc, params=params)


# The wheel loader's work cycle as battery current of the parallel hybrid (C-rate, positive =
# charge) per phase: (phase, duration in s, C-rate). Discharge peaks of 20C at digging and
# acceleration; charge from regenerative braking and lowering, and from load-point shifting
# (the engine charging through the ISG) while waiting, dumping and driving empty. The charge
# phases are scaled afterwards so the cycle has zero mean current (a factor near 0.85 here).
LOAD_CYCLE_PHASES: tuple[tuple[str, float, float], ...] = (
    ("wait: load-point shifting", 2.0, 6.0),
    ("approach pile", 3.0, -4.0),
    ("bucket filling: tractive + hydraulic peak", 2.0, -20.0),
    ("bucket filling: crowding", 3.0, -8.0),
    ("reversing: braking", 2.0, 12.0),
    ("direction change", 1.0, 4.0),
    ("accelerating to the truck", 1.5, -20.0),
    ("driving to the truck while lifting", 6.0, -7.0),
    ("braking at the truck", 2.0, 14.0),
    ("dumping: load-point shifting", 3.0, 6.0),
    ("reversing from the truck", 2.0, -12.0),
    ("braking", 2.0, 10.0),
    ("returning empty: load-point shifting", 5.0, 5.0),
    ("braking at the pile", 2.5, 14.0),
    ("lowering the boom", 3.0, 8.0),
    ("wait: load-point shifting", 2.0, 6.0),
)


def load_cycle(
    capacity_Ah: float = 4.4,
    dt_s: float = 0.01,
    peak_crate: float = 20.0,
    ramp_s: float = 0.2,
    jitter: float = 0.0,
    seed: int = 0,
) -> Signal:
    """One synthetic wheel-loader work cycle (about 40 s) of battery current, zero mean.

    Phases from :data:`LOAD_CYCLE_PHASES`, scaled so the largest discharge is ``peak_crate``;
    levels are joined by linear ramps of ``ramp_s``; ``jitter`` (relative) varies each phase's
    level and duration by seed, like a driver never repeating a cycle exactly.
    """
    _check_capacity_dt(capacity_Ah, dt_s)
    rng = np.random.default_rng(seed)
    largest = max(-c for _, _, c in LOAD_CYCLE_PHASES)
    levels, durations = [], []
    for _, duration, crate in LOAD_CYCLE_PHASES:
        factor = 1.0 + jitter * rng.uniform(-1.0, 1.0, 2)
        levels.append(crate / largest * peak_crate * factor[0] * capacity_Ah)
        durations.append(duration * factor[1])
    current = _ramped(np.asarray(levels), np.asarray(durations), ramp_s, dt_s)
    positive = current.clip(min=0.0).sum()
    current = np.where(current > 0, current * (-current.clip(max=0.0).sum() / positive), current)
    params = dict(
        capacity_Ah=capacity_Ah,
        dt_s=dt_s,
        peak_crate=peak_crate,
        ramp_s=ramp_s,
        jitter=jitter,
        seed=seed,
    )
    return Signal("load-cycle", dt_s, current, 0.5, params=params)


def soc_validation(
    capacity_Ah: float = 4.4,
    dt_s: float = 0.01,
    soc_targets: tuple[float, ...] = (0.85, 0.55, 0.7, 0.35, 0.5, 0.15, 0.45, 0.3, 0.8),
    offset_crate: float = 1.0,
    peak_crate: float = 20.0,
    jitter: float = 0.05,
    seed: int = 0,
) -> Signal:
    """The load cycle repeated, its mean lowered or raised by ``offset_crate`` leg by leg.

    The SoC starts at ``soc_targets[0]`` and walks to each next target in turn (whole cycles,
    so a target is passed by less than one cycle's charge); the mean changes direction at every
    target, which excites the dynamics more than one sweep (section 3.4.2).
    """
    _check_capacity_dt(capacity_Ah, dt_s)
    if len(soc_targets) < 2 or not all(0.0 < s < 1.0 for s in soc_targets):
        raise ValueError(f"soc_targets: expected >= 2 SoC values in (0, 1), got {soc_targets}")
    rng_seeds = np.random.default_rng(seed).integers(0, 2**31, 100_000)
    pieces, soc, k = [], soc_targets[0], 0
    for target in soc_targets[1:]:
        direction = np.sign(target - soc)
        while (target - soc) * direction > 0:
            cycle = load_cycle(capacity_Ah, dt_s, peak_crate, jitter=jitter, seed=int(rng_seeds[k]))
            current = cycle.current_A + direction * offset_crate * capacity_Ah
            pieces.append(current)
            soc += current.sum() * dt_s / (3600.0 * capacity_Ah)
            k += 1
    params = dict(
        capacity_Ah=capacity_Ah,
        dt_s=dt_s,
        soc_targets=list(soc_targets),
        offset_crate=offset_crate,
        peak_crate=peak_crate,
        jitter=jitter,
        seed=seed,
    )
    return Signal("soc-validation", dt_s, np.concatenate(pieces), soc_targets[0], params=params)


def temperature_validation(
    capacity_Ah: float = 4.4,
    dt_s: float = 0.01,
    soc_levels: tuple[float, ...] = (0.8, 0.5, 0.2),
    base_degC: float = 25.0,
    high_degC: float = 32.0,
    low_degC: float = 18.0,
    ramp_K_per_min: float = 0.5,
    move_crate: float = 1.0,
    peak_crate: float = 20.0,
    jitter: float = 0.05,
    seed: int = 0,
) -> Signal:
    """The load cycle at each SoC level while the chamber runs base → high → low → base.

    Between levels the cell is moved by a constant ``move_crate`` discharge (or charge). The
    chamber ramps at ``ramp_K_per_min``; the load cycles repeat (zero mean) for as long as the
    temperature programme lasts at each level.
    """
    _check_capacity_dt(capacity_Ah, dt_s)
    if not low_degC < base_degC < high_degC or not ramp_K_per_min > 0:
        raise ValueError("expected low_degC < base_degC < high_degC and a positive ramp")
    programme = _chamber_programme(base_degC, high_degC, low_degC, ramp_K_per_min, dt_s)
    seeds = np.random.default_rng(seed).integers(0, 2**31, 100_000)
    current_parts, ambient_parts, soc, k = [], [], soc_levels[0], 0
    for level in soc_levels:
        move_s = abs(level - soc) * 3600.0 / move_crate
        if move_s > 0:
            move = _hold(np.sign(level - soc) * move_crate * capacity_Ah, move_s, dt_s)
            current_parts.append(move)
            ambient_parts.append(np.full(move.size, base_degC))
            soc = level
        cycles: list[np.ndarray] = []
        while sum(c.size for c in cycles) < programme.size:
            cycles.append(
                load_cycle(
                    capacity_Ah, dt_s, peak_crate, jitter=jitter, seed=int(seeds[k])
                ).current_A
            )
            k += 1
        current_parts.append(np.concatenate(cycles)[: programme.size])
        ambient_parts.append(programme)
    params = dict(
        capacity_Ah=capacity_Ah,
        dt_s=dt_s,
        soc_levels=list(soc_levels),
        base_degC=base_degC,
        high_degC=high_degC,
        low_degC=low_degC,
        ramp_K_per_min=ramp_K_per_min,
        move_crate=move_crate,
        peak_crate=peak_crate,
        jitter=jitter,
        seed=seed,
    )
    return Signal(
        "temperature-validation",
        dt_s,
        np.concatenate(current_parts),
        soc_levels[0],
        ambient_degC=np.concatenate(ambient_parts),
        params=params,
    )


def _chamber_programme(
    base: float, high: float, low: float, ramp: float, dt_s: float
) -> np.ndarray:
    corners = np.array([base, high, low, base])
    minutes = np.concatenate([[0.0], np.cumsum(np.abs(np.diff(corners)) / ramp)])
    t = np.arange(0.0, minutes[-1] * 60.0, dt_s)
    return np.interp(t, minutes * 60.0, corners)


def _ramped(levels: np.ndarray, durations: np.ndarray, ramp_s: float, dt_s: float) -> np.ndarray:
    edges = np.concatenate([[0.0], np.cumsum(durations)])
    t = dt_s * np.arange(1, round(edges[-1] / dt_s) + 1)
    # knots: each level holds from ramp_s/2 after its start to ramp_s/2 before its end
    half = min(ramp_s, float(durations.min())) / 2.0
    knots_t = np.ravel(np.column_stack([edges[:-1] + half, edges[1:] - half]))
    knots_i = np.repeat(levels, 2)
    return np.interp(t, knots_t, knots_i)


def _round_hold(hold_s: float, dt_s: float) -> float:
    return max(1, round(hold_s / dt_s)) * dt_s


def _hold(current: float, hold_s: float, dt_s: float) -> np.ndarray:
    return np.full(round(_round_hold(hold_s, dt_s) / dt_s), float(current))


def _check_capacity_dt(capacity_Ah: float, dt_s: float) -> None:
    if not capacity_Ah > 0:
        raise ValueError(f"capacity_Ah: expected a positive capacity, got {capacity_Ah}")
    if not dt_s > 0:
        raise ValueError(f"dt_s: expected a positive interval, got {dt_s}")
