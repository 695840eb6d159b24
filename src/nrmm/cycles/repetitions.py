"""Varied repetitions of a duty cycle: what an operator does differently every time.

A cycle repeated back to back (``simulate(..., n_repeats=k)``, ``nrmm simulate --repeat k``) is
bit-identical in every repetition, which makes the cycle detector's job (section 4.4.2) easy.
:func:`vary_repetitions` makes each repetition differ the way a machine's repetitions do; it is
seeded and opt-in (the reference cycles themselves are unchanged). Per repetition, with the
spreads of :class:`RepetitionVariation`:

* **durations**: the repetition's length is the cycle's times a factor ``D`` drawn uniformly
  within ``1 ± duration_spread`` (±10 %); inside it, the cycle is cut into ``segments`` parts of
  equal length, each stretched by ``D g_s`` with ``g_s = u_s / mean(u)``, ``u_s`` uniform within
  ``1 ± phase_spread``: the phases are not all alike, the length stays ``D`` times the cycle's.
  The values at the new samples are interpolated linearly in the stretched (piecewise-linear)
  time;
* **amplitude**: the repetition's load is multiplied by one factor drawn uniformly within
  ``1 ± amplitude_spread`` (±15 %);
* **operator pauses**: with probability ``pause_probability``, a pause of a duration drawn
  uniformly in ``[pause_min_s, pause_max_s]`` follows the repetition: the load and the
  accelerator of the cycle's last sample held (an idling machine), driving speed 0;
* **noise**: low-pass filtered Gaussian noise on the load of the whole table (standard
  deviation ``noise_W``, first-order filter of time constant ``noise_tau_s``, as the phase
  model's noise, :class:`nrmm.cycles.phases.RenderSettings`).

**Energy bounds.** With ``E⁺`` and ``E⁻`` the positive and negative load energy of the cycle
(J, ``E⁻ <= 0``), ``a`` the amplitude spread and ``f_lo``, ``f_hi`` the smallest and largest
stretch of a part (``(1−d)(1−p)/(1+p)`` and ``(1+d)(1+p)/(1−p)``, ``d`` the duration and ``p``
the phase spread), a repetition's load energy without pause and noise lies in
``[(1−a) f_lo E⁺ + (1+a) f_hi E⁻, (1+a) f_hi E⁺ + (1−a) f_lo E⁻]`` (each stretched part's
energy scales with its factor, the load with the amplitude), up to the interpolation's
discretisation (:func:`repetition_energy_bounds_J`); a pause adds its held load times its
length.

The table gets the label column ``cycle_index`` (the repetition, 0-based, pauses included in
the repetition they follow), which :func:`nrmm.simulation.simulate` ignores.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields

import numpy as np
import pandas as pd
from scipy.signal import lfilter

from nrmm.cycles.schema import DEFAULT_DT_S, OPTIONAL_COLUMNS, validate_duty_cycle

__all__ = ["RepetitionVariation", "repetition_energy_bounds_J", "vary_repetitions"]


@dataclass(frozen=True)
class RepetitionVariation:
    """How much repetitions differ (module docstring); every field is validated.

    Attributes
    ----------
    duration_spread : float
        Half-width of the uniform length factor of each repetition, 0 <= value < 1 (±10 %).
    phase_spread : float
        Half-width of the uniform relative stretch of each part, 0 <= value < 1 (±10 %).
    amplitude_spread : float
        Half-width of the uniform load factor of each repetition, 0 <= value < 1 (±15 %).
    segments : int
        Parts of the cycle stretched independently, >= 1.
    pause_probability : float
        Chance of an operator pause after a repetition, 0..1.
    pause_min_s, pause_max_s : float
        Range of a pause's length (s), 0 < min <= max.
    noise_W : float
        Standard deviation of the load noise (W), >= 0.
    noise_tau_s : float
        Time constant of the noise's low-pass filter (s), > 0.
    """

    duration_spread: float = 0.10
    phase_spread: float = 0.10
    amplitude_spread: float = 0.15
    segments: int = 8
    pause_probability: float = 0.3
    pause_min_s: float = 1.0
    pause_max_s: float = 8.0
    noise_W: float = 3000.0
    noise_tau_s: float = 0.15

    def __post_init__(self) -> None:
        for f in fields(self):
            value = getattr(self, f.name)
            if isinstance(value, bool) or not isinstance(value, int | float):
                raise ValueError(f"variation.{f.name}: expected a number, got {value!r}")
            if not math.isfinite(value):
                raise ValueError(f"variation.{f.name}: expected a finite number, got {value!r}")
        for name in ("duration_spread", "phase_spread", "amplitude_spread"):
            value = getattr(self, name)
            if not 0.0 <= value < 1.0:
                raise ValueError(f"variation.{name}: expected 0 <= value < 1, got {value!r}")
        if not (isinstance(self.segments, int) and self.segments >= 1):
            raise ValueError(f"variation.segments: expected an integer >= 1, got {self.segments!r}")
        if not 0.0 <= self.pause_probability <= 1.0:
            raise ValueError(
                f"variation.pause_probability: expected 0 <= value <= 1, "
                f"got {self.pause_probability!r}"
            )
        if not 0.0 < self.pause_min_s <= self.pause_max_s:
            raise ValueError(
                "variation: expected 0 < pause_min_s <= pause_max_s, got "
                f"{self.pause_min_s!r}, {self.pause_max_s!r}"
            )
        if not self.noise_W >= 0.0:
            raise ValueError(f"variation.noise_W: expected >= 0, got {self.noise_W!r}")
        if not self.noise_tau_s > 0.0:
            raise ValueError(f"variation.noise_tau_s: expected > 0, got {self.noise_tau_s!r}")


def _stretched(table: pd.DataFrame, factors: np.ndarray, dt_s: float) -> pd.DataFrame:
    """The cycle with its equal parts stretched by ``factors`` (piecewise-linear time warp)."""
    n = len(table)
    t = np.arange(n) * dt_s
    length = n * dt_s  # the cycle covers n samples of dt each
    base_bounds = np.linspace(0.0, length, factors.size + 1)
    new_bounds = np.concatenate([[0.0], np.cumsum(np.diff(base_bounds) * factors)])
    n_new = max(1, round(new_bounds[-1] / dt_s))
    base_time = np.interp(np.arange(n_new) * dt_s, new_bounds, base_bounds)
    base_time = np.minimum(base_time, t[-1])  # the last sample holds to the end
    return pd.DataFrame({c: np.interp(base_time, t, table[c].to_numpy(float)) for c in table})


def _pause(table: pd.DataFrame, length_s: float, dt_s: float) -> pd.DataFrame:
    """An idling machine for ``length_s``: the last load and accelerator held, speed 0."""
    n = max(1, round(length_s / dt_s))
    last = table.iloc[-1].to_numpy(float)
    out = {c: np.full(n, value) for c, value in zip(table.columns, last, strict=True)}
    if "driving_speed_m_s" in out:
        out["driving_speed_m_s"][:] = 0.0
    return pd.DataFrame(out)


def vary_repetitions(
    cycle: pd.DataFrame,
    repetitions: int,
    seed: int,
    variation: RepetitionVariation | None = None,
    dt_s: float = DEFAULT_DT_S,
) -> pd.DataFrame:
    """``repetitions`` varied copies of ``cycle`` back to back (module docstring).

    Parameters
    ----------
    cycle : DataFrame
        A duty-cycle table (``time_s``, ``load_power_W`` in W, optional ``accelerator``,
        ``driving_speed_m_s``) at ``dt_s``; label columns are dropped.
    repetitions : int
        Number of repetitions, >= 1.
    seed : int
        Same seed, same table.
    variation : RepetitionVariation, optional
        Default: ±10 % durations, ±15 % amplitude, 30 % pauses of 1-8 s, 3 kW noise.

    Returns
    -------
    DataFrame
        The duty-cycle table at ``dt_s`` with ``cycle_index`` (the repetition of each row).
    """
    counted = isinstance(repetitions, int) and not isinstance(repetitions, bool)
    if not (counted and repetitions >= 1):
        raise ValueError(f"repetitions: expected an integer >= 1, got {repetitions!r}")
    v = variation if variation is not None else RepetitionVariation()
    base = validate_duty_cycle(cycle, source="cycle", dt_s=dt_s)
    signals = base[["load_power_W", *(c for c in OPTIONAL_COLUMNS if c in base)]]
    rng = np.random.default_rng(seed)
    parts, index = [], []
    for r in range(repetitions):
        length = rng.uniform(1.0 - v.duration_spread, 1.0 + v.duration_spread)
        u = rng.uniform(1.0 - v.phase_spread, 1.0 + v.phase_spread, v.segments)
        factors = length * u / u.mean()
        amplitude = rng.uniform(1.0 - v.amplitude_spread, 1.0 + v.amplitude_spread)
        part = _stretched(signals, factors, dt_s)
        part["load_power_W"] *= amplitude
        pieces = [part]
        if rng.uniform() < v.pause_probability:
            pieces.append(_pause(signals, rng.uniform(v.pause_min_s, v.pause_max_s), dt_s))
        for piece in pieces:
            parts.append(piece)
            index.append(np.full(len(piece), r, dtype=np.int64))
    table = pd.concat(parts, ignore_index=True)
    if v.noise_W > 0.0:  # first-order low-pass of white noise, scaled to the stationary σ
        a = math.exp(-dt_s / v.noise_tau_s)
        white = rng.standard_normal(len(table)) * v.noise_W * math.sqrt(1.0 - a * a)
        table["load_power_W"] += lfilter([1.0], [1.0, -a], white)
    table.insert(0, "time_s", np.arange(len(table)) * dt_s)
    table["cycle_index"] = np.concatenate(index)
    return table


def repetition_energy_bounds_J(
    cycle: pd.DataFrame, variation: RepetitionVariation | None = None, dt_s: float = DEFAULT_DT_S
) -> tuple[float, float]:
    """Bounds (J) of one varied repetition's load energy without pause and noise.

    ``[(1−a) f_lo E⁺ + (1+a) f_hi E⁻, (1+a) f_hi E⁺ + (1−a) f_lo E⁻]`` (module docstring)
    widened by the interpolation's discretisation: per stretched part, the largest load and
    load change over one sample times one sample (the sampled warp meets the energy of the
    continuous one to that order).
    """
    v = variation if variation is not None else RepetitionVariation()
    load = cycle["load_power_W"].to_numpy(float)
    e_pos = float(np.sum(np.maximum(load, 0.0))) * dt_s
    e_neg = float(np.sum(np.minimum(load, 0.0))) * dt_s
    p = v.phase_spread
    f_lo = (1.0 - v.duration_spread) * (1.0 - p) / (1.0 + p)
    f_hi = (1.0 + v.duration_spread) * (1.0 + p) / (1.0 - p)
    lo_f = (1.0 - v.amplitude_spread) * f_lo
    hi_f = (1.0 + v.amplitude_spread) * f_hi
    step = float(np.max(np.abs(np.diff(load)), initial=0.0)) + float(np.max(np.abs(load)))
    slack = (1.0 + v.amplitude_spread) * (v.segments + 1) * step * dt_s
    return lo_f * e_pos + hi_f * e_neg - slack, hi_f * e_pos + lo_f * e_neg + slack
