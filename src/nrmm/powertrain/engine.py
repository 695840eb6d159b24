"""Diesel engine: torque limits, first-order torque lag (eq. 4.5), fuel and emission maps.

The 290 kW engine of section 5.1 is built from the maps of the 205.7 kW Caterpillar 3126E
(``nrmm/data/engine``, see its NOTICE.md) by **similarity scaling in normalised speed**: the usual
scaling of engine maps between engines of one class, where speed is a fraction of the rated
speed and torque a fraction of the rated torque. With the speed factor
``s = ω_rated / ω_rated,src`` (2000/2180: rated at the top of the machine's speed range,
Table 5.1, from the source's peak-power speed) and the power factor
``k = P_rated / P_rated,src`` (290/205.7), the torque factor is ``k/s`` and

.. math::
    \\dot m(\\omega, T) = k\\, \\dot m_{src}(\\omega / s,\\; T s / k),

so at corresponding points the rated engine delivers k times the power at the same
brake-specific fuel consumption and the same emission indices; the map's optimal region moves
down in speed with the rated speed (downspeeding is possible inside the machine's
1000-2000 rpm range, as for the dissertation's engine, Fig. 5.2). The rated engine is then limited
to P_ice,max = 215 kW (Table 5.1): ``T_max(ω) = min(k/s · T_max,src(ω/s), P_ice,max / ω)``.
``rated_speed_rpm = source_rated_speed_rpm`` gives the torque-only scaling of the source speed axis.

Treatments of the data, each an explicit, documented choice:

* **Part load (fuel).** The source maps are fitted to measurements at 25-100 % load and
  extrapolated polynomially below. Below ``low_load_fraction`` (25 %) of the full-load torque the
  fuel map is replaced by a Willans line fitted to the measured region
  (``nrmm.powertrain.part_load``; Guzzella & Onder 2010).
* **Part load (emissions).** The same treatment in the emission index (g pollutant per g fuel):
  affine fit over the measured band, extrapolated below, bounded to ``[0, max measured index]`` at
  each speed, times the Willans fuel flow.
* **Motoring.** Between zero brake torque and the closed-throttle (motoring) torque the fuel flow
  falls linearly to zero (Willans line, fuel cut-off at the motoring torque); the emissions follow
  the fuel with the zero-torque emission index.
* **Soot.** The 3126E maps have no PM. A quasi-static PM index (g PM per g fuel) is taken from the
  small VW 1.9 TDI map in normalised coordinates (speed as a fraction of the map's speed range,
  torque as a fraction of the full-load torque at that speed) and multiplied by a transient factor
  ``1 + k_tr · max(0, dT_ice/dt) / (1000 N·m/s)``, after Nüesch et al. (2014), who model transient
  PM by the torque gradient. k_tr = 1 is an assumption.
* Outside the map grid the edge values are held; below ``stall_speed_rad_s`` the engine stalls.

References
----------
.. [GO] L. Guzzella, C. H. Onder, *Introduction to Modeling and Control of Internal Combustion
   Engine Systems*, 2nd ed., Springer 2010 (section 2.3: the Willans approximation).
.. [110] T. Nüesch, M. Wang, P. Isenegger, C. H. Onder, R. Steiner, P. Macri-Lassus,
   L. Guzzella, "Optimal energy management for a diesel hybrid electric vehicle considering
   transient PM and quasi-static NOx emissions", Control Engineering Practice 29, 2014.
"""

from __future__ import annotations

import math

import numpy as np

from nrmm.powertrain.map_files import read_map_file
from nrmm.powertrain.maps import Curve, GridMap
from nrmm.powertrain.parameters import EngineParameters
from nrmm.powertrain.part_load import (
    WillansLine,
    bounded_emission_index,
    fit_willans_line,
    willans_fuel_map,
)

__all__ = ["EMISSION_SPECIES", "Engine"]

EMISSION_SPECIES = ("fuel", "co", "hc", "nox", "soot")
_PM_GRID = (41, 21)  # normalised (speed, load) resampling of the small engine's PM index


