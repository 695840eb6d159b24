"""Hydraulic-excavator work cycles: the 90° truck-loading cycle as a phase model.

The cycle every excavator energy study uses is truck loading with a 90° swing: **dig** (bucket
and arm curl into the material, the highest pump power), **swing loaded** (the upper structure
accelerates and turns towards the truck while the boom lifts the full bucket), **dump** (arm out,
bucket open over the truck bed), **swing back** (the empty bucket returns while the boom lowers,
the swing decelerates at the trench) and a short **position** phase before the next pass. The
standard test of the Japan Construction Machinery and Construction Association for excavator
energy consumption (JCMAS H 020) measures exactly this digging-and-loading mode, and the energy
analyses of Vukovic et al. (2017) and Lin et al. (2010) break it down into these phases; a pass
takes about 15-20 s on a mid-size machine, with digging and the loaded swing taking most of the
pump power.

The nominal durations and powers below are our own engineering estimates for an excavator in
the class of the shipped 215 kW engine (~35-40 t), following that phase split; they are not
values taken from the references. The load is the pumps' shaft power (always positive: this is a
hydraulic machine, swing braking and boom lowering are throttled, not returned to the shaft).
The accelerator is the **throttle dial**: an excavator operator sets one engine-speed mode and
leaves it (0.85 here, "heavy digging" work mode) and drops to a low idle only while waiting;
the machine does not travel during the cycle (driving speed 0). Driver and material
variability is seeded as for the wheel loader: every duration and load level/peak drawn
uniformly within ``± spread`` of its nominal value.

References
----------
JCMAS H 020:2007, "Earth-moving machinery - Test method for energy consumption - Hydraulic
excavators", Japan Construction Machinery and Construction Association.
M. Vukovic, R. Leifeld, H. Murrenhoff, "Reducing fuel consumption in hydraulic excavators - a
comprehensive analysis", Energies 10(5), 687, 2017.
T. Lin, Q. Wang, B. Hu, W. Gong, "Development of hybrid powered hydraulic construction
machinery", Automation in Construction 19(1), 11-19, 2010.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pandas as pd

from nrmm.cycles.phases import Phase, RenderSettings, render_repeated

__all__ = ["TRUCK_LOADING_PHASES", "excavator_phases", "generate_excavator_cycle"]

_DIAL = 0.85  # throttle dial held through the work phases
# name, duration s, load kW, peak kW, accelerator (dial), driving speed m/s
_TRUCK_LOADING = (
    ("dig", 6.0, 110.0, 55.0, _DIAL, 0.0),
    ("swing loaded, boom up", 4.5, 105.0, 45.0, _DIAL, 0.0),
    ("dump", 2.5, 55.0, 0.0, _DIAL, 0.0),
    ("swing back, boom down", 4.5, 45.0, 15.0, _DIAL, 0.0),
    ("position bucket", 1.5, 35.0, 0.0, _DIAL, 0.0),
)
TRUCK_LOADING_PHASES = tuple(
    Phase(name, d, 1e3 * load, acc, v, peak_W=1e3 * peak)
    for name, d, load, peak, acc, v in _TRUCK_LOADING
)
# a pause for the next truck after this many passes (a truck takes 4-6 buckets)
_PASSES_PER_TRUCK = 5
_TRUCK_CHANGE = Phase("wait for the next truck", 12.0, 20e3, 0.2, 0.0)


def excavator_phases(rng: np.random.Generator, spread: float = 0.15) -> list[Phase]:
    """One truck load: ``_PASSES_PER_TRUCK`` passes with seeded variability, then the wait."""
    if not 0.0 <= spread < 1.0:
        raise ValueError(f"spread: expected 0 <= spread < 1, got {spread!r}")
    out = []
    for _ in range(_PASSES_PER_TRUCK):
        for p in TRUCK_LOADING_PHASES:
            u = rng.uniform(1.0 - spread, 1.0 + spread, 3)
            out.append(
                replace(
                    p, duration_s=p.duration_s * u[0], load_W=p.load_W * u[1],
                    peak_W=p.peak_W * u[2],
                )
            )  # fmt: skip
    wait = rng.uniform(1.0 - spread, 1.0 + spread)
    out.append(replace(_TRUCK_CHANGE, duration_s=_TRUCK_CHANGE.duration_s * wait))
    return out


def generate_excavator_cycle(
    duration_s: float,
    seed: int | None = None,
    spread: float = 0.15,
    settings: RenderSettings | None = None,
) -> pd.DataFrame:
    """Truck loading for exactly ``duration_s`` at 0.01 s (same seed, same table).

    Returns the duty-cycle table ``time_s, load_power_W, accelerator, driving_speed_m_s``.
    """
    return render_repeated(lambda rng: excavator_phases(rng, spread), duration_s, seed, settings)
