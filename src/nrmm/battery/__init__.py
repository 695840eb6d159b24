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
* :mod:`nrmm.battery.model_io` — versioned JSON save/load (never pickle).

The package namespace is import-light: import from the submodules.
"""

__all__: list[str] = []
