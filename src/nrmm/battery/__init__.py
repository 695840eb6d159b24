"""Layer 1: data-based battery cell models, their design of experiments and SoC estimation.

Sub-packages (each module one concept):

* :mod:`nrmm.battery.models` — local model networks built by LOLIMOT (eq. 2.1-2.7), the cell
  model fitted from measurement tables, R_int / V0 lookup tables (section 2.4), the 2-RC
  baseline ``ecm2rc``, the thermal model (eq. 2.24), module models Σ1..Σ4 (eq. 2.25-2.30) and
  versioned JSON model files;
* :mod:`nrmm.battery.doe` — optimal model-based design of experiments (section 2.3,
  eq. 2.9-2.23);
* :mod:`nrmm.battery.estimation` — the LMN fuzzy observer (eq. 2.34-2.46), the EKF on ``ecm2rc``,
  coulomb counting (eq. 2.32-2.33) and estimator runs over the records of a file.

The package namespace is import-light: import from the submodules.
"""

__all__: list[str] = []
