"""What each plant pack can deliver at the voltage floor, and whether ECMS then holds the engine.

The shipped machine's pack is 192S2P with a ±200 A current limit and a 550..700 V window. This
tool prints, for the series-resistance (ECM) pack of the built-in tables and for the LMN pack of
the shipped cell model:

* the pack voltage after 1 s at -100/-150/-200 A from rest at SoC 0.5, 25 °C (the plant's own
  model, not the controllers'), and the current at which it reaches the 550 V floor;
* ECMS (with its speed-floor recovery) on a synthetic load step beyond the engine: 30 kW, then
  within 0.5 s 230 kW for 14.5 s (the engine is rated 215 kW): stalled or not, the lowest speed,
  the largest discharge current, the lowest voltage; for the LMN pack also with the controllers'
  resistance chord at other C-rates than the default
  (:data:`nrmm.powertrain.lmn_pack.CONTROLLER_RESISTANCE_CRATE`).

A synthetic step, not a reference cycle: it asks whether the battery can carry the shaft through
a load the engine cannot, which is what the ISG's 120 kW and the 200 A limit are sized for.

``--lab`` also puts a 1 s pulse of 100 A (the cell's share of 200 A in 2P) on the virtual cell
itself (SoC 0.5, 25 °C) at its default contact resistance of 2 mΩ and at 0.5 and 0 mΩ: how much
of the cell's drop is the series resistance the lab's cell carries on top of its electrochemistry
(the floor allows (V_OCV − 550 V / 192) per cell).

Run: ``python tools/pack_capability.py [--lab]`` (4 s; ``--lab`` about 1 min more, cached by
the lab under ``$NRMM_CACHE``).
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import argparse
from dataclasses import replace

import numpy as np
import pandas as pd

from nrmm.control.strategies.ecms import EcmsStrategy
from nrmm.powertrain import ParallelHybridPlant, PowertrainConfig
from nrmm.powertrain.lmn_pack import (
    CONTROLLER_RESISTANCE_CRATE,
    LmnPack,
    cell_model_of,
    controller_tables,
)
from nrmm.simulation import simulate

CURRENTS_A = (-100.0, -150.0, -200.0)


def _step_cycle() -> pd.DataFrame:
    t = np.arange(0.0, 20.0, 0.01)
    load = np.interp(t, [0.0, 5.0, 5.5, 20.0], [30e3, 30e3, 230e3, 230e3])
    return pd.DataFrame({"time_s": t, "load_power_W": load, "accelerator": np.full_like(t, 0.8)})


def _pulse_voltage(plant: ParallelHybridPlant, current_A: float, seconds: float = 1.0) -> float:
    """The plant pack's terminal voltage after ``seconds`` at ``current_A`` from rest."""
    pack = plant.pack
    state = pack.initial_state()
    for _ in range(round(seconds / plant.dt_s) - 1):
        state = pack.step(state, current_A, plant.dt_s)
    return float(pack.voltage_V(state, current_A))


def _floor_current(plant: ParallelHybridPlant) -> float:
    """The 1-s pulse current that brings the pack to the battery's voltage floor (bisection)."""
    floor = plant.config.battery.voltage_min_V
    low, high = 0.0, -400.0
    for _ in range(30):
        mid = 0.5 * (low + high)
        low, high = (mid, high) if _pulse_voltage(plant, mid) > floor else (low, mid)
    return 0.5 * (low + high)


def _report(name: str, plant: ParallelHybridPlant) -> None:
    result = simulate(_step_cycle(), EcmsStrategy(floor_recovery_time_s=0.5), plant)
    table = result.table
    print(
        f"{name:<34} stalled {result.summary['stalled']!s:<5} "
        f"lowest {table['speed_rad_s'].min() * 30.0 / np.pi:6.0f} rpm  "
        f"largest discharge {-table['current_A'].min():5.1f} A  "
        f"lowest {table['voltage_V'].min():5.1f} V"
    )


def _lab_pulses() -> None:
    """The virtual cell's drop after 1 s at 100 A, at three contact resistances."""
    from nrmm.lab import run_signal
    from nrmm.lab.cell import LfpCellConfig
    from nrmm.lab.excitation import Signal

    current = np.concatenate([np.zeros(100), np.full(100, -100.0), np.zeros(100)])
    signal = Signal("pulse-probe", 0.01, current, 0.5)
    floor = PowertrainConfig().battery.voltage_min_V / PowertrainConfig().battery.n_series
    print(f"virtual cell, 1 s at 100 A from rest, SoC 0.5, 25 °C (the floor: {floor:.3f} V/cell)")
    for contact in (0.002, 0.0005, 0.0):
        config = LfpCellConfig(contact_resistance_ohm=contact)
        voltage = run_signal("pulse-probe", 25.0, 0, signal=signal, config=config)["voltage_V"]
        rest, loaded = float(voltage.iloc[95]), float(voltage.iloc[199])
        print(
            f"  contact {contact * 1e3:3.1f} mΩ: rest {rest:.3f} V, after 1 s {loaded:.3f} V, "
            f"drop {rest - loaded:.3f} V ({(rest - loaded) / 100.0 * 1e3:.2f} mΩ)"
        )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--lab", action="store_true", help="also pulse the virtual cell itself")
    args = parser.parse_args()
    base = PowertrainConfig()
    ecm = replace(base, battery=replace(base.battery, pack_model="ecm"))
    lmn = replace(base, battery=replace(base.battery, pack_model="lmn"))
    print("plant pack: voltage after 1 s from rest at SoC 0.5, 25 °C; current at the floor")
    for name, config in (("ecm (built-in tables)", ecm), ("lmn (shipped cell model)", lmn)):
        plant = ParallelHybridPlant(config)
        volts = "  ".join(f"{i:.0f} A: {_pulse_voltage(plant, i):5.1f} V" for i in CURRENTS_A)
        print(f"  {name:<26} {volts}  floor at {-_floor_current(plant):5.1f} A")
    print("ECMS on 30 kW -> 230 kW within 0.5 s (engine 215 kW)")
    _report("ecm", ParallelHybridPlant(ecm))
    model = cell_model_of(lmn.battery)
    for crate in (CONTROLLER_RESISTANCE_CRATE, 12.0, 23.0):
        cell = controller_tables(
            model, ocv_temperature_degC=lmn.battery.initial_degC, resistance_crate=crate
        )
        pack = LmnPack(lmn.battery, model, controller_cell=cell)
        _report(f"lmn, controllers' chord at {crate:g}C", ParallelHybridPlant(lmn, pack=pack))
    if args.lab:
        _lab_pulses()


if __name__ == "__main__":
    main()
