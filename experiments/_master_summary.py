"""The findings of the Table 5.3 analog (``exp_master.py``), measured against the targets the
project set the cascaded MPC: SoC-corrected fuel below both baselines, within 1 % of the
optimum's replay and never below its bound, every hybrid's mean speed below the conventional
machine's (downspeeding), cycle detection and load prediction that help; and the ICE rate rule
of section 5.2.2's simulations against the testbed's."""

from __future__ import annotations

ECONOMIC, RULE, ECMS = "mpc economic, CD", "hybrid-rule", "ecms"
CD_PAIRS = (("mpc economic, CD", "mpc economic, no CD"),
            ("mpc tracking Q_m 10, CD", "mpc tracking Q_m 10, no CD"))  # fmt: skip
LP_PAIR = ("mpc economic, CD + LP", "mpc economic, CD")
RATE_PAIR = ("mpc economic, CD, constant rate", "mpc economic, CD")


def _fuel(t: dict, label: str) -> float:
    return t[label]["fuel_corrected_g"]


def _d(a: float, b: float) -> str:
    return f"{100.0 * (a / b - 1.0):+.2f} %"


def _baselines(table: dict) -> str:
    wins, parts = 0, []
    for n, t in table.items():
        e = _fuel(t, ECONOMIC)
        wins += e < _fuel(t, RULE) and e < _fuel(t, ECMS)
        parts.append(f"{n}: {_d(e, _fuel(t, RULE))} / {_d(e, _fuel(t, ECMS))}")
    return (f"- **Economic master (CD) against `hybrid-rule` / ECMS**, corrected fuel: "
            f"{'; '.join(parts)}. Better than both on {wins} of {len(table)} cycles.")  # fmt: skip


def _optimum(table: dict, replay: str, bound: str) -> str:
    parts, within, above = [], 0, 0
    for n, t in table.items():
        e = _fuel(t, ECONOMIC)
        dr, db = e / _fuel(t, replay) - 1.0, e / _fuel(t, bound) - 1.0
        within += dr <= 0.01
        above += db >= 0.0
        parts.append(f"{n}: {100 * dr:+.2f} % / {100 * db:+.2f} %")
    return (f"- **Economic master (CD) against the optimum's replay / bound**: {'; '.join(parts)}. "
            f"Within 1 % of the replay on {within} of {len(table)} cycles, at or above the "
            f"bound on {above} of {len(table)}.")  # fmt: skip


def _downspeeding(table: dict, rows: list[str]) -> str:
    misses = []
    for n, t in table.items():
        conv = t["conventional"]["mean_speed_rpm"]
        misses += [f"{label} on {n} ({t[label]['mean_speed_rpm']:.0f} vs {conv:.0f} rpm)"
                   for label in rows if t[label]["mean_speed_rpm"] >= conv]  # fmt: skip
    head = "- **Mean speed below the conventional machine's** (downspeeding): "
    if not misses:
        return head + "every hybrid row on every cycle."
    return head + f"not {len(misses)} times: " + "; ".join(misses) + "."


def _pair(table: dict, on: str, off: str, title: str) -> str:
    parts = []
    for n, t in table.items():
        a, b = t[on], t[off]
        parts.append(
            f"{n}: fuel {_d(a['fuel_corrected_g'], b['fuel_corrected_g'])}, EEC "
            f"{a['eec_share']:.3f} vs {b['eec_share']:.3f}, below ω_min "
            f"{a['time_speed_below_min_s']:.2f} vs {b['time_speed_below_min_s']:.2f} s/cycle"
        )
    return f"- **{title}** (`{on}` against `{off}`): " + "; ".join(parts) + "."


def _stalls(table: dict, rows: list[str]) -> str:
    stalled = [f"{label} on {n}" for n, t in table.items() for label in rows
               if t[label].get("stalled")]  # fmt: skip
    return "- **Stalls**: " + (", ".join(stalled) if stalled else "none") + "."


def findings(table: dict, replay: str, bound: str) -> str:
    """The bullet list of the page's findings section."""
    rows = [k for k in next(iter(table.values())) if not k.startswith("_")]
    hybrids = [k for k in rows if k not in ("conventional", replay, bound)]
    lines = [
        _baselines(table),
        _optimum(table, replay, bound),
        _downspeeding(table, hybrids),
        *(_pair(table, on, off, "Cycle detection on/off") for on, off in CD_PAIRS),
        _pair(table, *LP_PAIR, "Load prediction on/off"),
        _pair(table, *RATE_PAIR, "Section 5.2.2's constant 1000 N·m/s against the testbed's rule"),
        _stalls(table, [k for k in rows if k != bound]),
    ]
    return "\n".join(lines)
