"""The pack's sensors in the closed loop: what the BMS measures of current, voltage, temperature.

Each channel reads, per 10 ms sample,

.. math::
    y_m(k) = (1 + g)\\, y(k) + y_{off} + \\sigma\\, e(k), \\qquad e(k) \\sim N(0, 1),

with the offset ``y_off`` a share of the sensor's full scale and the gain error ``g``
(:class:`nrmm.powertrain.bms_parameters.SensorChannelErrors`). Two faults come on top: a
**dropout** (the sample is missing: NaN, with the given probability per sample) and a **stuck**
sensor (with the given probability per sample the reading freezes at its present value for
``stuck_duration_s``). Everything is seeded: the same seed gives the same readings.

The virtual test bench has its own sensor model (:mod:`nrmm.lab.sensors`), which works on a
finished measurement table; this one runs sample by sample inside the loop, where the BMS must
react to each reading as it comes, and it adds the dropouts and stuck readings of an onboard
sensor. Random numbers are drawn in blocks (one generator call per block of samples, not per
sample) so that a step costs a few list look-ups.
"""

from __future__ import annotations

import math

import numpy as np

from nrmm.powertrain.bms_parameters import PackSensorErrors, SensorChannelErrors

__all__ = ["PackSensors", "SensorChannel"]

_BLOCK = 4096  # samples per block of random draws


class SensorChannel:
    """One sensor, read sample by sample (:meth:`read`), seeded.

    Parameters
    ----------
    errors : SensorChannelErrors
    dt_s : float
        Sampling interval (for the duration of a stuck episode).
    rng : numpy.random.Generator
    """

    def __init__(self, errors: SensorChannelErrors, dt_s: float, rng: np.random.Generator) -> None:
        if not dt_s > 0.0:
            raise ValueError(f"dt_s: expected a positive sampling interval, got {dt_s!r}")
        self.errors = errors
        self._rng = rng
        self._ideal = errors.is_ideal
        self._scale = 1.0 + errors.gain
        self._offset = errors.offset
        self._stuck_samples = max(1, round(errors.stuck_duration_s / dt_s))
        self._stuck_left = 0
        self._stuck_value = math.nan
        self._noise: list[float] = []
        self._drop: list[bool] = []
        self._stick: list[bool] = []
        self._i = _BLOCK

    def _refill(self) -> None:
        e, rng = self.errors, self._rng
        self._noise = (e.noise_sd * rng.standard_normal(_BLOCK)).tolist()
        self._drop = (rng.random(_BLOCK) < e.dropout_probability).tolist()
        self._stick = (rng.random(_BLOCK) < e.stuck_probability).tolist()
        self._i = 0

    def read(self, true_value: float) -> float:
        """The reading of ``true_value`` (NaN for a dropped sample)."""
        if self._ideal:
            return true_value
        if self._i >= _BLOCK:
            self._refill()
        i = self._i
        self._i = i + 1
        if self._stuck_left > 0:
            self._stuck_left -= 1
            return self._stuck_value
        if self._drop[i]:
            return math.nan
        value = self._scale * true_value + self._offset + self._noise[i]
        if self._stick[i]:
            self._stuck_left = self._stuck_samples - 1
            self._stuck_value = value
        return value


class PackSensors:
    """The pack's current, voltage and temperature sensors, one seeded generator for all three.

    Parameters
    ----------
    errors : PackSensorErrors
    dt_s : float
        Sampling interval in s.
    seed : int
    """

    def __init__(self, errors: PackSensorErrors, dt_s: float, seed: int) -> None:
        rng = np.random.default_rng(seed)
        streams = rng.spawn(3)
        self.errors = errors
        self.current = SensorChannel(errors.current, dt_s, streams[0])
        self.voltage = SensorChannel(errors.voltage, dt_s, streams[1])
        self.temperature = SensorChannel(errors.temperature, dt_s, streams[2])

    def read(
        self, current_A: float, voltage_V: float, temperature_degC: float
    ) -> tuple[float, float, float]:
        """Measured ``(current_A, voltage_V, temperature_degC)``, NaN where a sample dropped."""
        return (
            self.current.read(current_A),
            self.voltage.read(voltage_V),
            self.temperature.read(temperature_degC),
        )
