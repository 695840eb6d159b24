"""The ``hybrid-mpc`` loop's speed on each plant pack, alternating in one process.

The machine's speed swings by tens of per cent from one minute to the next, more than the
packs differ, so this tool runs the shipped ``hybrid-mpc`` (economic master, cycle detection,
true SoC) on reference cycle 3 on the ECM pack, the shipped LMN pack (eight cell classes) and
the LMN pack of identical cells one after the other, ``--rounds`` times, and prints each run's
real-time factor in simulated seconds per second of process CPU time (after one warm-up run
each). Run: ``python tools/loop_speed_by_pack.py [--rounds 3]`` (about 1 min per round).
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import argparse
import time
from dataclasses import replace
from typing import Any

from nrmm.control import make_strategy
from nrmm.cycles import reference_cycle
from nrmm.powertrain import ParallelHybridPlant, PowertrainConfig
from nrmm.simulation import simulate


def _configs() -> dict[str, Any]:
    shipped = PowertrainConfig()
    identical = replace(
        shipped.battery,
        cell_class_n_series=(),
        cell_class_capacity_factors=(),
        cell_class_resistance_factors=(),
    )
    return {
        "ecm": replace(shipped, battery=shipped.battery.with_pack_model("ecm")),
        "lmn, 8 classes": shipped,
        "lmn, 1 class": replace(shipped, battery=identical),
    }


def _realtime_factor(cycle: Any, config: Any) -> float:
    plant = ParallelHybridPlant(config)
    strategy = make_strategy("hybrid-mpc", cycle=cycle, config=config)
    cpu = time.process_time()
    simulate(cycle, strategy, plant)
    return len(cycle) * config.dt_s / (time.process_time() - cpu)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rounds", type=int, default=3)
    args = parser.parse_args()
    cycle, configs = reference_cycle(3), _configs()
    for config in configs.values():  # warm-up: numba caches, maps
        _realtime_factor(cycle, config)
    for k in range(args.rounds):
        factors = {name: _realtime_factor(cycle, c) for name, c in configs.items()}
        print(f"round {k + 1}: " + ", ".join(f"{n} {f:.1f}x" for n, f in factors.items()))


if __name__ == "__main__":
    main()
