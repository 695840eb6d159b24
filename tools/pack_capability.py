"""What each plant pack can deliver at the voltage floor, and whether ECMS then holds the engine.

The shipped machine's pack is 192S2P with a ±200 A current limit and a 550..700 V window. This
tool prints, for the series-resistance (ECM) pack of the built-in tables and for the LMN pack of
the shipped cell model:

* the pack voltage after 1 s at -100/-150/-200 A from rest at SoC 0.5, 25 °C (the plant's own
  model, not the controllers'), and the current at which it reaches the 550 V floor;
* ECMS (with its speed-floor recovery) on a synthetic load step beyond the engine: 30 kW, then
  within 0.5 s 230 kW for 14.5 s (the engine is rated 215 kW): stalled or not, the lowest speed,
  the largest discharge current, the lowest voltage; for the LMN pack also with the controllers'
  resistance chord at other C-rates than the default (the cell's share of the current limit,
  :func:`nrmm.powertrain.lmn_pack.limit_crate`).

A synthetic step, not a reference cycle: it asks whether the battery can carry the shaft through
a load the engine cannot, which is what the ISG's 120 kW and the 200 A limit are sized for.

``--lab`` also puts a 1 s pulse of 100 A (the cell's share of 200 A in 2P) on the virtual cell
itself (SoC 0.5, 25 °C) at its default contact resistance of 2 mΩ and at 0.5 and 0 mΩ: how much
of the cell's drop is the series resistance the lab's cell carries on top of its electrochemistry
(the floor allows (V_OCV − 550 V / 192) per cell).

``--cell-model FILE`` (and ``--connection-resistance-ohm R``, the pack's Σ2 connections; default
the machine's) puts another cell LMN in the LMN pack, e.g. one identified on a virtual cell of
another contact resistance (``experiments/exp_plant_cell.py --contact-resistance-ohm 0.002 --out
FILE``).
``--cycle reference-N TYPE:SEED ...`` also runs ``hybrid-rule`` and ``ecms`` on reference
cycles or generated ones (90 s of ``nrmm.cycles.generate_cycle``; seeds 21 and 22 are the
economic master's training cycles) on each pack: fuel (not SoC-corrected), ΔSoC, lowest speed,
time below the speed floor, lowest voltage.

Run: ``python tools/pack_capability.py [--lab] [--cell-model FILE] [--cycle reference-1]``
(4 s; ``--lab`` about 1 min more, cached by the lab under ``$NRMM_CACHE``; ``--cycle`` about
30 s per cycle).
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import argparse
import functools
from dataclasses import replace
from typing import Any

import numpy as np
import pandas as pd

from nrmm.control.strategies.ecms import EcmsStrategy
from nrmm.powertrain import ParallelHybridPlant, PowertrainConfig
from nrmm.powertrain.lmn_pack import (
    LmnPack,
    cell_model_of,
    controller_tables,
    limit_crate,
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


def _plants(ecm: PowertrainConfig, lmn: PowertrainConfig) -> dict[str, Any]:
    """A factory per pack: the ECM pack, and the LMN pack with the controllers' chord at
    the default C-rate (the cell's share of the current limit), at 6.3C and at 12C."""
    model = cell_model_of(lmn.battery)
    battery = lmn.battery
    classes = ParallelHybridPlant(lmn).pack.cell_classes  # the machine file's cell classes

    def lmn_plant(crate: float) -> ParallelHybridPlant:
        cell = controller_tables(
            model, ocv_temperature_degC=battery.initial_degC, resistance_crate=crate
        ).with_connection_resistance(
            battery.connection_resistance_ohm, battery.n_series, battery.n_parallel
        )
        pack = LmnPack(
            battery,
            model,
            cell_classes=classes,
            connection_resistance_ohm=battery.connection_resistance_ohm,
            controller_cell=cell,
        )
        return ParallelHybridPlant(lmn, pack=pack)

    plants: dict[str, Any] = {"ecm": lambda: ParallelHybridPlant(ecm)}
    for crate in (limit_crate(battery, model), 6.3, 12.0):
        plants[f"lmn, controllers' chord at {crate:.3g}C"] = functools.partial(lmn_plant, crate)
    return plants


def _duty_cycle(name: str) -> pd.DataFrame:
    """``reference-N`` or a generated ``TYPE:SEED`` (90 s, as the economic master's tuning)."""
    from nrmm.cycles import generate_cycle, reference_cycle

    if name.startswith("reference-"):
        return reference_cycle(int(name.removeprefix("reference-")))
    kind, seed = name.split(":")
    return generate_cycle(kind, 90.0, seed=int(seed))


def _cycle_runs(cycle_name: str, plants: dict[str, Any]) -> None:
    """``hybrid-rule`` and ``ecms`` on the duty cycle ``cycle_name`` on each pack."""
    from nrmm.control import make_strategy

    cycle = _duty_cycle(cycle_name)
    print(f"duty cycle {cycle_name}")
    for pack, make_plant in plants.items():
        for name in ("hybrid-rule", "ecms"):
            result = simulate(cycle, make_strategy(name), make_plant())
            s, table = result.summary, result.table
            lowest_rpm = table["speed_rad_s"].min() * 30.0 / np.pi
            print(
                f"  {pack:<34} {name:<12} fuel {s['fuel_g']:6.1f} g  ΔSoC "
                f"{table['soc'].iloc[-1] - table['soc'].iloc[0]:+.4f}  lowest {lowest_rpm:5.0f}"
                f" rpm  below floor {s['time_speed_below_min_s']:5.2f} s  lowest "
                f"{table['voltage_V'].min():5.1f} V  stalled {s['stalled']}"
            )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--lab", action="store_true", help="also pulse the virtual cell itself")
    parser.add_argument("--cell-model", default="", help="the LMN pack's cell model file")
    parser.add_argument("--connection-resistance-ohm", type=float, default=None)
    parser.add_argument(
        "--cycle",
        nargs="+",
        default=(),
        help="also run these duty cycles: reference-N or a generated TYPE:SEED (e.g. y:21)",
    )
    args = parser.parse_args()
    base = PowertrainConfig()
    ecm = replace(base, battery=base.battery.with_pack_model("ecm"))
    lmn = replace(
        base,
        battery=replace(
            base.battery,
            pack_model="lmn",
            cell_model_file=args.cell_model,
            connection_resistance_ohm=base.battery.connection_resistance_ohm
            if args.connection_resistance_ohm is None
            else args.connection_resistance_ohm,
        ),
    )
    print("plant pack: voltage after 1 s from rest at SoC 0.5, 25 °C; current at the floor")
    lmn_name = f"lmn ({args.cell_model or 'shipped cell model'})"
    for name, config in (("ecm (built-in tables)", ecm), (lmn_name, lmn)):
        plant = ParallelHybridPlant(config)
        volts = "  ".join(f"{i:.0f} A: {_pulse_voltage(plant, i):5.1f} V" for i in CURRENTS_A)
        print(f"  {name:<26} {volts}  floor at {-_floor_current(plant):5.1f} A")
    print("ECMS on 30 kW -> 230 kW within 0.5 s (engine 215 kW)")
    plants = _plants(ecm, lmn)
    for name, make_plant in plants.items():
        _report(name, make_plant())
    for cycle_name in args.cycle:
        _cycle_runs(cycle_name, plants)
    if args.lab:
        _lab_pulses()


if __name__ == "__main__":
    main()
