"""A virtual cell on the test bench: PyBaMM runs of protocol steps and current profiles.

:class:`VirtualCell` keeps the electrochemical state between runs, so a measurement procedure
is a sequence of calls, exactly as on a real tester: CC/CV/rest steps through
:meth:`VirtualCell.run_protocol` (PyBaMM experiments) and sampled current profiles through
:meth:`VirtualCell.apply_current` (a direct solve with the current as an interpolant, about an
order of magnitude faster than a PyBaMM drive-cycle step at 100 Hz).

Every run returns the *true* signals (no sensor effects) as a frame with
``time_s, current_A, voltage_V, temperature_degC, ambient_degC, charge_As``: time on the lab
clock, current in nrmm's sign (positive charges the cell), ``charge_As`` the charge put into
the cell since it was created (the integral of the true current, from PyBaMM's state).

Profile sampling: row ``k`` of a profile holds ``current_A[k]`` over the interval of length
``dt_s`` that *ends* at row ``k``'s voltage sample, as a tester logs it. PyBaMM interpolates
the current between its points; ``interpolation="step"`` duplicates the time stamp at each
change so a constant hold keeps its charge exactly (PyBaMM issue #3446; efficient for step
profiles, whose holds are long), ``"linear"`` joins the samples by ramps (fast for 100 Hz
signals) at a charge error reported in ``frame.attrs["charge_error_Ah"]``.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
import pandas as pd

from nrmm.lab.cell import LfpCellConfig, parameter_values, pybamm_model, quiet_pybamm

__all__ = ["VirtualCell", "VoltageLimitError"]

_OUTPUTS = (
    "Voltage [V]",
    "Current [A]",
    "Volume-averaged cell temperature [C]",
    "Ambient temperature [C]",
    "Discharge capacity [A.h]",
)
# Tight enough that the solver keeps the charge of a profile to ~0.01 A·s per minute of 100 Hz
# steps (measured: rtol 1e-4 loses ~0.5 A·s); costs about a quarter of the speed.
RTOL, ATOL = 1e-6, 1e-8


class VoltageLimitError(ValueError):
    """A profile drove the cell past its voltage window; the test bench stopped it."""


class VirtualCell:
    """One virtual cell on the bench.

    Parameters
    ----------
    config
        The cell (default: the 4.4 Ah LFP Cell B of :class:`nrmm.lab.cell.LfpCellConfig`).
    initial_soc
        PyBaMM's stoichiometric SoC of the cell as delivered, before any run.
    ambient_degC
        Chamber temperature at delivery (also the initial cell temperature).
    chunk_s
        Long profiles are solved in pieces of this many simulated seconds (progress and memory).
    """

    def __init__(
        self,
        config: LfpCellConfig | None = None,
        initial_soc: float = 0.5,
        ambient_degC: float = 25.0,
        chunk_s: float = 600.0,
    ) -> None:
        self.config = LfpCellConfig() if config is None else config
        if not 0.0 <= initial_soc <= 1.0:
            raise ValueError(f"initial_soc: expected 0..1, got {initial_soc}")
        if not chunk_s > 0:
            raise ValueError(f"chunk_s: expected a positive duration, got {chunk_s}")
        self.initial_soc = initial_soc
        self.chunk_s = chunk_s
        self.clock_s = 0.0
        self.ambient_degC = float(ambient_degC)
        self._state: Any = None
        with quiet_pybamm():
            self._model = pybamm_model(self.config)
            self._values = parameter_values(self.config, self._model)
        self._values["Ambient temperature [K]"] = self.ambient_degC + 273.15
        self._values["Initial temperature [K]"] = self.ambient_degC + 273.15

    # ----------------------------------------------------------------- protocol steps
    def run_protocol(
        self, steps: Sequence[str], ambient_degC: float | None = None, period_s: float = 1.0
    ) -> pd.DataFrame:
        """Run PyBaMM experiment steps (``"Charge at 1C until 3.6 V"``, ...) at a fixed ambient.

        The frame is sampled every ``period_s``. A step whose termination is never reached
        ends at PyBaMM's own limits; ``frame.attrs["step_charge_As"]`` holds each step's
        charge (our sign).
        """
        import pybamm

        if ambient_degC is not None:
            self.ambient_degC = float(ambient_degC)
        values = self._values.copy()
        values["Ambient temperature [K]"] = self.ambient_degC + 273.15
        experiment = pybamm.Experiment(list(steps), period=f"{period_s} seconds")
        with quiet_pybamm():
            sim = pybamm.Simulation(
                self._model, parameter_values=values, experiment=experiment, solver=_solver()
            )
            if self._state is None:
                solution = sim.solve(initial_soc=self.initial_soc)
            else:
                solution = sim.solve(starting_solution=self._state)
        frames, step_charges = [], []
        for cycle in solution.cycles[-len(experiment.cycles) :]:
            for step in cycle.steps:
                frame = self._frame(step, step.t, self.clock_s + step.t - step.t[0])
                frames.append(frame)
                step_charges.append(float(frame.charge_As.iloc[-1] - frame.charge_As.iloc[0]))
                self.clock_s = float(frame.time_s.iloc[-1])
        self._state = solution.last_state  # the history stays in the frames, not in memory
        out = pd.concat(frames, ignore_index=True).drop_duplicates("time_s", keep="last")
        out = out.reset_index(drop=True)
        out.attrs["step_charge_As"] = step_charges
        return out

    # ----------------------------------------------------------------- current profiles
    def apply_current(
        self,
        current_A: np.ndarray,
        dt_s: float,
        ambient_degC: float | np.ndarray | None = None,
        interpolation: str = "auto",
        progress: bool = False,
    ) -> pd.DataFrame:
        """Apply a sampled current profile (nrmm sign); return the true response, a row per sample.

        Parameters
        ----------
        current_A
            Current samples, held over the interval that ends at each sample.
        dt_s
            Sampling interval of the profile (the lab's is 0.01 s).
        ambient_degC
            Chamber temperature: a constant, or one value per sample (linear in between).
        interpolation
            ``"step"``, ``"linear"`` or ``"auto"`` (step when the current changes at fewer
            than 2 % of the samples).
        progress
            Show a progress bar over the chunks on standard error.

        Raises
        ------
        VoltageLimitError
            When the cell leaves its voltage window (the frame up to there is in ``.partial``).
        """
        current = np.asarray(current_A, dtype=float)
        if current.ndim != 1 or current.size < 2:
            raise ValueError(
                f"current_A: expected a 1-D profile of >= 2 samples, got {current.shape}"
            )
        if not np.isfinite(current).all():
            raise ValueError("current_A: expected finite values, got NaN or inf")
        if not dt_s > 0:
            raise ValueError(f"dt_s: expected a positive interval, got {dt_s}")
        ambient = self._ambient_profile(ambient_degC, current.size)
        mode = _choose_interpolation(current, interpolation)
        per_chunk = max(2, round(self.chunk_s / dt_s))
        frames = []
        starts = range(0, current.size, per_chunk)
        for start in _progress(starts, progress, "lab"):
            stop = min(start + per_chunk, current.size)
            frame = self._apply_chunk(current[start:stop], ambient[start:stop], dt_s, mode)
            frames.append(frame)
            if frame.attrs.get("stopped"):
                partial = pd.concat(frames, ignore_index=True)
                err = VoltageLimitError(frame.attrs["stopped"])
                err.partial = partial  # type: ignore[attr-defined]
                raise err
        out = pd.concat(frames, ignore_index=True)
        out.attrs["interpolation"] = mode
        out.attrs["charge_error_Ah"] = _charge_error_Ah(out, current, dt_s)
        return out

    def _apply_chunk(
        self, current: np.ndarray, ambient: np.ndarray, dt_s: float, mode: str
    ) -> pd.DataFrame:
        import pybamm

        tau = dt_s * np.arange(1, current.size + 1)  # sample k at the end of its interval
        t_points, i_points = _current_points(current, dt_s, mode)
        values = self._values.copy()
        values["Current function [A]"] = pybamm.Interpolant(
            t_points, -i_points, pybamm.t, interpolator="linear"
        )
        values["Ambient temperature [K]"] = _ambient_function(tau, ambient)
        with quiet_pybamm():
            model = self._model.new_copy()
            if self._state is not None:
                model.set_initial_conditions_from(self._state)
            sim = pybamm.Simulation(model, parameter_values=values, solver=_solver())
            kwargs = {} if self._state is not None else {"initial_soc": self.initial_soc}
            # the solver stops at every break of the current, so it never integrates across one
            t_stops = np.unique(np.concatenate([[0.0], t_points, [tau[-1]]]))
            if mode == "linear":
                t_stops = np.array([0.0, tau[-1]])
            solution = sim.solve(t_eval=t_stops, t_interp=np.concatenate([[0.0], tau]), **kwargs)
        reached = solution.t[-1]
        n_done = int(np.searchsorted(tau, reached + 1e-9))
        frame = self._frame(solution, tau[:n_done], self.clock_s + tau[:n_done])
        frame["current_A"] = current[:n_done]  # the commanded (held) current, exact
        self.clock_s += float(tau[n_done - 1]) if n_done else 0.0
        self._state = solution.last_state
        self.ambient_degC = float(ambient[max(n_done - 1, 0)])
        if n_done < current.size:
            frame.attrs["stopped"] = (
                f"voltage limit reached after {reached:.2f} s of a {tau[-1]:.2f} s profile chunk "
                f"(V = {float(solution['Voltage [V]'].entries[-1]):.3f} V): the profile exceeds "
                "the cell's capability at this state"
            )
        return frame

    # ----------------------------------------------------------------- helpers
    def _frame(self, solution: Any, t: np.ndarray, time_s: np.ndarray) -> pd.DataFrame:
        """The true signals of ``solution`` at its times ``t``, labelled with lab ``time_s``."""
        values = {name: np.asarray(solution[name](np.asarray(t)), dtype=float) for name in _OUTPUTS}
        return pd.DataFrame(
            {
                "time_s": np.asarray(time_s, dtype=float),
                "current_A": -values["Current [A]"],
                "voltage_V": values["Voltage [V]"],
                "temperature_degC": values["Volume-averaged cell temperature [C]"],
                "ambient_degC": values["Ambient temperature [C]"],
                "charge_As": -3600.0 * values["Discharge capacity [A.h]"],
            }
        )

    def _ambient_profile(self, ambient_degC: float | np.ndarray | None, n: int) -> np.ndarray:
        if ambient_degC is None:
            return np.full(n, self.ambient_degC)
        ambient = np.broadcast_to(np.asarray(ambient_degC, dtype=float), (n,)).copy()
        if not np.isfinite(ambient).all() or ambient.min() < -40 or ambient.max() > 80:
            raise ValueError("ambient_degC: expected finite chamber temperatures in -40..80 degC")
        return ambient


def _choose_interpolation(current: np.ndarray, interpolation: str) -> str:
    if interpolation not in ("auto", "step", "linear"):
        raise ValueError(
            f"interpolation: expected 'auto', 'step' or 'linear', got {interpolation!r}"
        )
    if interpolation != "auto":
        return interpolation
    changes = np.count_nonzero(np.diff(current))
    return "step" if changes < 0.02 * current.size else "linear"


def _current_points(current: np.ndarray, dt_s: float, mode: str) -> tuple[np.ndarray, np.ndarray]:
    """Interpolation points of the held profile on the chunk's time axis starting at 0."""
    n = current.size
    if mode == "linear":
        return dt_s * np.arange(n + 1), np.concatenate([[current[0]], current])
    # step: sample k holds over (k dt, (k+1) dt]. A change at boundary k dt gets two points a
    # microsecond after it, so the sample at the boundary still sees the old level (a solver
    # output exactly at a break is evaluated on its right side).
    change = np.flatnonzero(np.diff(current)) + 1  # first sample of each new level
    shift = 1e-6 * dt_s
    t_points = [0.0]
    i_points = [current[0]]
    for k in change:
        t_points += [k * dt_s + shift, k * dt_s + shift]
        i_points += [current[k - 1], current[k]]
    t_points.append(n * dt_s + shift)
    i_points.append(current[-1])
    return np.asarray(t_points), np.asarray(i_points)


def _ambient_function(tau: np.ndarray, ambient: np.ndarray) -> Any:
    import pybamm

    if np.all(ambient == ambient[0]):
        return float(ambient[0]) + 273.15
    t_points = np.concatenate([[0.0], tau])
    kelvin = np.concatenate([[ambient[0]], ambient]) + 273.15

    def temperature(y: Any, z: Any, t: Any) -> Any:
        return pybamm.Interpolant(t_points, kelvin, t, interpolator="linear")

    return temperature


def _charge_error_Ah(frame: pd.DataFrame, current: np.ndarray, dt_s: float) -> float:
    held = float(np.sum(current[: len(frame)]) * dt_s)
    simulated = float(frame.charge_As.iloc[-1] - frame.charge_As.iloc[0]) + current[0] * dt_s
    return abs(simulated - held) / 3600.0


def _solver() -> Any:
    import pybamm

    return pybamm.IDAKLUSolver(rtol=RTOL, atol=ATOL, output_variables=list(_OUTPUTS))


def _progress(iterable: range, enabled: bool, label: str) -> Any:
    if not enabled or len(iterable) < 2:
        return iterable
    from tqdm import tqdm

    return tqdm(iterable, desc=label, unit="chunk", leave=False)
