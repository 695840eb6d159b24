"""A seeded fault plan for the closed loop: which controller-facing faults occur, and when.

A :class:`FaultPlan` gives, per fault kind, a rate of episodes (per hour of operation) and an
episode length; :meth:`FaultPlan.schedule` draws the episodes for a run from the plan's seed
(Poisson-distributed count, uniform start times), so the same plan on the same run gives the same
faults, on any machine. The kinds (:data:`FAULT_KINDS`):

* ``qp_failure``: every QP solve of the step (slave and master MPC) returns non-optimal;
* ``qp_exception``: every QP solve of the step raises;
* ``observation_nonfinite``: one measured value the controller sees (``signals``: shaft speed,
  SoC or load power, drawn per episode) is NaN or ±inf;
* ``observation_frozen``: one measured value stays at its value from the episode's start;
* ``forecast_failure``: the load forecaster raises when asked for a forecast;
* ``forecast_stale``: the load forecaster stops receiving measurements;
* ``plant_limit``: the ISG's torque limit drops to ``plant_limit_factor`` of its map (an
  inverter derating the controller does not know of).

``sensors`` is the hook for the pack's sensor-error models (offset, gain, noise, dropouts, stuck
values of current, voltage and temperature): a mapping kept with the plan and handed to those
models by whoever runs them; the plan itself does not interpret it.

In a run configuration (TOML) the plan is the table ``[faults]``::

    [faults]
    seed = 7
    qp_failure = { rate_per_h = 120, duration_s = 0.1 }
    observation_frozen = { rate_per_h = 30, duration_s = 2.0 }
    signals = ["speed_rad_s", "soc", "load_power_W"]
"""

from __future__ import annotations

import math
import tomllib
from collections.abc import Mapping
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any

import numpy as np

__all__ = [
    "FAULT_KINDS",
    "OBSERVED_SIGNALS",
    "FaultEpisodes",
    "FaultPlan",
    "FaultSchedule",
    "default_fault_plan",
    "load_fault_plan",
]

FAULT_KINDS = (
    "qp_failure",
    "qp_exception",
    "observation_nonfinite",
    "observation_frozen",
    "forecast_failure",
    "forecast_stale",
    "plant_limit",
)
OBSERVED_SIGNALS = ("speed_rad_s", "soc", "load_power_W")
MAX_FAULT_PLAN_BYTES = 1 << 16
_BAD_VALUES = (math.nan, math.inf, -math.inf)


@dataclass(frozen=True)
class FaultEpisodes:
    """Episodes of one fault kind: ``rate_per_h`` starts per hour, each ``duration_s`` long."""

    rate_per_h: float = 0.0
    duration_s: float = 0.0

    def __post_init__(self) -> None:
        for name in ("rate_per_h", "duration_s"):
            value = getattr(self, name)
            if not (isinstance(value, int | float) and math.isfinite(value) and value >= 0):
                raise ValueError(f"{name}: expected a finite number >= 0, got {value!r}")
        if self.rate_per_h > 3.6e5:
            raise ValueError(
                f"rate_per_h: expected at most 360000 (one per 10 ms), got {self.rate_per_h}"
            )


@dataclass(frozen=True)
class FaultSchedule:
    """The faults of one run, per step: ``active[kind]`` is a boolean array over the steps;
    ``signal[kind]`` the index into ``signals`` for observation faults (-1 where none);
    ``bad_value`` the value a non-finite observation fault puts in."""

    n_steps: int
    active: dict[str, np.ndarray]
    signal: dict[str, np.ndarray]
    bad_value: np.ndarray
    signals: tuple[str, ...]

    def at(self, k: int) -> int:
        """Bit i set when fault kind ``FAULT_KINDS[i]`` is active at step ``k``."""
        bits = 0
        for i, kind in enumerate(FAULT_KINDS):
            if self.active[kind][k]:
                bits |= 1 << i
        return bits


