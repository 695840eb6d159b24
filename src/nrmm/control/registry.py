"""Build any energy manager by name: :func:`make_strategy`.

One place knows how each strategy of the command line (``nrmm simulate --strategy``) is put
together, so the CLI, the experiments and the benchmarks run the same controllers:

* ``conventional``: the ECU speed governor alone (:class:`ConventionalStrategy`)
* ``hybrid-rule``: rule supervisor + slave MPC (:class:`HybridRuleStrategy`)
* ``hybrid-mpc``: master MPC + slave MPC (:class:`HybridMpcStrategy`), Z_CD from a forecaster
* ``ecms``: ECMS + slave MPC (:class:`EcmsStrategy`)
* ``dp``: the offline optimum: a reference run, the DP on its speed trajectory
  (:func:`solve_dp`), then the replay (:class:`DpReplayStrategy`)

Parameters are keywords; an unknown name or parameter raises ValueError naming the valid ones.
The tuning dataclasses can be given whole (``ecms=EcmsParameters(...)``) or field by field
(``s0=2.4``), not both.

>>> from nrmm.control import make_strategy
>>> make_strategy("ecms", s0=2.4).ecms.s0
2.4
>>> make_strategy("hybrid-mpc", forecaster="persistence").name
'hybrid-mpc'
"""

from __future__ import annotations

import dataclasses
import inspect
from collections.abc import Callable
from typing import TYPE_CHECKING, Any

from nrmm.control.base import Strategy
from nrmm.control.forecast.base import KnownCycleForecaster, LoadForecaster, PersistenceForecaster
from nrmm.control.forecast.bayesian import BayesianLoadPredictor
from nrmm.control.forecast.cycle_detection import CycleDetector
from nrmm.control.mpc.master import MasterMpcParameters
from nrmm.control.mpc.qp import QpSolver
from nrmm.control.mpc.slave import SlaveMpcParameters
from nrmm.control.strategies.cascaded_mpc import HybridMpcStrategy
from nrmm.control.strategies.conventional import ConventionalStrategy
from nrmm.control.strategies.dp import DpGrid, DpReplayStrategy, dp_problem_from_run, solve_dp
from nrmm.control.strategies.ecms import EcmsParameters, EcmsStrategy
from nrmm.control.strategies.rule import HybridRuleStrategy, RuleSupervisorParameters
from nrmm.powertrain.parameters import GovernorParameters, PowertrainConfig
from nrmm.powertrain.plants import ParallelHybridPlant

if TYPE_CHECKING:
    import pandas as pd

    from nrmm.simulation.results import SimulationResult

__all__ = ["FORECASTERS", "STRATEGY_NAMES", "make_strategy", "strategy_parameters"]

STRATEGY_NAMES = ("conventional", "hybrid-rule", "hybrid-mpc", "ecms", "dp")
FORECASTERS = ("cycle-detection", "persistence", "known")


