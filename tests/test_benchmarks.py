"""The benchmarks' configs stay valid as the config rules change (a benchmark is run by
hand, so nothing else would notice a config it can no longer load)."""

import sys
from importlib import metadata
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


def test_bench_robots_builds_the_previous_rti_stage_in_its_block_only(bench_robots):
    """The "as before" variant: every state's sensitivity inside the block, the shipped
    stage (without the held disturbances) and the hot flags' bound after it."""
    from toolbox.controllers import codegen
    from toolbox.experiment import assemble

    try:
        metadata.distribution("example-robot-data")
    except metadata.PackageNotFoundError:
        pytest.skip("needs the robots extra (example-robot-data)")
    config = bench_robots.make_config("ur5", 1.0, compile_=False)
    bound = codegen.HOT_INSTRUCTIONS
    with bench_robots.previous_rti():
        assert codegen.HOT_INSTRUCTIONS == 0
        previous = bench_robots.sx_counts(assemble(config))["rti_stage"]
    assert codegen.HOT_INSTRUCTIONS == bound
    shipped = bench_robots.sx_counts(assemble(config))["rti_stage"]
    assert shipped < 0.8 * previous  # 6 of 18 states held: 109,165 against 141,895


@pytest.mark.parametrize("diagnoser", [None, "search", "momentum"])
def test_bench_robots_configs_load_for_every_arm_and_diagnoser(bench_robots, diagnoser):
    options = {"diagnoser": diagnoser} if diagnoser else None
    for arm in bench_robots.ARMS:
        config = bench_robots.make_config(arm, 1.0, options=options)
        (wrapper,) = config.controller.wrappers
        assert wrapper.type == "adaptive" and config.duration == 1.0


def test_bench_robots_momentum_fits_the_lost_torque_unless_asked_for_the_readings(bench_robots):
    for arm in bench_robots.ARMS:
        for asked, expected in ((None, "momentum"), ("readings", "readings")):
            options = {"diagnoser": "momentum", **({"identification": asked} if asked else {})}
            (wrapper,) = bench_robots.make_config(arm, 1.0, options=options).controller.wrappers
            assert wrapper.diagnoser.identification == expected
