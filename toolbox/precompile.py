"""``toolbox build CONFIG``: compile the CasADi functions of a config's controller ahead of a run.

The compiled libraries go into the disk cache (:mod:`toolbox.controllers.codegen`), so
that the runs, a campaign's workers and a benchmark find them there. One line per
function as it is done: its name, how long it took and whether it was compiled, found
in the cache or left on CasADi's virtual machine.
"""

from __future__ import annotations

import time


def _command(args) -> int:
    from toolbox.config import ExperimentConfig
    from toolbox.controllers import codegen
    from toolbox.experiment import build_sensors, build_stack
    from toolbox.plant_config import build_plant

    config = ExperimentConfig.from_yaml(args.config)
    plant = build_plant(config.plant, config.faults, config.base_dir)
    print(f"{config.name}:", flush=True)
    start = time.perf_counter()
    # the stack's construction compiles too (the EKF step, the momentum observer)
    with codegen.recording(on_record=_announce) as records:
        controller = build_stack(config, plant, build_sensors(config, plant))
        controller.build()
    print(f"  {controller!r}")
    if not records:
        print("  nothing to compile (compile: false in the optimizer's settings?)")
    compiled = sum(r["outcome"] == "compiled" for r in records)
    cached = sum(r["outcome"] == "cached" for r in records)
    fallback = [r["function"] for r in records if r["outcome"] == "vm"]
    print(
        f"{len(records)} functions in {time.perf_counter() - start:.1f} s: {compiled} compiled, "
        f"{cached} from the cache ({codegen.cache_dir()})"
        + (f", on the virtual machine: {', '.join(fallback)}" if fallback else "")
    )
    return 1 if fallback else 0


def _announce(record: dict) -> None:
    flags = f" {record['flags']}" if "flags" in record else ""
    reason = f" ({record['reason']})" if "reason" in record else ""
    print(
        f"  {record['function']}: {record['outcome']}{flags}{reason}, {record['seconds']:.1f} s",
        flush=True,
    )


def add_subcommands(subparsers) -> None:
    """Register ``toolbox build``."""
    p = subparsers.add_parser(
        "build", help="compile a config's CasADi functions into the disk cache, with progress"
    )
    p.add_argument("config", help="experiment YAML file")
    p.set_defaults(func=_command)
