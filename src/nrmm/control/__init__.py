"""Energy management controllers: slave MPC, constraints, QP adapter, load prediction."""

from nrmm.control.slave_model import (
    SlaveModel,
    augment,
    dare_terminal_weight,
    prediction_matrices,
    slave_model,
)

__all__ = ["SlaveModel", "augment", "dare_terminal_weight", "prediction_matrices", "slave_model"]
