"""Parameters of the battery management system (BMS): its sensors and its SoC estimator.

The ``[bms]`` section of the machine file, with one sub-table per measured signal of the pack::

    [bms]
    soc_source = "fuzzy"         # fuzzy | ekf | coulomb | true
    [bms.current_sensor]
    full_scale_A = 200.0
    offset_percent_full_scale = 0.5
    noise_sd_A = 1.0

Sensor keys carry the unit of their channel (``_A``, ``_V``, ``_degC``); the dataclass
:class:`SensorChannelErrors` holds them unit-free, in the channel's unit. The measured value is
``(1 + gain) · true + offset + noise``, a dropout reads NaN (no sample), a stuck sensor repeats
the value it read when it stuck (see :mod:`nrmm.simulation.sensors`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

__all__ = [
    "SOC_SOURCES",
    "BmsParameters",
    "PackSensorErrors",
    "SensorChannelErrors",
    "bms_from_mapping",
]

SOC_SOURCES = ("true", "ekf", "coulomb", "fuzzy")
ESTIMATOR_LEVELS = ("cell", "pack")
# sensor sub-table -> (field of PackSensorErrors, unit suffix of its keys)
_CHANNELS = {
    "current_sensor": ("current", "A"),
    "voltage_sensor": ("voltage", "V"),
    "temperature_sensor": ("temperature", "degC"),
}


@dataclass(frozen=True)
class SensorChannelErrors:
    """Errors of one sensor, in the unit of its channel (A, V or °C).

    Parameters
    ----------
    full_scale
        Measuring range (the offset is given as a share of it).
    offset_percent_full_scale
        Constant offset, % of ``full_scale`` (signed).
    gain_error_percent
        Gain error, % (1 reads 1 % high).
    noise_sd
        Standard deviation of white Gaussian noise per sample.
    dropout_probability
        Probability that a sample is missing (NaN), per sample.
    stuck_probability
        Probability per sample that the sensor sticks at its present reading.
    stuck_duration_s
        How long a stuck reading lasts.
    """

    full_scale: float = 1.0
    offset_percent_full_scale: float = 0.0
    gain_error_percent: float = 0.0
    noise_sd: float = 0.0
    dropout_probability: float = 0.0
    stuck_probability: float = 0.0
    stuck_duration_s: float = 1.0

    def __post_init__(self) -> None:
        for name in ("full_scale", "stuck_duration_s"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0.0):
                raise ValueError(f"{name}: expected a finite number > 0, got {value!r}")
        for name in ("offset_percent_full_scale", "gain_error_percent"):
            value = getattr(self, name)
            if not (math.isfinite(value) and abs(value) < 50.0):
                raise ValueError(f"{name}: expected a finite number within ±50 %, got {value!r}")
        if not (math.isfinite(self.noise_sd) and self.noise_sd >= 0.0):
            raise ValueError(f"noise_sd: expected a finite number >= 0, got {self.noise_sd!r}")
        for name in ("dropout_probability", "stuck_probability"):
            value = getattr(self, name)
            if not 0.0 <= value < 1.0:
                raise ValueError(f"{name}: expected a probability in [0, 1), got {value!r}")

    @property
    def offset(self) -> float:
        """The offset in the channel's unit."""
        return self.offset_percent_full_scale / 100.0 * self.full_scale

    @property
    def gain(self) -> float:
        """The gain error as a fraction."""
        return self.gain_error_percent / 100.0

    @property
    def is_ideal(self) -> bool:
        """True when the sensor reads the true value exactly."""
        return (
            self.offset == 0.0
            and self.gain == 0.0
            and self.noise_sd == 0.0
            and self.dropout_probability == 0.0
            and self.stuck_probability == 0.0
        )


IDEAL_CHANNEL = SensorChannelErrors()


