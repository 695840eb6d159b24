"""Phase model of machine operation: a work cycle is a sequence of phases, rendered at 0.01 s.

A :class:`Phase` holds a duration, a load level with an optional smooth peak
``P(s) = P_base + P_peak · sin²(π s)`` over the phase's normalised time s in 0..1, the driver's
accelerator angle α (0..1) and the driving speed (m/s, negative when reversing). Rendering joins
the phases with first-order transitions (the machine's inertia and the driver's hand) and adds
seeded, low-pass filtered noise on the load (ground, material and hydraulics).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace

import numpy as np
import pandas as pd
from scipy.signal import lfilter

__all__ = ["Phase", "RenderSettings", "render_phases", "render_repeated", "scale_durations"]


@dataclass(frozen=True)
class Phase:
    """One phase of a work cycle (load positive when the machine consumes shaft power)."""

    name: str
    duration_s: float
    load_W: float
    accelerator: float
    driving_speed_m_s: float
    peak_W: float = 0.0

    def __post_init__(self) -> None:
        if not self.duration_s > 0:
            raise ValueError(
                f"phase {self.name!r}: expected duration_s > 0, got {self.duration_s!r}"
            )
        if not 0.0 <= self.accelerator <= 1.0:
            raise ValueError(
                f"phase {self.name!r}: expected accelerator in 0..1, got {self.accelerator!r}"
            )


@dataclass(frozen=True)
class RenderSettings:
    """Transition time constants and load noise of :func:`render_phases`."""

    dt_s: float = 0.01
    load_tau_s: float = 0.25
    accelerator_tau_s: float = 0.3
    speed_tau_s: float = 0.8
    noise_W: float = 4000.0
    noise_tau_s: float = 0.15


def scale_durations(phases: Sequence[Phase], total_s: float) -> list[Phase]:
    """Stretch all phase durations by one factor so they sum to ``total_s``."""
    current = sum(p.duration_s for p in phases)
    factor = total_s / current
    return [replace(p, duration_s=p.duration_s * factor) for p in phases]


def _lowpass(x: np.ndarray, tau_s: float, dt_s: float, initial: float) -> np.ndarray:
    if tau_s <= 0:
        return x
    a = np.exp(-dt_s / tau_s)
    y, _ = lfilter([1.0 - a], [1.0, -a], x, zi=[a * initial])
    return y


def render_phases(
    phases: Sequence[Phase],
    seed: int | None = None,
    settings: RenderSettings | None = None,
    n_samples: int | None = None,
    rng: np.random.Generator | None = None,
) -> pd.DataFrame:
    """Render phases into a duty-cycle table at ``settings.dt_s``.

    Parameters
    ----------
    phases : sequence of Phase
    seed : int, optional
        Seed of the load noise (ignored when ``rng`` is given).
    settings : RenderSettings, optional
    n_samples : int, optional
        Exact number of samples; default ``round(sum of durations / dt)``. Phase boundaries
        are placed at the rounded cumulative times, so the total duration is exact.
    rng : numpy Generator, optional

    Returns
    -------
    DataFrame
        ``time_s, load_power_W, accelerator, driving_speed_m_s``.
    """
    if len(phases) == 0:
        raise ValueError("phases: expected at least one phase, got none")
    s = settings if settings is not None else RenderSettings()
    rng = rng if rng is not None else np.random.default_rng(seed)
    ends = np.cumsum([p.duration_s for p in phases])
    n = round(ends[-1] / s.dt_s) if n_samples is None else int(n_samples)
    bounds = np.concatenate([[0], np.round(ends / ends[-1] * n).astype(int)])
    load = np.empty(n)
    acc = np.empty(n)
    speed = np.empty(n)
    for p, lo, hi in zip(phases, bounds[:-1], bounds[1:], strict=True):
        m = hi - lo
        if m <= 0:
            continue
        shape = np.sin(np.pi * (np.arange(m) + 0.5) / m) ** 2
        load[lo:hi] = p.load_W + p.peak_W * shape
        acc[lo:hi] = p.accelerator
        speed[lo:hi] = p.driving_speed_m_s
    load = _lowpass(load, s.load_tau_s, s.dt_s, load[0])
    if s.noise_W > 0:
        a = np.exp(-s.dt_s / s.noise_tau_s)
        white = rng.standard_normal(n) * s.noise_W * np.sqrt(1.0 - a * a)
        load = load + lfilter([1.0], [1.0, -a], white)
    acc = np.clip(_lowpass(acc, s.accelerator_tau_s, s.dt_s, acc[0]), 0.0, 1.0)
    speed = _lowpass(speed, s.speed_tau_s, s.dt_s, speed[0])
    return pd.DataFrame(
        {
            "time_s": np.arange(n) * s.dt_s,
            "load_power_W": load,
            "accelerator": acc,
            "driving_speed_m_s": speed,
        }
    )


def render_repeated(
    next_cycle: Callable[[np.random.Generator], list[Phase]],
    duration_s: float,
    seed: int | None = None,
    settings: RenderSettings | None = None,
) -> pd.DataFrame:
    """Work cycles from ``next_cycle(rng)`` (each with fresh variability) back to back, rendered
    and cut to exactly ``duration_s`` (the last, partial cycle is cut); same seed, same table."""
    s = settings if settings is not None else RenderSettings()
    if not duration_s >= 2 * s.dt_s:
        raise ValueError(f"duration_s: expected at least {2 * s.dt_s} s, got {duration_s!r}")
    rng = np.random.default_rng(seed)
    phases: list[Phase] = []
    while sum(p.duration_s for p in phases) < duration_s:
        phases.extend(next_cycle(rng))
    n = round(duration_s / s.dt_s)
    total = sum(p.duration_s for p in phases)
    table = render_phases(phases, settings=s, n_samples=round(total / s.dt_s), rng=rng)
    return table.iloc[:n].reset_index(drop=True)
