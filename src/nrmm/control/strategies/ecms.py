"""ECMS: the equivalent consumption minimisation strategy, a real-time baseline.

The classic form of Paganelli et al. (2002) and Serrao et al. (2009): at every 10 ms sample the
torque split minimises the *equivalent* fuel flow, the engine's fuel flow plus the battery's
chemical power weighted by the equivalence factor ``s`` and converted to fuel by the lower
heating value,

.. math::
    (T_{ice}^*, T_{isg}^*) = \\arg\\min_{T_{ice} + T_{isg} = T_{dmd}}
        \\dot m_f(\\omega, T_{ice})
        + s(\\mathrm{SoC}) \\, \\frac{P_{batt}(\\omega, T_{isg})}{Q_{lhv}}

    P_{batt} = -V_0 I, \\qquad P_{el}(\\omega, T_{isg}) = -(V_0 + R I) I

(``P_batt`` positive when discharging, battery current ``I`` positive when charging as
docs/conventions.md; ``P_el`` the ISG's DC power, :meth:`nrmm.powertrain.Isg.electrical_power_W`,
``V_0`` and ``R`` from the pack model at the measured SoC and temperature). ``s`` is adapted by a
PI law on the SoC deviation so the strategy stays charge sustaining (the "adaptive ECMS" of
Onori/Serrao, here in its simplest feedback form):

.. math::
    s(k) = s_0 + k_p (\\mathrm{SoC}_{target} - \\mathrm{SoC}(k))
         + k_i \\sum_{j \\le k} (\\mathrm{SoC}_{target} - \\mathrm{SoC}(j)) \\, t_s

The admissible candidates are the ICE torques of the structured window eq. 4.25/4.26 (which
already couples the engine to the ISG limits eq. 4.27-4.30 through the demand, eq. 4.13),
``n_candidates`` of them evaluated at once on one-speed slices of the maps (one row blend and
one ``np.interp`` per map, equal to the plant's bilinear maps). ``T_dmd = P_load/ω`` is the
load torque at the measured speed.

Choices (each measured on reference cycle 1, see docs/baselines.md):

* the minimiser is taken over the *whole* window, not only over what the rate limits reach in
  one sample: the fuel map's marginal consumption is not monotonic (≈ 370 g/kWh in the first
  100 N·m, < 200 g/kWh above), so a rate-limited local search stays at low torque and drives
  with the battery;
* the slave is asked for the optimal ICE torque, the ISG for the rest of the demand after what
  the ICE can reach this sample (its rate limits, phlegmatisation included); demanding the
  optimal ISG torque instead leaves the shaft short of torque while the ICE ramps, and the
  speed collapsed (stall on reference cycle 1);
* the stall protection of ``hybrid-mpc`` (:mod:`nrmm.control.mpc.speed_floor`, τ_r 0.5 s):
  near the speed floor the demands are raised towards the torque that returns the shaft to
  it; without it a load ramp to 200 kW stalled the engine in the soak
  (``python benchmarks/soak.py --soc-source ekf --hours 1``, fourth segment);
* s0 = 2.3 and k_p = 20 per unit SoC: s0 holds the charge on generated y and v cycles
  (60 s, seeds 11 and 12; ΔSoC −0.003 at 2.2, +0.017 at 2.6) with the engine's Willans part-load
  map, whose constant marginal fuel per kW makes the split sensitive to s.

Speed control is not invented here: as :class:`nrmm.control.HybridRuleStrategy`, the strategy
feeds its demands ``(ω_dmd, T_ice,dmd, T_isg,dmd)`` to the slave MPC (eq. 4.45), which keeps the
speed, the rate limits and the phlegmatisation. ``ω_dmd`` is the same operating line as
``hybrid-rule``, at the low-passed load power (the ECMS decides the split, not the speed).
:class:`nrmm.control.strategies.slave_driven.SlaveDrivenStrategy` holds that wiring, shared with
``hybrid-rule``, ``hybrid-mpc`` and the dynamic-programming replay
(:mod:`nrmm.control.strategies.dp`).

In the dissertation's review (section 4.1.2) this family appears as the model-based optimal
control of an on-road parallel HEV by Sciarretta, Back and Guzzella [129], an equivalence-factor
strategy of this kind, and in the comparison of supervisory strategies by Pisu and Rizzoni
[115]; the dissertation notes that neither considers the future load, which is the gap its MPC
fills. Section 5.2.3 cites [129] again for the correction of SoC deviations when fuel is
compared, which the baselines experiment does with the DP's marginal value of charge. Here
ECMS is the real-time baseline between the rule and the offline optimum.

References
----------
.. [129] A. Sciarretta, M. Back, L. Guzzella, "Optimal control of parallel hybrid electric
   vehicles", IEEE Trans. Control Systems Technology 12(3), 2004.
.. [115] P. Pisu, G. Rizzoni, "A comparative study of supervisory control strategies for hybrid
   electric vehicles", IEEE Trans. Control Systems Technology 15(3), 2007.
.. G. Paganelli, S. Delprat, T. M. Guerra, J. Rimaux, J. J. Santin, "Equivalent consumption
   minimization strategy for parallel hybrid powertrains", IEEE VTC 2002.
.. L. Serrao, S. Onori, G. Rizzoni, "ECMS as a realization of Pontryagin's minimum principle
   for HEV control", American Control Conference 2009.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from nrmm.control.base import CycleInput, HybridPlant, Observation, Pack
from nrmm.control.mpc.constraints import SlaveLimits
from nrmm.control.strategies.slave_driven import SlaveDrivenStrategy
from nrmm.powertrain.engine import Engine
from nrmm.powertrain.isg import Isg
from nrmm.powertrain.operating_line import OperatingLine
from nrmm.powertrain.pack import PackState

__all__ = [
    "EcmsParameters",
    "EcmsStrategy",
    "battery_chemical_power_W",
    "ecms_candidates",
    "ecms_split",
    "electrical_power_at_speed",
    "fuel_rate_at_speed",
    "pack_v0_r",
]


@dataclass(frozen=True)
class EcmsParameters:
    """Tuning of the ECMS (assumptions; see the module docstring and docs/baselines.md).

    Parameters
    ----------
    s0 : float
        Equivalence factor at the SoC target (dimensionless, > 0).
    kp : float
        Proportional gain of the SoC feedback, per unit SoC (>= 0).
    ki_1_s : float
        Integral gain, per unit SoC and second (>= 0).
    soc_target : float, optional
        SoC the feedback holds; default the SoC at the start of the run (charge sustaining).
    n_candidates : int
        ICE torques evaluated per sample (>= 2), spread evenly over the structured window.
    load_filter_tau_s : float
        Low-pass of the load power for the speed demand (as ``hybrid-rule``).
    """

    s0: float = 2.3
    kp: float = 20.0
    ki_1_s: float = 0.0
    soc_target: float | None = None
    n_candidates: int = 41
    load_filter_tau_s: float = 0.5

    def __post_init__(self) -> None:
        if not (math.isfinite(self.s0) and self.s0 > 0):
            raise ValueError(f"ecms.s0: expected a finite number > 0, got {self.s0!r}")
        for name in ("kp", "ki_1_s"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0):
                raise ValueError(f"ecms.{name}: expected a finite number >= 0, got {value!r}")
        if self.soc_target is not None and not 0.0 < self.soc_target < 1.0:
            raise ValueError(f"ecms.soc_target: expected 0 < value < 1, got {self.soc_target!r}")
        if not (isinstance(self.n_candidates, int) and self.n_candidates >= 2):
            raise ValueError(
                f"ecms.n_candidates: expected an integer >= 2, got {self.n_candidates!r}"
            )
        if not (math.isfinite(self.load_filter_tau_s) and self.load_filter_tau_s > 0):
            raise ValueError(
                f"ecms.load_filter_tau_s: expected a number > 0, got {self.load_filter_tau_s!r}"
            )


def pack_v0_r(pack: Pack, soc: float, temperature_degC: float) -> tuple[float, float]:
    """Open-circuit voltage and resistance of ``V = V_0 + R I`` from any :class:`BatteryPack`."""
    state = PackState(soc, temperature_degC)
    v0 = pack.open_circuit_voltage_V(state)
    return v0, max(pack.voltage_V(state, 1.0) - v0, 1e-9)


def battery_chemical_power_W(
    electrical_power_W: np.ndarray, v0_V: np.ndarray | float, r_ohm: np.ndarray | float
) -> tuple[np.ndarray, np.ndarray]:
    """Chemical power ``−V_0 I`` (positive discharging) and current for DC powers ``P_el``.

    ``I`` is the root nearer zero of ``P_el = −(V_0 + R I) I``; beyond the pack's maximum power
    ``V_0²/(4R)`` the current is NaN (not deliverable). Vectorised over all arguments.
    """
    p = np.asarray(electrical_power_W, float)
    disc = v0_V * v0_V - 4.0 * r_ohm * p
    root = (np.sqrt(np.maximum(disc, 0.0)) - v0_V) / (2.0 * r_ohm)
    current = np.where(disc >= 0, root, np.nan)
    return -v0_V * current, current


def _row(grid: Any, x: float) -> np.ndarray:
    """The bilinear map at a fixed first coordinate: a curve over the second axis (exact)."""
    xs = grid.x
    xc = min(max(x, xs[0]), xs[-1])
    i = min(max(int(np.searchsorted(xs, xc, side="right")) - 1, 0), xs.size - 2)
    w = (xc - xs[i]) / (xs[i + 1] - xs[i])
    return (1.0 - w) * grid.z[i] + w * grid.z[i + 1]


def fuel_rate_at_speed(engine: Engine, speed_rad_s: float, torque_Nm: np.ndarray) -> np.ndarray:
    """:meth:`Engine.fuel_rate_g_s` at one speed over many torques, on the map's row (fast).

    Equal to the engine's bilinear map and Willans line when motoring; one row blend and one
    ``np.interp`` instead of a 2-D lookup per call.
    """
    t = np.asarray(torque_Nm, float)
    positive = np.interp(np.maximum(t, 0.0), engine.fuel_map.y, _row(engine.fuel_map, speed_rad_s))
    t_min = float(engine.min_torque_Nm(speed_rad_s))
    weight = np.clip((t - t_min) / max(-t_min, 1e-9), 0.0, 1.0)
    return np.where(t > 0, positive, positive * weight)


def electrical_power_at_speed(isg: Isg, speed_rad_s: float, torque_Nm: np.ndarray) -> np.ndarray:
    """:meth:`Isg.electrical_power_W` at one speed over many torques (fast, exact)."""
    t = np.asarray(torque_Nm, float)
    eta = np.interp(t, isg.efficiency_map.y, _row(isg.efficiency_map, speed_rad_s))
    mech = t * speed_rad_s
    return np.where(mech >= 0, mech / eta, mech * eta)


def ecms_candidates(
    engine: Engine,
    isg: Isg,
    v0_V: float,
    r_ohm: float,
    speed_rad_s: float,
    torque_demand_Nm: float,
    ice_window_Nm: tuple[float, float],
    isg_window_Nm: tuple[float, float],
    s: float,
    n_candidates: int,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The candidate splits and their equivalent fuel flows: ``(T_ice, T_isg, cost g/s)``.

    ``T_ice`` spans ``ice_window_Nm`` evenly; ``T_isg = T_dmd − T_ice`` (eq. 4.13) clipped to
    ``isg_window_Nm``. A candidate the pack cannot deliver costs ``inf``.
    """
    lo, hi = ice_window_Nm
    t_ice = lo + (hi - lo) * (np.arange(n_candidates) / (n_candidates - 1))
    t_isg = np.clip(torque_demand_Nm - t_ice, isg_window_Nm[0], isg_window_Nm[1])
    fuel = fuel_rate_at_speed(engine, speed_rad_s, t_ice)
    p_el = electrical_power_at_speed(isg, speed_rad_s, t_isg)
    p_batt, _ = battery_chemical_power_W(p_el, v0_V, r_ohm)
    cost = fuel + s * p_batt / engine.params.fuel_lhv_J_g  # equivalent fuel flow
    return t_ice, t_isg, np.where(np.isfinite(cost), cost, np.inf)


