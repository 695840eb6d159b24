"""Sensor effects of the virtual test bench: what a real tester adds to the true signals.

Voltage: Gaussian noise and quantisation; current: Gaussian noise, a constant offset and a
gain error; temperature: a first-order sensor lag (a thermocouple on the can). The reference
``soc`` is computed from the *true* current before any of this is applied.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Any

import numpy as np
import pandas as pd

__all__ = ["IDEAL_SENSORS", "SensorModel", "apply_sensors"]


@dataclass(frozen=True)
class SensorModel:
    """Sensor imperfections of the bench (defaults: a good 16-bit cell tester).

    Parameters
    ----------
    voltage_noise_V
        Standard deviation of white voltage noise.
    voltage_step_V
        Quantisation step of the voltage (0 for none).
    current_noise_A
        Standard deviation of white current noise.
    current_offset_A
        Constant current offset.
    current_gain
        Relative gain error of the current sensor (0.01 reads 1 % high).
    temperature_lag_s
        Time constant of the temperature sensor (0 for none).
    """

    voltage_noise_V: float = 0.5e-3
    voltage_step_V: float = 0.15e-3
    current_noise_A: float = 0.02
    current_offset_A: float = 0.0
    current_gain: float = 0.0
    temperature_lag_s: float = 5.0

    def __post_init__(self) -> None:
        for name in ("voltage_noise_V", "voltage_step_V", "current_noise_A", "temperature_lag_s"):
            value = getattr(self, name)
            if not (np.isfinite(value) and value >= 0.0):
                raise ValueError(f"SensorModel.{name}: expected a number >= 0, got {value!r}")
        if not (np.isfinite(self.current_offset_A) and abs(self.current_gain) < 0.5):
            raise ValueError(
                "SensorModel: expected a finite current_offset_A and |current_gain| < 0.5, got "
                f"{self.current_offset_A!r}, {self.current_gain!r}"
            )

    def to_dict(self) -> dict[str, Any]:
        """All parameters as a plain dict."""
        return asdict(self)


IDEAL_SENSORS = SensorModel(0.0, 0.0, 0.0, 0.0, 0.0, 0.0)


def apply_sensors(frame: pd.DataFrame, sensors: SensorModel, seed: int) -> pd.DataFrame:
    """The measured signals: ``frame`` (true signals) with the sensor effects applied."""
    rng = np.random.default_rng(seed)
    out = frame.copy()
    n = len(out)
    current = out["current_A"].to_numpy(float)
    out["current_A"] = (
        current * (1.0 + sensors.current_gain)
        + sensors.current_offset_A
        + sensors.current_noise_A * rng.standard_normal(n)
    )
    voltage = out["voltage_V"].to_numpy(float) + sensors.voltage_noise_V * rng.standard_normal(n)
    if sensors.voltage_step_V > 0.0:
        voltage = np.round(voltage / sensors.voltage_step_V) * sensors.voltage_step_V
    out["voltage_V"] = voltage
    if sensors.temperature_lag_s > 0.0:
        out["temperature_degC"] = _first_order_lag(
            out["time_s"].to_numpy(float),
            out["temperature_degC"].to_numpy(float),
            sensors.temperature_lag_s,
        )
    return out


def _first_order_lag(t: np.ndarray, x: np.ndarray, tau_s: float) -> np.ndarray:
    """Exact discretisation of tau dy/dt = x - y with x held over each interval."""
    from scipy.signal import lfilter

    dt = np.diff(t)
    if np.allclose(dt, dt[0], rtol=1e-6):
        a = np.exp(-dt[0] / tau_s)
        y, _ = lfilter([1.0 - a], [1.0, -a], x[1:], zi=[a * x[0]])
        return np.concatenate([[x[0]], y])
    y = np.empty_like(x)
    y[0] = x[0]
    alphas = np.exp(-dt / tau_s)
    for k in range(1, len(x)):
        y[k] = alphas[k - 1] * y[k - 1] + (1.0 - alphas[k - 1]) * x[k]
    return y
