"""What a one-sample input delay costs on the paper run, told to the NMPC or not.

    python examples/delay_study.py [--predictor fcc] [--optimizer bobyqa] [--preset tuned]

Nominal and adaptive NMPC of the paper (fault on tau1 at 8 s), each without the
delay, with ``controller.delay: one_sample`` (the NMPC plans for it) and with the
naive late application (the loop delays the input, the controller is not told).
Prints a Markdown table (docs/estimation.md): chi (rad^2) per angle and interval,
solver failures and the adaptive alarm time.
"""

from __future__ import annotations

import argparse
from dataclasses import replace

from toolbox.controllers.delayed import InputDelay
from toolbox.experiment import assemble, run_closed_loop
from toolbox.presets import paper_configs

CASES = {  # name -> (controller.delay, the loop's delay)
    "no delay": ("none", "none"),
    "delay, planned for": ("one_sample", "one_sample"),
    "delay, not told": ("none", "one_sample"),
}


def run(config, loop_delay: str):
    rig = assemble(config)
    if loop_delay == "one_sample" and config.controller.delay == "none":  # the NMPC is not told
        rig = replace(rig, controller=InputDelay(rig.controller))
    return run_closed_loop(rig, config.duration)


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--predictor", default="fcc")
    parser.add_argument("--optimizer", default="bobyqa")
    parser.add_argument("--preset", default="tuned")
    parser.add_argument("--duration", type=float, default=40.0)
    args = parser.parse_args(argv)
    configs = paper_configs(args.predictor, args.optimizer, args.duration, args.preset)
    print("| run | chi th1 (a, b, c, d) | chi th2 (a, b, c, d) | solver failures | alarm |")
    print("|---|---|---|---|---|")
    for key in ("adaptive", "nominal"):
        for case, (told, loop_delay) in CASES.items():
            config = configs[key]
            config = config.replace(controller=replace(config.controller, delay=told))
            metrics = run(config, loop_delay).metrics()
            chi = [", ".join(f"{v:.2f}" for v in values) for values in metrics["chi"].values()]
            alarms = [e["time"] for e in metrics["events"] if e.get("type") == "fault_alarm"]
            alarm = f"{alarms[0]:.3f} s" if alarms else "-"
            failures = metrics["solver_failures"]
            print(f"| {key}, {case} | {chi[0]} | {chi[1]} | {failures} | {alarm} |")


if __name__ == "__main__":
    main()