@dataclass(frozen=True)
class PackSensorErrors:
    """The pack's current, voltage and temperature sensors (defaults of the machine file)."""

    current: SensorChannelErrors = SensorChannelErrors(
        full_scale=200.0, offset_percent_full_scale=0.5, noise_sd=1.0
    )
    voltage: SensorChannelErrors = SensorChannelErrors(full_scale=700.0, noise_sd=1.0)
    temperature: SensorChannelErrors = SensorChannelErrors(full_scale=100.0)

    @classmethod
    def ideal(cls) -> PackSensorErrors:
        """Sensors without any error."""
        return cls(IDEAL_CHANNEL, IDEAL_CHANNEL, IDEAL_CHANNEL)


@dataclass(frozen=True)
class BmsParameters:
    """The onboard BMS: where the EMS's SoC comes from, the estimator's model and tuning.

    Parameters
    ----------
    soc_source
        ``fuzzy`` (the shipped BMS), ``ekf``, ``coulomb`` or ``true`` (the plant's SoC, no
        BMS).
    estimator_level
        ``cell``: the estimator sees one average cell (current / n_p, voltage / n_s);
        ``pack``: the pack's signals with a pack-sized model.
    model_file
        A cell model file (``nrmm battery identify``): ``ecm2rc`` for the EKF (empty: the
        pack's own cell tables as a series-resistance ECM), an LMN for the fuzzy observer.
    initial_soc_error_percent
        The estimator's start guess minus the true initial SoC, %-points.
    initial_soc_sd_percent
        The estimator's own standard deviation of its start guess, %-points (EKF: ``P(0)``).
    ekf_voltage_noise_V
        The EKF's measurement noise (pack level, V; divided by n_s at cell level).
    ekf_soc_process_noise
        The EKF's SoC process noise variance per sample (fraction²).
    fuzzy_measurement_noise
        The fuzzy observer's measurement noise ``R`` in its normalised voltage units (with its
        process noise ``Q = I``): 2.5e7 chosen in the loop on the LMN pack on generated training
        cycles (load-carry seed 1, excavator seed 2, 200 s; 2.5e4 .. 2.5e7 tried); the observer's
        own default 2.5e4 (section 3.7.1) gave up to 3.7 %-points of RMSE there.
    current_zero_calibration_s
        Length of the current sensor's zero calibration at key-on (contactors open, the true
        current is zero): the BMS averages the readings and subtracts the mean from every later
        reading. 0 switches it off.
    sensors
        The sensor errors.
    seed
        Seed of the sensor noise, dropouts and stuck episodes.
    """

    soc_source: str = "fuzzy"
    estimator_level: str = "cell"
    model_file: str = ""
    initial_soc_error_percent: float = 0.0
    initial_soc_sd_percent: float = 2.0
    ekf_voltage_noise_V: float = 1.0
    ekf_soc_process_noise: float = 1e-10
    fuzzy_measurement_noise: float = 2.5e7
    current_zero_calibration_s: float = 2.0
    sensors: PackSensorErrors = field(default_factory=PackSensorErrors)
    seed: int = 1

    def __post_init__(self) -> None:
        if self.soc_source not in SOC_SOURCES:
            raise ValueError(
                f"bms.soc_source: expected one of {list(SOC_SOURCES)}, got {self.soc_source!r}"
            )
        if self.estimator_level not in ESTIMATOR_LEVELS:
            raise ValueError(
                f"bms.estimator_level: expected one of {list(ESTIMATOR_LEVELS)}, "
                f"got {self.estimator_level!r}"
            )
        if not (math.isfinite(self.initial_soc_error_percent)):
            raise ValueError("bms.initial_soc_error_percent: expected a finite number")
        if not (math.isfinite(self.initial_soc_sd_percent) and self.initial_soc_sd_percent > 0):
            raise ValueError(
                "bms.initial_soc_sd_percent: expected a number > 0, "
                f"got {self.initial_soc_sd_percent!r}"
            )
        if not (math.isfinite(self.ekf_voltage_noise_V) and self.ekf_voltage_noise_V > 0.0):
            raise ValueError(
                f"bms.ekf_voltage_noise_V: expected a number > 0, got {self.ekf_voltage_noise_V!r}"
            )
        if not (math.isfinite(self.ekf_soc_process_noise) and self.ekf_soc_process_noise >= 0):
            raise ValueError(
                "bms.ekf_soc_process_noise: expected a number >= 0, "
                f"got {self.ekf_soc_process_noise!r}"
            )
        if not (math.isfinite(self.fuzzy_measurement_noise) and self.fuzzy_measurement_noise > 0):
            raise ValueError(
                "bms.fuzzy_measurement_noise: expected a number > 0, "
                f"got {self.fuzzy_measurement_noise!r}"
            )
        calibration = self.current_zero_calibration_s
        if not (math.isfinite(calibration) and 0.0 <= calibration <= 600.0):
            raise ValueError(
                f"bms.current_zero_calibration_s: expected 0..600 s, got {calibration!r}"
            )
        if not (isinstance(self.seed, int) and self.seed >= 0):
            raise ValueError(f"bms.seed: expected an integer >= 0, got {self.seed!r}")


