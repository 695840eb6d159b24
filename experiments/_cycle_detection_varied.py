"""Cycle detection on varied repetitions of the reference cycles (part 4 of
``exp_cycle_detection.py``).

Every reference cycle of Table 5.2 is repeated ``REPETITIONS`` times back to back, once
bit-identically (what ``--repeat`` does) and once with varied repetitions
(:func:`nrmm.cycles.vary_repetitions` with its default :class:`RepetitionVariation`: length
±10 % with the parts stretched independently ±10 %, load ±15 %, a pause of 1-8 s after 30 % of
the repetitions, 3 kW load noise; seed ``SEED_BASE + n`` for cycle n). Per table:

* **detection** (the :class:`CycleDetector` on the load alone, as inside ``hybrid-mpc``): the
  share of the master instants after the first repetition in each mode (detected and correct,
  i.e. t_cyc within 10 % of the running repetition's length; detected but wrong; held; mean
  load fallback), the first correct detection, and the **hold** of a lost cycle: every time a
  detected cycle is lost, how long the detector keeps forecasting it ("held") before it detects
  again or falls back to the mean load;
* **closed loop**: ``hybrid-mpc`` as shipped (economic master) with ``--forecast
  cycle-detection`` against ``--forecast persistence``, one run over the whole table: fuel,
  SoC-corrected fuel ``fuel − λ ΔSoC`` (λ = the machine file's ``master_charge_value_g``,
  1175 g per unit SoC), ΔSoC, EEC share and the master's fallbacks.
"""

from __future__ import annotations

import math

import numpy as np
import pandas as pd

from nrmm.control import make_strategy
from nrmm.control.forecast.cycle_detection import CycleDetector
from nrmm.cycles import RepetitionVariation, reference_cycle, vary_repetitions
from nrmm.powertrain import ParallelHybridPlant, PowertrainConfig
from nrmm.simulation import simulate

DT = 0.01
BLOCK = 25  # 10 ms samples per master step
REPETITIONS = 10
SEED_BASE = 100
CORRECT = 0.10
FORECASTS = ("cycle-detection", "persistence")
NO_VARIATION = RepetitionVariation(
    duration_spread=0.0, phase_spread=0.0, amplitude_spread=0.0, pause_probability=0.0,
    noise_W=0.0,
)  # fmt: skip


def tables(number: int) -> dict[str, pd.DataFrame]:
    """The identical and the varied repetitions of reference cycle ``number``."""
    base = reference_cycle(number)
    seed = SEED_BASE + number
    return {
        "identical": vary_repetitions(base, REPETITIONS, seed, NO_VARIATION),
        "varied": vary_repetitions(base, REPETITIONS, seed),
    }


def detection(table: pd.DataFrame) -> dict:
    """Modes, correctness and holds of the cycle detector over ``table`` (module docstring)."""
    index = table["cycle_index"].to_numpy()
    lengths = np.bincount(index) * DT  # each repetition's length incl. its pause, s
    detector = CycleDetector()
    load, times = table["load_power_W"].to_numpy(), table["time_s"].to_numpy()
    modes, t_cyc, truth, t_rec = [], [], [], []
    for k in range(load.size):
        detector.update(float(times[k]), float(load[k]))
        if (k + 1) % BLOCK == 0:
            s = detector.status
            modes.append(s.mode)
            t_cyc.append(s.t_cyc_s)
            truth.append(lengths[index[k]])
            t_rec.append((k + 1) * DT)
    mode, tc, true, t = (np.asarray(x) for x in (modes, t_cyc, truth, t_rec))
    after = t >= lengths[0]  # from the second repetition on: one cycle is needed to compare
    close = np.isfinite(tc) & (np.abs(tc - true) <= CORRECT * true)
    share = {
        "detected correct": (mode == "cycle") & close,
        "detected wrong": (mode == "cycle") & ~close,
        "held": mode == "held",
        "fallback": ~np.isin(mode, ("cycle", "held")),
    }
    first = np.flatnonzero((mode == "cycle") & close)
    holds, start = [], None  # a lost cycle: from "cycle" to "held", until it ends
    for i in range(1, mode.size):
        if mode[i] == "held" and mode[i - 1] == "cycle":
            start = t[i]
        elif start is not None and mode[i] != "held":
            holds.append({"s": float(t[i] - start), "then": str(mode[i])})
            start = None
    if start is not None:
        holds.append({"s": float(t[-1] - start), "then": "end"})
    return {
        "shares": {k: float(np.mean(v[after])) for k, v in share.items()},
        "first_correct_s": float(t[first[0]]) if first.size else math.nan,
        "first_correct_cycles": float(t[first[0]] / np.mean(lengths)) if first.size else math.nan,
        "mean_length_s": float(np.mean(lengths)),
        "holds": holds,
    }