def make_strategy(name: str, **params: Any) -> Strategy:
    """The strategy ``name`` (one of :data:`STRATEGY_NAMES`) built from keyword parameters.

    Parameters per name (all optional unless marked; units SI):

    * ``conventional``: ``governor`` (:class:`GovernorParameters`; default the plant's).
    * ``hybrid-rule``: ``supervisor`` (:class:`RuleSupervisorParameters`) or its fields
      (``soc_target``, ``soc_gain_W``, ``load_filter_tau_s``, ...); ``slave``
      (:class:`SlaveMpcParameters`), ``backend`` (QP backend, default ``"daqp"``),
      ``load_predictor`` (a fitted :class:`BayesianLoadPredictor`), ``slave_solver``.
    * ``hybrid-mpc``: ``forecaster``: one of :data:`FORECASTERS` (default
      ``"cycle-detection"``; ``"known"`` needs ``cycle``, the duty cycle the run repeats) or a
      :class:`LoadForecaster` object; ``master`` (:class:`MasterMpcParameters`) or its fields
      (``q_m``, ...) taken over Table 5.1 of ``config`` (default the shipped configuration);
      ``slave``, ``backend``, ``load_predictor``, ``master_solver``, ``slave_solver``.
    * ``ecms``: ``ecms`` (:class:`EcmsParameters`) or its fields (``s0``, ``kp``, ``ki_1_s``,
      ...); ``slave``, ``backend``, ``load_predictor``, ``slave_solver``.
    * ``dp``: ``plant`` and ``cycle`` (required), ``n_repeats`` (1); ``reference``: the run
      whose speed the DP keeps, a strategy name (default ``"ecms"``) or object, or
      ``reference_run``, a finished :class:`nrmm.simulation.SimulationResult` of it;
      ``grid`` (:class:`DpGrid`) or ``step_s`` (DP step in s, default 0.5) and the
      emission weights ``nox_weight``, ``soot_weight`` (g of fuel per g, default 0);
      ``soc_gain_W``, ``slave``, ``backend``, ``slave_solver`` of the replay. The reference
      run and the DP are computed here (seconds to a minute); the replay runs in the closed
      loop.

    Raises
    ------
    ValueError
        Unknown ``name`` or parameter (the message lists the valid ones), or a bad value.
    """
    builder = _BUILDERS.get(name)
    if builder is None:
        raise ValueError(f"strategy: unknown name {name!r}; valid names: {list(STRATEGY_NAMES)}")
    valid = strategy_parameters(name)
    unknown = sorted(set(params) - set(valid))
    if unknown:
        raise ValueError(
            f"strategy {name!r}: unknown parameter(s) {unknown}; valid parameters: {list(valid)}"
        )
    return builder(**params)


def strategy_parameters(name: str) -> tuple[str, ...]:
    """The keyword parameters :func:`make_strategy` accepts for ``name``, sorted."""
    builder = _BUILDERS.get(name)
    if builder is None:
        raise ValueError(f"strategy: unknown name {name!r}; valid names: {list(STRATEGY_NAMES)}")
    names = [
        p.name
        for p in inspect.signature(builder).parameters.values()
        if p.kind is inspect.Parameter.KEYWORD_ONLY
    ]
    tuning = _TUNING.get(name)
    if tuning is not None:
        names += [f.name for f in dataclasses.fields(tuning)]
    return tuple(sorted(names))


def _tuning(cls: type[Any], whole: Any, fields: dict[str, Any], label: str) -> Any:
    """A tuning dataclass given whole or field by field (``None``: neither)."""
    if whole is not None and fields:
        raise ValueError(f"{label}: give either {label}= or its fields {sorted(fields)}, not both")
    if whole is not None:
        if not isinstance(whole, cls):
            raise ValueError(f"{label}: expected a {cls.__name__}, got {type(whole).__name__}")
        return whole
    return cls(**fields) if fields else None


def _conventional(*, governor: GovernorParameters | None = None) -> Strategy:
    return ConventionalStrategy(governor)


def _hybrid_rule(
    *,
    supervisor: RuleSupervisorParameters | None = None,
    slave: SlaveMpcParameters | None = None,
    backend: str = "daqp",
    load_predictor: BayesianLoadPredictor | None = None,
    slave_solver: QpSolver | None = None,
    **supervisor_fields: Any,
) -> Strategy:
    tuning = _tuning(RuleSupervisorParameters, supervisor, supervisor_fields, "supervisor")
    return HybridRuleStrategy(
        supervisor=tuning if tuning is not None else RuleSupervisorParameters(),
        slave=slave,
        backend=backend,
        load_predictor=load_predictor,
        slave_solver=slave_solver,
    )


def _forecaster(choice: str | LoadForecaster, cycle: pd.DataFrame | None) -> LoadForecaster:
    if not isinstance(choice, str):
        return choice
    if choice == "cycle-detection":
        return CycleDetector()
    if choice == "persistence":
        return PersistenceForecaster()
    if choice == "known":
        if cycle is None:
            raise ValueError("forecaster 'known': give cycle=, the duty cycle the run repeats")
        return KnownCycleForecaster(cycle, periodic=True)
    raise ValueError(f"forecaster: unknown name {choice!r}; valid names: {list(FORECASTERS)}")


