"""Experiment: cycle detection by cross-correlation (section 4.4.2, Fig. 4.10 analog).

Parts (cached as JSON in ``results/experiments/cycle_detection/``, keyed by settings and code
version; rerun with ``--force``):

1. **change**: a sequence of wheel-loader cycles without pauses (6 Y, 6 V, 4 load-and-carry,
   6 Y; generator variability ±15 %, seed 7): detected t_cyc against the true duration of the
   running cycle, the delay of each cycle change, and one detection snapshot (y_CD, the parts
   x_CD,i, their R_xy,i, Z_CD against the measured future) for the Fig. 4.10 plot.
2. **sessions**: ``--sessions`` operating sessions of ``--hours`` each (seeds 21, 22, ...;
   blocks of 3..8 cycles of one type separated by 10..60 s transfers): detection coverage,
   wrong detections, delay per block, and the forecast error over the master's horizon
   (N_p = 100 non-equidistant steps up to 250 s, the master's own step grid and step means,
   :func:`nrmm.control.mpc.master.forecast_means`) of the cycle detection against persistence
   (last 10 ms value) and the mean load of the last 60 s; at 0.25 s ahead also against the
   Bayesian short-term predictor (h = 25 at 10 ms, trained on ``operating_session(3600 s,
   seed=1)`` as in ``exp_slave.py``), the only horizon the two share.

3. **hold**: the forecast error for ``hold_cycles`` 0, 0.5 and 1 (how long a lost cycle is
   kept before the mean-load fallback) on ``operating_session(3600 s, seed=21)``.
4. **varied**: each reference cycle 10 times, bit-identical and with varied repetitions
   (``vary_repetitions``): detection coverage, how long a lost cycle is held, and ``hybrid-mpc``
   with the cycle-detection against the persistence forecast (fuel, SoC-corrected fuel, EEC)
   (:mod:`_cycle_detection_varied`, ≈ 8 min).

Plots: ``fig410.png`` (Fig. 4.10 analog), ``sessions_tcyc.png``, ``horizon_rmse.png``; tables
and plots in the results page ``docs/results/cycle-detection.md``.

Run: ``python experiments/exp_cycle_detection.py [--sessions 2] [--hours 2] [--force]``
(≈ 2 min per session hour on the shared 2-core machine).
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import shutil
from pathlib import Path

import numpy as np
import pandas as pd
from _cache import cached_json, commits_of
from _cycle_detection_varied import REPETITIONS, SEED_BASE, part_varied
from _cycle_detection_varied import markdown as varied_markdown
from _results import write_results_page

from nrmm.control import BayesianLoadPredictor
from nrmm.control.forecast.base import PersistenceForecaster
from nrmm.control.forecast.cycle_detection import CycleDetectionParameters, CycleDetector
from nrmm.control.mpc.master import MasterMpcParameters, forecast_means
from nrmm.control.mpc.master_model import prediction_steps
from nrmm.cycles import operating_session, render_phases
from nrmm.cycles.wheel_loader import cycle_phases

OUT = Path("results/experiments/cycle_detection")
DT = 0.01
BLOCK = 25
WARMUP_S = 60.0
CORRECT = 0.10  # a detected t_cyc within 10 % of the running cycle's duration is correct
CHANGE_BLOCKS = (("y", 6), ("v", 6), ("load-carry", 4), ("y", 6))
OFFSET_GROUPS_S = ((0.0, 1.0), (1.0, 10.0), (10.0, 50.0), (50.0, 250.0))


class MeanLoadForecaster:
    """The mean load of the last ``window_s`` held over the horizon (a LoadForecaster)."""

    def __init__(self, window_s: float = 60.0) -> None:
        self.window = round(window_s / DT)
        self.reset()

    def reset(self) -> None:
        self._values = np.zeros(self.window)
        self._n, self._sum = 0, 0.0

    def update(self, time_s: float, load_power_W: float) -> None:
        i = self._n % self.window
        self._sum += load_power_W - self._values[i]
        self._values[i] = load_power_W
        self._n += 1

    def forecast(self, offsets_s: np.ndarray) -> np.ndarray:
        return np.full(np.shape(offsets_s), self._sum / max(1, min(self._n, self.window)))


class VariantView:
    """The forecast of ``detector`` with other forecast settings (shares its detection)."""

    def __init__(self, detector: CycleDetector, **overrides: float) -> None:
        self.detector, self.overrides = detector, overrides

    def reset(self) -> None:
        """Nothing of its own to forget."""

    def update(self, time_s: float, load_power_W: float) -> None:
        """The shared detector is updated by its owner."""

    def forecast(self, offsets_s: np.ndarray) -> np.ndarray:
        own = self.detector.params
        self.detector.params = dataclasses.replace(own, **self.overrides)
        try:
            return self.detector.forecast(offsets_s)
        finally:
            self.detector.params = own


# -- scenarios ---------------------------------------------------------------------------------
def change_scenario(seed: int = 7) -> tuple[pd.DataFrame, np.ndarray, list[dict]]:
    """Cycles back to back; the true duration of the running cycle per sample; the blocks."""
    rng = np.random.default_rng(seed)
    phases, ends, blocks, t = [], [], [], 0.0
    for kind, n in CHANGE_BLOCKS:
        start, first = t, len(ends)
        for _ in range(n):
            cycle = cycle_phases(kind, rng)
            phases.extend(cycle)
            t += sum(p.duration_s for p in cycle)
            ends.append(t)
        blocks.append({"type": kind, "start_s": start, "end_s": t, "n_cycles": n, "first": first})
    table = render_phases(phases, rng=rng)
    n = len(table)
    bounds = np.round(np.asarray(ends) / ends[-1] * n).astype(int)
    durations = np.diff(np.concatenate([[0], bounds])) * DT
    true = durations[np.searchsorted(bounds, np.arange(n), side="right")]
    for b in blocks:
        first = b.pop("first")
        b["mean_cycle_s"] = float(np.mean(durations[first : first + b["n_cycles"]]))
    return table, true, blocks


def session_truth(table: pd.DataFrame) -> tuple[np.ndarray, list[dict]]:
    """True cycle duration per sample (nan in transfers) and the blocks of one cycle type."""
    index = table["cycle_index"].to_numpy()
    kinds = table["cycle_type"].to_numpy()
    numbers, counts = np.unique(index[index >= 0], return_counts=True)
    duration = dict(zip(numbers.tolist(), (counts * DT).tolist(), strict=True))
    true = np.array([duration.get(int(i), math.nan) for i in index])
    change = np.flatnonzero(kinds[1:] != kinds[:-1]) + 1
    starts, ends = np.concatenate([[0], change]), np.concatenate([change, [len(kinds)]])
    blocks = []
    for s, e in zip(starts, ends, strict=True):
        if kinds[s] == "transfer":
            continue
        cycles = np.unique(index[s:e])
        whole = [c for c in cycles if c != index[-1]]  # the cycle cut by the session's end
        blocks.append(
            {
                "type": str(kinds[s]),
                "start_s": s * DT,
                "end_s": e * DT,
                "n_cycles": int(cycles.size),
                "mean_cycle_s": float(np.mean([duration[int(c)] for c in whole or cycles])),
            }
        )
    return true, blocks


# -- runs --------------------------------------------------------------------------------------
def _truth_means(load: np.ndarray, k: int, offsets: np.ndarray, steps: np.ndarray) -> np.ndarray:
    """Mean measured load over each prediction step after sample k (the master's Z_CD entries)."""
    c = np.concatenate([[0.0], np.cumsum(load)])
    lo = k + 1 + np.round(offsets / DT).astype(int)
    hi = lo + np.round(steps / DT).astype(int)
    return (c[hi] - c[lo]) / (hi - lo)


def run(table: pd.DataFrame, lps: dict[str, BayesianLoadPredictor], record_every: int = 1) -> dict:
    """Feed a duty cycle through the detector and the baselines; errors at every master step."""
    load = table["load_power_W"].to_numpy()
    acc = table["accelerator"].to_numpy()
    speed = np.abs(table["driving_speed_m_s"].to_numpy())
    mp = MasterMpcParameters()
    steps = prediction_steps(mp.dt_s, mp.n_p, mp.horizon_s)
    offsets = np.concatenate([[0.0], np.cumsum(steps)[:-1]])
    horizon = round(float(offsets[-1] + steps[-1]) / DT) + 1
    detector = CycleDetector()
    names = (
        "cycle detection",
        "CD, 3-cycle mean",
        "CD, 3-cycle mean, anchored 2 s",
        "persistence",
        "mean 60 s",
    )
    forecasters = (
        detector,
        VariantView(detector, cycles_averaged=3),
        VariantView(detector, cycles_averaged=3, anchor_tau_s=2.0),
        PersistenceForecaster(),
        MeanLoadForecaster(),
    )
    sq = {n: np.zeros(steps.size) for n in names}
    sq_cycle = {n: np.zeros(steps.size) for n in names}
    energy = {n: 0.0 for n in names}
    short = {n: 0.0 for n in (*names, *(f"bayes {r}" for r in lps))}
    n_eval = n_eval_cycle = 0
    rec: dict[str, list] = {"time_s": [], "t_cyc_s": [], "mode": [], "confidence": []}
    lp_state = {r: lp.initial_state(load[0]) for r, lp in lps.items()}
    z_lp = {r: np.full(25, load[0]) for r in lps}
    for k in range(load.size):
        for f in forecasters:
            f.update(k * DT, load[k])
        for r, lp in lps.items():
            lp_state[r], z_lp[r] = lp.predict_step(lp_state[r], acc[k], speed[k], load[k])
        if (k + 1) % BLOCK:
            continue
        status = detector.status
        if (k + 1) // BLOCK % record_every == 0:
            rec["time_s"].append((k + 1) * DT)
            rec["t_cyc_s"].append(status.t_cyc_s)
            rec["mode"].append(status.mode)
            rec["confidence"].append(status.confidence)
        if k * DT < WARMUP_S or k + horizon >= load.size:
            continue
        truth = _truth_means(load, k, offsets, steps)
        n_eval += 1
        in_cycle = status.mode == "cycle"
        n_eval_cycle += in_cycle
        for name, f in zip(names, forecasters, strict=True):
            err = forecast_means(f, offsets, steps, mp.forecast_points) - truth
            sq[name] += err**2
            if in_cycle:
                sq_cycle[name] += err**2
            energy[name] += float(steps @ err / steps.sum()) ** 2
            short[name] += float(f.forecast(np.array([0.25]))[0] - load[k + BLOCK]) ** 2
        for r in lps:
            short[f"bayes {r}"] += float(z_lp[r][BLOCK - 1] - load[k + BLOCK]) ** 2  # h = 25
    return {
        "record": rec,
        "offsets_s": offsets.tolist(),
        "steps_s": steps.tolist(),
        "n_eval": n_eval,
        "n_eval_cycle": n_eval_cycle,
        "sq": {n: v.tolist() for n, v in sq.items()},
        "sq_cycle": {n: v.tolist() for n, v in sq_cycle.items()},
        "energy_sq": energy,
        "short_sq": short,
    }


# -- metrics -----------------------------------------------------------------------------------
def detection_metrics(record: dict, truth: np.ndarray, blocks: list[dict]) -> dict:
    """Coverage, wrong and stale detections, and each block's delay.

    The delay runs from the block's start to the first detection within 10 % of the block's
    mean cycle duration.

    ``truth`` is the running cycle's duration at the record times (nan in transfers). Correct:
    a detected cycle (mode "cycle") within 10 % of it; "stale": a held cycle that is not.
    """
    t = np.asarray(record["time_s"])
    tc = np.asarray(record["t_cyc_s"], float)
    mode = np.asarray(record["mode"])
    inside = np.isfinite(truth)
    close = np.isfinite(tc) & (np.abs(tc - truth) <= CORRECT * truth)
    correct = close & (mode == "cycle")
    rows = []
    for b in blocks:
        sel = (t >= b["start_s"]) & (t < b["end_s"])
        own = np.abs(tc - b["mean_cycle_s"]) <= CORRECT * b["mean_cycle_s"]  # this block's cycle
        hit = np.flatnonzero(sel & correct & own)
        delay = float(t[hit[0]] - b["start_s"]) if hit.size else math.nan
        after = sel & (t >= (t[hit[0]] if hit.size else math.inf))
        rows.append(
            {
                **{k: b[k] for k in ("type", "start_s", "end_s", "n_cycles", "mean_cycle_s")},
                "delay_s": delay,
                "delay_cycles": delay / b["mean_cycle_s"],
                "correct_after_first": float(close[after].mean()) if after.any() else math.nan,
            }
        )
    share = lambda x, where: float(x[where].mean()) if where.any() else 0.0  # noqa: E731
    return {
        "correct_in_cycles": share(correct, inside),
        "held_correct_in_cycles": share(close & (mode == "held"), inside),
        "wrong_in_cycles": share((mode == "cycle") & ~close, inside),
        "stale_in_cycles": share((mode == "held") & ~close, inside),
        "cycle_in_transfers": share(mode == "cycle", ~inside),
        "held_in_transfers": share(mode == "held", ~inside),
        "blocks": rows,
    }


def truth_at(data: dict) -> np.ndarray:
    """The stored true t_cyc (step function) at the record times."""
    time = np.asarray(data["true_time_s"])
    values = np.asarray([math.nan if v is None else v for v in data["true_t_cyc_s"]], float)
    i = np.searchsorted(time, np.asarray(data["record"]["time_s"]) - 1e-9, side="right") - 1
    return values[np.clip(i, 0, values.size - 1)]


def snapshot(table: pd.DataFrame, at_s: float) -> dict:
    """The detector's state at ``at_s``: y_CD, parts, correlations, Z_CD vs the measured future."""
    load = table["load_power_W"].to_numpy()
    detector = CycleDetector()
    k_now = round(at_s / DT)
    for k in range(k_now):
        detector.update(k * DT, load[k])
    det = detector.last_detection_
    future = np.arange(1, 1001) * 0.25
    n_future = min(round(future[-1] / DT), load.size - k_now)
    return {
        "time_s": at_s,
        "status": detector.status._asdict(),
        "y_cd": detector.y_cd.tolist(),
        "master_dt_s": detector.params.master_dt_s,
        "band": detector.params.band,
        "templates": [
            {
                "length": t.length,
                "r_by_lag": t.r_by_lag.tolist(),
                "peak_lags": t.peak_lags.tolist(),
                "s_cyc": t.s_cyc,
            }
            for t in det.templates
        ],
        "forecast_offsets_s": future.tolist(),
        "z_cd": detector.forecast(future).tolist(),
        "measured_future": load[k_now : k_now + n_future : 5].tolist(),
        "measured_past": load[max(0, k_now - round(300 / DT)) : k_now : 5].tolist(),
        "measured_dt_s": 5 * DT,
    }


# -- parts -------------------------------------------------------------------------------------
def part_hold(seed: int = 21, hours: float = 1.0, holds: tuple = (0.0, 0.5, 1.0)) -> dict:
    """Forecast error against ``hold_cycles`` (how long a lost cycle is kept) on one session."""
    load = operating_session(3600.0 * hours, seed=seed)["load_power_W"].to_numpy()
    mp = MasterMpcParameters()
    steps = prediction_steps(mp.dt_s, mp.n_p, mp.horizon_s)
    offsets = np.concatenate([[0.0], np.cumsum(steps)[:-1]])
    horizon = round(float(offsets[-1] + steps[-1]) / DT) + 1
    detectors = [CycleDetector(CycleDetectionParameters(hold_cycles=h)) for h in holds]
    sq, energy, n = np.zeros(len(holds)), np.zeros(len(holds)), 0
    for k in range(load.size):
        for d in detectors:
            d.update(k * DT, load[k])
        if (k + 1) % BLOCK or k * DT < WARMUP_S or k + horizon >= load.size:
            continue
        truth = _truth_means(load, k, offsets, steps)
        n += 1
        for i, d in enumerate(detectors):
            err = forecast_means(d, offsets, steps, mp.forecast_points) - truth
            sq[i] += np.mean(err**2)
            energy[i] += float(steps @ err / steps.sum()) ** 2
    return {
        "session": f"operating_session({3600.0 * hours:g} s, seed={seed})",
        "hold_cycles": list(holds),
        "rmse_all_steps_W": np.sqrt(sq / n).tolist(),
        "rmse_horizon_mean_W": np.sqrt(energy / n).tolist(),
    }


def part_change() -> dict:
    table, true, blocks = change_scenario()
    result = run(table, {})
    data = {
        **result,
        "blocks": blocks,
        "true_time_s": (np.arange(0, len(table), 25) * DT).tolist(),
        "true_t_cyc_s": true[::25].tolist(),
    }
    second = detection_metrics(result["record"], truth_at(data), blocks)["blocks"][1]
    at = second["start_s"] + (second["delay_s"] if math.isfinite(second["delay_s"]) else 150.0)
    data["snapshot"] = snapshot(table, math.floor((at + 5.0) / 0.25) * 0.25)  # Y -> V, detected
    return data


def part_session(seed: int, hours: float, lps: dict[str, BayesianLoadPredictor]) -> dict:
    table = operating_session(3600.0 * hours, seed=seed)
    true, blocks = session_truth(table)
    result = run(table, lps, record_every=4)
    return {
        **result,
        "seed": seed,
        "hours": hours,
        "blocks": blocks,
        "true_time_s": (np.arange(0, len(table), 100) * DT).tolist(),
        "true_t_cyc_s": [None if math.isnan(v) else v for v in true[::100]],
    }


def _rmse_groups(data: list[dict], key: str, count: str) -> dict:
    offsets = np.asarray(data[0]["offsets_s"])
    n = sum(d[count] for d in data)
    out = {}
    for name in data[0][key]:
        total = sum(np.asarray(d[key][name]) for d in data)
        per_step = np.sqrt(total / max(n, 1))
        groups = [
            float(np.sqrt(np.mean(per_step[(offsets >= lo) & (offsets < hi)] ** 2)))
            for lo, hi in OFFSET_GROUPS_S
        ]
        out[name] = {
            "per_step": per_step.tolist(),
            "groups": groups,
            "all": float(np.sqrt(np.mean(per_step**2))),
        }
    return out


_SHARES = (
    "correct_in_cycles",
    "held_correct_in_cycles",
    "wrong_in_cycles",
    "stale_in_cycles",
    "cycle_in_transfers",
    "held_in_transfers",
)


def _shares(m: dict) -> str:
    return (
        f"Share of the time inside work cycles: detected and correct (t_cyc within "
        f"{CORRECT:.0%}) {m['correct_in_cycles']:.0%}, held and correct "
        f"{m['held_correct_in_cycles']:.0%}, detected but wrong {m['wrong_in_cycles']:.1%}, "
        f"held but stale {m['stale_in_cycles']:.1%}; in transfers a cycle is detected "
        f"{m['cycle_in_transfers']:.0%} and held {m['held_in_transfers']:.0%} of the time."
    )


def markdown(change: dict, sessions: list[dict]) -> str:
    lines = ["## Cycle change (6 Y, 6 V, 4 load-and-carry, 6 Y back to back, seed 7)", ""]
    lines += [
        "| block | true mean t_cyc s | delay s | delay in cycles | correct after first |",
        "|---|---|---|---|---|",
    ]
    for b in change["metrics"]["blocks"]:
        lines.append(
            f"| {b['type']} ({b['n_cycles']} cycles) | {b['mean_cycle_s']:.1f} | "
            f"{b['delay_s']:.1f} | {b['delay_cycles']:.2f} | {b['correct_after_first']:.0%} |"
        )
    lines += ["", _shares(change["metrics"]), ""]
    lines += [
        f"## Operating sessions ({len(sessions)} × {sessions[0]['hours']} h, seeds "
        f"{', '.join(str(s['seed']) for s in sessions)})",
        "",
    ]
    lines += [
        "| block type | blocks | detected | delay p50 cycles | delay max cycles | "
        "correct after first |",
        "|---|---|---|---|---|---|",
    ]
    rows = [b for s in sessions for b in s["metrics"]["blocks"]]
    for kind in ("y", "v", "load-carry"):
        sel = [b for b in rows if b["type"] == kind]
        hit = [b for b in sel if math.isfinite(b["delay_cycles"])]
        d = np.array([b["delay_cycles"] for b in hit])
        after = np.array([b["correct_after_first"] for b in hit])
        lines.append(
            f"| {kind} | {len(sel)} | {len(hit)} | {np.median(d):.2f} | {d.max():.2f} | "
            f"{after.mean():.0%} |"
            if hit
            else f"| {kind} | {len(sel)} | 0 | - | - | - |"
        )
    mean = {k: float(np.mean([s["metrics"][k] for s in sessions])) for k in _SHARES}
    lines += ["", _shares(mean), ""]
    for key, count, title in (
        ("sq", "n_eval", "all master instants"),
        ("sq_cycle", "n_eval_cycle", "instants with a detected cycle"),
    ):
        g = _rmse_groups(sessions, key, count)
        n = sum(s[count] for s in sessions)
        lines += [f"Forecast RMSE in kW of the master's step means, {title} ({n}):", ""]
        head = " | ".join(f"{lo:g}-{hi:g} s" for lo, hi in OFFSET_GROUPS_S)
        lines += [f"| forecaster | {head} | all steps |", "|---" * (len(OFFSET_GROUPS_S) + 2) + "|"]
        for name, v in g.items():
            vals = " | ".join(f"{x / 1e3:.1f}" for x in v["groups"])
            lines.append(f"| {name} | {vals} | {v['all'] / 1e3:.1f} |")
        lines.append("")
    n = sum(s["n_eval"] for s in sessions)
    lines += [
        "Horizon-mean load error (RMSE of the time-weighted mean over the 250 s horizon, "
        "the energy the master plans with) and 0.25 s ahead (vs the 10 ms load):",
        "",
        "| forecaster | horizon mean kW | 0.25 s ahead kW |",
        "|---|---|---|",
    ]
    for name in sessions[0]["short_sq"]:
        e = sessions[0]["energy_sq"].get(name)
        hm = (
            f"{math.sqrt(sum(s['energy_sq'][name] for s in sessions) / n) / 1e3:.1f}"
            if e is not None
            else "-"
        )
        short = math.sqrt(sum(s["short_sq"][name] for s in sessions) / n) / 1e3
        lines.append(f"| {name} | {hm} | {short:.1f} |")
    return "\n".join(lines) + "\n"


def _hold_table(hold: dict) -> str:
    lines = [
        "",
        f"Hold of a lost cycle ({hold['session']}), RMSE kW:",
        "",
        "| hold_cycles | all steps | horizon-mean load |",
        "|---|---|---|",
    ]
    for h, a, e in zip(
        hold["hold_cycles"], hold["rmse_all_steps_W"], hold["rmse_horizon_mean_W"], strict=True
    ):
        lines.append(f"| {h:g} | {a / 1e3:.1f} | {e / 1e3:.1f} |")
    return "\n".join(lines) + "\n"


def main() -> int:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--sessions", type=int, default=2)
    parser.add_argument("--hours", type=float, default=2.0)
    parser.add_argument("--force", action="store_true")
    args = parser.parse_args()
    print("part 1: cycle change", flush=True)
    change = cached_json(OUT, "change", args.force, part_change, {"part": "change"})
    lps: dict[str, BayesianLoadPredictor] = {}

    def predictors() -> dict[str, BayesianLoadPredictor]:
        """The short-term predictors, trained once and only when a session is computed."""
        if not lps:
            train = operating_session(3600.0, seed=1)
            for r in ("max", "expected"):
                lps[r] = BayesianLoadPredictor(representative=r).fit(train)
        return lps

    sessions = []
    for i in range(args.sessions):
        seed = 21 + i
        name = f"session_{seed}_{args.hours:g}h"
        print(f"part 2: session seed {seed}", flush=True)
        config = {"part": "session", "seed": seed, "hours": args.hours, "train_seed": 1}
        sessions.append(
            cached_json(
                OUT,
                name,
                args.force,
                lambda s=seed: part_session(s, args.hours, predictors()),
                config,
            )
        )
    print("part 3: hold after a lost cycle", flush=True)
    hold = cached_json(OUT, "hold", args.force, part_hold, {"part": "hold"})
    varied = []
    for n in (1, 2, 3, 4):
        print(f"part 4: varied repetitions of reference cycle {n}", flush=True)
        config = {"part": "varied", "number": n, "repetitions": REPETITIONS, "seed": SEED_BASE + n}
        varied.append(
            cached_json(OUT, f"varied_{n}", args.force, lambda n=n: part_varied(n), config)
        )
    for data in (change, *sessions):
        blocks = data.get("blocks") or data["metrics"]["blocks"]  # older caches: in the metrics
        data["metrics"] = detection_metrics(data["record"], truth_at(data), blocks)
    from nrmm.reporting.cycle_detection_plots import (
        plot_cycle_change,
        plot_horizon_rmse,
        plot_session_tcyc,
    )

    plot_cycle_change(change, OUT / "fig410.png")
    plot_session_tcyc(sessions[0], OUT / "sessions_tcyc.png")
    plot_horizon_rmse(
        _rmse_groups(sessions, "sq", "n_eval"), sessions[0]["offsets_s"], OUT / "horizon_rmse.png"
    )
    text = markdown(change, sessions) + _hold_table(hold) + varied_markdown(varied)
    (OUT / "cycle_detection.md").write_text(text)
    figures = {
        "fig410.png": "Fig. 4.10 analog: one detection snapshot at a cycle change",
        "sessions_tcyc.png": "Detected against true cycle duration over an operating session",
        "horizon_rmse.png": "Forecast RMSE over the master's horizon per forecaster",
    }
    body = text + "\n" + "".join(f"![{c}](img/cycle_detection_{f})\n\n" for f, c in figures.items())
    copies = []
    for f in figures:
        copy = OUT / f"cycle_detection_{f}"
        shutil.copy2(OUT / f, copy)
        copies.append(copy)
    page = write_results_page(
        "cycle-detection",
        "Cycle detection by cross-correlation",
        body,
        "python experiments/exp_cycle_detection.py "
        f"--sessions {args.sessions} --hours {args.hours:g}",
        figures=copies,
        computed_at=commits_of([change, sessions, hold, varied]),
    )
    print(text)
    print(f"wrote {page}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
