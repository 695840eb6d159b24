"""Structured constraints of the slave MPC (eq. 4.24-4.33), phlegmatisation, and their linear
inequality form ``M_s ΔU ≤ γ_s`` (eq. 4.44).

*Structured* (section 4.3.3): battery current and voltage, the ISG and battery temperatures and
the SoC are not states of the slave model, so they enter as the most constraining ISG torque
limit (eq. 4.27-4.28); the ICE torque window is coupled to it through the load (eq. 4.25-4.26):

.. math::
    \\hat\\omega_{min} = \\max(\\omega_{min}, \\omega_{min,driver}) \\qquad (4.24)

    \\hat T_{ice,min} = \\max(T_{ice,min}(\\omega), P_{load}/\\omega_{dmd} - \\hat T_{isg,max})
    \\qquad (4.25)

    \\hat T_{ice,max} = \\min(T_{ice,max}(\\omega), P_{load}/\\omega_{dmd} - \\hat T_{isg,min})
    \\qquad (4.26)

    \\hat T_{isg,max} = \\min(T_{isg,max}(\\omega, V), T(\\vartheta_{isg}, \\vartheta_{batt}),
    T(\\mathrm{SoC}), T(V, I)) \\qquad (4.28; 4.27 \\text{ likewise with max})

Choices (each documented, parameters in :class:`SlaveConstraintParameters`):

* eq. 4.25/4.26 are clipped into the ICE map window, so the window is never empty (a load
  beyond ICE + ISG gives the full ICE torque, not an infeasible problem);
* temperature and SoC limits derate the ISG linearly to zero torque over a band before the limit
  (in the direction that would cross it: motoring discharges, generating charges);
* eq. 4.29-4.30 become DC power limits from the pack's ``V = V_0 + R I``:
  ``I ∈ [max(I_min, (V_min − V_0)/R), min(I_max, (V_max − V_0)/R)]``, then torque through the
  ISG efficiency at the operating point;
* the driver's minimum speed ω_min,driver rises linearly with the accelerator above a threshold
  (section 5.2.2 reports operating points at ~1250 rpm caused by it);
* **phlegmatisation** (section 5.2.3): ICE torque increments are limited to 500 N·m/s, relaxed
  to 1500 N·m/s once the limit was active for the past 15 samples; the relaxation ends at the
  first sample whose increment stays below the base limit.

Feasibility (eq. 4.44): the rate bounds are hard; the input windows are hard but *reachable*:
at prediction step i the window is widened to what the rate limits can reach from the last
input, ``[min(lo, u_prev + (i+1)δ_max), max(hi, u_prev + (i+1)δ_min)]``, so the QP is feasible
whenever the rates admit zero; the speed bounds are soft with one slack ε ≥ 0.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, NamedTuple

import numpy as np

from nrmm.control.mpc.limits_kernel import BINDING_NAMES, limits_at
from nrmm.control.mpc.slave_kernel import fill_window_bounds
from nrmm.powertrain.pack import EquivalentCircuitPack, PackState
from nrmm.powertrain.parameters import BatteryParameters, ShaftParameters, rpm_to_rad_s

if TYPE_CHECKING:
    from numpy.typing import ArrayLike

    from nrmm.control.base import HybridPlant, Observation, Pack
    from nrmm.powertrain.engine import Engine
    from nrmm.powertrain.isg import Isg

__all__ = [
    "LimitComponents",
    "LimitMeasurement",
    "Phlegmatisation",
    "RateBounds",
    "SlaveConstraintParameters",
    "SlaveLimits",
    "clip_split",
    "constraint_matrix",
    "constraint_vectors",
    "phlegmatisation_rate_Nm_s",
    "phlegmatisation_step",
    "rate_bounds",
    "structured_limits",
]


@dataclass(frozen=True)
class SlaveConstraintParameters:
    """Rate limits, phlegmatisation and derating bands of the slave constraints."""

    ice_rate_max_Nm_s: float = 500.0  # section 5.2.3: ΔT_ice,max on the testbed
    ice_rate_relaxed_Nm_s: float = 1500.0  # section 5.2.3: after 15 active samples
    relax_after_samples: int = 15  # section 5.2.3
    ice_rate_min_Nm_s: float = -5000.0  # assumption: torque decrease (no soot) is fast
    isg_rate_max_Nm_s: float = 20000.0  # assumption: ISG set-point slew rate
    driver_accelerator_threshold: float = 0.6  # assumption
    driver_speed_max_rad_s: float = rpm_to_rad_s(1250.0)  # section 5.2.2 outliers at 1250 rpm
    isg_derate_start_degC: float = 120.0  # assumption
    isg_max_degC: float = 150.0  # assumption
    battery_derate_band_K: float = 3.0  # assumption, before the pack's 0..40 °C limits
    soc_derate_band: float = 0.02  # assumption, before SoC_min/SoC_max of Table 5.1

    def __post_init__(self) -> None:
        for name in (
            "ice_rate_max_Nm_s",
            "ice_rate_relaxed_Nm_s",
            "isg_rate_max_Nm_s",
            "driver_speed_max_rad_s",
            "battery_derate_band_K",
            "soc_derate_band",
        ):
            value = getattr(self, name)
            if not (isinstance(value, int | float) and math.isfinite(value) and value > 0):
                raise ValueError(f"slave constraints.{name}: expected a number > 0, got {value!r}")
        if not self.ice_rate_min_Nm_s < 0:
            raise ValueError(
                f"slave constraints.ice_rate_min_Nm_s: expected < 0, got {self.ice_rate_min_Nm_s!r}"
            )
        if self.ice_rate_relaxed_Nm_s < self.ice_rate_max_Nm_s:
            raise ValueError(
                "slave constraints: expected ice_rate_relaxed_Nm_s >= ice_rate_max_Nm_s, got "
                f"{self.ice_rate_relaxed_Nm_s!r} < {self.ice_rate_max_Nm_s!r}"
            )
        if not (isinstance(self.relax_after_samples, int) and self.relax_after_samples >= 1):
            raise ValueError(
                "slave constraints.relax_after_samples: expected an integer >= 1, "
                f"got {self.relax_after_samples!r}"
            )
        if not 0.0 <= self.driver_accelerator_threshold < 1.0:
            raise ValueError(
                "slave constraints.driver_accelerator_threshold: expected 0 <= value < 1, "
                f"got {self.driver_accelerator_threshold!r}"
            )
        if not self.isg_derate_start_degC < self.isg_max_degC:
            raise ValueError(
                "slave constraints: expected isg_derate_start_degC < isg_max_degC, got "
                f"{self.isg_derate_start_degC!r}, {self.isg_max_degC!r}"
            )


class SlaveLimits(NamedTuple):
    """The window of eq. 4.33 at one sample (SI). ``isg_binding`` names the active ISG limit."""

    speed_min_rad_s: float
    speed_max_rad_s: float
    ice_min_Nm: float
    ice_max_Nm: float
    isg_min_Nm: float
    isg_max_Nm: float
    isg_binding: str


class Phlegmatisation(NamedTuple):
    """State of the time-variant ICE rate limit: consecutive samples at the base limit."""

    active_samples: int = 0


def phlegmatisation_rate_Nm_s(state: Phlegmatisation, params: SlaveConstraintParameters) -> float:
    """ΔT_ice,max in N·m/s at this sample (base, or relaxed after 15 active samples)."""
    if state.active_samples >= params.relax_after_samples:
        return params.ice_rate_relaxed_Nm_s
    return params.ice_rate_max_Nm_s


def phlegmatisation_step(
    state: Phlegmatisation, ice_increment_Nm: float, dt_s: float, params: SlaveConstraintParameters
) -> Phlegmatisation:
    """Count the sample as active when the applied increment reached the base limit."""
    active = ice_increment_Nm >= params.ice_rate_max_Nm_s * dt_s * (1.0 - 1e-6)
    if not (active or state.active_samples):
        return state  # inactive and staying so (the usual sample): no new object
    return Phlegmatisation(state.active_samples + 1 if active else 0)


def driver_min_speed_rad_s(
    accelerator: float, speed_min_rad_s: float, params: SlaveConstraintParameters
) -> float:
    """ω_min,driver: the hybrid minimum below the threshold, rising to the driver maximum at α=1."""
    if not math.isfinite(accelerator):
        return speed_min_rad_s
    share = (accelerator - params.driver_accelerator_threshold) / (
        1.0 - params.driver_accelerator_threshold
    )
    share = 0.0 if share < 0.0 else (1.0 if share > 1.0 else share)
    return speed_min_rad_s + share * max(0.0, params.driver_speed_max_rad_s - speed_min_rad_s)


def _ramp(distance: float, band: float) -> float:
    """1 beyond the band, 0 at (or past) the limit, linear between."""
    return 0.0 if distance <= 0.0 else (1.0 if distance >= band else distance / band)


def _isg_power_torques(
    isg: Isg, pack: Pack, battery: BatteryParameters, w: float, soc: float, battery_degC: float
) -> tuple[float, float]:
    """ISG torque window from the battery current and voltage limits (eq. 4.29-4.30)."""
    state = PackState(soc, battery_degC)
    v0 = pack.open_circuit_voltage_V(state)
    r = pack.voltage_V(state, 1.0) - v0  # V = V_0 + R I (charging positive), eq. 4.17
    r = max(r, 1e-9)
    i_lo = min(max(battery.current_min_A, (battery.voltage_min_V - v0) / r), 0.0)
    i_hi = max(min(battery.current_max_A, (battery.voltage_max_V - v0) / r), 0.0)
    p_discharge = -i_lo * (v0 + r * i_lo)  # DC power the pack can deliver, >= 0
    p_charge = i_hi * (v0 + r * i_hi)  # DC power the pack can take, >= 0
    t_max = p_discharge / w
    t_min = -p_charge / w
    for _ in range(2):  # fixed point on the efficiency at the limiting torque
        t_max = p_discharge * isg.efficiency_map.scalar(w, t_max) / w  # P_el = T ω / η
        t_min = -p_charge / (isg.efficiency_map.scalar(w, t_min) * w)  # P_el = T ω η
    return t_min, t_max


@dataclass(frozen=True, slots=True)
class LimitComponents:
    """What the structured constraints read from the plant, fixed during a run.

    Parameters
    ----------
    engine : Engine
        Torque limits ``T_ice,min/max(ω)`` in N·m.
    isg : Isg
        Peak torque ``T_isg(ω, V)`` in N·m and efficiency map.
    pack : Pack
        ``V = V_0 + R I`` for the current and voltage limits (eq. 4.29-4.30).
    battery : BatteryParameters
        Current (A), voltage (V), SoC and temperature (°C) limits.
    shaft : ShaftParameters
        Speed window in rad/s.
    params : SlaveConstraintParameters
        Derating bands, driver minimum speed, phlegmatisation.

    With the series-resistance pack, ``compiled_`` holds the arrays of the compiled path
    (:mod:`nrmm.control.mpc.limits_kernel`); ``None`` for any other pack model.
    """

    engine: Engine
    isg: Isg
    pack: Pack
    battery: BatteryParameters
    shaft: ShaftParameters
    params: SlaveConstraintParameters
    compiled_: tuple[Any, ...] | None = field(init=False, default=None, repr=False, compare=False)

    def __post_init__(self) -> None:
        if type(self.pack) is EquivalentCircuitPack:  # exactly: a subclass may differ
            object.__setattr__(self, "compiled_", _kernel_arguments(self))

    @classmethod
    def from_plant(cls, plant: HybridPlant, params: SlaveConstraintParameters) -> LimitComponents:
        """The components of a :class:`nrmm.powertrain.ParallelHybridPlant`."""
        c = plant.config
        return cls(plant.engine, plant.isg, plant.pack_model, c.battery, c.shaft, params)


class LimitMeasurement(NamedTuple):
    """What the structured constraints read at one sample (SI; temperatures in °C).

    ``speed_demand_rad_s`` is the speed at which the load torque of eq. 4.25/4.26 is taken
    (rad/s); the other fields are the measured ones of :class:`nrmm.control.base.Observation`.
    """

    speed_rad_s: float
    speed_demand_rad_s: float
    load_power_W: float
    accelerator: float
    soc: float
    voltage_V: float
    battery_degC: float
    isg_degC: float

    @classmethod
    def from_observation(cls, obs: Observation, speed_demand_rad_s: float) -> LimitMeasurement:
        """The measured fields of ``obs`` with a speed demand in rad/s."""
        return cls(
            obs.speed_rad_s,
            speed_demand_rad_s,
            obs.load_power_W,
            obs.accelerator,
            obs.soc,
            obs.voltage_V,
            obs.battery_degC,
            obs.isg_degC,
        )  # a NamedTuple: built every 10 ms, cheaper than a frozen dataclass


def _tightest(*candidates: tuple[float, str]) -> tuple[float, str]:
    """The smallest of ``(value, name)`` pairs, the first one on a tie."""
    best = candidates[0]
    for c in candidates[1:]:
        if c[0] < best[0]:
            best = c
    return best


def _kernel_arguments(c: LimitComponents) -> tuple[Any, ...]:
    """The arrays and constants :func:`~nrmm.control.mpc.limits_kernel.limits_at` reads."""
    isg, engine, b, p, s = c.isg, c.engine, c.battery, c.params, c.shaft
    e, peak = isg.efficiency_map, isg.peak_torque_curve
    scalars = np.array([isg.params.reference_voltage_V, isg.max_speed_rad_s])
    bands = np.array([
        s.speed_min_rad_s, s.speed_max_rad_s, p.driver_accelerator_threshold,
        p.driver_speed_max_rad_s, p.isg_max_degC, p.isg_derate_start_degC,
        p.battery_derate_band_K, p.soc_derate_band, b.current_min_A, b.current_max_A,
        b.voltage_min_V, b.voltage_max_V, b.soc_min, b.soc_max, b.temperature_min_degC,
        b.temperature_max_degC,
    ], dtype=float)  # fmt: skip
    full, motoring = engine.full_load_curve, engine.motoring_curve
    pack = c.pack.lookup_arrays()  # type: ignore[attr-defined]
    return (e.x, e.y, e.z, peak.x, peak.y, scalars, full.x, full.y, motoring.x, motoring.y,
            float(engine.params.max_power_W), *pack, bands)  # fmt: skip


def structured_limits(components: LimitComponents, m: LimitMeasurement) -> SlaveLimits:
    """The constraint window of eq. 4.24-4.33 from the measured state (pure function); the
    compiled path where the components have one (:class:`LimitComponents`)."""
    if components.compiled_ is not None:
        w_lo, w_hi, ice_lo, ice_hi, isg_lo, isg_hi, code = limits_at(m, *components.compiled_)
        return SlaveLimits(w_lo, w_hi, ice_lo, ice_hi, isg_lo, isg_hi, BINDING_NAMES[code])
    return _structured_limits(components, m)


def _structured_limits(components: LimitComponents, m: LimitMeasurement) -> SlaveLimits:
    """:func:`structured_limits` in Python: the definition, and the path for any pack."""
    isg, battery, params = components.isg, components.battery, components.params
    shaft = components.shaft
    w = max(m.speed_rad_s, 1.0)
    speed_min = max(
        shaft.speed_min_rad_s,
        driver_min_speed_rad_s(m.accelerator, shaft.speed_min_rad_s, params),
    )  # eq. 4.24
    t_map = isg.max_torque_scalar(w, m.voltage_V)  # T_isg(ω, V)
    thermal = min(
        _ramp(
            params.isg_max_degC - m.isg_degC,
            params.isg_max_degC - params.isg_derate_start_degC,
        ),
        _ramp(battery.temperature_max_degC - m.battery_degC, params.battery_derate_band_K),
        _ramp(m.battery_degC - battery.temperature_min_degC, params.battery_derate_band_K),
    )
    power_min, power_max = _isg_power_torques(
        isg, components.pack, battery, w, m.soc, m.battery_degC
    )
    # the most constraining limit of each side (eq. 4.27-4.28); ties: the first named
    isg_max, bind_max = _tightest(
        (t_map, "map"),
        (thermal * t_map, "temperature"),
        (_ramp(m.soc - battery.soc_min, params.soc_derate_band) * t_map, "soc"),
        (power_max, "current/voltage"),
    )
    neg_min, bind_min = _tightest(
        (t_map, "map"),
        (thermal * t_map, "temperature"),
        (_ramp(battery.soc_max - m.soc, params.soc_derate_band) * t_map, "soc"),
        (-power_min, "current/voltage"),
    )
    isg_min = -neg_min
    binding = bind_max if isg_max <= -isg_min else bind_min
    t_ice_min, t_ice_max = components.engine.torque_limits_scalar(w)
    demand_torque = m.load_power_W / max(m.speed_demand_rad_s, 1.0)
    ice_min = min(max(t_ice_min, demand_torque - isg_max), t_ice_max)  # eq. 4.25, clipped
    ice_max = max(min(t_ice_max, demand_torque - isg_min), t_ice_min)  # eq. 4.26, clipped
    return SlaveLimits(
        speed_min, shaft.speed_max_rad_s, ice_min, ice_max, isg_min, isg_max, binding
    )


def constraint_matrix(Phi_speed: np.ndarray, n_c: int, n_u: int = 2) -> np.ndarray:
    """``M_s`` of eq. 4.44 over ``x = [ΔU; ε]``: input rows, then soft speed rows (low, high).

    The rate constraints ``M_s,Δu`` are simple bounds on ΔU (:func:`constraint_vectors`).
    """
    n = n_c * n_u
    L = np.kron(np.tril(np.ones((n_c, n_c))), np.eye(n_u))  # u(k+i) = u(k-1) + Σ Δu
    n_y = Phi_speed.shape[0]
    return np.block(
        [
            [L, np.zeros((n, 1))],  # M_s,u
            [Phi_speed, np.ones((n_y, 1))],  # M_s,y: ω + ε >= ω_min
            [Phi_speed, -np.ones((n_y, 1))],  # M_s,y: ω - ε <= ω_max
        ]
    )


class RateBounds(NamedTuple):
    """What the rate limits fix in ``γ_s`` (eq. 4.44), computed once per rate limit.

    ``lb, ub``: the bounds on ``x = [ΔU; ε]``; ``reach_lo, reach_hi`` (n_c × 2): what the rates
    reach from u(k−1) after i + 1 samples, ``(i+1) δ_min`` and ``(i+1) δ_max``.
    """

    rate_min_Nm: np.ndarray
    rate_max_Nm: np.ndarray
    lb: np.ndarray
    ub: np.ndarray
    reach_lo: np.ndarray
    reach_hi: np.ndarray


def rate_bounds(rate_min_Nm: ArrayLike, rate_max_Nm: ArrayLike, n_c: int) -> RateBounds:
    """:class:`RateBounds` for the increment limits per sample of (T_ice,set, T_isg,set)."""
    d_lo = np.array(rate_min_Nm, float)
    d_hi = np.array(rate_max_Nm, float)
    steps = np.arange(1.0, n_c + 1.0)[:, None]
    lb = np.concatenate([np.tile(d_lo, n_c), [0.0]])
    ub = np.concatenate([np.tile(d_hi, n_c), [np.inf]])
    out = RateBounds(d_lo, d_hi, lb, ub, steps * d_lo, steps * d_hi)
    for array in out:
        array.flags.writeable = False  # shared between samples
    return out


def constraint_vectors(
    limits: SlaveLimits, rates: RateBounds, u_prev: np.ndarray, free_speed: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """``γ_s`` of eq. 4.44 as ``(lb, ub, l, u)`` for :func:`constraint_matrix`.

    Parameters
    ----------
    rates : RateBounds
        From :func:`rate_bounds` (``lb``, ``ub`` are returned as they are, read-only).
    u_prev : ndarray (2,)
        u(k−1).
    free_speed : ndarray (n_p,)
        Predicted speeds with ΔU = 0 (F x_s + Φ_z ΔZ, speed rows).
    """
    n, n_y = rates.lb.shape[0] - 1, free_speed.shape[0]
    u0, u1 = float(u_prev[0]), float(u_prev[1])
    low = np.empty(n + 2 * n_y)
    high = np.empty(n + 2 * n_y)
    window = (
        limits.ice_min_Nm - u0,
        limits.isg_min_Nm - u1,
        limits.ice_max_Nm - u0,
        limits.isg_max_Nm - u1,
    )  # the reachable window minus u(k−1), then the soft speed rows: one compiled call
    fill_window_bounds(
        low, high, rates.reach_lo, rates.reach_hi, np.asarray(free_speed, float), window,
        float(limits.speed_min_rad_s), float(limits.speed_max_rad_s),
    )  # fmt: skip
    return rates.lb, rates.ub, low, high


def clip_split(
    torque_ice_Nm: float, torque_demand_Nm: float, limits: SlaveLimits
) -> tuple[float, float]:
    """``T_isg = T_dmd − T_ice`` clipped to the ISG window; the rest back to the ICE window."""
    t_isg = torque_demand_Nm - torque_ice_Nm  # eq. 4.13
    t_isg_c = min(max(t_isg, limits.isg_min_Nm), limits.isg_max_Nm)
    t_ice = min(max(torque_ice_Nm + (t_isg - t_isg_c), limits.ice_min_Nm), limits.ice_max_Nm)
    return t_ice, t_isg_c
