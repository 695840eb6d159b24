"""Where the fuel goes: ICE work, BSFC and the energy through ISG and battery, per strategy.

    python tools/energy_flows.py [--cycles 2 4] [--forecast known] [--variation varied]

On the Table 5.3 analog's tables (ten repetitions of a reference cycle, identical or varied, one
closed loop; ``experiments/_master_runs.duty_table``), for ECMS, ``hybrid-rule`` and ``hybrid-mpc``
(economic master, cycle detection; ``--forecast known`` adds the master with the cycle's exact
future), over the last eight repetitions (after cycle detection has locked on):

* fuel (g) and the positive ICE work (kWh), their ratio the mean BSFC (g/kWh);
* the ISG's mechanical energy motoring and generating, and the battery's terminal energy out and
  in (kWh): what goes round the electric path, each kWh of which loses ISG, inverter and battery
  efficiency;
* mean shaft speed (rpm) and ΔSoC over those repetitions.

A diagnosis of why one strategy burns more than another on the same table, not a results page.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "experiments"))

from _master_runs import duty_table

from nrmm.control import make_strategy
from nrmm.powertrain import ParallelHybridPlant
from nrmm.simulation import simulate

DT, KWH, RPM = 0.01, 3.6e6, 60.0 / (2.0 * np.pi)
ROWS = {
    "ecms": ("ecms", {}),
    "hybrid-rule": ("hybrid-rule", {}),
    "mpc economic, CD": ("hybrid-mpc", {"cost": "economic", "forecaster": "cycle-detection"}),
}


def flows(table, strategy) -> dict[str, float]:
    """The energy figures of one closed loop over ``table``, its first fifth left out."""
    t = simulate(table, strategy, ParallelHybridPlant()).table
    t = t.iloc[len(t) // 5 :]
    w = t["speed_rad_s"].to_numpy()
    p_ice = t["torque_ice_Nm"].to_numpy() * w
    p_isg = t["torque_isg_Nm"].to_numpy() * w
    p_bat = t["current_A"].to_numpy() * t["voltage_V"].to_numpy()  # + charging
    fuel = float(t["fuel_g_s"].sum() * DT)
    ice = float(p_ice.clip(0.0).sum() * DT / KWH)
    return {
        "fuel g": fuel,
        "ICE kWh": ice,
        "BSFC g/kWh": fuel / ice,
        "ISG motoring kWh": float(p_isg.clip(0.0).sum() * DT / KWH),
        "ISG generating kWh": float(-p_isg.clip(max=0.0).sum() * DT / KWH),
        "battery out kWh": float(-p_bat.clip(max=0.0).sum() * DT / KWH),
        "battery in kWh": float(p_bat.clip(0.0).sum() * DT / KWH),
        "mean rpm": float(w.mean() * RPM),
        "ΔSoC %": float(100.0 * (t["soc"].iloc[-1] - t["soc"].iloc[0])),
    }


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--cycles", type=int, nargs="+", default=[2, 4])
    parser.add_argument("--forecast", choices=("known",), default=None)
    parser.add_argument("--variation", choices=("identical", "varied"), default="identical")
    args = parser.parse_args()
    for number in args.cycles:
        table = duty_table(number, args.variation)
        rows = dict(ROWS)
        if args.forecast:
            known = {"cost": "economic", "forecaster": "known", "cycle": table}
            rows["mpc economic, known"] = ("hybrid-mpc", known)
        results = {name: flows(table, make_strategy(s, **kw)) for name, (s, kw) in rows.items()}
        fields = list(next(iter(results.values())))
        print(f"\nreference-{number} ({args.variation}), repetitions 3-10")
        print("| row | " + " | ".join(fields) + " |")
        print("|---|" + "---|" * len(fields))
        for name, r in results.items():
            print(f"| {name} | " + " | ".join(f"{r[f]:.3f}" for f in fields) + " |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
