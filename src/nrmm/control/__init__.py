"""Energy management of the parallel hybrid: the cascaded MPC (slave eq. 4.35-4.47 every
10 ms, master eq. 4.48-4.59 every 0.25 s), its load forecasts (Bayesian short-term prediction
eq. 4.75-4.78, cycle detection eq. 4.79-4.80) and the baselines (rule supervisor, ECMS, the
offline optimum by dynamic programming, the conventional governor).

Build a strategy by name with :func:`make_strategy` and run it with
:func:`nrmm.simulation.simulate`; the set-points are N·m, speeds rad/s, powers W, SoC 0-1:

>>> from nrmm.control import STRATEGY_NAMES, make_strategy
>>> STRATEGY_NAMES
('conventional', 'hybrid-rule', 'hybrid-mpc', 'ecms', 'dp')
>>> strategy = make_strategy("hybrid-rule", soc_target=0.55)
>>> strategy.name, strategy.supervisor.soc_target
('hybrid-rule', 0.55)

The building blocks (slave and master MPC, structured constraints, QP adapter, forecasters)
stay importable from their modules: :mod:`nrmm.control.mpc`, :mod:`nrmm.control.forecast`,
:mod:`nrmm.control.strategies`.

Import-light: this package imports only numpy/scipy/pandas at import time; a QP backend (DAQP,
quadprog, OSQP, ProxSuite) is imported when a solver is created.
"""

from nrmm.control.base import Strategy
from nrmm.control.forecast.bayesian import BayesianLoadPredictor
from nrmm.control.forecast.cycle_detection import CycleDetector
from nrmm.control.mpc.master import MasterMpcParameters
from nrmm.control.mpc.slave import SlaveMpcParameters
from nrmm.control.registry import STRATEGY_NAMES, make_strategy
from nrmm.control.strategies.cascaded_mpc import HybridMpcStrategy
from nrmm.control.strategies.conventional import ConventionalStrategy
from nrmm.control.strategies.dp import DpGrid, DpReplayStrategy, solve_dp
from nrmm.control.strategies.ecms import EcmsParameters, EcmsStrategy
from nrmm.control.strategies.rule import HybridRuleStrategy

__all__ = [
    "STRATEGY_NAMES",
    "BayesianLoadPredictor",
    "ConventionalStrategy",
    "CycleDetector",
    "DpGrid",
    "DpReplayStrategy",
    "EcmsParameters",
    "EcmsStrategy",
    "HybridMpcStrategy",
    "HybridRuleStrategy",
    "MasterMpcParameters",
    "SlaveMpcParameters",
    "Strategy",
    "make_strategy",
    "solve_dp",
]
