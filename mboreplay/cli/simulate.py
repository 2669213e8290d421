"""`mboreplay simulate`: run the MuJoCo bench and write a labelled Quad-SDK log."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import typer

from mboreplay.cli.common import err_console, print_json
from mboreplay.cli.progress import bar


def simulate(
    scenario: str = typer.Argument(
        ..., help="free, bungee, soft, rope, rigid, mixed, wire, excitation."
    ),
    controller: str = typer.Option(
        "default",
        "--controller",
        help="default, high-step, knee-forward, always-retract, underbrush.",
    ),
    duration: float = typer.Option(8.0, "--duration", help="Simulated seconds."),
    seed: int = typer.Option(0, "--seed", help="Sensor-noise seed."),
    truth_seed: int = typer.Option(1, "--truth-seed", help="Seed of the true parameters."),
    speed: float = typer.Option(0.5, "--speed", help="Commanded speed, m/s."),
    period: float = typer.Option(0.54, "--period", help="Gait period, s."),
    fmt: str = typer.Option(
        None, "--format", metavar="bag|mcap|rosbag2",
        help="bag (ROS 1 bag file), mcap (one standalone MCAP file, ROS 2 messages) or rosbag2"
        " (a rosbag2 directory with MCAP storage). Default: from --out's suffix (.bag, .mcap;"
        " else bag)."),
    out: Path = typer.Option(..., "--out", metavar="LOG", help="Output log path."),
    estimator_reset: str = typer.Option(
        "source", "--estimator-reset", metavar="source|match",
        help="The robot estimator's swing-start rule: source (as coded: p̂ = r = 0 for the"
        " window after the last planned-contact tick) or match (p̂ = p on the first swing"
        " tick)."),
    estimator_friction: str = typer.Option(
        "coded", "--estimator-friction", metavar="coded|no-viscous|FILE",
        help="The robot estimator's friction compensation: coded (the source's Coulomb and"
        " viscous terms), no-viscous (Coulomb only) or a parameter file as `mboreplay"
        " identify` writes (−c·sign(q̇) − d·q̇ per joint)."),
    estimator_gain: float = typer.Option(
        None, "--estimator-gain", metavar="K", help="The robot estimator's K_O, 1/s (25)."),
    estimator_window_ms: float = typer.Option(
        None, "--estimator-window-ms", metavar="W",
        help="The source rule's re-zeroing window, ms (30)."),
    as_json: bool = typer.Option(False, "--json", help="Print the summary as JSON on stdout."),
) -> None:
    """Simulate Spirit walking into obstacles; log it with ground truth."""
    from mboreplay.atomic import check_output_dir
    from mboreplay.errors import ConfigError
    from mboreplay.quadsdk import JOINT_NAMES
    from mboreplay.sim.estimator import EstimatorVariant
    from mboreplay.sim.run import RunOptions
    from mboreplay.sim.run import simulate as run

    formats = {"bag": "bag", "mcap": "mcap-ros2", "rosbag2": "rosbag2-mcap"}
    if fmt is None:
        fmt = {".bag": "bag", ".mcap": "mcap"}.get(out.suffix, "bag")
    if fmt not in formats:
        raise ConfigError(f"--format {fmt!r}: expected bag, mcap or rosbag2")
    if fmt == "rosbag2" and out.suffix in (".mcap", ".bag"):
        raise ConfigError(f"--out {out}: a rosbag2 log is a directory; name it without"
                          f" {out.suffix} (or use --format {out.suffix[1:]} for one file)")
    if fmt != "rosbag2" and out.suffix not in ("", f".{fmt}"):
        raise ConfigError(f"--out {out}: --format {fmt} writes a .{fmt} file")
    check_output_dir(out)
    variant = EstimatorVariant.parse(estimator_reset, estimator_friction, estimator_gain,
                                     estimator_window_ms, JOINT_NAMES)
    opts = RunOptions(scenario, controller, duration, seed, truth_seed, speed, period,
                      estimator=variant)
    with bar(f"simulating {scenario} ({duration:g} s, control ticks)") as progress:
        summary = run(opts, out, formats[fmt], progress=progress)  # type: ignore[arg-type]
    summary["out"] = str(out)
    if as_json:
        print_json(summary)
        return
    err_console.print(f"{out}: {summary_line(summary)} (wall {summary['wall_s']:.1f} s)",
                      markup=False)


#: Obstacle states that do not judge a run: the log ended before the robot got past.
UNJUDGED = ("not reached", "reached, not yet passed")


def summary_line(summary: dict[str, Any]) -> str:
    """What a person needs from a run, for its kind of scenario, in one line.

    A stand (excitation) has no travel and no obstacle: only what was run. A walk without
    obstacles: how far, and whether the robot kept moving. With obstacles: how many were
    cleared, and success, failure, or "not judged" when the log ends before one is reached.
    """
    head = f"{summary['scenario']} / {summary['controller']}"
    estimator = summary.get("estimator")
    if estimator and (summary["controller"] == "underbrush" or estimator != "as-coded"):
        # the reaction acts on the estimate; other controllers only log it
        head += f" / estimator {estimator}"
    duration = summary["duration_s"]
    if summary["scenario"] == "excitation":
        return (f"{summary['scenario']}, torso on a stand, feet in the air: {duration:g} s of "
                "multi-sine joint trajectories (for identification)")
    stuck = summary["stuck_at_s"]
    moving = "kept moving" if stuck is None else f"stopped for good at {stuck:g} s"
    travel = f"{head}, {round(summary['distance_m'], 2) + 0.0:.2f} m in {duration:g} s"
    obstacles = summary["obstacles"]
    if not obstacles["total"]:
        return f"{travel}, no obstacle, {moving}"
    status = summary["obstacle_status"]
    cleared = f"cleared {obstacles['cleared']}/{obstacles['total']}"
    if summary["success"]:
        return f"{travel}, {cleared}: success"
    why = str(summary["why"])
    if stuck is None and all(s in UNJUDGED for s in status if s != "cleared"):
        return f"{travel}, {moving}, {cleared}: not judged ({why})"
    return f"{travel}, {moving}, {cleared}: failed ({why})"
