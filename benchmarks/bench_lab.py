"""Speed of the virtual lab: simulated seconds per wall-clock second at 100 Hz output.

Profiles: 120 s of the wheel-loader load cycle (ramps: linear interpolation) and 120 s of the
random multi-level excitation (holds: step interpolation with duplicated time stamps), on a
fresh cell at SoC 0.6, for SPMe and DFN. The wall time includes building the PyBaMM model.

    python benchmarks/bench_lab.py          # prints a table, writes results/bench/lab.json
"""

from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np

from nrmm.lab import LfpCellConfig, VirtualCell, load_cycle, random_excitation

OUT = Path("results/bench/lab.json")
SECONDS = 120.0


def profiles() -> dict[str, tuple[np.ndarray, str]]:
    cycle = load_cycle(jitter=0.05, seed=1).current_A
    repeated = np.tile(cycle, int(np.ceil(SECONDS / 42.0)))[: int(SECONDS / 0.01)]
    rand = random_excitation(duration_s=SECONDS, initial_soc=0.6, seed=1).current_A
    return {"load cycle (linear)": (repeated, "linear"), "random (step)": (rand, "step")}


def run_once(model: str, current: np.ndarray, mode: str) -> dict[str, float | str]:
    cell = VirtualCell(LfpCellConfig(model=model), initial_soc=0.6)
    start = time.perf_counter()
    try:
        frame = cell.apply_current(current, 0.01, interpolation=mode)
    except Exception as err:  # a solver failure is a result to report, not a crash
        return {"status": f"failed: {type(err).__name__}: {str(err)[:80]}"}
    wall = time.perf_counter() - start
    return {
        "status": "ok",
        "wall_s": wall,
        "realtime_factor": current.size * 0.01 / wall,
        "charge_error_mAh": 1e3 * float(frame.attrs["charge_error_Ah"]),
    }


def main() -> None:
    results = []
    for model in ("spme", "dfn"):
        for name, (current, mode) in profiles().items():
            row = {"model": model, "profile": name, **run_once(model, current, mode)}
            results.append(row)
            rtf = row.get("realtime_factor")
            shown = f"{rtf:7.1f}x" if isinstance(rtf, float) else row["status"]
            print(f"{model:5s} {name:22s} {shown}", flush=True)
    OUT.parent.mkdir(parents=True, exist_ok=True)
    OUT.write_text(json.dumps({"simulated_s": SECONDS, "dt_s": 0.01, "runs": results}, indent=2))
    print(f"wrote {OUT}")


if __name__ == "__main__":
    main()
