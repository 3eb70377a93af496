"""Joint lock: the nominal NMPC against the lock-aware one, one lock per joint, with the
reachability of the path once the joint is locked (docs/joint_lock.md).

For each joint of ``--joints`` the config's first fault becomes a lock of that joint (at
the config's onset) and two runs are made: ``nominal`` (the config without wrappers,
which does not know about the lock) and ``lock_aware`` (the config's controller). The
tool's position error before and after the lock, the lock's detection delay and the
joint-limit margins are printed as a table; ``reachable_rms_mm`` and
``reachable_max_mm`` are, over the path after the lock (every fifth sample), the RMS and
the largest distance between the reference and the nearest position the arm can reach
with that joint held where it came to rest (inverse kinematics with IPOPT within the
joint limits): where they are not 0, no controller can follow the path, and the
lock-aware one tracks the nearest reachable path.

    python examples/joint_lock_study.py examples/configs/panda_circle_lock.yaml \\
        --joints 1 3 --out runs/joint_lock
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import casadi as ca
import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from toolbox.config import ExperimentConfig  # noqa: E402
from toolbox.experiment import assemble, run_closed_loop  # noqa: E402


def variants(config: ExperimentConfig, joint: int, onset=None) -> dict[str, ExperimentConfig]:
    """The config with its first fault a lock of ``joint`` (at ``onset``, s, default the
    fault's own): nominal and as given."""
    data = config.to_dict()
    onset = data["faults"][0]["start_time"] if onset is None else onset
    data["faults"][0] = {"type": "lock", "joint": joint, "start_time": onset}
    nominal = {**data, "controller": {**data["controller"], "wrappers": []}}
    return {
        "nominal": ExperimentConfig.load(nominal, base_dir=config.base_dir),
        "lock_aware": ExperimentConfig.load(data, base_dir=config.base_dir),
    }


def nearest_reachable(plant, frame: str, joint: int, angle: float, q0, targets) -> np.ndarray:
    """Distance, m, from each target (T, 3) to the nearest position of ``frame`` with
    ``joint`` held at ``angle`` (rad) and the others within their limits; from ``q0``."""
    fk = plant.frame_position(frame)
    q = ca.SX.sym("q", len(q0))
    target = ca.SX.sym("target", 3)
    limits = plant.position_limits or (np.full(len(q0), -np.inf), np.full(len(q0), np.inf))
    lower, upper = (np.asarray(b, float).copy() for b in limits)
    lower[joint] = upper[joint] = angle
    solver = ca.nlpsol(
        "nearest",
        "ipopt",
        {"x": q, "p": target, "f": ca.sumsqr(fk(q) - target)},
        {"ipopt.print_level": 0, "ipopt.sb": "yes", "print_time": False, "ipopt.tol": 1e-12},
    )
    guess, distances = np.clip(np.asarray(q0, float), lower, upper), []
    for point in targets:
        solution = solver(x0=guess, p=point, lbx=lower, ubx=upper)
        guess = np.asarray(solution["x"]).ravel()
        distances.append(float(np.sqrt(float(solution["f"]))))
    return np.array(distances)


def study(config: ExperimentConfig, joints, duration: float | None, onset=None):
    """Run every (joint, variant); return the table rows, the results and the nearest
    reachable distances."""
    rows, results, reach = [], {}, {}
    for joint in joints:
        for name, variant in variants(config, joint, onset).items():
            rig = assemble(variant)
            result = run_closed_loop(rig, duration or variant.duration)
            results[(joint, name)] = result
            metrics = result.metrics()
            tool, ftc = metrics["tool"], metrics["ftc"]["per_fault"][0]
            onset = variant.faults[0].start_time
            after = result.time >= onset
            angle = result.states[-1, rig.plant.output_index[joint]]
            reachable = (
                nearest_reachable(
                    rig.plant, rig.reference.frame, joint, angle,
                    result.states[-1, list(rig.plant.output_index)],
                    result.tool_references[after][::5],
                )
                if after.any() else np.full(1, np.nan)
            )  # fmt: skip
            reach[joint] = (result.time[after][::5], reachable)
            rows.append(
                {
                    "joint": joint,
                    "controller": name,
                    "before_rms_mm": (tool["before"] or {}).get("rms_mm"),
                    "after_rms_mm": (tool["after"] or {}).get("rms_mm"),
                    "after_max_mm": (tool["after"] or {}).get("max_mm"),
                    "recovery_s": tool["recovery_s"],
                    "detection_s": ftc["detection_delay_s"],
                    "onset_speed_rad_s": ftc["onset_speed_rad_s"],
                    "reachable_rms_mm": 1e3 * float(np.sqrt(np.mean(reachable**2))),
                    "reachable_max_mm": 1e3 * float(reachable.max()),
                    "worst_margin_deg": (metrics["joint_limits"] or {}).get("worst_margin_deg"),
                    "step_median_ms": 1e3 * float(np.median(result.stats["step_time"])),
                }
            )
    return rows, results, reach


def table(rows) -> str:
    keys = list(rows[0])
    lines = ["| " + " | ".join(keys) + " |", "|" + "---|" * len(keys)]
    for row in rows:
        cells = [
            v if isinstance(v, str) else "-" if v is None else f"{v:.3g}" for v in row.values()
        ]
        lines.append("| " + " | ".join(str(c) for c in cells) + " |")
    return "\n".join(lines)


def figure(results, reach, path: Path, onset: float) -> None:
    joints = sorted({j for j, _ in results})
    fig, axes = plt.subplots(1, len(joints), figsize=(6 * len(joints), 3.8), squeeze=False)
    for ax, joint in zip(axes[0], joints):
        for name, style in (("nominal", "--"), ("lock_aware", "-")):
            r = results[(joint, name)]
            error = 1e3 * np.linalg.norm(r.tool_positions - r.tool_references, axis=1)
            ax.plot(r.time, error, style, label=name.replace("_", "-"))
        times, distance = reach[joint]
        ax.plot(times, 1e3 * distance, ":", color="k", label="nearest reachable")
        ax.axvline(onset, color="tab:red", lw=0.8, ls=":", label="lock")
        label = results[(joint, "nominal")].facts.labels["outputs"][joint]
        ax.set(
            title=f"{label} locks (joint {joint})",
            xlabel="time (s)",
            ylabel="tool position error (mm)",
        )
        ax.grid(alpha=0.3)
        ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("config", help="a config with an end-effector reference and a fault")
    parser.add_argument("--joints", type=int, nargs="+", default=[1, 3], help="0-based joints")
    parser.add_argument("--duration", type=float, help="s (default: the config's)")
    parser.add_argument("--onset", type=float, help="the lock's onset, s (default: the config's)")
    parser.add_argument("--out", type=Path, help="folder for results.md, rows.json, the figure")
    args = parser.parse_args(argv)
    config = ExperimentConfig.from_yaml(args.config)
    rows, results, reach = study(config, args.joints, args.duration, args.onset)
    text = table(rows)
    print(text)
    if args.out is not None:
        args.out.mkdir(parents=True, exist_ok=True)
        (args.out / "results.md").write_text(text + "\n")
        (args.out / "rows.json").write_text(json.dumps(rows, indent=1) + "\n")
        onset = config.faults[0].start_time if args.onset is None else args.onset
        figure(results, reach, args.out / "joint_lock.png", onset)


if __name__ == "__main__":
    main()
