"""Layer 1: data-based battery cell models (section 2.2 of the dissertation).

Modules (each one concept):

* :mod:`nrmm.battery.features` — model inputs from a measurement table: coulomb-counted SoC
  (eq. 2.33 with the coulombic efficiency of eq. 4.19), relaxation input (eq. 2.7) and its time
  constant, hysteresis state;
* :mod:`nrmm.battery.validity` — normalised Gaussian validity functions (eq. 2.4-2.6);
* :mod:`nrmm.battery.recursion` — the fast solver of the linear time-varying output recursion;
* :mod:`nrmm.battery.lmn` — the local model network (eq. 2.1-2.3): ``simulate`` and ``predict``;
* :mod:`nrmm.battery.lolimot` — LOLIMOT construction with prepartitions and forbidden splits;
* :mod:`nrmm.battery.structures` — LMN structures: Γ1..Γ5 (Tables 3.1, 3.2) and presets;
* :mod:`nrmm.battery.cell` — :class:`LmnCellModel`: measurement tables -> fitted cell model;
* :mod:`nrmm.battery.interpret` — R_int and V0 lookup tables (section 2.4, Fig. 2.8);
* :mod:`nrmm.battery.ecm` — the 2-RC equivalent-circuit baseline ``ecm2rc``;
* :mod:`nrmm.battery.model_io` — versioned JSON save/load (never pickle);
* :mod:`nrmm.battery.doe`, :mod:`nrmm.battery.doe_optimizer`, :mod:`nrmm.battery.doe_constraints`
  — optimal model-based design of experiments (section 2.3, eq. 2.9-2.23);
* :mod:`nrmm.battery.thermal` — the lumped thermal model (eq. 2.24) and its identification;
* :mod:`nrmm.battery.module_models` — module models Σ1..Σ4 (eq. 2.25-2.30);
* :mod:`nrmm.battery.coulomb` — coulomb counting with sensor offset and gain (eq. 2.32-2.33);
* :mod:`nrmm.battery.fuzzy_observer` — the LMN fuzzy observer (eq. 2.34-2.46);
* :mod:`nrmm.battery.ekf` — the extended Kalman filter on ``ecm2rc`` (comparison estimator);
* :mod:`nrmm.battery.soc_runs` — estimators over the records of a file, and their errors.

The package namespace is import-light: import from the submodules.
"""

__all__: list[str] = []
