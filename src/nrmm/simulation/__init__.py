"""Closed-loop runs: plant + energy manager at 10 ms, results tables and summaries.

* ``simulate``: a duty cycle, a :class:`Strategy` and a plant -> :class:`SimulationResult`
* ``SimulationResult``: ``table`` (one row per 10 ms: rad/s, N·m, SoC, A, V, °C, g/s),
  ``summary`` (per cycle: fuel g and l, emissions g, ΔSoC, rpm, kW) and ``per_repetition``
* ``Strategy``: the energy-manager base class (set-points in N·m)
* ``Observation``: what a strategy measures each step (SI, current positive charging)
* ``CycleInput``: one duty-cycle row (s, W, accelerator 0-1, m/s)
* ``ConventionalStrategy``: the engine's ECU speed governor (the conventional baseline)
* ``repeat_cycle``: a cycle n times back to back, time continuing (s)
* ``FaultPlan``, ``FaultEpisodes``, ``load_fault_plan``: a seeded plan of faults to inject into
  the loop (``simulate(..., faults=plan)``); every step is guarded, flagged and counted;
  ``default_fault_plan``: every kind a few times an hour (the soak's plan)
* ``RepetitionRecord``: a finished repetition, handed to ``on_repetition`` as it finishes and
  taken back as ``finished`` to resume a run

Build hybrid strategies by name with :func:`nrmm.control.make_strategy`:

>>> from nrmm.control import make_strategy
>>> from nrmm.cycles import reference_cycle
>>> from nrmm.powertrain import ConventionalPlant
>>> from nrmm.simulation import simulate
>>> cycle = reference_cycle(1).iloc[:500]  # the first 5 s
>>> result = simulate(cycle, make_strategy("conventional"), ConventionalPlant())
>>> len(result.table), result.summary["strategy"], result.summary["stalled"]
(500, 'conventional', False)
>>> bool(result.summary["fuel_g"] > 0)  # g per cycle
True
"""

from nrmm.control.base import CycleInput, Observation, Strategy
from nrmm.control.strategies.conventional import ConventionalStrategy
from nrmm.simulation.faults import FaultEpisodes, FaultPlan, default_fault_plan, load_fault_plan
from nrmm.simulation.results import SimulationResult
from nrmm.simulation.runner import RepetitionRecord, repeat_cycle, simulate

__all__ = [
    "ConventionalStrategy",
    "CycleInput",
    "FaultEpisodes",
    "FaultPlan",
    "Observation",
    "RepetitionRecord",
    "SimulationResult",
    "Strategy",
    "default_fault_plan",
    "load_fault_plan",
    "repeat_cycle",
    "simulate",
]
