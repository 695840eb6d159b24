"""Experiment: the slave's terminal set and 25-step admissible set (section 4.3.4, Fig. 4.4).

At the shipped slave tuning (Table 5.1: Q_s, R_s, n_p = 25) and the testbed's base
phlegmatisation rate (500 N·m/s; ISG ±20 kN·m/s; ICE down −5 kN·m/s), around a speed demand
of ``--speed`` rad/s (default 150: the dissertation's 100 rad/s lies below the hybrid minimum
of 1000 rpm here) inside the 1000-2000 rpm window, with ``--load-kW`` (default 60) carried by
the engine and the ISG idle, the set-points bounded by the engine's and the ISG's torque
limits: the terminal set ``X_f`` of the LQ law of eq. 4.39
(:func:`nrmm.control.mpc.stability.slave_admissible_sets`) and membership of ``X_25``.

Reported: the steps that determine ``X_f``; the range of speed errors ``ω − ω_dmd`` from rest
(Δω = ΔT = 0) inside ``X_f`` and inside ``X_25`` (bisection on membership); two slices of both
sets (speed error × speed increment at ΔT = 0; the two torque increments at ω = ω_dmd,
Δω = 0) with, on the first, the terminal law's trajectory from a state inside ``X_f`` and the
LP's admissible moves from a state in ``X_25`` outside it.

Run: ``python experiments/exp_stability.py [--speed 150] [--load-kW 60]`` (about 1 min; not
cached: it reads no other stage and its LPs are the computation).
"""

from __future__ import annotations

import argparse
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
from _results import markdown_table, write_results_page

from nrmm.control.mpc.slave import SlaveMpc
from nrmm.control.mpc.slave_model import dare_terminal_weight
from nrmm.control.mpc.stability import AdmissibleSets, slave_admissible_sets
from nrmm.powertrain import ParallelHybridPlant
from nrmm.powertrain.parameters import PowertrainConfig

OUT = Path("results/experiments/stability")
GRID = 41


def sets_at(speed: float, load_W: float) -> AdmissibleSets:
    """The sets around ``speed`` with the engine carrying ``load_W`` and the ISG idle."""
    config = PowertrainConfig()
    plant = ParallelHybridPlant(config)
    slave = SlaveMpc(config=config)
    m, p = slave.problem.model, slave.params
    _, K = dare_terminal_weight(m.A_s, m.B_s, m.C_s, p.q_s, np.diag(p.r_s))
    c, dt = p.constraints, m.dt_s
    ice_lo, ice_hi = plant.engine.torque_limits_scalar(speed)
    isg_max = plant.isg.max_torque_scalar(speed, config.battery.n_series * 3.3)
    u_star = (load_W / speed, 0.0)
    window = (config.shaft.speed_min_rad_s, config.shaft.speed_max_rad_s)
    return slave_admissible_sets(
        m.A_s, m.B_s, K,
        ((c.ice_rate_min_Nm_s * dt, -c.isg_rate_max_Nm_s * dt),
         (c.ice_rate_max_Nm_s * dt, c.isg_rate_max_Nm_s * dt)),
        ((ice_lo - u_star[0], -isg_max - u_star[1]), (ice_hi - u_star[0], isg_max - u_star[1])),
        window, speed, steps=p.n_p,
    )  # fmt: skip


def _edge(inside, direction: float, limit: float) -> float:
    """The largest |e| ≤ limit along ``direction`` with ``inside(e)`` (bisection)."""
    lo, hi = 0.0, limit
    if inside(direction * hi):
        return direction * hi
    for _ in range(40):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if inside(direction * mid) else (lo, mid)
    return direction * lo


def speed_ranges(sets: AdmissibleSets) -> dict:
    def state(e: float) -> np.ndarray:
        return np.array([0.0, 0.0, 0.0, e, 0.0, 0.0])

    out = {}
    for name, inside in (
        ("terminal", lambda e: bool(sets.terminal.contains(state(e)))),
        ("admissible", lambda e: sets.in_admissible_set(state(e))[0]),
    ):
        w_lo, w_hi = sets.output_low[0], sets.output_high[0]
        out[name] = (_edge(inside, -1.0, -w_lo), _edge(inside, 1.0, w_hi))
    return out


def slice_masks(sets: AdmissibleSets, ranges: dict) -> dict:
    lo, hi = ranges["admissible"]
    speed_err = np.linspace(1.15 * lo, 1.15 * hi, GRID)
    speed_inc = np.linspace(-1.0, 1.0, GRID)
    torque = np.linspace(-400.0, 400.0, GRID)
    out = {}
    for name, (xs, ys, build) in {
        "speed": (speed_err, speed_inc, lambda a, b: np.array([b, 0.0, 0.0, a, 0.0, 0.0])),
        "torque": (torque, torque, lambda a, b: np.array([0.0, a, b, 0.0, 0.0, 0.0])),
    }.items():
        points = [[build(a, b) for a in xs] for b in ys]
        terminal = np.array([[bool(sets.terminal.contains(x)) for x in row] for row in points])
        admissible = np.array([[sets.in_admissible_set(x)[0] for x in row] for row in points])
        out[name] = (xs, ys, terminal, admissible)
    return out


