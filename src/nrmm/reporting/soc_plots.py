"""SoC estimation plots: estimates against the reference, and their error (Fig. 3.20-3.23 style).

matplotlib is imported inside the functions, so importing this module stays cheap.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["plot_soc_runs"]


def plot_soc_runs(
    panels: Sequence[Mapping[str, Any]],
    path: str | Path | None = None,
    band: float = 0.02,
) -> Any:
    """One panel pair per entry: SoC estimates with the reference, and their errors in %.

    Each panel is a mapping with ``title``, ``time_s`` and ``soc_reference`` (arrays) and
    ``estimates``: ``{label: soc array}``. The error axis shows the ``±band`` lines.
    Returns the :class:`matplotlib.figure.Figure` (written to ``path`` if given).
    """
    from matplotlib.figure import Figure

    if not panels:
        raise ValueError("plot_soc_runs: expected at least one panel, got none")
    fig = Figure(figsize=(10, 3.4 * len(panels)), layout="constrained")
    axes = fig.subplots(2 * len(panels), 1, squeeze=False, height_ratios=[2, 1] * len(panels))
    for n, panel in enumerate(panels):
        t = np.asarray(panel["time_s"], float) / 3600.0
        ref = np.asarray(panel["soc_reference"], float)
        ax_s, ax_e = axes[2 * n, 0], axes[2 * n + 1, 0]
        ax_s.plot(t, 100.0 * ref, color="black", lw=1.2, label="reference")
        for label, soc in panel["estimates"].items():
            soc = np.asarray(soc, float)
            ax_s.plot(t, 100.0 * soc, lw=0.8, label=label)
            ax_e.plot(t, 100.0 * (soc - ref), lw=0.8, label=label)
        for sign in (-1.0, 1.0):
            ax_e.axhline(100.0 * sign * band, color="grey", lw=0.6, ls="--")
        ax_s.set_ylabel("SoC / %")
        ax_s.set_title(str(panel["title"]))
        ax_s.legend(loc="best", fontsize=8)
        ax_e.set_ylabel("error / %")
        ax_e.set_ylim(-10.0, 10.0)
        ax_e.set_xlabel("time / h")
    if path is not None:
        Path(path).parent.mkdir(parents=True, exist_ok=True)
        fig.savefig(path, dpi=120)
    return fig
