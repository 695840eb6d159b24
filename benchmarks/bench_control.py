"""Benchmark: slave MPC step per QP backend, load prediction per step, hybrid-rule real time.

Targets: slave step (update + solve) p50 <= 0.2 ms and p99 <= 1 ms over a whole
reference cycle; load prediction <= 50 µs per step; ``hybrid-rule`` on the 190 s reference
cycle 3 >= 20x faster than real time.

Prints a table and writes ``results/bench/control.json``. Run:
``python benchmarks/bench_control.py [--repeats 3] [--backends daqp,quadprog,osqp,proxsuite]``.
Slave step times are collected over a full closed-loop run of reference cycle 3 (18 984 steps)
per backend, in wall-clock time (what a real-time loop sees) and, replaying the recorded inputs
(identical QPs), in thread CPU time (without the preemption of a shared machine: other jobs
ran beside this benchmark). Real-time factors are the best of ``--repeats`` runs.
"""

from __future__ import annotations

import argparse
import json
import platform
import time
from pathlib import Path

import numpy as np

from nrmm.control import BayesianLoadPredictor, make_strategy
from nrmm.control.mpc.qp import available_backends
from nrmm.control.mpc.slave import SlaveMpc
from nrmm.cycles import operating_session, reference_cycle
from nrmm.powertrain import ParallelHybridPlant
from nrmm.simulation import simulate

TARGETS = {"slave_p50_ms": 0.2, "slave_p99_ms": 1.0, "lp_us": 50.0, "realtime_factor": 20.0}


class _Recorder(SlaveMpc):
    """A SlaveMpc that records its inputs, for the CPU-time replay."""

    def step(self, *args):
        self.inputs_.append(args)
        return super().step(*args)


def _replay_cpu_ms(plant, inputs, backend: str) -> np.ndarray:
    """Replay the recorded inputs (identical QPs) timing each step in thread CPU time."""
    mpc = SlaveMpc(config=plant.config, backend=backend)
    x0, z0 = inputs[0][0], inputs[0][1]
    mpc.reset(np.array([x0[0], 0.0, 0.0]), z0)  # as the recorded run: at rest in torque
    cpu = np.empty(len(inputs))
    for k, args in enumerate(inputs):
        start = time.thread_time()
        mpc.step(*args)
        cpu[k] = time.thread_time() - start
    return cpu * 1e3


def _slave_times(plant, cycle, backend: str) -> dict:
    strategy = make_strategy("hybrid-rule", backend=backend)
    strategy_reset = strategy.reset

    def reset(p, first):
        w0 = strategy_reset(p, first)
        recorder = _Recorder(strategy.mpc_.params, p.config, backend=backend)
        recorder.inputs_ = []
        recorder.reset(np.array([w0, 0.0, 0.0]), first.load_power_W / w0)
        strategy.mpc_ = recorder
        return w0

    strategy.reset = reset
    result = simulate(cycle, strategy, plant)
    t = np.asarray(strategy.mpc_.step_times_s_) * 1e3
    cpu = _replay_cpu_ms(plant, strategy.mpc_.inputs_, backend)
    return {
        "slave_cpu_p50_ms": float(np.percentile(cpu, 50)),
        "slave_cpu_p99_ms": float(np.percentile(cpu, 99)),
        "slave_cpu_max_ms": float(cpu.max()),
        "backend": backend,
        "steps": int(t.size),
        "slave_p50_ms": float(np.percentile(t, 50)),
        "slave_p99_ms": float(np.percentile(t, 99)),
        "slave_max_ms": float(t.max()),
        "fallbacks": int(result.summary["fallback_count"]),
        "stalled": bool(result.summary["stalled"]),
        "fuel_g": float(result.summary["fuel_g"]),
    }


def _lp_us(repeats: int) -> dict:
    lp = BayesianLoadPredictor().fit(operating_session(3600.0, seed=1))
    test = operating_session(600.0, seed=2)
    acc = test["accelerator"].to_numpy().tolist()
    v = np.abs(test["driving_speed_m_s"].to_numpy()).tolist()
    load = test["load_power_W"].to_numpy().tolist()
    best = float("inf")
    for _ in range(repeats):
        state = lp.initial_state(load[0])
        start = time.perf_counter()
        for k in range(len(load)):
            state, _ = lp.predict_step(state, acc[k], v[k], load[k])
        best = min(best, time.perf_counter() - start)
    return {"steps": len(load), "us_per_step": best / len(load) * 1e6}


