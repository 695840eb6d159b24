"""State-of-charge estimation: the LMN fuzzy observer, the EKF on the 2-RC model, coulomb counting.

Every estimator follows one protocol (:class:`SocEstimator`: ``reset(soc0)``, then
``step(current_A, voltage_V, temperature_degC, dt_s)`` per sample, and ``estimate(table,
soc_init)`` over a measurement table); :func:`make_estimator` builds one by name for a model file.
"""

from nrmm.battery.estimation.base import (
    SocEstimate,
    SocEstimator,
    SocTrajectory,
    estimate_by_steps,
)
from nrmm.battery.estimation.coulomb import CoulombCounter
from nrmm.battery.estimation.ekf import EkfSocEstimator
from nrmm.battery.estimation.fuzzy import FuzzySocObserver
from nrmm.battery.estimation.runs import estimate_records, make_estimator, soc_errors

__all__ = [
    "CoulombCounter",
    "EkfSocEstimator",
    "FuzzySocObserver",
    "SocEstimate",
    "SocEstimator",
    "SocTrajectory",
    "estimate_by_steps",
    "estimate_records",
    "make_estimator",
    "soc_errors",
]
