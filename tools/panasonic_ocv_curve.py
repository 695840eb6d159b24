"""Write the Panasonic 18650PF OCV curve the ``panasonic18650pf`` preset ships
(``src/nrmm/data/cells/panasonic18650pf_c20_ocv.csv``): the mean of the 25 °C C/20 test's
discharge and charge branches (:func:`nrmm.signals.c20_ocv_branches`) at SoC 0, 0.01, ..., 1,
from the measured data beside the repository. ::

    python tools/panasonic_ocv_curve.py [--out FILE]

``tests/battery/test_ocv_curve.py`` checks that the shipped file is what this writes.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "experiments"))

from _lmn_panasonic_data import c20_ocv_curve  # noqa: E402

from nrmm.battery.models.ocv_curve import PANASONIC_OCV_CURVE_FILE, write_ocv_curve  # noqa: E402


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=PANASONIC_OCV_CURVE_FILE)
    args = parser.parse_args()
    write_ocv_curve(args.out, c20_ocv_curve(), source=PANASONIC_OCV_SOURCE)
    print(f"wrote {args.out}")
    return 0


PANASONIC_OCV_SOURCE = (
    "Panasonic 18650PF (Kollmeyer 2018, doi:10.17632/wykht8y7tg.1), "
    "25degC/C20 OCV and 1C discharge tests_start_of_tests/"
    "05-08-17_13.26 C20 OCV Test_C20_25dC.mat: "
    "mean of the C/20 discharge and charge branches, SoC counted from full with the "
    "offset-corrected current; written by python tools/panasonic_ocv_curve.py"
)

if __name__ == "__main__":
    raise SystemExit(main())
