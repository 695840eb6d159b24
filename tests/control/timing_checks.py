"""Properties every step-time summary of a slave-driven strategy must have (ms, wall clock).

Step times are machine dependent, so the checks are relations that hold on any machine and
fail on a mis-measured or mis-converted time: percentiles ordered; the slave timed inside the
controller step (each slave step is at most its controller step, so every percentile is too);
the timed steps fit in the run's wall-clock time (at least half the steps take the median).
"""


def assert_step_times_consistent(summary: dict) -> None:
    s = summary
    c50, c99, cmax = (s[f"controller_step_ms_{q}"] for q in ("p50", "p99", "max"))
    s50, s99, smax = (s[f"slave_step_ms_{q}"] for q in ("p50", "p99", "max"))
    assert 0.0 < c50 <= c99 <= cmax
    assert 0.0 < s50 <= s99 <= smax
    assert s50 <= c50 and s99 <= c99 and smax <= cmax
    assert s["controller_steps"] / 2 * c50 / 1e3 <= s["wall_clock_s"]


def assert_master_times_consistent(summary: dict) -> None:
    """As :func:`assert_step_times_consistent`, plus the master: timed inside the controller
    step, and its thread CPU time never above its wall-clock time (one thread)."""
    s = summary
    assert_step_times_consistent(s)
    m50, m99, mmax = (s[f"master_step_ms_{q}"] for q in ("p50", "p99", "max"))
    u50, u99, umax = (s[f"master_cpu_ms_{q}"] for q in ("p50", "p99", "max"))
    assert 0.0 < m50 <= m99 <= mmax <= s["controller_step_ms_max"]

    # Two clock sources (the thread's CPU clock, the monotonic wall clock) tick apart by their
    # read-out granularity and, on a virtual machine, by the CPU clock's accounting; a CPU time
    # well above wall time (a mis-measured or mis-converted time) still fails.
    def at_most(cpu_ms: float, wall_ms: float) -> bool:
        return cpu_ms <= 1.02 * wall_ms + 0.05

    assert at_most(u50, m50) and at_most(u99, m99) and at_most(umax, mmax)
    assert s["master_steps"] / 2 * m50 / 1e3 <= s["wall_clock_s"]