def _channel(name: str, unit: str, raw: Any) -> SensorChannelErrors:
    """One sensor sub-table (keys with the channel's unit suffix) -> SensorChannelErrors."""
    if not isinstance(raw, dict):
        raise ValueError(f"[bms.{name}]: expected a table of keys, got {raw!r}")
    keys = {
        f"full_scale_{unit}": "full_scale",
        "offset_percent_full_scale": "offset_percent_full_scale",
        "gain_error_percent": "gain_error_percent",
        f"noise_sd_{unit}": "noise_sd",
        "dropout_probability": "dropout_probability",
        "stuck_probability": "stuck_probability",
        "stuck_duration_s": "stuck_duration_s",
    }
    kwargs: dict[str, float] = {}
    for key, value in raw.items():
        if key not in keys:
            raise ValueError(f"[bms.{name}] {key}: unknown parameter; expected one of {list(keys)}")
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise ValueError(f"[bms.{name}] {key}: expected a number, got {value!r}")
        kwargs[keys[key]] = float(value)
    defaults = getattr(PackSensorErrors(), _CHANNELS[name][0])
    merged = {**defaults.__dict__, **kwargs}
    try:
        return SensorChannelErrors(**merged)
    except ValueError as err:
        raise ValueError(f"[bms.{name}] {err}") from None


def bms_from_mapping(raw: Any) -> BmsParameters:
    """The ``[bms]`` section of a machine file (a mapping) -> :class:`BmsParameters`."""
    if not isinstance(raw, dict):
        raise ValueError(f"[bms]: expected a table of keys, got {raw!r}")
    scalars = {
        "soc_source": str,
        "estimator_level": str,
        "model_file": str,
        "initial_soc_error_percent": float,
        "initial_soc_sd_percent": float,
        "ekf_voltage_noise_V": float,
        "ekf_soc_process_noise": float,
        "fuzzy_measurement_noise": float,
        "current_zero_calibration_s": float,
        "seed": int,
    }
    kwargs: dict[str, Any] = {}
    channels: dict[str, SensorChannelErrors] = {}
    for key, value in raw.items():
        if key in _CHANNELS:
            channels[_CHANNELS[key][0]] = _channel(key, _CHANNELS[key][1], value)
            continue
        if key not in scalars:
            raise ValueError(
                f"[bms] {key}: unknown parameter; expected one of {[*scalars, *_CHANNELS]}"
            )
        kind = scalars[key]
        ok = (
            isinstance(value, str)
            if kind is str
            else (isinstance(value, int | float) and not isinstance(value, bool))
        )
        if kind is int:
            ok = isinstance(value, int) and not isinstance(value, bool)
        if not ok:
            raise ValueError(f"[bms] {key}: expected a {kind.__name__}, got {value!r}")
        kwargs[key] = kind(value)
    defaults = PackSensorErrors()
    sensors = PackSensorErrors(
        channels.get("current", defaults.current),
        channels.get("voltage", defaults.voltage),
        channels.get("temperature", defaults.temperature),
    )
    return BmsParameters(**kwargs, sensors=sensors)