class Engine:
    """The rated-then-limited diesel engine of Table 5.1 on the Caterpillar 3126E maps.

    Parameters
    ----------
    params : EngineParameters, optional
        Rating (power and speed), power limit, time constant, stall speed and soot transient gain.

    Attributes
    ----------
    speed_scale, power_scale, torque_scale : float
        s, k and k/s of the similarity scaling (module docstring).
    fuel_map, co_map, hc_map, nox_map : GridMap
        Scaled flows in g/s over (speed rad/s, torque N·m), low load from the Willans line.
    raw_maps : dict of GridMap
        The scaled source maps without the part-load treatment (for comparison).
    willans_line : WillansLine
        The part-load fit, in the source engine's coordinates.
    pm_index_map : GridMap
        Quasi-static PM per gram of fuel over (speed fraction, load fraction).
    """

    def __init__(self, params: EngineParameters | None = None) -> None:
        self.params = params if params is not None else EngineParameters()
        self.speed_scale = s = self.params.speed_scale
        self.power_scale = self.params.power_scale
        self.torque_scale = k_t = self.params.torque_scale
        limits = read_map_file(self.params.limits_file, "engine.limits_file")
        speed = s * limits["speed_rad_s"].to_numpy(float)
        self.full_load_curve = Curve(speed, k_t * limits["max_torque_Nm"].to_numpy(float))
        self.motoring_curve = Curve(
            speed, k_t * limits["closed_throttle_torque_Nm"].to_numpy(float)
        )
        self.speed_range_rad_s = (float(speed[0]), float(speed[-1]))
        self._build_flow_maps()
        self._build_pm_index()

    # -- construction -------------------------------------------------------------------------
    def _build_flow_maps(self) -> None:
        """Part-load treatment on the source grid, then the similarity scaling of the axes."""
        table = read_map_file(self.params.maps_file, "engine.maps_file")
        maps = {
            name: GridMap.from_long_table(table, "speed_rad_s", "torque_Nm", f"{name}_g_s")
            for name in ("fuel", "hc", "co", "nox")
        }
        s, k, k_t = self.speed_scale, self.power_scale, self.torque_scale
        speed_src, torque_src = maps["fuel"].x, maps["fuel"].y
        full_src = self.full_load_curve(s * speed_src) / k_t
        lhv, frac = self.params.fuel_lhv_J_g, self.params.low_load_fraction
        raw_fuel = np.maximum(maps["fuel"].z, 0.0)
        self.willans_line: WillansLine = fit_willans_line(
            speed_src, torque_src, raw_fuel, full_src, lhv
        )
        fuel = willans_fuel_map(
            self.willans_line, speed_src, torque_src, raw_fuel, full_src, lhv, frac
        )
        speed, torque = s * speed_src, k_t * torque_src
        self.raw_maps = {name: GridMap(speed, torque, k * m.z) for name, m in maps.items()}
        self.fuel_map = GridMap(speed, torque, k * fuel)
        flows = {}
        for name in ("hc", "co", "nox"):
            index = bounded_emission_index(
                speed_src, torque_src, raw_fuel, maps[name].z, full_src, frac
            )
            flows[name] = GridMap(speed, torque, k * index * fuel)
        self.hc_map, self.co_map, self.nox_map = flows["hc"], flows["co"], flows["nox"]

    def _build_pm_index(self) -> None:
        table = read_map_file(self.params.soot_maps_file, "engine.soot_maps_file")
        limits = read_map_file(self.params.soot_limits_file, "engine.soot_limits_file")
        fuel = GridMap.from_long_table(table, "speed_rad_s", "torque_Nm", "fuel_g_s")
        pm = GridMap.from_long_table(table, "speed_rad_s", "torque_Nm", "pm_g_s")
        full = Curve(limits["speed_rad_s"].to_numpy(float), limits["max_torque_Nm"].to_numpy(float))
        s = np.linspace(0.0, 1.0, _PM_GRID[0])
        load = np.linspace(0.0, 1.0, _PM_GRID[1])
        w = fuel.x[0] + s[:, None] * (fuel.x[-1] - fuel.x[0])
        t = load[None, :] * full(w)
        index = pm(w, t) / np.maximum(fuel(w, t), 1e-9)
        self.pm_index_map = GridMap(s, load, index)

    # -- limits and dynamics --------------------------------------------------------------------
    def max_torque_Nm(self, speed_rad_s: np.ndarray | float) -> np.ndarray:
        """Full-load torque of the rated engine limited to P_ice,max (vectorised)."""
        w = np.asarray(speed_rad_s, dtype=float)
        return np.minimum(self.full_load_curve(w), self.params.max_power_W / np.maximum(w, 1e-9))

    def min_torque_Nm(self, speed_rad_s: np.ndarray | float) -> np.ndarray:
        """Closed-throttle (motoring) torque, negative (vectorised)."""
        return self.motoring_curve(speed_rad_s)

    def torque_limits_scalar(self, speed_rad_s: float) -> tuple[float, float]:
        """``(T_min, T_max)`` at one speed, for the time-step loop (the last speed's limits
        are remembered: controller and plant ask at the same speed every 10 ms)."""
        memo = getattr(self, "_limits_memo", None)
        if memo is not None and memo[0] == speed_rad_s:
            return memo[1]
        t_max = self.full_load_curve.scalar(speed_rad_s)
        p_lim = self.params.max_power_W / max(speed_rad_s, 1e-9)
        limits = self.motoring_curve.scalar(speed_rad_s), (t_max if t_max < p_lim else p_lim)
        self._limits_memo = (speed_rad_s, limits)
        return limits

    def lag_coefficient(self, dt_s: float) -> float:
        """Exact zero-order-hold pole of eq. 4.5: T(k+1) = a T(k) + (1 - a) T_set(k)."""
        if not dt_s > 0:
            raise ValueError(f"dt_s: expected a positive step, got {dt_s!r}")
        return math.exp(-dt_s / self.params.tau_s)

    def is_stalled(self, speed_rad_s: float) -> bool:
        """True when the shaft speed is below the stall speed."""
        return speed_rad_s < self.params.stall_speed_rad_s

    # -- fuel and emissions -------------------------------------------------------------------
    def _motoring_weight(self, speed: np.ndarray, torque: np.ndarray) -> np.ndarray:
        t_min = self.min_torque_Nm(speed)
        return np.clip((torque - t_min) / np.maximum(-t_min, 1e-9), 0.0, 1.0)

    def fuel_rate_g_s(
        self, speed_rad_s: np.ndarray | float, torque_Nm: np.ndarray | float
    ) -> np.ndarray:
        """Fuel mass flow in g/s (bilinear on the scaled map; Willans line when motoring)."""
        w, t = np.broadcast_arrays(np.asarray(speed_rad_s, float), np.asarray(torque_Nm, float))
        positive = self.fuel_map(w, np.maximum(t, 0.0))
        return np.where(t > 0, positive, positive * self._motoring_weight(w, t))

    def emission_rates(
        self,
        speed_rad_s: np.ndarray,
        torque_Nm: np.ndarray,
        torque_rate_Nm_s: np.ndarray | None = None,
        soot_transient_gain: float | None = None,
    ) -> dict[str, np.ndarray]:
        """Fuel, CO, HC, NOx and soot mass flows in g/s over a whole run, in one pass.

        Parameters
        ----------
        speed_rad_s, torque_Nm : ndarray
            Engine speed and brake torque trajectories.
        torque_rate_Nm_s : ndarray, optional
            dT_ice/dt for the transient soot factor (zeros if omitted: quasi-static soot).
        soot_transient_gain : float, optional
            k_tr; default the engine parameter.

        Returns
        -------
        dict
            ``fuel_g_s, co_g_s, hc_g_s, nox_g_s, soot_g_s`` arrays of the input shape.
        """
        w, t = np.broadcast_arrays(np.asarray(speed_rad_s, float), np.asarray(torque_Nm, float))
        k_tr = (
            self.params.soot_transient_gain if soot_transient_gain is None else soot_transient_gain
        )
        if not (math.isfinite(k_tr) and k_tr >= 0):
            raise ValueError(f"soot_transient_gain: expected a finite number >= 0, got {k_tr!r}")
        tp = np.maximum(t, 0.0)
        weight = np.where(t > 0, 1.0, self._motoring_weight(w, t))
        out = {
            "fuel_g_s": self.fuel_map(w, tp) * weight,
            "co_g_s": self.co_map(w, tp) * weight,
            "hc_g_s": self.hc_map(w, tp) * weight,
            "nox_g_s": self.nox_map(w, tp) * weight,
        }
        lo, hi = self.speed_range_rad_s
        s = (w - lo) / (hi - lo)
        load = tp / (self.full_load_curve(w))
        soot_qs = self.pm_index_map(s, load) * out["fuel_g_s"]
        if torque_rate_Nm_s is None:
            factor = 1.0
        else:
            rate = np.broadcast_to(np.asarray(torque_rate_Nm_s, float), w.shape)
            factor = 1.0 + k_tr * np.maximum(rate, 0.0) / self.params.soot_gradient_ref_Nm_s
        out["soot_g_s"] = soot_qs * factor
        return out

    def bsfc_g_kWh(self, speed_rad_s: np.ndarray, torque_Nm: np.ndarray) -> np.ndarray:
        """Brake-specific fuel consumption in g/kWh (NaN where the brake power is not positive)."""
        w, t = np.broadcast_arrays(np.asarray(speed_rad_s, float), np.asarray(torque_Nm, float))
        power = w * t
        fuel = self.fuel_rate_g_s(w, t)
        with np.errstate(divide="ignore", invalid="ignore"):
            return np.where(power > 0, fuel / np.where(power > 0, power, 1.0) * 3.6e6, np.nan)

    def efficiency(self, speed_rad_s: np.ndarray, torque_Nm: np.ndarray) -> np.ndarray:
        """Dimensionless energetic efficiency T ω / (m_dot_fuel · LHV), as Fig. 5.2."""
        bsfc = self.bsfc_g_kWh(speed_rad_s, torque_Nm)
        return 3.6e6 / (bsfc * self.params.fuel_lhv_J_g)
