"""The closed loop runs with one BLAS thread and gives the caller's setting back afterwards."""

import numpy as np
import pandas as pd
import pytest
from threadpoolctl import threadpool_info, threadpool_limits

from nrmm.powertrain import ConventionalPlant
from nrmm.simulation import ConventionalStrategy, simulate


def _blas_threads() -> list[int]:
    return [int(pool["num_threads"]) for pool in threadpool_info() if pool["user_api"] == "blas"]


class _ThreadProbe(ConventionalStrategy):
    """The conventional governor, recording the BLAS thread counts at every step."""

    def __init__(self) -> None:
        super().__init__()
        self.seen: list[list[int]] = []

    def step(self, obs):
        self.seen.append(_blas_threads())
        return super().step(obs)


@pytest.fixture(scope="module")
def plant():
    return ConventionalPlant()


def test_blas_limited_to_one_thread_inside_the_loop_and_restored_after(plant):
    assert _blas_threads(), "numpy's BLAS is not visible to threadpoolctl: the limit is unchecked"
    n = 50
    cycle = pd.DataFrame(
        {"time_s": np.arange(n) * 0.01, "load_power_W": np.full(n, 20e3), "accelerator": 0.5}
    )
    probe = _ThreadProbe()
    with threadpool_limits(limits=2, user_api="blas"):
        outside = _blas_threads()
        if max(outside) < 2:  # a one-core machine: nothing to limit, nothing to check
            pytest.skip("this BLAS cannot run two threads here")
        simulate(cycle, probe, plant)
        after = _blas_threads()
    assert len(probe.seen) == n
    assert all(counts and max(counts) == 1 for counts in probe.seen)
    assert after == outside
