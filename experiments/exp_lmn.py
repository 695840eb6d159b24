"""Experiment: LMN battery cell models on the real Panasonic cell and the virtual cell.

Stages (each cached as JSON under ``results/experiments/lmn/``; rerun a stage with ``--force``):

* ``panasonic`` (``_lmn_panasonic.py``): Panasonic 18650PF (NCA) drive cycles and HPPC pulse
  tests at 25, 10, 0 °C, 0.1 s. Settings are checked on two folds of the training data only
  (``_lmn_panasonic_selection.py``: a candidate must win on both); the chosen model and the
  ``ecm2rc`` baselines are then trained on all of it and validated on HWFET (``HWFTa`` at
  25 °C) and NN at each temperature: NRMSE and max absolute error per file, a figure of
  measured vs LMN vs ECM voltage on one validation file, and the results page
  ``cell-models``. ``--part selection|lmn|ecm`` computes one cached part alone.
* ``lab`` (``_lmn_lab.py``): Table 3.3 analog. Γ3, Γ4, Γ5, ``gamma5-bv`` (Γ5 with the asinh
  overpotential term), ``gamma5-lowpass`` (Γ5's partition, local equivalent circuits) and
  ``ecm2rc`` trained on the lab's high-dynamic random excitation at the ten temperatures
  12.5..35 °C (2000 s each, 2·10⁶ samples in all), validated on the temperature validation
  signal and the SoC validation signals at 20, 25, 30 °C; NRMSE per model and signal; each
  LMN's extracted V0 against the cell's true OCV; a figure.

Writes ``results/experiments/lmn/*.json``, ``lmn.md``, plots and the results pages
``docs/results/cell-models.md`` (Panasonic) and ``docs/results/cell-models-lab.md`` (virtual cell).
Run: ``python experiments/exp_lmn.py [--stage panasonic|lab|all] [--force]``.
"""

from __future__ import annotations

import argparse
import os
from pathlib import Path
from typing import Any

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")  # 2 shared cores: threaded BLAS only spins

from _cache import commits_of
from _lmn_lab import lab_markdown, stage_lab
from _lmn_panasonic import OUT, PANASONIC, stage_panasonic
from _lmn_panasonic_report import panasonic_markdown
from _results import write_results_page


def markdown(pan: dict[str, Any] | None, lab: dict[str, Any] | None) -> str:
    lines: list[str] = []
    if pan is not None:
        lines += panasonic_markdown(pan)
    if lab is not None:
        lines += ["", *lab_markdown(lab)]
    return "\n".join(lines) + "\n"


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--stage", choices=("panasonic", "lab", "all"), default="all")
    parser.add_argument("--force", action="store_true")
    parser.add_argument(
        "--part",
        choices=("all", "selection", "lmn", "ecm"),
        default="all",
        help="panasonic: compute (and cache) only one part, e.g. to run them in parallel",
    )
    args = parser.parse_args()
    pan = lab = None
    if args.stage in ("panasonic", "all"):
        if PANASONIC.exists():
            pan = stage_panasonic(args.force, args.part)
            if args.part != "all":
                return 0
        else:
            print(f"skipped: Panasonic data not present at {PANASONIC}")
    if args.stage in ("lab", "all"):
        lab = stage_lab(args.force)
    text = markdown(pan, lab)
    (OUT / "lmn.md").write_text(text)
    if pan is not None:
        write_results_page(
            "cell-models",
            "Battery cell models: LMN vs the 2-RC equivalent circuit",
            "\n".join(panasonic_markdown(pan)),
            "python experiments/exp_lmn.py --stage panasonic",
            [Path(pan["figure"])],
            computed_at=commits_of(pan),
        )
    if lab is not None:
        write_results_page(
            "cell-models-lab",
            "Battery cell models on the virtual LFP cell (Table 3.3 analog)",
            "\n".join(lab_markdown(lab)),
            "python experiments/exp_lmn.py --stage lab",
            [Path(lab["figure"])],
            computed_at=commits_of(lab),
        )
    print(text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
