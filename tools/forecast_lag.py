"""How far the cycle-detection forecast is off in time: its error against the true future, shifted.

    python tools/forecast_lag.py [--cycle 2] [--variation identical|varied]

Feeds the ten repetitions of a reference cycle (``experiments/_master_runs.duty_table``) to the
cycle detector and, at every master instant after the fourth repetition, compares its forecast
over the next 20 s with the table's true future shifted by δ (``known(τ + δ)``). Prints the RMSE
(kW) per horizon band for each δ and the δ that fits best: 0 for a forecast in phase, negative
for one that lags the load. A diagnosis, not a results page.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "experiments"))

from _master_runs import duty_table

from nrmm.control.forecast.base import KnownCycleForecaster
from nrmm.control.forecast.cycle_detection import CycleDetector

BANDS_S = ((0.0, 1.0), (1.0, 5.0), (5.0, 10.0), (10.0, 20.0))


def shifted_errors(table, shifts_s: np.ndarray) -> tuple[np.ndarray, CycleDetector]:
    """RMSE (W) per shift and horizon band, and the detector at the end of the table."""
    t = table["time_s"].to_numpy()
    p = table["load_power_W"].to_numpy()
    known, detector = KnownCycleForecaster(table, periodic=True), CycleDetector()
    tau = np.arange(0.1, 20.0, 0.05)
    bands = [(tau >= a) & (tau < b) for a, b in BANDS_S]
    sums, count = np.zeros((shifts_s.size, len(bands))), 0
    first, last = 4 * (t.size // 10), t.size - round(30.0 / 0.01)
    for i in range(t.size):
        known.update(t[i], p[i])
        detector.update(t[i], p[i])
        if first < i < last and i % 25 == 24:  # the end of a master sample
            z = detector.forecast(tau)
            for j, shift in enumerate(shifts_s):
                e2 = (z - known.forecast(np.clip(tau + shift, 0.0, None))) ** 2
                sums[j] += [e2[m].mean() for m in bands]
            count += 1
    return np.sqrt(sums / max(count, 1)), detector


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--cycle", type=int, default=2)
    parser.add_argument("--variation", choices=("identical", "varied"), default="identical")
    args = parser.parse_args()
    table = duty_table(args.cycle, args.variation)
    shifts = np.round(np.arange(-0.5, 0.51, 0.05), 2) + 0.0  # no -0.00
    rmse, detector = shifted_errors(table, shifts)
    duration = len(table) * 0.01 / 10
    print(f"reference-{args.cycle} ({args.variation}): mean repetition {duration:.2f} s, "
          f"detected t_cyc {detector.status.t_cyc_s:.3f} s")  # fmt: skip
    print("| shift δ s | " + " | ".join(f"{a:g}-{b:g} s kW" for a, b in BANDS_S) + " |")
    print("|---|" + "---|" * len(BANDS_S))
    for shift, row in zip(shifts, rmse, strict=True):
        print(f"| {shift:+.2f} | " + " | ".join(f"{v / 1e3:.2f}" for v in row) + " |")
    print(f"best shift over the first second: {shifts[int(np.argmin(rmse[:, 0]))]:+.2f} s")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
