"""The C-rate of the controllers' resistance chord, from the currents the plant's cells carry.

The LMN plant cell's Butler-Volmer term ``g I0 asinh(I/I0)`` is not linear in the current; the
controllers get ``V = V0 + R I``. The R that fits that term best in least squares over the cell
currents of a run is ``Σ I g I0 asinh(I/I0) / Σ I²``: this tool runs ``hybrid-rule`` on the LMN
plant over generated Y cycles (200 s, seeds 1 and 2: training cycles, not the held-out ones) and
prints the cell current statistics and the C-rate whose chord equals that least-squares R
(:data:`nrmm.powertrain.lmn_pack.CONTROLLER_RESISTANCE_CRATE`).

Run: ``python tools/controller_resistance_crate.py`` (about 20 s).
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

from dataclasses import replace

import numpy as np

from nrmm.control import HybridRuleStrategy
from nrmm.cycles.wheel_loader import generate_cycle
from nrmm.powertrain import ParallelHybridPlant
from nrmm.powertrain.lmn_pack import cell_model_of
from nrmm.powertrain.parameters import load_powertrain_config
from nrmm.simulation import simulate


def main() -> None:
    config = load_powertrain_config()
    config = replace(config, battery=replace(config.battery, pack_model="lmn"))
    model = cell_model_of(config.battery)
    scale, capacity = model.structure_.overpotential_scale_A, model.capacity_Ah_
    crates = np.linspace(1.0, 20.0, 191)
    chord = scale * np.arcsinh(crates * capacity / scale) / (crates * capacity)
    for seed in (1, 2):
        run = simulate(generate_cycle("y", 200.0, seed=seed), HybridRuleStrategy(),
                       ParallelHybridPlant(config))  # fmt: skip
        current = run.table["current_A"].to_numpy() / config.battery.n_parallel
        size = np.abs(current)
        fit = np.sum(current * scale * np.arcsinh(current / scale)) / np.sum(current**2)
        print(
            f"Y cycle seed {seed}: cell |I| rms {np.sqrt(np.mean(size**2)) / capacity:.1f}C, "
            f"95th percentile {np.percentile(size, 95) / capacity:.1f}C, largest "
            f"{size.max() / capacity:.1f}C; least-squares chord at "
            f"{crates[np.argmin(np.abs(chord - fit))]:.1f}C"
        )


if __name__ == "__main__":
    main()
