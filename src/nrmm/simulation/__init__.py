"""Closed-loop runs: plant + energy manager at 10 ms, results tables and summaries."""

from nrmm.control.base import CycleInput, Observation, Strategy
from nrmm.control.strategies.conventional import ConventionalStrategy, governor_step
from nrmm.simulation.results import SimulationResult, summarize, summarize_repetitions
from nrmm.simulation.runner import repeat_cycle, simulate

__all__ = [
    "ConventionalStrategy",
    "CycleInput",
    "Observation",
    "SimulationResult",
    "Strategy",
    "governor_step",
    "repeat_cycle",
    "simulate",
    "summarize",
    "summarize_repetitions",
]
