"""Regenerate the committed excerpts of the Panasonic 18650PF data from ../shared.

Run from the project root: ``python tests/data/panasonic-18650pf/make_excerpts.py``.
Each excerpt keeps the struct ``meas`` and all its fields, cut to a row range, so the reader
is tested on the real file format.
"""

from pathlib import Path

import numpy as np
from scipy.io import loadmat, savemat

SHARED = Path(__file__).resolve().parents[4] / "shared" / "data" / "cells" / "panasonic-18650pf"
HERE = Path(__file__).resolve().parent

# (source file under SHARED, first row, stop row, excerpt name)
EXCERPTS = [
    ("25degC/Drive cycles/03-21-17_16.27 25degC_NN_Pan18650PF.mat", 0, 12000, "25degC_NN_head.mat"),
    (
        "25degC/Drive cycles/03-18-17_02.17 25degC_Cycle_1_Pan18650PF.mat",
        37500,
        41500,
        "25degC_Cycle_1_pause.mat",
    ),
    (
        "25degC/C20 OCV and 1C discharge tests_start_of_tests/"
        "05-08-17_13.26 C20 OCV Test_C20_25dC.mat",
        0,
        None,
        "25degC_C20_OCV.mat",
    ),
    (
        "0degC/Drive cycles/06-02-17_10.43 0degC_HWFET_Pan18650PF.mat",
        0,
        3000,
        "0degC_HWFET_head.mat",
    ),
]


def main() -> None:
    for source, start, stop, name in EXCERPTS:
        meas = loadmat(SHARED / source, squeeze_me=True, struct_as_record=False)["meas"]
        cut = {f: np.atleast_1d(getattr(meas, f))[start:stop] for f in meas._fieldnames}
        cut["TimeStamp"] = np.array(cut["TimeStamp"], dtype=object)
        savemat(HERE / name, {"meas": cut}, do_compression=True)
        print(name, len(cut["Time"]))


if __name__ == "__main__":
    main()