def closed_loop(table: pd.DataFrame, forecast: str) -> dict:
    """``hybrid-mpc`` (economic master) over the whole table with the master's forecast."""
    config = PowertrainConfig()
    result = simulate(
        table, make_strategy("hybrid-mpc", forecaster=forecast), ParallelHybridPlant(config),
        keep_table=False,
    )  # fmt: skip
    s = result.summary
    lam = config.controller.master_charge_value_g
    return {
        "fuel_g": float(s["fuel_g"]),
        "delta_soc": float(s["total_delta_soc"]),
        "fuel_corrected_g": float(s["fuel_g"] - lam * s["total_delta_soc"]),
        "eec_share": float(s["eec_share"]),
        "master_fallbacks": int(s.get("master_fallback_count", 0)),
        "stall_time_s": float(s["stall_time_s"]) if s.get("stalled") else None,
        "duration_s": float(len(table) * DT),
        "charge_value_g": lam,
    }


def part_varied(number: int) -> dict:
    """Detection and closed loop for reference cycle ``number`` (one cache entry)."""
    out = {"number": number, "repetitions": REPETITIONS, "seed": SEED_BASE + number}
    for kind, table in tables(number).items():
        out[kind] = {
            "detection": detection(table),
            **{f: closed_loop(table, f) for f in FORECASTS},
        }
    return out


def _pct(x: float) -> str:
    return "-" if not math.isfinite(x) else f"{100 * x:.0f}%"


def markdown(parts: list[dict]) -> str:
    """The tables of part 4 for the results page."""
    v = RepetitionVariation()
    lines = [
        "",
        f"## Varied repetitions of the reference cycles ({REPETITIONS} repetitions each)",
        "",
        "Each reference cycle repeated bit-identically (what `--repeat` does) and with varied "
        f"repetitions (`vary_repetitions`, seed {SEED_BASE} + cycle number: length "
        f"±{100 * v.duration_spread:.0f} % with {v.segments} parts stretched "
        f"±{100 * v.phase_spread:.0f} %, load ±{100 * v.amplitude_spread:.0f} %, a pause of "
        f"{v.pause_min_s:g}-{v.pause_max_s:g} s after {100 * v.pause_probability:.0f} % of the "
        f"repetitions, {v.noise_W / 1e3:g} kW load noise). Detection: shares of the master "
        "instants from the second repetition on; correct = t_cyc within 10 % of the running "
        "repetition's length (pause included). Hold: each time a detected cycle is lost, how "
        "long it is still forecast (held) before a new detection or the mean-load fallback.",
        "",
        "| cycle | repetitions | detected correct | detected wrong | held | fallback | "
        "first correct (cycles) | losses | hold mean s | hold max s | ended by |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for p in parts:
        for kind in ("identical", "varied"):
            d = p[kind]["detection"]
            sh, holds = d["shares"], d["holds"]
            hold_s = [h["s"] for h in holds]
            ends: dict[str, int] = {}
            for h in holds:
                ends[h["then"]] = ends.get(h["then"], 0) + 1
            lines.append(
                f"| {p['number']} | {kind} | {_pct(sh['detected correct'])} | "
                f"{_pct(sh['detected wrong'])} | {_pct(sh['held'])} | {_pct(sh['fallback'])} | "
                f"{d['first_correct_cycles']:.1f} | {len(holds)} | "
                f"{np.mean(hold_s) if hold_s else math.nan:.1f} | "
                f"{max(hold_s) if hold_s else math.nan:.1f} | "
                f"{', '.join(f'{k} {n}' for k, n in sorted(ends.items())) or '-'} |"
            )
    lam = parts[0]["varied"]["cycle-detection"]["charge_value_g"]
    lines += [
        "",
        "Closed loop, `hybrid-mpc` (economic master) over the whole table, `--forecast "
        "cycle-detection` (CD) against `--forecast persistence` (P): fuel, SoC-corrected fuel "
        f"`fuel − λ ΔSoC` (λ = {lam:g} g per unit SoC), EEC share; the change is CD against P. "
        "A run whose engine stalled (speed below the stall speed; the plant then stops, and "
        "its fuel is that of the time before) is marked with the time of the stall.",
        "",
        "| cycle | repetitions | fuel CD g | fuel P g | corrected CD g | corrected P g | "
        "corrected change | ΔSoC CD | ΔSoC P | EEC CD | EEC P | master fallbacks CD/P |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for p in parts:
        for kind in ("identical", "varied"):
            cd, ps = p[kind]["cycle-detection"], p[kind]["persistence"]
            change = cd["fuel_corrected_g"] / ps["fuel_corrected_g"] - 1.0
            stalls = [r.get("stall_time_s") for r in (cd, ps)]
            if any(t is not None for t in stalls):
                change = math.nan  # one of the two did not run the whole table
            mark = [f" (stalled at {t:.0f} s)" if t is not None else "" for t in stalls]
            lines.append(
                f"| {p['number']} | {kind} | {cd['fuel_g']:.1f}{mark[0]} | "
                f"{ps['fuel_g']:.1f}{mark[1]} | "
                f"{cd['fuel_corrected_g']:.1f} | {ps['fuel_corrected_g']:.1f} | "
                f"{'-' if math.isnan(change) else f'{100 * change:+.2f} %'} | "
                f"{cd['delta_soc']:+.4f} | {ps['delta_soc']:+.4f} | "
                f"{100 * cd['eec_share']:.1f} % | {100 * ps['eec_share']:.1f} % | "
                f"{cd['master_fallbacks']}/{ps['master_fallbacks']} |"
            )
    return "\n".join(lines) + "\n\n"