def _realtime(plant, cycle, repeats: int, predictor) -> dict:
    best, summary = float("inf"), {}
    for _ in range(repeats):
        strategy = make_strategy("hybrid-rule", load_predictor=predictor)
        start = time.perf_counter()
        summary = simulate(cycle, strategy, plant).summary
        best = min(best, time.perf_counter() - start)
    sim_s = len(cycle) * plant.dt_s
    return {
        "simulated_s": sim_s,
        "wall_s": best,
        "realtime_factor": sim_s / best,
        "controller_p50_ms": summary["controller_step_ms_p50"],
        "controller_p99_ms": summary["controller_step_ms_p99"],
        "fallbacks": summary["fallback_count"],
    }


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--backends", default=",".join(available_backends()))
    parser.add_argument("--out", default="results/bench/control.json")
    args = parser.parse_args()
    plant = ParallelHybridPlant()
    cycle = reference_cycle(3)
    backends = [b for b in args.backends.split(",") if b]
    slave = [_slave_times(plant, cycle, b) for b in backends]
    print(
        f"{'slave MPC step, reference-3':28s} {'steps':>6s} {'p50 ms':>7s} {'p99 ms':>7s} "
        f"{'max ms':>7s} {'cpu p50':>8s} {'cpu p99':>8s} {'cpu max':>8s} {'fallbacks':>9s}"
    )
    for r in slave:
        print(
            f"{r['backend']:28s} {r['steps']:6d} {r['slave_p50_ms']:7.3f} "
            f"{r['slave_p99_ms']:7.3f} {r['slave_max_ms']:7.2f} {r['slave_cpu_p50_ms']:8.3f} "
            f"{r['slave_cpu_p99_ms']:8.3f} {r['slave_cpu_max_ms']:8.2f} {r['fallbacks']:9d}"
        )
    lp = _lp_us(args.repeats)
    print(
        f"load prediction online step: {lp['us_per_step']:.1f} µs "
        f"(target <= {TARGETS['lp_us']:.0f} µs)"
    )
    predictor = BayesianLoadPredictor().fit(operating_session(3600.0, seed=1))
    rt = {
        "hybrid-rule": _realtime(plant, cycle, args.repeats, None),
        "hybrid-rule + load prediction": _realtime(plant, cycle, args.repeats, predictor),
    }
    for name, r in rt.items():
        print(
            f"{name}, reference-3 ({r['simulated_s']:.2f} s): wall {r['wall_s']:.2f} s, "
            f"{r['realtime_factor']:.1f}x real time (target >= {TARGETS['realtime_factor']:.0f}x), "
            f"controller p50 {r['controller_p50_ms']:.3f} ms, p99 {r['controller_p99_ms']:.3f} ms"
        )
    daqp = next((r for r in slave if r["backend"] == "daqp"), None)
    met = {
        "slave_p50": daqp is not None and daqp["slave_p50_ms"] <= TARGETS["slave_p50_ms"],
        "slave_p99": daqp is not None and daqp["slave_p99_ms"] <= TARGETS["slave_p99_ms"],
        "slave_p99_cpu": daqp is not None and daqp["slave_cpu_p99_ms"] <= TARGETS["slave_p99_ms"],
        "load_prediction": lp["us_per_step"] <= TARGETS["lp_us"],
        "realtime": rt["hybrid-rule"]["realtime_factor"] >= TARGETS["realtime_factor"],
    }
    print("targets met (daqp):", ", ".join(f"{k}: {'yes' if v else 'NO'}" for k, v in met.items()))
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    payload = {
        "slave": slave,
        "load_prediction": lp,
        "realtime": rt,
        "targets": TARGETS,
        "met": met,
        "python": platform.python_version(),
        "machine": platform.machine(),
        "repeats": args.repeats,
    }
    out.write_text(json.dumps(payload, indent=2) + "\n")
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