def _hybrid_mpc(
    *,
    forecaster: str | LoadForecaster = "cycle-detection",
    cycle: pd.DataFrame | None = None,
    master: MasterMpcParameters | None = None,
    config: PowertrainConfig | None = None,
    slave: SlaveMpcParameters | None = None,
    backend: str = "daqp",
    load_predictor: BayesianLoadPredictor | None = None,
    master_solver: QpSolver | None = None,
    slave_solver: QpSolver | None = None,
    **master_fields: Any,
) -> Strategy:
    if master is not None and master_fields:
        raise ValueError(
            f"master: give either master= or its fields {sorted(master_fields)}, not both"
        )
    if master is None and master_fields:
        base = config if config is not None else PowertrainConfig()
        master = MasterMpcParameters.from_config(base, **master_fields)
    elif master is None and config is not None:
        master = MasterMpcParameters.from_config(config)
    return HybridMpcStrategy(
        forecaster=_forecaster(forecaster, cycle),
        master=_tuning(MasterMpcParameters, master, {}, "master"),
        slave=slave,
        backend=backend,
        load_predictor=load_predictor,
        master_solver=master_solver,
        slave_solver=slave_solver,
    )


def _ecms(
    *,
    ecms: EcmsParameters | None = None,
    slave: SlaveMpcParameters | None = None,
    backend: str = "daqp",
    load_predictor: BayesianLoadPredictor | None = None,
    slave_solver: QpSolver | None = None,
    **ecms_fields: Any,
) -> Strategy:
    tuning = _tuning(EcmsParameters, ecms, ecms_fields, "ecms")
    return EcmsStrategy(
        ecms=tuning if tuning is not None else EcmsParameters(),
        slave=slave,
        backend=backend,
        load_predictor=load_predictor,
        slave_solver=slave_solver,
    )


def _dp(
    *,
    plant: ParallelHybridPlant | None = None,
    cycle: pd.DataFrame | None = None,
    n_repeats: int = 1,
    reference: str | Strategy = "ecms",
    reference_run: SimulationResult | None = None,
    grid: DpGrid | None = None,
    step_s: float | None = None,
    nox_weight: float = 0.0,
    soot_weight: float = 0.0,
    soc_gain_W: float = 1e6,
    slave: SlaveMpcParameters | None = None,
    backend: str = "daqp",
    slave_solver: QpSolver | None = None,
) -> Strategy:
    """Reference run (unless given), DP on its speed trajectory, the replay strategy."""
    if not isinstance(plant, ParallelHybridPlant):
        raise ValueError(
            f"dp: give plant=, the ParallelHybridPlant the DP plans for, got {type(plant).__name__}"
        )
    hybrid = plant
    if grid is not None and (step_s is not None or nox_weight or soot_weight):
        raise ValueError("dp: give either grid= or step_s=/nox_weight=/soot_weight=, not both")
    if grid is None:
        grid = DpGrid(
            dt_s=0.5 if step_s is None else step_s, nox_weight=nox_weight, soot_weight=soot_weight
        )
    if reference_run is None:
        if cycle is None:
            raise ValueError("dp: give cycle= (the duty cycle) or reference_run=")
        if isinstance(reference, str):
            if reference == "dp":
                raise ValueError("dp: the reference run cannot be 'dp' itself")
            reference = make_strategy(reference, backend=backend)
        from nrmm.simulation.runner import simulate  # the runner sits above nrmm.control

        reference_run = simulate(cycle, reference, hybrid, n_repeats=n_repeats)
    problem = dp_problem_from_run(reference_run.table, hybrid)
    solution = solve_dp(problem, hybrid, hybrid.pack_model.initial_state().soc, grid=grid)
    return DpReplayStrategy(
        solution=solution,
        soc_gain_W=soc_gain_W,
        slave=slave,
        backend=backend,
        slave_solver=slave_solver,
    )


_BUILDERS: dict[str, Callable[..., Strategy]] = {
    "conventional": _conventional,
    "hybrid-rule": _hybrid_rule,
    "hybrid-mpc": _hybrid_mpc,
    "ecms": _ecms,
    "dp": _dp,
}
_TUNING: dict[str, type[Any]] = {
    "hybrid-rule": RuleSupervisorParameters,
    "hybrid-mpc": MasterMpcParameters,
    "ecms": EcmsParameters,
}