@dataclass(frozen=True)
class FaultPlan:
    """Which faults, how often, how long (see the module docstring).

    Parameters
    ----------
    seed : int
        Seed of the episode draw.
    qp_failure, qp_exception, observation_nonfinite, observation_frozen, forecast_failure,
    forecast_stale, plant_limit : FaultEpisodes
    signals : tuple of str
        The observed values the observation faults pick from (of :data:`OBSERVED_SIGNALS`).
    plant_limit_factor : float
        The ISG torque limit during a ``plant_limit`` episode, as a share of the map (0..1).
    sensors : mapping
        Sensor-error models of the pack's measurements, for the sensor module (not used here).
    """

    seed: int = 0
    qp_failure: FaultEpisodes = field(default_factory=FaultEpisodes)
    qp_exception: FaultEpisodes = field(default_factory=FaultEpisodes)
    observation_nonfinite: FaultEpisodes = field(default_factory=FaultEpisodes)
    observation_frozen: FaultEpisodes = field(default_factory=FaultEpisodes)
    forecast_failure: FaultEpisodes = field(default_factory=FaultEpisodes)
    forecast_stale: FaultEpisodes = field(default_factory=FaultEpisodes)
    plant_limit: FaultEpisodes = field(default_factory=FaultEpisodes)
    signals: tuple[str, ...] = OBSERVED_SIGNALS
    plant_limit_factor: float = 0.0
    sensors: Mapping[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if not isinstance(self.seed, int) or isinstance(self.seed, bool) or self.seed < 0:
            raise ValueError(f"faults.seed: expected an integer >= 0, got {self.seed!r}")
        unknown = [s for s in self.signals if s not in OBSERVED_SIGNALS]
        if unknown or not self.signals:
            raise ValueError(
                f"faults.signals: expected names of {list(OBSERVED_SIGNALS)}, "
                f"got {list(self.signals)}"
            )
        if not 0.0 <= self.plant_limit_factor <= 1.0:
            raise ValueError(
                f"faults.plant_limit_factor: expected 0..1, got {self.plant_limit_factor!r}"
            )

    @property
    def empty(self) -> bool:
        """True when no fault kind has episodes."""
        return all(getattr(self, k).rate_per_h == 0 for k in FAULT_KINDS)

    def schedule(self, n_steps: int, dt_s: float) -> FaultSchedule:
        """The episodes of a run of ``n_steps`` steps of ``dt_s`` (same plan, same schedule)."""
        hours = n_steps * dt_s / 3600.0
        active, signal = {}, {}
        bad = np.full(n_steps, math.nan)
        for index, kind in enumerate(FAULT_KINDS):
            episodes: FaultEpisodes = getattr(self, kind)
            rng = np.random.default_rng([self.seed, index])
            count = int(rng.poisson(episodes.rate_per_h * hours)) if n_steps else 0
            starts = np.sort(rng.integers(0, max(n_steps, 1), size=count))
            length = max(1, round(episodes.duration_s / dt_s))
            on = np.zeros(n_steps, dtype=bool)
            which = np.full(n_steps, -1, dtype=np.int8)
            picks = rng.integers(0, len(self.signals), size=count)
            values = rng.integers(0, len(_BAD_VALUES), size=count)
            for start, pick, value in zip(starts, picks, values, strict=True):
                stop = min(n_steps, start + length)
                on[start:stop] = True
                which[start:stop] = pick
                if kind == "observation_nonfinite":
                    bad[start:stop] = _BAD_VALUES[value]
            active[kind] = on
            signal[kind] = which
        return FaultSchedule(n_steps, active, signal, bad, tuple(self.signals))

    def to_mapping(self) -> dict[str, Any]:
        """The plan as its TOML table (for run records)."""
        out: dict[str, Any] = {"seed": self.seed}
        for kind in FAULT_KINDS:
            e: FaultEpisodes = getattr(self, kind)
            out[kind] = {"rate_per_h": e.rate_per_h, "duration_s": e.duration_s}
        out["signals"] = list(self.signals)
        out["plant_limit_factor"] = self.plant_limit_factor
        out["sensors"] = dict(self.sensors)
        return out

    @classmethod
    def from_mapping(cls, raw: Mapping[str, Any], source: str = "faults") -> FaultPlan:
        """A plan from its TOML table; errors name ``source`` and the key."""
        if not isinstance(raw, Mapping):
            raise ValueError(f"{source}: [faults] expected a table, got {type(raw).__name__}")
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(raw) - known)
        if unknown:
            raise ValueError(
                f"{source}: [faults] unknown key(s) {unknown}; expected {sorted(known)}"
            )
        kwargs: dict[str, Any] = {}
        for key, value in raw.items():
            try:
                kwargs[key] = _field_value(key, value)
            except (TypeError, ValueError) as exc:
                raise ValueError(f"{source}: [faults] {key}: {exc}") from None
        try:
            return cls(**kwargs)
        except ValueError as exc:
            raise ValueError(f"{source}: {exc}") from None


