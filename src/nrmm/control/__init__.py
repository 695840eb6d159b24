"""Energy management of the parallel hybrid: the cascaded MPC (slave eq. 4.35-4.47 every
10 ms, master eq. 4.48-4.59 every 0.25 s), its load forecasts (Bayesian short-term prediction
eq. 4.75-4.78, cycle detection eq. 4.79-4.80) and the baselines (rule supervisor, ECMS, the
offline optimum by dynamic programming, the conventional governor).

Set-points are N·m, speeds rad/s, powers W, SoC 0-1, times s:

* ``make_strategy``: a strategy by name and keyword parameters (ValueError lists valid ones)
* ``STRATEGY_NAMES``: ``conventional``, ``hybrid-rule``, ``hybrid-mpc``, ``ecms``, ``dp``
* ``Strategy``: the base class: ``reset(plant, first) -> ω_0`` (rad/s), ``step(obs) ->
  (T_ice,set, T_isg,set)`` (N·m), ``controller_stats()`` (step times in ms)
* ``ConventionalStrategy``: the ECU speed governor, PI on the accelerator's speed (rad/s)
* ``HybridRuleStrategy``: rule supervisor (ICE power W, operating-line speed rad/s) + slave MPC
* ``HybridMpcStrategy``: master MPC (0.25 s, horizon 250 s) + slave MPC (10 ms)
* ``EcmsStrategy``: equivalent fuel (g/s) minimisation + slave MPC
* ``DpReplayStrategy``: the DP's ICE torque (N·m) replayed through the slave MPC
* ``solve_dp``: dynamic programming of the ICE torque (N·m) on a known cycle; fuel in g
* ``DpGrid``: DP step (s), SoC nodes, torque levels, terminal penalty (g per unit SoC)
* ``EcmsParameters``: equivalence factor ``s0`` (1), SoC feedback gains (1, 1/s)
* ``MasterMpcParameters``: Table 5.1 master tuning: step (s), horizon, weights Q_m, R_m
* ``SlaveMpcParameters``: Table 5.1 slave tuning: horizons, weights, constraint parameters
* ``BayesianLoadPredictor``: short-term load prediction Z_LP (W) from accelerator (0-1) and speed
* ``CycleDetector``: online cycle detection: period t_cyc (s) and the load forecast Z_CD (W)

>>> from nrmm.control import STRATEGY_NAMES, make_strategy
>>> STRATEGY_NAMES
('conventional', 'hybrid-rule', 'hybrid-mpc', 'ecms', 'dp')
>>> strategy = make_strategy("hybrid-rule", soc_target=0.55)
>>> strategy.name, strategy.supervisor.soc_target
('hybrid-rule', 0.55)

Run a strategy with :func:`nrmm.simulation.simulate`. The building blocks (slave and master
MPC, structured constraints, QP adapter, forecasters) stay importable from their modules:
:mod:`nrmm.control.mpc`, :mod:`nrmm.control.forecast`, :mod:`nrmm.control.strategies`.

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
