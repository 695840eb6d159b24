"""Putting a :class:`nrmm.simulation.faults.FaultSchedule` into a running closed loop.

:class:`FaultInjector` is driven by the runner: it corrupts the observation the controller sees,
derates the plant's ISG limit, and, attached to a strategy after its reset, wraps the strategy's
QP solvers (slave ``mpc_.solver``, master ``master_.solver``) and its load forecaster
(``forecaster``) so that they fail on the scheduled steps. A strategy without such parts (the
conventional governor, ECMS without a master) simply has nothing to fail there; the injected
steps are still counted, so the summary shows that they had no effect.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from nrmm.control.base import Observation
from nrmm.control.mpc.qp import QpResult
from nrmm.simulation.faults import FAULT_KINDS, FaultPlan, FaultSchedule

__all__ = ["FaultInjector", "FaultyForecaster", "FaultyQpSolver"]


class _Clock:
    """The step the loop is at (shared by the wrappers of one run)."""

    def __init__(self) -> None:
        self.k = 0


class FaultyQpSolver:
    """A QP solver that fails on the scheduled steps: non-optimal status, or an exception."""

    def __init__(self, inner: Any, schedule: FaultSchedule, clock: _Clock) -> None:
        self.inner = inner
        self.backend = getattr(inner, "backend", type(inner).__name__)
        self._fail = schedule.active["qp_failure"]
        self._raise = schedule.active["qp_exception"]
        self._clock = clock

    def setup(self, *args: Any, **kwargs: Any) -> None:
        self.inner.setup(*args, **kwargs)

    def update(self, **kwargs: Any) -> None:
        self.inner.update(**kwargs)

    def solve(self) -> QpResult:
        k = self._clock.k
        if k < len(self._raise) and self._raise[k]:
            raise RuntimeError("injected QP solver exception")
        if k < len(self._fail) and self._fail[k]:
            return QpResult(np.full(self.inner.n_, np.nan), "failed (injected)")
        result: QpResult = self.inner.solve()
        return result

    def __getattr__(self, name: str) -> Any:  # n_, settings, ... of the real solver
        return getattr(self.inner, name)


class FaultyForecaster:
    """A load forecaster that raises on ``forecast``, or whose measurements are held back on
    scheduled steps (a stale data link: they arrive, in order, when the episode ends, as a
    forecaster that needs gap-free samples requires).

    It tells its age (``last_update_time_s``), as a forecaster fed by a data link would.
    """

    def __init__(self, inner: Any, schedule: FaultSchedule, clock: _Clock) -> None:
        self.inner = inner
        self._fail = schedule.active["forecast_failure"]
        self._stale = schedule.active["forecast_stale"]
        self._clock = clock
        self._held: list[tuple[float, float]] = []
        self.last_update_time_s = -math.inf

    def reset(self) -> None:
        self.inner.reset()
        self._held.clear()
        self.last_update_time_s = -math.inf

    def update(self, time_s: float, load_power_W: float) -> None:
        k = self._clock.k
        if k < len(self._stale) and self._stale[k]:
            self._held.append((time_s, load_power_W))  # held back by the link
            return
        for held in self._held:
            self.inner.update(*held)
        self._held.clear()
        self.inner.update(time_s, load_power_W)
        self.last_update_time_s = time_s

    def forecast(self, offsets_s: np.ndarray) -> np.ndarray:
        k = self._clock.k
        if k < len(self._fail) and self._fail[k]:
            raise RuntimeError("injected forecast failure")
        result: np.ndarray = self.inner.forecast(offsets_s)
        return result

    def __getattr__(self, name: str) -> Any:
        return getattr(self.inner, name)


class FaultInjector:
    """The faults of one run (``schedule`` drawn from ``plan``), applied step by step."""

    def __init__(self, plan: FaultPlan, schedule: FaultSchedule) -> None:
        self.plan = plan
        self.schedule = schedule
        self.clock = _Clock()
        self._frozen: dict[str, float] = {}
        self._bits = np.zeros(schedule.n_steps, dtype=np.int32)
        for i, kind in enumerate(FAULT_KINDS):
            self._bits |= schedule.active[kind].astype(np.int32) << i

    def attach(self, strategy: Any) -> None:
        """Wrap the QP solvers and the forecaster of a reset strategy (where it has them)."""
        s, c = self.schedule, self.clock
        for owner_name in ("mpc_", "master_"):
            owner = getattr(strategy, owner_name, None)
            if owner is not None and hasattr(owner, "solver"):
                owner.solver = FaultyQpSolver(owner.solver, s, c)
        if hasattr(strategy, "forecaster") and hasattr(strategy, "master_"):
            strategy.forecaster = FaultyForecaster(strategy.forecaster, s, c)

    def injected(self, k: int) -> int:
        """Bit i set when ``FAULT_KINDS[i]`` is active at step ``k``."""
        return int(self._bits[k])

    def isg_limit_factor(self, k: int) -> float:
        """The share of the ISG torque map available at step ``k``."""
        return self.plan.plant_limit_factor if self.schedule.active["plant_limit"][k] else 1.0

    def observe(self, k: int, obs: Observation) -> Observation:
        """The observation as the faulty sensors deliver it at step ``k``."""
        self.clock.k = k
        s = self.schedule
        changes: dict[str, float] = {}
        frozen_pick = s.signal["observation_frozen"][k]
        if frozen_pick >= 0:
            name = s.signals[frozen_pick]
            held = self._frozen.setdefault(name, getattr(obs, name))
            changes[name] = held
        else:
            self._frozen.clear()
        bad_pick = s.signal["observation_nonfinite"][k]
        if bad_pick >= 0:
            changes[s.signals[bad_pick]] = float(s.bad_value[k])
        return obs._replace(**changes) if changes else obs
