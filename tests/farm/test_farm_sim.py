"""bench/farm_sim.py's pure parts: the makespan bounds it measures the farm against and the
projection of how many workers one Redis serves (the simulation itself is a benchmark: no timed
tests)."""

from __future__ import annotations

import heapq
import random

from bench.farm_sim import fit_tile_cost, ideal_makespan, workers_served


def greedy_makespan(durations: list[float], workers: int) -> float:
    """List scheduling, as the farm's workers do it: each free worker takes the next tile."""
    free = [0.0] * workers
    for d in durations:
        heapq.heappush(free, heapq.heappop(free) + d)
    return max(free)


def test_ideal_makespan_closed_forms():
    assert ideal_makespan([1.0, 2.0, 3.0, 4.0], 2) == (5.0, 9.0)
    assert ideal_makespan([10.0, 1.0, 1.0], 3) == (10.0, 14.0)  # the longest tile bounds it
    assert ideal_makespan([0.5] * 8, 8) == (0.5, 1.0)


def test_greedy_schedules_lie_between_the_bounds():
    rng = random.Random(15)
    for _ in range(200):
        durations = [rng.expovariate(1.0) for _ in range(rng.randint(1, 400))]
        workers = rng.randint(1, 64)
        lower, greedy = ideal_makespan(durations, workers)
        assert lower - 1e-9 <= greedy_makespan(durations, workers) <= greedy + 1e-9


def test_projection_closed_forms():
    # 0.5 ms of Redis per tile and 0.25 ms per worker-second: a 1 s tile costs 0.75 ms a second
    assert workers_served(0.0005, 0.00025, 1.0) == 1333
    assert workers_served(0.0005, 0.00025, 1.0, budget=0.75) == 1000
    assert workers_served(0.0005, 0.0, 0.05) == 100  # no time-proportional cost: 1 / (c / t)
    assert fit_tile_cost(2.0, 1000, 1000.0, 0.001) == 0.001
    assert fit_tile_cost(0.5, 10, 1000.0, 0.001) == 0.0  # never negative