def ecms_split(
    engine: Engine,
    isg: Isg,
    v0_V: float,
    r_ohm: float,
    speed_rad_s: float,
    torque_demand_Nm: float,
    ice_window_Nm: tuple[float, float],
    isg_window_Nm: tuple[float, float],
    s: float,
    n_candidates: int,
) -> tuple[float, float, float]:
    """The ECMS split at one sample: ``(T_ice, T_isg, equivalent fuel flow g/s)``."""
    t_ice, t_isg, cost = ecms_candidates(
        engine, isg, v0_V, r_ohm, speed_rad_s, torque_demand_Nm, ice_window_Nm, isg_window_Nm,
        s, n_candidates,
    )  # fmt: skip
    i = int(np.argmin(cost))
    return float(t_ice[i]), float(t_isg[i]), float(cost[i])


@dataclass(kw_only=True)
class EcmsStrategy(SlaveDrivenStrategy):
    """ECMS supervisor + slave MPC as a :class:`nrmm.control.base.Strategy` (``ecms``).

    Parameters
    ----------
    ecms : EcmsParameters
    slave : SlaveMpcParameters, optional
        Default: Table 5.1 from the plant's configuration.
    backend : str
        QP backend of the slave.
    floor_recovery_time_s : float, optional
        τ_r of the stall protection (s); ``None`` switches it off.
    """

    ecms: EcmsParameters = field(default_factory=EcmsParameters)
    floor_recovery_time_s: float | None = 0.5
    name: str = "ecms"

    def _start(self, plant: HybridPlant, first: CycleInput) -> float:
        c = plant.config
        self.line_ = OperatingLine.from_engine(
            plant.engine, c.shaft.speed_min_rad_s, c.shaft.speed_max_rad_s
        )
        self.filter_a_ = math.exp(-self.dt_s_ / self.ecms.load_filter_tau_s)
        self.filtered_load_W_ = float(first.load_power_W)
        p = self.ecms
        self.soc_target_ = (
            p.soc_target if p.soc_target is not None else plant.pack_model.initial_state().soc
        )
        self.integral_ = 0.0
        self.s_: list[float] = []
        w0 = self.line_.speed(max(first.load_power_W, 0.0))
        return min(max(w0, c.shaft.speed_min_rad_s), c.shaft.speed_max_rad_s)

    def equivalence_factor(self, soc: float) -> float:
        """s(SoC) of the PI law (advances the integral by one sample)."""
        e = self.soc_target_ - soc
        self.integral_ += e * self.dt_s_
        return self.ecms.s0 + self.ecms.kp * e + self.ecms.ki_1_s * self.integral_

    def _demands(
        self, obs: Observation, limits: SlaveLimits, predicted_load_W: np.ndarray | None
    ) -> tuple[float, float, float]:
        plant, c = self.plant_, self.plant_.config
        a = self.filter_a_
        self.filtered_load_W_ = a * self.filtered_load_W_ + (1.0 - a) * obs.load_power_W
        w_dmd = min(
            max(self.line_.speed(max(self.filtered_load_W_, 0.0)), limits.speed_min_rad_s),
            c.shaft.speed_max_rad_s,
        )
        s = self.equivalence_factor(obs.soc)
        self.s_.append(s)
        v0, r = pack_v0_r(plant.pack_model, obs.soc, obs.battery_degC)
        t_dmd = obs.load_power_W / obs.speed_rad_s
        t_opt, _, _ = ecms_split(
            plant.engine, plant.isg, v0, r, obs.speed_rad_s, t_dmd,
            (limits.ice_min_Nm, limits.ice_max_Nm), (limits.isg_min_Nm, limits.isg_max_Nm), s,
            self.ecms.n_candidates,
        )  # fmt: skip
        t_ice, t_isg = self._split_demands(t_opt, t_dmd, limits)
        return w_dmd, t_ice, t_isg

    def controller_stats(self) -> dict[str, Any]:
        """As :class:`SlaveDrivenStrategy`, plus the range of the equivalence factor."""
        stats = super().controller_stats()
        s = np.asarray(self.s_) if self.s_ else np.array([math.nan])
        stats.update(
            ecms_s_min=float(s.min()), ecms_s_mean=float(s.mean()), ecms_s_max=float(s.max())
        )
        return stats
