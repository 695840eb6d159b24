"""Tuning of the master MPC (Table 5.1) and of its cost: tracking (eq. 4.50) or economic.

Units: SoC as a fraction unless a name says per cent; the tracking weights Q_m, R_m as in
:mod:`nrmm.control.mpc.master`; the economic weights in grams of fuel
(:mod:`nrmm.control.mpc.master_economic`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

from nrmm.powertrain.parameters import PowertrainConfig

__all__ = ["MASTER_COSTS", "MasterMpcParameters"]

MASTER_COSTS = ("tracking", "economic")


@dataclass(frozen=True)
class MasterMpcParameters:
    """Tuning of the master (Table 5.1 defaults) and of its iteration loops."""

    dt_s: float = 0.25  # t_s,m
    n_p: int = 100  # N_p
    n_c: int = 100  # N_c
    horizon_s: float = 250.0  # instants cover cycles up to 250 s (section 4.3.5)
    q_m: float = 10.0  # Table 5.1: 0.1 or 10
    r_m: float = 0.01  # Table 5.1
    soc_target: float = 0.5  # SoC_dmd
    ice_rate_max_Nm_s: float = 500.0  # phlegmatisation base rate (section 5.2.3)
    ice_rate_min_Nm_s: float = -5000.0  # as the slave (assumption)
    power_min_W: float = 0.0  # P_ice,min of eq. 4.59 (assumption: no planned motoring)
    inner_tolerance_V: float = 0.1  # δ
    inner_iterations: int = 10  # n_iter,inner (section 5.1)
    outer_tolerance_W: float = 1000.0  # γ (assumption)
    outer_iterations: int = 3  # n_iter,outer (section 5.1)
    slack_linear: float = 1e4  # ρ_1 per % SoC beyond the limits
    slack_quadratic: float = 1e2  # ρ_2
    forecast_points: int = 8  # forecast samples averaged per prediction step
    offset_filter: float = 0.2  # low-pass gain of the current offset δI per master step
    offset_max_A: float = 50.0
    ool_fuel_tolerance: float | None = None  # operating line; None: 0.02 tracking, 0.005 economic
    ool_power_step_W: float = 2500.0
    cost: str = "economic"  # "economic": fuel + value of charge; "tracking": eq. 4.50
    charge_value_g: float = 1175.0  # economic: λ, g fuel per unit SoC (the DP's)
    terminal_weight_g: float = 5.0  # economic: Q_T, g per (% SoC)² at the horizon's end
    soc_weight_g: float = 0.03  # economic: Q_S, g per (% SoC)² and s along the horizon
    move_weight_g: float = 1e-5  # economic: R_e, g per (N·m)² of ICE torque move (chosen on
    # training cycles, experiments/exp_economic_repeated.py)
    charge_fit_fraction: float = 1.0  # economic: share of the ISG torque range the loss fit covers

    def __post_init__(self) -> None:
        if not (isinstance(self.n_p, int) and isinstance(self.n_c, int) and 1 <= self.n_c):
            raise ValueError(f"master: expected integers n_p, n_c, got {self.n_p!r}, {self.n_c!r}")
        if not (2 <= self.n_p and self.n_c <= self.n_p):
            raise ValueError(
                f"master: expected 1 <= n_c <= n_p, n_p >= 2, got n_p={self.n_p}, n_c={self.n_c}"
            )
        for name in ("dt_s", "horizon_s", "q_m", "r_m", "inner_tolerance_V", "outer_tolerance_W"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"master.{name}: expected a number > 0, got {value!r}")
        if not 0.0 < self.soc_target < 1.0:
            raise ValueError(f"master.soc_target: expected 0 < value < 1, got {self.soc_target!r}")
        if not (self.ice_rate_min_Nm_s < 0 < self.ice_rate_max_Nm_s):
            raise ValueError(
                "master: expected ice_rate_min_Nm_s < 0 < ice_rate_max_Nm_s, got "
                f"{self.ice_rate_min_Nm_s!r}, {self.ice_rate_max_Nm_s!r}"
            )
        for name in ("inner_iterations", "outer_iterations", "forecast_points"):
            value = getattr(self, name)
            if not (isinstance(value, int) and value >= 1):
                raise ValueError(f"master.{name}: expected an integer >= 1, got {value!r}")
        if self.cost not in MASTER_COSTS:
            raise ValueError(
                f"master.cost: expected one of {list(MASTER_COSTS)}, got {self.cost!r}"
            )
        for name in ("charge_value_g", "terminal_weight_g", "soc_weight_g"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value >= 0):
                raise ValueError(f"master.{name}: expected a finite number >= 0, got {value!r}")
        if not (math.isfinite(self.move_weight_g) and self.move_weight_g > 0):
            raise ValueError(
                f"master.move_weight_g: expected a number > 0, got {self.move_weight_g!r}"
            )
        tol = self.ool_fuel_tolerance
        if tol is not None and not (math.isfinite(tol) and 0.0 <= tol < 0.5):
            raise ValueError(f"master.ool_fuel_tolerance: expected 0 <= value < 0.5, got {tol!r}")
        if not 0.0 < self.charge_fit_fraction <= 1.0:
            raise ValueError(
                "master.charge_fit_fraction: expected 0 < value <= 1, got "
                f"{self.charge_fit_fraction!r}"
            )
        if not 0.0 < self.offset_filter <= 1.0:
            raise ValueError(
                f"master.offset_filter: expected 0 < value <= 1, got {self.offset_filter!r}"
            )

    @property
    def line_fuel_tolerance(self) -> float:
        """The operating line's fuel tolerance: 0.02 (as ``hybrid-rule``) for the tracking cost,
        0.005 for the economic one (chosen on generated training cycles, docs/cascaded-mpc.md)."""
        if self.ool_fuel_tolerance is not None:
            return self.ool_fuel_tolerance
        return 0.005 if self.cost == "economic" else 0.02

    @classmethod
    def from_config(cls, config: PowertrainConfig, **overrides: Any) -> MasterMpcParameters:
        """Table 5.1 tuning from the ``[controller]`` section (Q_m: the larger of the two), the
        cost (``master_cost``, ``master_charge_value_g``, ``master_terminal_weight_g``,
        ``master_soc_weight_g``) and, with
        ``phlegmatisation = "constant"``, the ICE rate ``torque_gradient_max_Nm_s``."""
        c = config.controller
        kwargs: dict[str, Any] = {
            "dt_s": c.dt_master_s,
            "n_p": c.horizon_master,
            "n_c": c.horizon_master,
            "q_m": max(c.q_master),
            "r_m": c.r_master,
            "cost": c.master_cost,
            "charge_value_g": c.master_charge_value_g,
            "terminal_weight_g": c.master_terminal_weight_g,
            "soc_weight_g": c.master_soc_weight_g,
        }
        if c.phlegmatisation == "constant":  # the plan's rate as the slave's (section 5.2.2)
            kwargs["ice_rate_max_Nm_s"] = c.torque_gradient_max_Nm_s
        kwargs.update(overrides)
        return cls(**kwargs)
