"""Experiment: the OCV an LMN extracts (its local biases, section 2.4) vs the true OCV.

    python experiments/exp_ocv.py    # needs results/experiments/lmn/lab_gamma5.json
                                     # (python experiments/exp_lmn.py --stage lab)

The virtual cell's true OCV comes from its electrochemistry (:func:`nrmm.lab.true_ocv`, per
hysteresis branch); the LMN's V0 tables from :func:`nrmm.battery.models.interpret.lookup_tables`.
Writes results/experiments/ocv.{json,md}.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np

OUT = Path("results/experiments")
MODEL = OUT / "lmn" / "lab_gamma5.json"
TEMPERATURES = (15.0, 25.0, 35.0)


def main() -> int:
    from nrmm.battery.models.interpret import lookup_tables
    from nrmm.battery.models.io import load_model
    from nrmm.lab import true_ocv
    from nrmm.lab.runs import cached_capacity_check

    if not MODEL.exists():
        print(f"missing {MODEL}: run python experiments/exp_lmn.py --stage lab first")
        return 1
    capacity = cached_capacity_check().capacity_Ah
    soc = np.arange(0.1, 0.91, 0.1)
    tables = lookup_tables(load_model(MODEL), soc_grid=soc, temperature_grid_degC=TEMPERATURES)
    rows = []
    for branch, key in (("discharge", "v0_discharge_V"), ("charge", "v0_charge_V"), (None, "v0_V")):
        truth = true_ocv(soc, capacity, branch)
        extracted = np.asarray(tables[key])
        for j, temperature in enumerate(TEMPERATURES):
            error_mV = 1e3 * (extracted[:, j] - truth)
            rows.append(
                {
                    "branch": branch or "mean",
                    "temperature_degC": temperature,
                    "error_mV": error_mV.tolist(),
                    "mean_abs_mV": float(np.mean(np.abs(error_mV))),
                    "max_abs_mV": float(np.max(np.abs(error_mV))),
                }
            )
    result = {
        "capacity_Ah": capacity,
        "soc": soc.tolist(),
        "rows": rows,
        "true_ocv_V": true_ocv(soc, capacity).tolist(),
    }
    OUT.mkdir(parents=True, exist_ok=True)
    (OUT / "ocv.json").write_text(json.dumps(result, indent=2))
    header = (
        "| branch | T °C | " + " | ".join(f"SoC {s:.1f}" for s in soc) + " | mean abs | max abs |"
    )
    lines = [
        "Error of the Γ5 V0 table against the true OCV, mV (extracted − true)",
        "",
        header,
        "|---" * (len(soc) + 4) + "|",
    ]
    for r in rows:
        lines.append(
            f"| {r['branch']} | {r['temperature_degC']:g} | "
            + " | ".join(f"{e:+.0f}" for e in r["error_mV"])
            + f" | {r['mean_abs_mV']:.0f} | {r['max_abs_mV']:.0f} |"
        )
    lines += [
        "",
        "True OCV (mean of the branches), V: "
        + ", ".join(f"{v:.4f}" for v in result["true_ocv_V"]),
    ]
    (OUT / "ocv.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    sys.exit(main())
