"""Energy management controllers: the cascaded MPC (slave eq. 4.35-4.47 every 10 ms, master
eq. 4.48-4.59 every 0.25 s, ``hybrid-mpc``), structured constraints (eq. 4.24-4.34), the QP
solver adapter, the Bayesian short-term load prediction (eq. 4.75-4.78), cycle detection
(eq. 4.79-4.80) as the master's load forecaster, and the baselines: the ``hybrid-rule``
stand-in supervisor, ECMS and the offline optimum by dynamic programming (replayed).

Import-light: this package imports only numpy/scipy at import time; a QP backend (DAQP,
quadprog, OSQP, ProxSuite) is imported when a solver is created.
"""

from nrmm.control.forecast.base import KnownCycleForecaster, LoadForecaster, PersistenceForecaster
from nrmm.control.forecast.bayesian import BayesianLoadPredictor, incremental_trajectory
from nrmm.control.forecast.cycle_detection import (
    CycleDetectionParameters,
    CycleDetector,
    CycleDetectorStatus,
    detect_cycle,
    incremental_disturbance,
)
from nrmm.control.mpc.constraints import (
    Phlegmatisation,
    SlaveConstraintParameters,
    SlaveLimits,
    phlegmatisation_step,
    structured_limits,
)
from nrmm.control.mpc.master import (
    MasterMeasurement,
    MasterMpc,
    MasterMpcParameters,
    MasterPlan,
    MasterStatus,
    master_step,
)
from nrmm.control.mpc.qp import QP_BACKENDS, QpResult, QpSolver, available_backends, make_qp_solver
from nrmm.control.mpc.slave import (
    SlaveMpc,
    SlaveMpcParameters,
    SlaveMpcProblem,
    SlaveState,
    SlaveStatus,
    build_slave_problem,
    slave_step,
)
from nrmm.control.mpc.slave_model import (
    SlaveModel,
    augment,
    dare_terminal_weight,
    prediction_matrices,
    slave_model,
)
from nrmm.control.strategies.cascaded_mpc import HybridMpcStrategy
from nrmm.control.strategies.dp import (
    DpGrid,
    DpProblem,
    DpReplayStrategy,
    DpSolution,
    dp_problem_from_run,
    solve_dp,
)
from nrmm.control.strategies.ecms import (
    EcmsParameters,
    EcmsStrategy,
    SlaveDrivenStrategy,
    ecms_split,
)
from nrmm.control.strategies.rule import (
    HybridRuleStrategy,
    RuleSupervisorParameters,
    rule_demands,
)
from nrmm.powertrain.operating_line import OperatingLine

__all__ = [
    "QP_BACKENDS",
    "BayesianLoadPredictor",
    "CycleDetectionParameters",
    "CycleDetector",
    "CycleDetectorStatus",
    "DpGrid",
    "DpProblem",
    "DpReplayStrategy",
    "DpSolution",
    "EcmsParameters",
    "EcmsStrategy",
    "HybridMpcStrategy",
    "HybridRuleStrategy",
    "KnownCycleForecaster",
    "LoadForecaster",
    "MasterMeasurement",
    "MasterMpc",
    "MasterMpcParameters",
    "MasterPlan",
    "MasterStatus",
    "OperatingLine",
    "PersistenceForecaster",
    "Phlegmatisation",
    "QpResult",
    "QpSolver",
    "RuleSupervisorParameters",
    "SlaveConstraintParameters",
    "SlaveDrivenStrategy",
    "SlaveLimits",
    "SlaveModel",
    "SlaveMpc",
    "SlaveMpcParameters",
    "SlaveMpcProblem",
    "SlaveState",
    "SlaveStatus",
    "augment",
    "available_backends",
    "build_slave_problem",
    "dare_terminal_weight",
    "detect_cycle",
    "dp_problem_from_run",
    "ecms_split",
    "incremental_disturbance",
    "incremental_trajectory",
    "make_qp_solver",
    "master_step",
    "phlegmatisation_step",
    "prediction_matrices",
    "rule_demands",
    "slave_model",
    "slave_step",
    "solve_dp",
    "structured_limits",
]
