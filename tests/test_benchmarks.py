"""The benchmarks' configs stay valid as the config rules change (a benchmark is run by
hand, so nothing else would notice a config it can no longer load)."""

import sys
from pathlib import Path

import pytest

BENCHMARKS = Path(__file__).resolve().parents[1] / "benchmarks"


@pytest.fixture(scope="module")
def bench_robots():
    sys.path.insert(0, str(BENCHMARKS))
    try:
        import bench_robots

        yield bench_robots
    finally:
        sys.path.remove(str(BENCHMARKS))


@pytest.mark.parametrize("diagnoser", [None, "search", "momentum"])
def test_bench_robots_configs_load_for_every_arm_and_diagnoser(bench_robots, diagnoser):
    options = {"diagnoser": diagnoser} if diagnoser else None
    for arm in bench_robots.ARMS:
        config = bench_robots.make_config(arm, 1.0, options=options)
        (wrapper,) = config.controller.wrappers
        assert wrapper.type == "adaptive" and config.duration == 1.0
