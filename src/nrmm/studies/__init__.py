"""Studies at scale: tuning, sizing and Pareto sweeps, one Dask task per closed-loop run.

* ``load_study``: a study file (TOML) -> a checked :class:`StudySpec`
* ``parse_study``: the same from a mapping (the TOML's content)
* ``StudySpec``: cycles, strategies and parameter sets of a study; ``runs()`` lists them
* ``RunSpec``: one run: cycle, strategy, parameters by path, repetitions, ``run_id``
* ``run_study``: run a study into a folder (local Dask cluster, an address, or serial)
* ``StudyOutcome``: runs done, skipped and failed, and the results table's path
* ``read_rows``: the finished rows of a study folder
* ``run_one``: one run -> its summary row (fuel g, emissions g, mean speed rpm, ...)
* ``soc_corrected_fuel_g``: fuel at equal SoC, ``fuel − λ ΔSoC`` (g; λ in g per unit SoC)
* ``pareto_mask``: the non-dominated rows of a table (all objectives minimised)

>>> from nrmm.studies import parse_study
>>> spec = parse_study(
...     {"study": {"strategies": ["hybrid-rule", "ecms"]},
...      "cycle": [{"type": "v", "duration_s": 20, "seeds": [1]}],
...      "grid": {"strategy.ecms.s0": [2.4, 2.6]}},
...     source="example")
>>> for run in spec.runs():
...     print(run.strategy, run.parameters)
hybrid-rule {}
ecms {'strategy.ecms.s0': 2.4}
ecms {'strategy.ecms.s0': 2.6}

``nrmm sweep STUDY.toml --out DIR`` runs a study file (:func:`load_study`) with
:func:`run_study`; ``nrmm report DIR`` draws its Pareto fronts.
"""

from nrmm.studies.execute import StudyOutcome, read_rows, run_study
from nrmm.studies.pareto import pareto_mask
from nrmm.studies.runner import run_one, soc_corrected_fuel_g
from nrmm.studies.spec import RunSpec, StudySpec, load_study, parse_study

__all__ = [
    "RunSpec",
    "StudyOutcome",
    "StudySpec",
    "load_study",
    "pareto_mask",
    "parse_study",
    "read_rows",
    "run_one",
    "run_study",
    "soc_corrected_fuel_g",
]
