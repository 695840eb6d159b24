"""Cycle detection by cross-correlation (section 4.4.2, eq. 4.79-4.80).

The master MPC (section 4.3.5) needs the load over a whole work cycle, up to 250 s ahead, at its
sampling time t_s,m = 0.25 s. Wheel loaders repeat cycles, so the past load signal y_CD predicts
the future: find the recurrent cycle z_cyc (its last s_cyc samples) and continue it periodically,
``Z_CD = [z_cyc ... z_cyc]`` (phase-aligned to now), with increments ΔZ_CD by eq. 4.80.

Method (Unger 2015, after Mayr et al. [101], adapted to detect cycle *changes* quickly):

1. y_CD is the load averaged over blocks of t_s,m (25 samples at 10 ms), the last ``history_s``.
2. Parts x_CD,i of y_CD are taken systematically: the most recent ``template_s[i]`` seconds,
   sizes within the possible cycle durations (default 20, 40, 80 and 160 s).
3. For each part, the normalised cross-correlation with y_CD (eq. 4.79) over all lags l
   (samples back in time) is

   .. math::
       \\hat R_{xy,i}(l) = \\sigma(l) \\sum_{k=1}^{m} (x(k) - \\bar x)\\, y(k - l),
       \\qquad \\sigma(l) = \\Big(\\sum_k (x(k) - \\bar x)^2
                               \\sum_k (y(k - l) - \\bar y_l)^2\\Big)^{-1/2}

   i.e. eq. 4.79 with a scaling factor σ per lag (the Pearson correlation of x with each window
   of y). A per-lag σ bounds R to [-1, 1] with R = 1 only for an identical *shape*, whatever the
   load level of the window; a single σ for all lags (the textbook estimate) would let windows of
   high load outrank a true repetition. The sums Σ x(k) y(k−l) for all lags and all parts come
   from one FFT of y (``scipy.fft``; :func:`normalised_cross_correlation` does the same for one
   part with ``scipy.signal.correlate``); the window sums of y and y² for σ(l) come from
   cumulative sums (O(n) for all lags: no library function gives the per-lag normalisation).
4. R(0) = 1 (the part matches itself); maxima inside this main lobe are not repetitions. A
   cycle is detected when *more than two* local maxima, counting the one at l = 0, lie in the
   band ``R ≥ 1 − band`` and their spacing agrees: the first maximum l_1 lies in
   [min_cycle_s, max_cycle_s], another lies within ``spacing_tolerance`` of 2 l_1, and no maximum
   in the band up to 2 l_1 lies off the multiples of l_1 (a part that matches everywhere, such
   as a single load step, is ambiguous).
5. The period is checked on the whole cycle: z_cyc (the last l_1 samples, itself a part)
   against the cycle before it, R ≥ 1 − band and the same mean and spread (R alone ignores
   level and scale, which the forecast does not).
6. The parts vote: the period supported by most parts wins (ties: the higher mean R), and s_cyc
   is the median l_1 of its supporters; t_cyc = s_cyc · t_s,m. Online, a *new* period is
   adopted once it has been detected for ``confirm_s`` (1 s); drifts of the period in use within
   the tolerance are followed at once.

A cycle change is therefore seen once the new cycle has run about two cycles plus the part length
(2 s_cyc + m samples): the "almost 3 cycles" of Fig. 4.10.

Without a detection the forecast falls back to the mean of the last ``fallback_window_s`` of
y_CD (``fallback="mean"``) or the last master sample (``"persistence"``); after a detection is
lost, the last period is first held for ``hold_cycles`` cycle durations (z_cyc stays the last
s_cyc samples, so new data enters it). The status names which of them produced the forecast.

The detector implements :class:`nrmm.control.forecast.base.LoadForecaster`.

Cost: :meth:`CycleDetector.update` (every 10 ms) adds to a block sum and, once per master sample,
writes y_CD into a ring buffer (written twice, so the last ``history_s`` are always one
contiguous view: no copy) and runs the detection: O(1) per sample except at the master rate.

Time stamps: master sample n is the mean over the 25 samples of its block and carries the time of
the block's centre (0.12 s before its last sample: a mean stamped at its end would make every
forecast lag the load by that much); a forecast for ``now + τ`` is y_CD linearly interpolated at
``now + τ − k t_cyc`` (k the number of whole cycles that brings it into the last cycle), i.e.
the predicted *master-rate* (0.25 s mean) load. t_cyc is not a whole number of master samples:
the detected period is refined between samples (:func:`refined_period`), since a period off by
up to half a sample would shift the forecast by that much per cycle of the horizon. With
``phase_window_s`` (an extension, on by default) the first cycle ahead is read from where now lies
in the last cycle (:func:`phase_lag`), not exactly one period back.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
from scipy.signal import find_peaks

from nrmm.control.forecast.bayesian import incremental_trajectory
from nrmm.control.forecast.correlation import correlations_of_parts, normalised_cross_correlation
from nrmm.control.forecast.periodic import periodic_forecast, phase_lag, refined_period

__all__ = [
    "CycleDetection",
    "CycleDetectionParameters",
    "CycleDetector",
    "CycleDetectorStatus",
    "TemplateCorrelation",
    "detect_cycle",
    "incremental_disturbance",
    "normalised_cross_correlation",
    "periodic_forecast",
    "phase_lag",
    "refined_period",
]

_FALLBACKS = ("mean", "persistence")


@dataclass(frozen=True)
class CycleDetectionParameters:
    """Tuning of the cycle detection (times in s; ``band`` and tolerances as fractions).

    Parameters
    ----------
    dt_s : float
        Sampling time of the load signal given to :meth:`CycleDetector.update` (0.01 s).
    master_dt_s : float
        t_s,m, the rate of y_CD and of the master MPC (0.25 s); a multiple of ``dt_s``.
    min_cycle_s, max_cycle_s : float
        Range of possible cycle durations (10 s .. 250 s, section 4.3.5).
    template_s : tuple of float
        Lengths of the parts x_CD,i (the most recent seconds of y_CD).
    history_s : float
        Length of y_CD; at least 2 max_cycle_s + max(template_s) to confirm the longest cycle.
    band : float
        Local maxima with R ≥ 1 − band count as repetitions.
    spacing_tolerance : float
        Relative tolerance of "the spacing agrees" (|l_2 − 2 l_1| ≤ tol · l_1, at least one
        sample) and of "the same period" between parts.
    level_tolerance : float
        z_cyc and the cycle before it must agree in mean (within this many standard deviations)
        and in standard deviation (within a factor 1 + this).
    fallback : {"mean", "persistence"}
        Forecast without a detected cycle.
    fallback_window_s : float
        Window of the mean-load fallback.
    hold_cycles : float
        After a detection is lost, keep forecasting the last cycle for this many cycle durations.
    confirm_s : float
        A new period is adopted once detections agree on it for this long (isolated
        coincidences are ignored); small drifts of the period in use are followed at once.
    cycles_averaged : int
        z_cyc is the last cycle (1, the dissertation) or, an extension, the mean of the last
        ``cycles_averaged`` cycles.
    anchor_tau_s : float
        Extension (0: off, the dissertation): Z_CD starts at the measured load and the gap to
        the cycle decays with this time constant.
    phase_window_s : float
        Extension (0: off, the dissertation's Z_CD one period back): the first cycle ahead is
        read from where the last ``phase_window_s`` seconds of y_CD best match the cycle before
        (:func:`nrmm.control.forecast.periodic.phase_lag`), which follows a repetition running
        faster or slower than the last one.
    detect_every : int
        Run the detection every this many master samples (1: at the master rate).
    """

    dt_s: float = 0.01
    master_dt_s: float = 0.25
    min_cycle_s: float = 10.0
    max_cycle_s: float = 250.0
    template_s: tuple[float, ...] = (20.0, 40.0, 80.0, 160.0)
    history_s: float = 680.0
    band: float = 0.3
    spacing_tolerance: float = 0.1
    level_tolerance: float = 0.25
    fallback: str = "mean"
    fallback_window_s: float = 60.0
    hold_cycles: float = 1.0
    confirm_s: float = 1.0
    cycles_averaged: int = 1
    anchor_tau_s: float = 0.0
    phase_window_s: float = 4.0
    detect_every: int = 1

    def __post_init__(self) -> None:
        ratio = self.master_dt_s / self.dt_s if self.dt_s > 0 else math.nan
        if not (self.dt_s > 0 and ratio >= 1 and abs(ratio - round(ratio)) < 1e-9):
            raise ValueError(
                "master_dt_s, dt_s: expected dt_s > 0 and master_dt_s an integer multiple of it, "
                f"got {self.master_dt_s!r}, {self.dt_s!r}"
            )
        if not self.master_dt_s * 2 <= self.min_cycle_s < self.max_cycle_s:
            raise ValueError(
                "min_cycle_s, max_cycle_s: expected 2 master_dt_s <= min < max, got "
                f"{self.min_cycle_s!r}, {self.max_cycle_s!r}"
            )
        if len(self.template_s) == 0 or min(self.template_s) < 4 * self.master_dt_s:
            raise ValueError(
                f"template_s: expected at least one length >= 4 master samples, "
                f"got {self.template_s!r}"
            )
        needed = 2 * self.min_cycle_s + max(self.template_s)
        if self.history_s < needed:
            raise ValueError(
                f"history_s: expected >= 2 min_cycle_s + max(template_s) = {needed} s, "
                f"got {self.history_s!r}"
            )
        if not (0 < self.band < 1 and 0 <= self.spacing_tolerance < 0.5):
            raise ValueError(
                "band, spacing_tolerance: expected 0 < band < 1 and 0 <= tolerance < 0.5, got "
                f"{self.band!r}, {self.spacing_tolerance!r}"
            )
        if self.fallback not in _FALLBACKS:
            raise ValueError(f"fallback: expected one of {_FALLBACKS}, got {self.fallback!r}")
        if not (self.fallback_window_s >= self.master_dt_s and self.hold_cycles >= 0):
            raise ValueError(
                "fallback_window_s, hold_cycles: expected >= master_dt_s and >= 0, got "
                f"{self.fallback_window_s!r}, {self.hold_cycles!r}"
            )
        if not self.anchor_tau_s >= 0:
            raise ValueError(f"anchor_tau_s: expected >= 0, got {self.anchor_tau_s!r}")
        if not 0 <= self.phase_window_s <= self.max_cycle_s:
            raise ValueError(
                f"phase_window_s: expected 0 <= window <= max_cycle_s = {self.max_cycle_s}, "
                f"got {self.phase_window_s!r}"
            )
        if self.cycles_averaged < 1:
            raise ValueError(f"cycles_averaged: expected >= 1, got {self.cycles_averaged!r}")
        if self.detect_every < 1:
            raise ValueError(f"detect_every: expected >= 1, got {self.detect_every!r}")

    def samples(self, seconds: float) -> int:
        """Seconds as a whole number of master samples."""
        return round(seconds / self.master_dt_s)

    @property
    def block(self) -> int:
        """Samples of ``dt_s`` per master sample (25)."""
        return round(self.master_dt_s / self.dt_s)


class TemplateCorrelation(NamedTuple):
    """One part x_CD,i and its correlation with y_CD."""

    length: int  # m, master samples
    r_by_lag: np.ndarray  # R(l), l = 0 .. n - m samples back
    peak_lags: np.ndarray  # local maxima of R inside the band (l >= 1)
    s_cyc: int  # detected period in samples, 0 if none
    confidence: float  # mean R of the maxima that confirm s_cyc, 0 if none


class CycleDetection(NamedTuple):
    """Result of :func:`detect_cycle` on one y_CD."""

    detected: bool
    s_cyc: int  # 0 if not detected
    confidence: float  # mean R of the supporting maxima (0..1)
    n_supporting: int  # parts whose period agrees with s_cyc
    templates: tuple[TemplateCorrelation, ...]
    period: float = 0.0  # s_cyc refined between samples (0.0 if not detected)


class CycleDetectorStatus(NamedTuple):
    """What :meth:`CycleDetector.forecast` is based on right now."""

    detected: bool  # a detected (and confirmed) cycle is in use
    t_cyc_s: float  # cycle duration in use (nan when none)
    confidence: float
    samples_since_change: int  # master samples since a cycle came, went or changed period
    mode: str  # "cycle", "held", "mean", "persistence" or "warm-up"
    n_master_samples: int
    n_invalid: int  # non-finite load samples replaced by the previous value


def incremental_disturbance(z_cd: np.ndarray, load_power_W: float) -> np.ndarray:
    """ΔZ_CD of eq. 4.80: ``Z_CD(1) − P_load(k)``, then ``Z_CD(i) − Z_CD(i−1)``.

    Eq. 4.80 is eq. 4.77 with Z_CD for Z_LP, so this is
    :func:`nrmm.control.forecast.bayesian.incremental_trajectory`.
    """
    return incremental_trajectory(z_cd, load_power_W)  # eq. 4.80


def _period_of(r: np.ndarray, p: CycleDetectionParameters) -> tuple[np.ndarray, int, float]:
    """Maxima in the band, the period they give and its mean R (0, 0.0 if none).

    Maxima inside the main lobe around l = 0 (before R first leaves the band) are not
    repetitions. The first maximum l_1 after it must lie in [min_cycle_s, max_cycle_s] and be
    confirmed by another within tolerance of 2 l_1 (with l = 0: three maxima), and the spacing
    must agree: every maximum in the band up to 2 l_1 lies on a multiple of l_1 (a part that
    matches everywhere, such as a single load step, is ambiguous and gives nothing).
    """
    below = np.flatnonzero(r < 1.0 - p.band)
    if below.size == 0:
        return np.empty(0, np.int64), 0, 0.0
    peaks, _ = find_peaks(r, height=1.0 - p.band)
    peaks = peaks[peaks > below[0]]
    if peaks.size < 2:
        return peaks, 0, 0.0
    l1 = int(peaks[0])
    tol = max(1.0, p.spacing_tolerance * l1)
    near = peaks[peaks <= 2 * l1 + tol]
    confirm = near[np.abs(near - 2 * l1) <= tol]
    on_grid = np.abs(near - l1 * np.round(near / l1)) <= tol
    in_range = p.samples(p.min_cycle_s) <= l1 <= p.samples(p.max_cycle_s)
    if not (in_range and confirm.size and on_grid.all()):
        return peaks, 0, 0.0
    l2 = confirm[np.argmax(r[confirm])]
    return peaks, l1, float((r[l1] + r[l2]) / 2)  # maxima at 0, l_1, l_2 ≈ 2 l_1


def _whole_cycle_repeats(y: np.ndarray, s: int, p: CycleDetectionParameters) -> bool:
    """z_cyc (the last s samples, itself a part) repeats the cycle before it.

    R ≥ 1 − band at a lag within tolerance of s, and the same level and spread there: means
    within ``level_tolerance`` standard deviations of z_cyc, standard deviations within a factor
    1 + level_tolerance (R alone ignores level and scale, which the forecast does not).
    """
    tol = int(max(1.0, p.spacing_tolerance * s))
    if y.size < 2 * s + tol:
        return False
    z = y[-s:]
    r = normalised_cross_correlation(y[-(2 * s + tol) :], z)
    lag = s - tol + int(np.argmax(r[s - tol :]))
    prev = y[y.size - s - lag : y.size - lag]
    sd, sd_prev = float(np.std(z)), float(np.std(prev))
    same_level = abs(float(np.mean(prev) - np.mean(z))) <= p.level_tolerance * sd
    same_spread = (
        sd_prev <= (1 + p.level_tolerance) * sd and sd <= (1 + p.level_tolerance) * sd_prev
    )
    return bool(r[lag] >= 1.0 - p.band and same_level and same_spread)


def detect_cycle(y_cd: np.ndarray, params: CycleDetectionParameters) -> CycleDetection:
    """Detect the recurrent cycle at the end of ``y_cd`` (master samples, oldest first)."""
    y = np.asarray(y_cd, float)
    s_min = params.samples(params.min_cycle_s)
    lengths = [m for m in map(params.samples, params.template_s) if m <= y.size - 2 * s_min]
    results = []  # parts too long to confirm even the shortest cycle are skipped
    repeats: dict[int, bool] = {}  # per period: the parts usually agree on one
    for m, r in zip(lengths, correlations_of_parts(y, lengths) if lengths else [], strict=True):
        peaks, s, conf = _period_of(r, params)
        if s and s not in repeats:
            repeats[s] = _whole_cycle_repeats(y, s, params)
        if s and not repeats[s]:
            s, conf = 0, 0.0
        results.append(TemplateCorrelation(m, r, peaks, s, conf))
    found = [t for t in results if t.s_cyc > 0]
    if not found:
        return CycleDetection(False, 0, 0.0, 0, tuple(results))
    vote = _vote(found, params, tuple(results))
    return vote._replace(period=refined_period(y, vote.s_cyc, params))


def _vote(
    found: list[TemplateCorrelation],
    params: CycleDetectionParameters,
    results: tuple[TemplateCorrelation, ...],
) -> CycleDetection:
    """The period most parts agree on (ties: higher mean R); s_cyc is their median."""
    best: list[TemplateCorrelation] = []
    best_key = (0, 0.0)
    for t in found:
        tol = max(1.0, params.spacing_tolerance * t.s_cyc)
        group = [u for u in found if abs(u.s_cyc - t.s_cyc) <= tol]
        key = (len(group), float(np.mean([u.confidence for u in group])))
        if key > best_key:
            best, best_key = group, key
    s_cyc = round(float(np.median([u.s_cyc for u in best])))
    return CycleDetection(True, s_cyc, best_key[1], best_key[0], results)


class CycleDetector:
    """Online cycle detection and the master's disturbance forecast (the ``LoadForecaster``).

    Call :meth:`update` with every 10 ms load sample; :meth:`forecast` gives the predicted load
    at future offsets; :attr:`status` says what the forecast is based on.

    Parameters
    ----------
    params : CycleDetectionParameters, optional
    """

    def __init__(self, params: CycleDetectionParameters | None = None) -> None:
        self.params = params if params is not None else CycleDetectionParameters()
        self.reset()

    # -- LoadForecaster ------------------------------------------------------------------------
    def reset(self) -> None:
        """Forget all history."""
        p = self.params
        self._n_hist = p.samples(p.history_s)
        self._ring = np.zeros(2 * self._n_hist)
        self._head = 0  # next write index in 0 .. n_hist - 1
        self._count = 0  # master samples written
        self._block_sum, self._block_n = 0.0, 0
        self._time_s = math.nan
        self._last_load_W = math.nan
        self._block_time_s = math.nan  # centre time of the last completed master sample
        self._n_invalid = 0
        self._s_cyc = 0  # cycle in use (0: none)
        self._period = 0.0  # its duration refined between samples (the forecast's period)
        self._lag_s, self._lag_at = 0.0, -1  # phase_lag and the master sample it belongs to
        self._confidence = 0.0
        self._detected = False
        self._lost_at = 0  # master sample count when the detection was lost
        self._since_change = 0
        self._candidate, self._candidate_n = 0, 0  # a new period waiting for confirmation
        self._was_in_use = False  # a cycle (detected or held) at the last detection
        self.last_detection_: CycleDetection | None = None

    def update(self, time_s: float, load_power_W: float) -> None:
        """Add one load sample (W) at ``time_s``; samples must come every ``dt_s``."""
        self._check_time(time_s)
        value = float(load_power_W)
        if not math.isfinite(value):
            self._n_invalid += 1
            value = self._last_load_W if math.isfinite(self._last_load_W) else 0.0
        self._last_load_W = value
        self._block_sum += value
        self._block_n += 1
        if self._block_n == self.params.block:
            self._push(self._block_sum / self._block_n, time_s)
            self._block_sum, self._block_n = 0.0, 0

    def forecast(self, offsets_s: np.ndarray) -> np.ndarray:
        """Predicted P_load in W at ``now + offsets_s`` (now: the time of the last update)."""
        tau = np.asarray(offsets_s, float)
        if tau.ndim != 1 or not np.all(np.isfinite(tau)) or np.any(tau < 0):
            raise ValueError(
                f"offsets_s: expected a 1-D array of finite offsets >= 0 s, got {offsets_s!r}"
            )
        if math.isnan(self._time_s):
            raise ValueError("forecast: expected at least one update before forecasting")
        with_now = np.concatenate(([0.0], tau))
        z = self._base_forecast(with_now)
        tau_a = self.params.anchor_tau_s
        if tau_a > 0:  # extension: start at the measured load, the gap decaying with tau_a
            z = z + (self._last_load_W - z[0]) * np.exp(-with_now / tau_a)
        return z[1:]

    def _base_forecast(self, tau: np.ndarray) -> np.ndarray:
        mode = self.status.mode
        if mode == "warm-up":
            return np.full(tau.shape, self._last_load_W)
        y = self.y_cd
        if mode in ("cycle", "held"):
            pos = (y.size - 1) + (self._time_s - self._block_time_s + tau) / self.params.master_dt_s
            return periodic_forecast(y, self._period, pos, self.params.cycles_averaged, self._lag())
        if mode == "persistence":
            return np.full(tau.shape, y[-1])
        window = y[-self.params.samples(self.params.fallback_window_s) :]
        return np.full(tau.shape, float(np.mean(window)))

    # -- state -----------------------------------------------------------------------------------
    @property
    def y_cd(self) -> np.ndarray:
        """The past load signal y_CD at t_s,m, oldest first (a view, at most ``history_s``)."""
        n = min(self._count, self._n_hist)
        return self._ring[self._head + self._n_hist - n : self._head + self._n_hist]

    @property
    def z_cyc(self) -> np.ndarray:
        """The last s_cyc samples of y_CD (empty without a cycle in use)."""
        return self.y_cd[-self._s_cyc :] if self._s_cyc else np.empty(0)

    @property
    def status(self) -> CycleDetectorStatus:
        """Detection state and the source of the forecast."""
        p = self.params
        if self._count == 0:
            mode = "warm-up"
        elif self._s_cyc and (self._detected or self._count - self._lost_at <= self._hold()):
            mode = "cycle" if self._detected else "held"
        else:
            mode = p.fallback
        t_cyc = self._period * p.master_dt_s if mode in ("cycle", "held") else math.nan
        return CycleDetectorStatus(
            self._detected,
            t_cyc,
            self._confidence if mode in ("cycle", "held") else 0.0,
            self._since_change,
            mode,
            self._count,
            self._n_invalid,
        )

    # -- private -----------------------------------------------------------------------------------
    def _check_time(self, time_s: float) -> None:
        t = float(time_s)
        dt = self.params.dt_s
        if not math.isfinite(t):
            raise ValueError(f"time_s: expected a finite time, got {time_s!r}")
        if not math.isnan(self._time_s) and abs(t - self._time_s - dt) > 1e-3 * dt:
            raise ValueError(
                f"time_s: expected samples every dt_s = {dt} s (after {self._time_s} s: "
                f"{self._time_s + dt} s), got {t} s; resample explicitly"
            )
        self._time_s = t

    def _push(self, value: float, time_s: float) -> None:
        h, n = self._head, self._n_hist
        self._ring[h] = value  # written twice: y_cd is always one contiguous view
        self._ring[h + n] = value
        self._head = (h + 1) % n
        self._count += 1
        self._block_time_s = time_s - 0.5 * (self.params.block - 1) * self.params.dt_s
        self._since_change += 1
        if self._count % self.params.detect_every == 0:
            self._detect()

    def _lag(self) -> float | None:
        """Where in the last cycle now is (samples back), once per master sample."""
        p = self.params
        if p.phase_window_s <= 0:
            return None
        if self._lag_at != self._count:
            window = p.samples(p.phase_window_s)
            self._lag_s = phase_lag(self.y_cd, self._period, window, p.spacing_tolerance)
            self._lag_at = self._count
        return self._lag_s

    def _hold(self) -> int:
        return int(self.params.hold_cycles * self._s_cyc)

    def _detect(self) -> None:
        result = detect_cycle(self.y_cd, self.params)
        self.last_detection_ = result
        s_before = self._s_cyc
        if not result.detected:
            if self._detected:
                self._lost_at = self._count
            self._detected, self._candidate, self._candidate_n = False, 0, 0
        elif self._detected and not self._changed(self._s_cyc, result.s_cyc):
            self._adopt(result)  # follow drift
        else:
            self._confirm(result)
        in_use = self.status.mode in ("cycle", "held")
        if in_use != self._was_in_use or self._changed(s_before, self._s_cyc):
            self._since_change = 0  # a cycle came, went or changed (not: detected <-> held)
        self._was_in_use = in_use

    def _confirm(self, result: CycleDetection) -> None:
        """Adopt a new period once it has been detected for ``confirm_s``."""
        p = self.params
        if self._candidate and not self._changed(self._candidate, result.s_cyc):
            self._candidate_n += 1
        else:
            self._candidate, self._candidate_n = result.s_cyc, 1
        if self._candidate_n * p.detect_every * p.master_dt_s >= p.confirm_s:
            self._adopt(result)
            self._detected, self._candidate, self._candidate_n = True, 0, 0
        elif self._detected:
            self._detected, self._lost_at = False, self._count  # the old cycle is gone

    def _adopt(self, result: CycleDetection) -> None:
        self._s_cyc, self._confidence = result.s_cyc, result.confidence
        self._period = result.period if result.period > 0 else float(result.s_cyc)

    def _changed(self, s_old: int, s_new: int) -> bool:
        return abs(s_new - s_old) > max(1.0, self.params.spacing_tolerance * max(s_old, 1))
