"""What the economic master's SoC weight Q_S costs in CPU: `hybrid-mpc` on reference cycle 3
with Q_S = 0 and with the default, alternating in one process (so that the machine's swings
hit both alike), after one warm-up run.

    python tools/soc_weight_cost.py [--repeats 2]

Prints per run the process CPU time, the real-time factor (simulated s per CPU s) and the
master's CPU p50/p99 per step. The gating speed benchmark is ``benchmarks/bench_master.py``.
"""

from __future__ import annotations

import argparse
import time

from nrmm.control import make_strategy
from nrmm.control.mpc.master_parameters import MasterMpcParameters
from nrmm.cycles import reference_cycle
from nrmm.powertrain import ParallelHybridPlant
from nrmm.simulation import simulate


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=2)
    args = parser.parse_args()
    cycle = reference_cycle(3)
    simulate(cycle.iloc[:3000], make_strategy("hybrid-mpc"), ParallelHybridPlant())  # warm-up
    for _ in range(args.repeats):
        for weight in (0.0, MasterMpcParameters().soc_weight_g):
            start = time.process_time()
            strategy = make_strategy("hybrid-mpc", soc_weight_g=weight)
            s = simulate(cycle, strategy, ParallelHybridPlant(), keep_table=False).summary
            cpu = time.process_time() - start
            print(
                f"Q_S {weight:g}: CPU {cpu:.2f} s, real time x {len(cycle) * 0.01 / cpu:.1f}, "
                f"master CPU p50 {s['master_cpu_ms_p50']:.2f} ms, p99 "
                f"{s['master_cpu_ms_p99']:.2f} ms",
                flush=True,
            )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
