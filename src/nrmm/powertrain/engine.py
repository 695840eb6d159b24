"""Diesel engine: torque limits, first-order torque lag (eq. 4.5), fuel and emission maps.

The 290 kW engine of section 5.1 is built from the maps of the 205.7 kW Caterpillar 3126E
(``nrmm/data/engine``, see its NOTICE.md) by torque scaling with k = 290/205.7: the rated engine
delivers k times the source torque at the same speed with the same brake-specific fuel consumption,
so every flow map is scaled as ``m_dot(ω, T) = k · m_dot_src(ω, T / k)``. The rated engine is then
limited to P_ice,max = 215 kW (Table 5.1): ``T_max(ω) = min(k · T_max,src(ω), P_ice,max / ω)``.

Treatments of the data, each an explicit, documented choice:

* **Low-load emissions.** The source maps are fitted to 13-mode points at 25-100 % load and
  extrapolated below, where HC and NOx per kWh explode. Below ``low_load_fraction`` (25 %) of the
  full-load torque, the emission index (g pollutant per g fuel) is bounded at each speed by the
  largest index the map shows in the measured region (>= 25 % load) at that speed.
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
.. [110] T. Nüesch, M. Wang, P. Isenegger, C. H. Onder, R. Steiner, P. Macri-Lassus,
   L. Guzzella, "Optimal energy management for a diesel hybrid electric vehicle considering
   transient PM and quasi-static NOx emissions", Control Engineering Practice 29, 2014.
"""

from __future__ import annotations

import math

import numpy as np

from nrmm.powertrain.maps import Curve, GridMap, read_package_csv
from nrmm.powertrain.parameters import EngineParameters

__all__ = ["EMISSION_SPECIES", "Engine"]

EMISSION_SPECIES = ("fuel", "co", "hc", "nox", "soot")
_PM_GRID = (41, 21)  # normalised (speed, load) resampling of the small engine's PM index


def _bounded_low_load(
    fuel: np.ndarray, emission: np.ndarray, load: np.ndarray, low_load_fraction: float
) -> np.ndarray:
    """Bound the emission index below ``low_load_fraction`` by the measured region's maximum."""
    index = np.where(fuel > 0, np.maximum(emission, 0.0) / np.maximum(fuel, 1e-12), 0.0)
    measured = load >= low_load_fraction
    cap = np.where(measured, index, -np.inf).max(axis=1, keepdims=True)
    cap = np.where(np.isfinite(cap), cap, index.max(axis=1, keepdims=True))
    bounded = np.where(measured, index, np.minimum(index, cap))
    return bounded * fuel


class Engine:
    """The rated-then-limited diesel engine of Table 5.1 on the Caterpillar 3126E maps.

    Parameters
    ----------
    params : EngineParameters, optional
        Rating, power limit, time constant, stall speed and soot transient gain.

    Attributes
    ----------
    torque_scale : float
        k = rated / source power.
    fuel_map, co_map, hc_map, nox_map : GridMap
        Scaled flows in g/s over (speed rad/s, torque N·m), low-load emissions bounded.
    pm_index_map : GridMap
        Quasi-static PM per gram of fuel over (speed fraction, load fraction).
    """

    def __init__(self, params: EngineParameters | None = None) -> None:
        self.params = params if params is not None else EngineParameters()
        k = self.params.torque_scale
        self.torque_scale = k
        limits = read_package_csv("engine", "cat3126e_limits.csv")
        speed = limits["speed_rad_s"].to_numpy(float)
        self.full_load_curve = Curve(speed, k * limits["max_torque_Nm"].to_numpy(float))
        self.motoring_curve = Curve(speed, k * limits["closed_throttle_torque_Nm"].to_numpy(float))
        self.speed_range_rad_s = (float(speed[0]), float(speed[-1]))
        self._build_flow_maps(k)
        self._build_pm_index()

    # -- construction -------------------------------------------------------------------------
    def _build_flow_maps(self, k: float) -> None:
        table = read_package_csv("engine", "cat3126e_maps.csv")
        maps = {
            name: GridMap.from_long_table(table, "speed_rad_s", "torque_Nm", f"{name}_g_s")
            for name in ("fuel", "hc", "co", "nox")
        }
        speed, torque_src = maps["fuel"].x, maps["fuel"].y
        fuel = np.maximum(maps["fuel"].z, 0.0)
        full_src = self.full_load_curve(speed)[:, None] / k
        load = torque_src[None, :] / full_src
        self.raw_maps = {name: GridMap(speed, k * torque_src, k * m.z) for name, m in maps.items()}
        self.fuel_map = GridMap(speed, k * torque_src, k * fuel)
        frac = self.params.low_load_fraction
        self.hc_map = GridMap(
            speed, k * torque_src, k * _bounded_low_load(fuel, maps["hc"].z, load, frac)
        )
        self.co_map = GridMap(
            speed, k * torque_src, k * _bounded_low_load(fuel, maps["co"].z, load, frac)
        )
        self.nox_map = GridMap(
            speed, k * torque_src, k * _bounded_low_load(fuel, maps["nox"].z, load, frac)
        )

    def _build_pm_index(self) -> None:
        table = read_package_csv("engine", "vw19tdi_maps.csv")
        limits = read_package_csv("engine", "vw19tdi_limits.csv")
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
        """``(T_min, T_max)`` at one speed, for the time-step loop."""
        t_max = self.full_load_curve.scalar(speed_rad_s)
        p_lim = self.params.max_power_W / max(speed_rad_s, 1e-9)
        return self.motoring_curve.scalar(speed_rad_s), (t_max if t_max < p_lim else p_lim)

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