def _field_value(key: str, value: Any) -> Any:
    if key in FAULT_KINDS:
        if not isinstance(value, Mapping):
            raise ValueError("expected a table { rate_per_h = ..., duration_s = ... }")
        extra = sorted(set(value) - {"rate_per_h", "duration_s"})
        if extra:
            raise ValueError(f"unknown key(s) {extra}; expected rate_per_h, duration_s")
        return FaultEpisodes(**{k: _number(k, v) for k, v in value.items()})
    if key == "signals":
        if not isinstance(value, list) or not all(isinstance(v, str) for v in value):
            raise ValueError(f"expected a list of names, got {value!r}")
        return tuple(value)
    if key == "sensors":
        if not isinstance(value, Mapping):
            raise ValueError(f"expected a table, got {type(value).__name__}")
        return dict(value)
    if key == "seed" and not (isinstance(value, int) and not isinstance(value, bool)):
        raise ValueError(f"expected an integer, got {value!r}")
    if key == "plant_limit_factor":
        return _number(key, value)
    return value


def _number(key: str, value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise ValueError(f"{key}: expected a number, got {value!r}")
    return float(value)


def load_fault_plan(path: str | Path) -> FaultPlan:
    """The ``[faults]`` table of a TOML file (size-bounded); errors name the file."""
    file = Path(path)
    if not file.is_file():
        raise ValueError(f"{path}: no such file; expected a TOML file with a [faults] table")
    size = file.stat().st_size
    if size > MAX_FAULT_PLAN_BYTES:
        raise ValueError(f"{path}: {size} bytes; expected at most {MAX_FAULT_PLAN_BYTES}")
    try:
        raw = tomllib.loads(file.read_bytes().decode("utf-8"))
    except UnicodeDecodeError as exc:
        raise ValueError(f"{path}: not UTF-8 text (position {exc.start})") from None
    except tomllib.TOMLDecodeError as exc:
        raise ValueError(f"{path}: not valid TOML ({exc})") from None
    if "faults" not in raw:
        raise ValueError(f"{path}: no [faults] table; expected one (see nrmm.simulation.faults)")
    return FaultPlan.from_mapping(raw["faults"], str(path))


def default_fault_plan(seed: int = 0) -> FaultPlan:
    """The plan of the soak benchmark and the reliability page: every kind a few times an hour
    (QP faults and observation faults 60/h, forecast faults 20/h, derating 10/h)."""
    return FaultPlan(
        seed=seed,
        qp_failure=FaultEpisodes(60.0, 0.1),
        qp_exception=FaultEpisodes(60.0, 0.05),
        observation_nonfinite=FaultEpisodes(60.0, 0.05),
        observation_frozen=FaultEpisodes(60.0, 1.0),
        forecast_failure=FaultEpisodes(20.0, 1.0),
        forecast_stale=FaultEpisodes(20.0, 3.0),
        plant_limit=FaultEpisodes(10.0, 2.0),
    )
