r"""Constraints and extensions of the optimal excitation (section 2.3.2, Fig. 2.7; section 2.3.4).

**Constraints from a real load cycle** (Fig. 2.7):

1. the distribution density of the load current by a histogram of ``n_intervals`` intervals
   (:func:`load_histogram`, Fig. 2.7b);
2. lower and upper current bounds at the interval limits, 3. held for durations in proportion
   to the densities (:func:`histogram_bounds`, Fig. 2.7d). Each interval's total time is cut
   into pieces of at most ``max_piece_s`` and the pieces are interleaved (round robin), so every
   current range recurs throughout the sequence instead of one long block per range;
4. the SoC-dependent limitation ratio of the physical minimum / maximum current (Fig. 2.7c),
   which keeps the voltage within its limits indirectly (:func:`limit_bounds`). The ratio is a
   callable ``soc -> (discharge fraction, charge fraction)``, e.g.
   :func:`nrmm.lab.limitation_ratio` (passed in: this layer does not import the lab).

**Extensions** (section 2.3.4, :func:`design_excitation`): the optimised sequences are made at
``n_levels`` SoC levels evenly spread over the SoC range of interest (level ``j`` at the centre
of the ``j``-th of ``n_levels`` equal parts, walked from the top down). In front of each
sequence a constant-current pulse moves the SoC to its level, followed by a rest of
``rest_ratio`` (8) times the pulse duration; a last pulse and rest follow the last sequence.
Each pulse starts where the SoC actually is (after the drift of the sequence before it), so
its duration compensates that drift: every level is reached exactly (up to rounding). Pulses
use ``pulse_crate`` times the limitation ratio; a pulse shorter than ``min_pulse_s`` (tied to
the longest time constant) is lengthened at a lower current. SoC here is the plain coulomb
count of the planned current (``Signal.soc_trajectory`` of the lab: no coulombic efficiency).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import pandas as pd

from nrmm.battery.doe.fisher import criteria, fisher_information, sensitivities
from nrmm.battery.doe.optimizer import DOptimalDesign
from nrmm.battery.models.cell import LmnCellModel

__all__ = [
    "ExcitationDesign",
    "design_excitation",
    "histogram_bounds",
    "limit_bounds",
    "load_histogram",
    "signal_log_det",
]

Ratio = Callable[[Any], tuple[Any, Any]]


def load_histogram(current_A: np.ndarray, n_intervals: int = 6) -> tuple[np.ndarray, np.ndarray]:
    """Interval edges (A, ``n_intervals + 1``) and densities (fractions summing to 1), Fig. 2.7b."""
    current_A = np.asarray(current_A, float)
    if current_A.ndim != 1 or current_A.size < 2 or not np.isfinite(current_A).all():
        raise ValueError(
            f"load current: expected a finite 1-D signal of >= 2 samples, got shape "
            f"{current_A.shape}"
        )
    if int(n_intervals) != n_intervals or n_intervals < 1:
        raise ValueError(f"n_intervals: expected an integer >= 1, got {n_intervals!r}")
    if np.ptp(current_A) <= 0.0:
        raise ValueError("load current: expected a varying current, got a constant")
    counts, edges = np.histogram(current_A, bins=int(n_intervals))
    return edges, counts / counts.sum()


def histogram_bounds(
    current_A: np.ndarray,
    n_samples: int,
    dt_s: float,
    n_intervals: int = 6,
    max_piece_s: float = 2.0,
) -> tuple[np.ndarray, np.ndarray]:
    """Sample-wise bounds ``(lower_A, upper_A)`` of ``n_samples`` from the load histogram.

    Interval ``j`` bounds the current to ``[edge_j, edge_{j+1}]`` for a share of the samples
    equal to its density (largest-remainder rounding); empty intervals get no time.
    """
    if int(n_samples) != n_samples or n_samples < 1:
        raise ValueError(f"n_samples: expected an integer >= 1, got {n_samples!r}")
    if not dt_s > 0.0 or not max_piece_s >= dt_s:
        raise ValueError(f"expected dt_s > 0 and max_piece_s >= dt_s, got {dt_s}, {max_piece_s}")
    edges, density = load_histogram(current_A, n_intervals)
    exact = density * n_samples
    share = np.floor(exact).astype(int)
    share[np.argsort(exact - share)[::-1][: n_samples - share.sum()]] += 1
    piece = max(1, round(max_piece_s / dt_s))
    queues = [[piece] * (s // piece) + ([s % piece] if s % piece else []) for s in share]
    lower, upper = [], []
    while any(queues):
        for j, queue in enumerate(queues):  # round robin over the intervals
            if queue:
                n = queue.pop(0)
                lower.append(np.full(n, edges[j]))
                upper.append(np.full(n, edges[j + 1]))
    return np.concatenate(lower), np.concatenate(upper)


def limit_bounds(
    lower_A: np.ndarray,
    upper_A: np.ndarray,
    soc: np.ndarray | float,
    max_discharge_A: float,
    max_charge_A: float,
    ratio: Ratio,
) -> tuple[np.ndarray, np.ndarray]:
    """Bounds clipped to the physical currents times the limitation ratio at ``soc`` (Fig. 2.7c)."""
    if not max_discharge_A > 0.0 or not max_charge_A > 0.0:
        raise ValueError(
            f"expected positive maximum discharge/charge currents, got {max_discharge_A}, "
            f"{max_charge_A}"
        )
    frac_dis, frac_ch = (np.asarray(r, float) for r in ratio(soc))
    low_lim = -max_discharge_A * frac_dis
    high_lim = max_charge_A * frac_ch
    lower = np.clip(np.asarray(lower_A, float), low_lim, high_lim)
    upper = np.clip(np.asarray(upper_A, float), low_lim, high_lim)
    return lower, upper


@dataclass(frozen=True)
class ExcitationDesign:
    """The extended optimal excitation: current, bounds, planned SoC and its segments."""

    dt_s: float
    current_A: np.ndarray
    lower_A: np.ndarray
    upper_A: np.ndarray
    initial_soc: float
    capacity_Ah: float
    segments: pd.DataFrame  # kind, level, start, n_samples, current_A, soc_target
    levels: list[dict[str, float]] = field(default_factory=list)  # per level: log-dets, drift

    def soc(self) -> np.ndarray:
        """Planned SoC after each sample (plain coulomb count)."""
        return self.initial_soc + np.cumsum(self.current_A) * self.dt_s / (3600 * self.capacity_Ah)

    def to_frame(self) -> pd.DataFrame:
        """``time_s, current_A, lower_A, upper_A, soc_planned`` (what ``nrmm lab run`` reads)."""
        frame = pd.DataFrame(
            {
                "time_s": self.dt_s * np.arange(self.current_A.size),
                "current_A": self.current_A,
                "lower_A": self.lower_A,
                "upper_A": self.upper_A,
                "soc_planned": self.soc(),
            }
        )
        frame.attrs.update(initial_soc=self.initial_soc, capacity_Ah=self.capacity_Ah)
        return frame


def design_excitation(
    model: LmnCellModel,
    load_current_A: np.ndarray,
    soc_range: tuple[float, float],
    ratio: Ratio,
    n_levels: int = 3,
    sequence_s: float = 60.0,
    n_intervals: int = 6,
    max_piece_s: float = 2.0,
    max_discharge_A: float | None = None,
    max_charge_A: float | None = None,
    pulse_crate: float = 5.0,
    min_pulse_s: float = 10.0,
    rest_ratio: float = 8.0,
    temperature_degC: float = 22.5,
    max_iter: int = 200,
    seed: int = 0,
    charge_neutral: bool = False,
    limit_passes: int = 3,
) -> ExcitationDesign:
    """D-optimal sequences at ``n_levels`` SoC levels, joined by pulses and rests (section 2.3.4).

    ``max_discharge_A`` / ``max_charge_A`` default to the largest discharge / charge of the
    load cycle. Each sequence is optimised by :class:`~nrmm.battery.doe.fisher.DOptimalDesign`
    from a random start (seed ``seed + level``) under the histogram bounds clipped by the limitation
    ratio at its level; ``charge_neutral`` keeps each sequence's net charge at zero
    (:class:`~nrmm.battery.doe.fisher.DOptimalDesign`), else the next pulse compensates its drift.
    The limitation ratio is applied along the sequence's own SoC trajectory: up to
    ``limit_passes`` warm-started re-optimisations under the bounds of the previous trajectory;
    ``levels[j]["limit_violation_A"]`` reports what remains (0 when the bounds hold).
    """
    model._check_fitted()
    low, high = (float(s) for s in soc_range)
    if not 0.0 < low < high < 1.0:
        raise ValueError(f"soc_range: expected 0 < low < high < 1, got {soc_range}")
    if int(limit_passes) != limit_passes or limit_passes < 1:
        raise ValueError(f"limit_passes: expected an integer >= 1, got {limit_passes!r}")
    if int(n_levels) != n_levels or n_levels < 1:
        raise ValueError(f"n_levels: expected an integer >= 1, got {n_levels!r}")
    if not rest_ratio >= 0.0 or not pulse_crate > 0.0 or not min_pulse_s > 0.0:
        raise ValueError(
            f"expected rest_ratio >= 0, pulse_crate > 0, min_pulse_s > 0, got {rest_ratio}, "
            f"{pulse_crate}, {min_pulse_s}"
        )
    load = np.asarray(load_current_A, float)
    dt_s, capacity = model.dt_s_, model.capacity_Ah_
    max_dis = float(-load.min()) if max_discharge_A is None else float(max_discharge_A)
    max_ch = float(load.max()) if max_charge_A is None else float(max_charge_A)
    n_seq = round(sequence_s / dt_s)
    seq_lower, seq_upper = histogram_bounds(load, n_seq, dt_s, n_intervals, max_piece_s)
    levels = high - (np.arange(n_levels) + 0.5) * (high - low) / n_levels
    pieces: list[tuple[str, float, np.ndarray, np.ndarray, np.ndarray, float]] = []
    soc, hyst, info = high, -1.0, []

    def pulse(target: float, level: float) -> None:
        nonlocal soc, hyst
        current = _pulse(soc, target, capacity, dt_s, pulse_crate, min_pulse_s, ratio)
        if current.size:
            pieces.append(("pulse", level, current, current, current, target))
            rest = np.zeros(round(rest_ratio * current.size))
            pieces.append(("rest", level, rest, rest, rest, target))
            soc += current.sum() * dt_s / (3600.0 * capacity)
            hyst = float(np.sign(current[0]))

    for j, level in enumerate(levels):
        pulse(float(level), float(level))
        # the limitation ratio along the sequence's own SoC: re-optimise (warm start) under the
        # bounds of the last trajectory until they hold along the new one
        soc_path = np.full(n_seq, float(level))
        initial: np.ndarray | None = None
        start_log_det = float("nan")
        for n_pass in range(int(limit_passes)):
            lo, hi = limit_bounds(seq_lower, seq_upper, soc_path, max_dis, max_ch, ratio)
            opt = DOptimalDesign(
                max_iter=max_iter,
                temperature_degC=temperature_degC,
                hysteresis_start=hyst,
                seed=seed + j,
                charge_neutral=charge_neutral,
            ).fit(model, lo, hi, soc_start=float(level), initial_A=initial)
            if n_pass == 0:
                start_log_det = float(opt.initial_log_det_)
            u = np.asarray(opt.current_A_, float)
            initial = u
            soc_path = level + np.cumsum(u) * dt_s / (3600.0 * capacity)
            lo_now, hi_now = limit_bounds(seq_lower, seq_upper, soc_path, max_dis, max_ch, ratio)
            violation = float(max(0.0, np.max(lo_now - u), np.max(u - hi_now)))
            if violation <= 1e-9:
                break
        drift = float(u.sum() * dt_s / (3600.0 * capacity))
        info.append(
            {
                "level": float(level),
                "log_det_start": start_log_det,
                "log_det": float(opt.log_det_),
                "n_iter": int(opt.n_iter_),
                "soc_drift": drift,
                "soc_min": float(soc_path.min()),
                "soc_max": float(soc_path.max()),
                "limit_violation_A": violation,
            }
        )
        pieces.append(("optimal", float(level), u, lo, hi, float(level) + drift))
        soc += drift
        hyst = (
            float(np.sign(u[np.abs(u) > model.structure_.zero_current_A][-1]))
            if np.any(np.abs(u) > model.structure_.zero_current_A)
            else hyst
        )
    pulse(float(levels[-1]), float(levels[-1]))  # the last pulse compensates the last drift
    rows, start = [], 0
    for kind, level, current, _, _, target in pieces:
        rows.append(
            {
                "kind": kind,
                "level": level,
                "start": start,
                "n_samples": int(current.size),
                "current_A": float(current[0]) if kind == "pulse" else float("nan"),
                "soc_target": target,
            }
        )
        start += current.size
    return ExcitationDesign(
        dt_s=dt_s,
        current_A=np.concatenate([p[2] for p in pieces]),
        lower_A=np.concatenate([p[3] for p in pieces]),
        upper_A=np.concatenate([p[4] for p in pieces]),
        initial_soc=high,
        capacity_Ah=capacity,
        segments=pd.DataFrame(rows),
        levels=info,
    )


def signal_log_det(
    model: LmnCellModel,
    current_A: np.ndarray,
    soc_start: float,
    temperature_degC: float = 22.5,
    noise_std_V: float = 1e-3,
) -> dict[str, float]:
    """Criteria A, D (log det) and E of the FIM (eq. 2.13-2.15) for any current profile."""
    net = model.network_
    sens = sensitivities(model, current_A, soc_start, temperature_degC)
    low, high = net.scalers["voltage_V"]
    return criteria(fisher_information(sens.psi, noise_std_V / (high - low)))


def _pulse(
    soc: float,
    target: float,
    capacity_Ah: float,
    dt_s: float,
    pulse_crate: float,
    min_pulse_s: float,
    ratio: Ratio,
) -> np.ndarray:
    """Constant current from ``soc`` to exactly ``target`` (section 2.3.4)."""
    charge_As = (target - soc) * 3600.0 * capacity_Ah
    if abs(charge_As) < 1e-12:
        return np.zeros(0)
    frac_dis, frac_ch = ratio(np.array([soc, target]))
    frac = float(np.min(frac_ch if charge_As > 0 else frac_dis))
    magnitude = pulse_crate * capacity_Ah * frac
    duration = max(abs(charge_As) / magnitude, min_pulse_s)
    n = max(1, int(np.ceil(duration / dt_s - 1e-9)))
    return np.full(n, charge_As / (n * dt_s))  # exact charge: the target is reached
