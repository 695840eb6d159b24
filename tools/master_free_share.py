"""How often the master's QP ends with no active row (the free minimiser answers it).

    python tools/master_free_share.py [--cycles 1 2 3 4]

``hybrid-mpc`` as shipped (economic master, cycle detection, the shipped plant, true SoC), one
repetition of each reference cycle. The master's solver tries the QP's free minimiser before
DAQP's set-up (``QpSolver(free_first=True)``, ``nrmm.control.mpc.qp``); a master step whose
every QP it answered reports 0 QP iterations. Prints, per cycle, the master steps and the share
of them answered without DAQP.
"""

from __future__ import annotations

import argparse

from nrmm.control import make_strategy
from nrmm.cycles import reference_cycle
from nrmm.powertrain import ParallelHybridPlant
from nrmm.simulation import simulate


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--cycles", type=int, nargs="+", default=[1, 2, 3, 4])
    args = parser.parse_args()
    print("| cycle | master steps | answered by the free minimiser |")
    print("|---|---|---|")
    for number in args.cycles:
        strategy = make_strategy("hybrid-mpc")
        simulate(reference_cycle(number), strategy, ParallelHybridPlant(), keep_table=False)
        solved = [s for s in strategy.master_.statuses_ if not s.fallback]
        free = sum(s.qp_iterations == 0 for s in solved)
        print(f"| {number} | {len(solved)} | {100.0 * free / max(len(solved), 1):.1f} % |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
