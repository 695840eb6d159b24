"""Studies at scale: tuning, sizing and Pareto sweeps, one Dask task per closed-loop run.

>>> from nrmm.studies import parse_study
>>> spec = parse_study(
...     {"study": {"strategies": ["hybrid-rule", "ecms"]},
...      "cycle": [{"type": "v", "duration_s": 20, "seeds": [1]}],
...      "grid": {"strategy.ecms.s0": [2.4, 2.6]}},
...     source="example")
>>> [(r.strategy, r.parameters) for r in spec.runs()]
[('hybrid-rule', {}), ('ecms', {'strategy.ecms.s0': 2.4}), ('ecms', {'strategy.ecms.s0': 2.6})]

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
