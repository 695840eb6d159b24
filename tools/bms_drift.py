"""The onboard BMS's SoC error over one generated segment, per sensor-error variant.

Isolates what makes an estimator drift in long operation (the soak): one operating session
(``--seconds``, ``--seed``) under ``--strategy`` (default ``hybrid-mpc``) on the LMN plant
pack, the BMS started at the truth (or ``--initial-soc-error`` off it), with the machine
file's sensor errors (``default``), none (``ideal``), or one error at a time: the current
sensor's noise (``current-noise``), its offset (``current-offset``, removed by the key-on
calibration), the voltage sensor's noise (``voltage-noise``). ``--fuzzy-measurement-noise``
overrides the fuzzy observer's R. Prints the estimate's RMSE and its error at four instants. ::

    python tools/bms_drift.py --soc-source fuzzy --sensors current-noise
"""

from __future__ import annotations

import argparse
from dataclasses import replace

import numpy as np

from nrmm.control import make_strategy
from nrmm.cycles import operating_session
from nrmm.powertrain import ParallelHybridPlant, load_powertrain_config
from nrmm.powertrain.bms_parameters import IDEAL_CHANNEL, PackSensorErrors, SensorChannelErrors
from nrmm.simulation import simulate
from nrmm.simulation.bms import make_bms


def _sensors(name: str, default: PackSensorErrors) -> PackSensorErrors:
    current = SensorChannelErrors(full_scale=200.0, noise_sd=default.current.noise_sd)
    offset = SensorChannelErrors(
        full_scale=200.0, offset_percent_full_scale=default.current.offset_percent_full_scale
    )
    voltage = SensorChannelErrors(full_scale=700.0, noise_sd=default.voltage.noise_sd)
    return {
        "default": default,
        "ideal": PackSensorErrors.ideal(),
        "current-noise": PackSensorErrors(current, IDEAL_CHANNEL, IDEAL_CHANNEL),
        "current-offset": PackSensorErrors(offset, IDEAL_CHANNEL, IDEAL_CHANNEL),
        "voltage-noise": PackSensorErrors(IDEAL_CHANNEL, voltage, IDEAL_CHANNEL),
    }[name]


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--soc-source", choices=("fuzzy", "ekf", "coulomb"), default="fuzzy")
    parser.add_argument(
        "--sensors",
        choices=("default", "ideal", "current-noise", "current-offset", "voltage-noise"),
        default="default",
    )
    parser.add_argument("--seconds", type=float, default=600.0)
    parser.add_argument("--seed", type=int, default=100_004)
    parser.add_argument("--strategy", choices=("hybrid-mpc", "ecms", "hybrid-rule"),
                        default="hybrid-mpc")  # fmt: skip
    parser.add_argument("--fuzzy-measurement-noise", type=float, default=None,
                        help="the fuzzy observer's R (default: the machine file's)")  # fmt: skip
    parser.add_argument("--initial-soc-error", type=float, default=0.0,
                        help="start guess minus the true SoC, %%-points")  # fmt: skip
    args = parser.parse_args()
    if not 0.0 < args.seconds < 1e6:
        parser.error(f"--seconds: expected a duration in (0, 1e6) s, got {args.seconds}")
    if not abs(args.initial_soc_error) < 100.0:
        parser.error(f"--initial-soc-error: expected %-points within ±100, got "
                     f"{args.initial_soc_error}")  # fmt: skip
    config = load_powertrain_config()
    config = replace(config, battery=replace(config.battery, pack_model="lmn"))
    bms_config = replace(config.bms, sensors=_sensors(args.sensors, config.bms.sensors))
    bms_config = replace(bms_config, initial_soc_error_percent=args.initial_soc_error)
    if args.fuzzy_measurement_noise is not None:
        bms_config = replace(bms_config, fuzzy_measurement_noise=args.fuzzy_measurement_noise)
    plant = ParallelHybridPlant(config)
    bms = make_bms(bms_config, config.battery, plant.pack_model.cell, config.dt_s, args.soc_source)
    cycle = operating_session(args.seconds, seed=args.seed)
    table = simulate(cycle, make_strategy(args.strategy), plant, bms=bms).table
    error = 100.0 * (table["soc_estimated"] - table["soc"]).to_numpy()
    n = len(error)
    marks = [round(n * f) - 1 for f in (0.1, 0.2, 0.5, 1.0)]
    print(
        f"{args.soc_source} ({args.strategy}, seed {args.seed}, start {args.initial_soc_error:+g}"
        f" %-points), sensors {args.sensors}: "
        f"SoC RMSE {np.sqrt(np.mean(error**2)):.2f}, error (%-points) "
        + ", ".join(f"{error[k]:+.2f} at {(k + 1) * config.dt_s:.0f} s" for k in marks)
        + f"; true SoC {table['soc'].min():.3f}..{table['soc'].max():.3f}"
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