def trajectories(sets: AdmissibleSets, ranges: dict) -> dict:
    A_cl = sets.A - sets.B @ sets.K
    x = np.array([0.0, 0.0, 0.0, 0.8 * ranges["terminal"][0], 0.0, 0.0])
    inside = [x]
    for _ in range(sets.steps):
        inside.append(A_cl @ inside[-1])
    x = np.array([0.0, 0.0, 0.0, 0.9 * ranges["admissible"][0], 0.0, 0.0])
    _, moves = sets.in_admissible_set(x)
    outside = [x]
    for du in moves if moves is not None else ():
        outside.append(sets.A @ outside[-1] + sets.B @ du)
    return {"terminal law": np.array(inside), "admissible moves": np.array(outside)}


def plot(masks: dict, paths: dict, speed: float, path: Path) -> None:
    fig, axes = plt.subplots(1, 2, figsize=(11, 4.6))
    labels = {
        "speed": ("ω − ω_dmd [rad/s]", "Δω [rad/s per sample]", "ΔT_ice = ΔT_isg = 0"),
        "torque": ("ΔT_ice [N·m per sample]", "ΔT_isg [N·m per sample]", "ω = ω_dmd, Δω = 0"),
    }
    for ax, (name, (xs, ys, terminal, admissible)) in zip(axes, masks.items(), strict=True):
        ax.contourf(xs, ys, admissible.astype(float), levels=[0.5, 1.5], colors=["#c6dbef"])
        ax.contour(xs, ys, admissible.astype(float), levels=[0.5], colors=["#2171b5"])
        ax.contourf(xs, ys, terminal.astype(float), levels=[0.5, 1.5], colors=["#6baed6"])
        ax.contour(xs, ys, terminal.astype(float), levels=[0.5], colors=["#08306b"])
        xlabel, ylabel, title = labels[name]
        ax.set_xlabel(xlabel)
        ax.set_ylabel(ylabel)
        ax.set_title(f"slice {title}")
    for (label, traj), colour in zip(paths.items(), ("black", "red"), strict=True):
        axes[0].plot(traj[:, 3], traj[:, 0], ".-", color=colour, ms=3, label=label)
    axes[0].legend(loc="upper right", title="X_f dark, X_25 light")
    fig.suptitle(
        f"Slave MPC: terminal set X_f and 25-step admissible set X_25, ω_dmd = {speed:g} rad/s"
    )
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main() -> int:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--speed", type=float, default=150.0)
    parser.add_argument("--load-kW", type=float, default=60.0)
    args = parser.parse_args()
    sets = sets_at(args.speed, 1e3 * args.load_kW)
    ranges = speed_ranges(sets)
    masks = slice_masks(sets, ranges)
    OUT.mkdir(parents=True, exist_ok=True)
    plot(masks, trajectories(sets, ranges), args.speed, OUT / "stability.png")
    rows = [
        ["terminal set X_f", sets.determined_after, len(sets.terminal.h),
         f"{ranges['terminal'][0]:+.2f} .. {ranges['terminal'][1]:+.2f}"],
        [f"{sets.steps}-step admissible set X_{sets.steps}", "—", "—",
         f"{ranges['admissible'][0]:+.2f} .. {ranges['admissible'][1]:+.2f}"],
    ]  # fmt: skip
    body = "\n\n".join(
        [
            f"Slave at Table 5.1's tuning, ω_dmd = {args.speed:g} rad/s, load {args.load_kW:g} "
            f"kW on the engine (set-points {1e3 * args.load_kW / args.speed:.0f} / 0 N·m), "
            "speed window "
            f"{args.speed + sets.output_low[0]:.1f}-{args.speed + sets.output_high[0]:.1f} rad/s, "
            f"moves per 10 ms sample ΔT_ice {sets.move_low[0]:g}..{sets.move_high[0]:g} N·m, "
            f"ΔT_isg {sets.move_low[1]:g}..{sets.move_high[1]:g} N·m, set-point windows ICE "
            f"{sets.output_low[1]:+.0f}..{sets.output_high[1]:+.0f} N·m and ISG "
            f"{sets.output_low[2]:+.0f}..{sets.output_high[2]:+.0f} N·m around them. Speed errors "
            "from rest: Δω = ΔT_ice = ΔT_isg = 0, the set-points at the equilibrium's, ω − ω_dmd "
            "in the range given.",
            markdown_table(
                [
                    "set",
                    "steps that determine it (k*)",
                    "inequalities",
                    "speed error from rest [rad/s]",
                ],
                rows,
            ),
            "![Terminal and admissible sets](img/stability.png)",
            "The trajectories on the left are projected on the slice: their torque increments are "
            "not zero, so the admissible moves' last state lies in X_f although its projection "
            "falls outside the slice's X_f.",
        ]
    )
    command = (
        "python experiments/exp_stability.py"
        + (f" --speed {args.speed:g}" if args.speed != 150.0 else "")
        + (f" --load-kW {args.load_kW:g}" if args.load_kW != 60.0 else "")
    )
    write_results_page("stability", "Terminal and admissible sets of the slave MPC", body,
                       command, [OUT / "stability.png"])  # fmt: skip
    print(body)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
