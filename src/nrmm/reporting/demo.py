"""``nrmm demo``: the main job end to end on the shipped defaults, as a report folder.

1. The virtual lab: the capacity check of the 4.4 Ah LFP cell (cached after the first run) and
   two minutes of the SoC validation signal at 25 °C through the procedure of section 3.1.1.
2. The machine: the conventional wheel loader on reference cycle 1, operating points on the
   BSFC map and its fuel and emissions.

Everything lands in one folder: PNG figures, the measurement table, ``summary.json`` and an
``index.html`` that shows them together.
"""

from __future__ import annotations

import html
import json
import os
from pathlib import Path
from typing import Any

__all__ = ["run_demo_report"]


def run_demo_report(
    out: str | os.PathLike[str], lab_seconds: float = 120.0, config: Any = None
) -> dict[str, Any]:
    """Run the demo into the folder ``out``; return its summary (also written as JSON).

    ``config`` is the machine (a :class:`~nrmm.powertrain.PowertrainConfig`, e.g. from a
    machine file); default the shipped wheel loader.
    """
    folder = Path(out)
    folder.mkdir(parents=True, exist_ok=True)
    lab = _lab_part(folder, lab_seconds)
    machine = _machine_part(folder, config)
    summary = {"report": str(folder / "index.html"), "lab": lab, "machine": machine}
    (folder / "summary.json").write_text(json.dumps(summary, indent=2, sort_keys=True) + "\n")
    (folder / "index.html").write_text(_html(summary))
    return summary


def _lab_part(folder: Path, seconds: float) -> dict[str, Any]:
    from nrmm.lab import run_signal
    from nrmm.reporting.lab_plots import plot_measurement
    from nrmm.signals import summarize
    from nrmm.signals.io import write_parquet

    table = run_signal("soc-validation", temperature_degC=25.0, duration_s=seconds, progress=True)
    write_parquet(table, folder / "lab_soc_validation.parquet")
    plot_measurement(
        table,
        folder / "lab_soc_validation.png",
        title="Virtual 4.4 Ah LFP cell: SoC validation signal at 25 °C",
    )
    summary = summarize(table)
    return {
        "signal": "soc-validation",
        "duration_s": summary["duration_s"],
        "capacity_Ah": table.attrs["capacity_Ah"],
        "voltage_range_V": summary["ranges"]["voltage_V"],
        "current_range_A": summary["ranges"]["current_A"],
        "soc_span": summary["soc_span"],
        "temperature_rise_K": table.attrs["temperature_rise_K"],
        "figure": "lab_soc_validation.png",
    }


def _machine_part(folder: Path, config: Any = None) -> dict[str, Any]:
    from nrmm.cycles import reference_cycle
    from nrmm.powertrain import ConventionalPlant
    from nrmm.reporting.plant_plots import plot_bsfc_operating_points
    from nrmm.simulation import ConventionalStrategy, simulate

    plant = ConventionalPlant(config)
    result = simulate(reference_cycle("reference-1"), ConventionalStrategy(), plant)
    plot_bsfc_operating_points(
        plant.engine, {"conventional, reference-1": result.table}, folder / "machine_bsfc.png"
    )
    keys = (
        "fuel_g",
        "fuel_l",
        "co_g",
        "hc_g",
        "nox_g",
        "soot_g",
        "mean_speed_rpm",
        "mean_load_power_W",
        "stalled",
        "realtime_factor",
    )
    return {
        "cycle": "reference-1",
        "strategy": "conventional",
        **{k: result.summary[k] for k in keys if k in result.summary},
        "figure": "machine_bsfc.png",
    }


def _html(summary: dict[str, Any]) -> str:
    def rows(part: dict[str, Any]) -> str:
        return "\n".join(
            f"<tr><td>{html.escape(k)}</td><td>{html.escape(_fmt(v))}</td></tr>"
            for k, v in part.items()
            if k != "figure"
        )

    lab, machine = summary["lab"], summary["machine"]
    return f"""<!doctype html>
<html><head><meta charset="utf-8"><title>nrmm demo</title>
<style>body{{font-family:sans-serif;max-width:1000px;margin:2em auto}}
td{{padding:2px 12px}} img{{max-width:100%}}</style></head><body>
<h1>nrmm demo</h1>
<h2>Virtual LFP cell on the test bench</h2>
<img src="{lab["figure"]}" alt="lab measurement"><table>{rows(lab)}</table>
<h2>Conventional wheel loader on reference cycle 1</h2>
<img src="{machine["figure"]}" alt="BSFC operating points"><table>{rows(machine)}</table>
</body></html>
"""


def _fmt(value: Any) -> str:
    if isinstance(value, float):
        return f"{value:.4g}"
    if isinstance(value, list):
        return " .. ".join(_fmt(v) for v in value)
    return str(value)
