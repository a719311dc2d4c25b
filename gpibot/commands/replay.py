"""`gpibot replay LOG`: re-run the controller on a session log; compare, re-tune, plot, export."""

from __future__ import annotations

import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

import click

from gpibot.jsonout import dumps
from gpibot.log import schemas as topics
from gpibot.log.reader import Session, read_session
from gpibot.outputs import check_figure, check_writable
from gpibot.replay.rerun import (
    REPLAY_TOPICS,
    ReplayResult,
    RobotTopics,
    check_robot,
    replay,
    replay_group,
    session_config,
)

EXIT_PARTIAL = 3
"""Exit status of a replay of a log that was not read whole (cut short or damaged)."""

PROGRESS_MIN_FRAMES = 5000
"""Below this a replay takes well under a few seconds: no progress bar."""


@click.command("replay")
@click.argument("log", type=click.Path(dir_okay=False, path_type=Path))
@click.option("--robot", type=int, metavar="K",
              help="In a log of several robots, replay robot K only (1..N; default: all).")
@click.option("--set", "overrides", multiple=True, metavar="KEY=VALUE",
              help="Replay with a changed setting, e.g. --set controller.observer.sigma1=4 "
                   "(repeatable; any key of the run configuration).")
@click.option("--plot", "plot_path", type=click.Path(dir_okay=False, path_type=Path),
              help="Write the path, errors, wheel commands and velocities (PNG, PDF, SVG).")
@click.option("--export", "export_fmt", type=click.Choice(["csv", "mat"]),
              help="Write the replayed steps as CSV or MATLAB .mat.")
@click.option("--out", "out_path", type=click.Path(dir_okay=False, path_type=Path),
              help="File for --export (default: LOG with the format's suffix).")
@click.option("--json", "as_json", is_flag=True, help="Print one JSON object.")
@click.option("--view", "view_address", metavar="[HOST:]PORT", is_flag=False,
              flag_value="127.0.0.1:0", help="Then play the session back in the browser, "
              "with a time slider (default address 127.0.0.1:0, a free port); Ctrl-C ends.")
@click.option("--view-public", is_flag=True, help="Allow --view on a non-loopback address.")
@click.option("--plant", "plant_path", type=click.Path(dir_okay=False, path_type=Path),
              help="Re-simulate the closed loop on this plant (a gpibot calibrate servos or "
                   "gpibot identify fragment), with the logged settings and with --set.")
def replay_command(log: Path, robot: int | None, overrides: tuple[str, ...],
                   plot_path: Path | None, export_fmt: str | None, out_path: Path | None,
                   as_json: bool, view_address: str | None = None, view_public: bool = False,
                   plant_path: Path | None = None) -> None:
    """Re-run observer and controller on the measurements and times logged in LOG.

    With the logged settings the wheel commands must come out as logged (max_command_diff
    <= 1e-9 rad/s); with --set, they show how the same measurements would have been
    answered. A log of several robots replays each robot's controller, with the safety
    layer's logged inputs where it steered that robot (--robot K: robot K only). A log cut
    short (a crash, SIGKILL) or damaged is read as far as it is intact, with a warning, and
    the exit status is then 3 (0: the whole log was replayed).
    """
    if plant_path is not None and (plot_path is not None or export_fmt is not None):
        raise click.UsageError("--plot and --export write the open-loop replay, which --plant "
                               "replaces by a closed-loop re-simulation; give them without "
                               "--plant")
    # Before the replay: a bad output path costs nothing and is named.
    if plot_path is not None:
        check_figure(plot_path, "--plot")
    target = None
    if export_fmt is not None:
        target = out_path or log.with_suffix(f".{export_fmt}")
        check_writable(target, "--out" if out_path else "--export")
    session = read_session(log, topics=RobotTopics(REPLAY_TOPICS))
    cfg = session_config(session)
    check_robot(cfg, robot, str(log))
    n = cfg.n_robots
    if n > 1 and robot is None:
        for flag, value in (("--plot", plot_path), ("--export", export_fmt)):
            if value is not None:
                raise click.UsageError(f"{flag}: {log} holds {n} robots; give --robot K to "
                                       f"{flag[2:]} one of them")
    if n > 1 and plant_path is not None:
        raise click.UsageError(f"--plant: {log} holds {n} robots; --plant re-simulates a "
                               "one-robot session")
    if session.problem:
        intact = sum(len(m) for t, m in session.messages.items()
                     if topics.robot_of(t)[1] == topics.COMMAND)
        click.echo(f"warning: {log}: {session.problem}; replaying the {intact} frames that "
                   "are intact", err=True)
    if plant_path is not None:
        from gpibot.calibrate import resimulate

        closed = resimulate.resimulate(session, plant_path, overrides)
        click.echo(dumps(closed) if as_json else resimulate.describe(closed))
    else:
        _replay_open_loop(log, session, robot if n > 1 else 0, overrides, plot_path,
                          export_fmt, target, as_json)
    if view_address is not None:
        from gpibot.commands.view import replay_view

        replay_view(read_session(log), view_address, view_public)
    if session.problem:
        sys.exit(EXIT_PARTIAL)


def _replay_open_loop(log: Path, session: Session, robot: int | None,
                      overrides: tuple[str, ...], plot_path: Path | None,
                      export_fmt: str | None, target: Path | None, as_json: bool) -> None:
    """The replay of the logged measurements, its report printed, its plot and export
    written. `robot`: 0 for a one-robot log, K for robot K of a group's, None for all."""
    frames = sum(len(m) for t, m in session.messages.items()
                 if topics.robot_of(t)[1] == topics.CONTROL_INPUT
                 and robot in (None, 0, topics.robot_of(t)[0]))

    def run(progress: Callable[[int], None] | None) -> list[ReplayResult]:
        if robot is None:
            return replay_group(session, overrides, progress)
        return [replay(session, overrides, progress, robot or None)]

    if sys.stderr.isatty() and frames >= PROGRESS_MIN_FRAMES:
        with click.progressbar(length=frames, label="replaying", file=sys.stderr) as bar:
            done = [0]

            def advance(n: int) -> None:
                bar.update(n - done[0])
                done[0] = n

            results = run(advance)
    else:
        results = run(None)
    if robot is None:
        whole = group_report(results)
        whole.update(log=str(log), log_intact=session.problem is None,
                     log_problem=session.problem)
        click.echo(dumps(whole) if as_json else describe_group(whole))
        return
    result = results[0]
    report: dict[str, Any] = result.summary()
    report["log"] = str(log)
    report["log_intact"] = session.problem is None
    report["log_problem"] = session.problem
    if plot_path is not None:
        from gpibot.replay.plot import plot

        plot(result, plot_path, title=f"{log.name}" + (f"  ({', '.join(overrides)})"
                                                       if overrides else ""))
        report["plot"] = str(plot_path)
    if export_fmt is not None and target is not None:
        from gpibot.replay.export import export

        export(result, target, export_fmt)
        report["export"] = str(target)
    click.echo(dumps(report) if as_json else describe(report))


def group_report(results: list[ReplayResult]) -> dict[str, Any]:
    """The --json object of a group's replay: the figures over all robots, and `robots`,
    one replay summary per robot (robot 1 first)."""
    each = [r.summary() for r in results]
    return {"frames": sum(r["frames"] for r in each),
            "max_command_diff": max(r["max_command_diff"] for r in each),
            "max_command_diff_unit": "rad/s (wheel speed)",
            "pulse_mismatches": sum(r["pulse_mismatches"] for r in each),
            "reproduces_log": all(r["reproduces_log"] for r in each),
            "safety_overrides": sum(r["safety_overrides"] for r in each),
            "overrides": each[0]["overrides"], "robots": each}


def describe_group(r: dict[str, Any]) -> str:
    """The human-readable report of a group's replay: one line per robot."""
    lines = [f"log              {r['log']}" + ("" if r["log_intact"] else
                                                f" ({r['log_problem']})"),
             f"robots           {len(r['robots'])}, {r['frames']} frames replayed"
             + ("  (every robot reproduces the log)" if r["reproduces_log"] else "")]
    for each in r["robots"]:
        e = each["tracking_error_mm"]
        err = "--" if e["mean"] is None else f"mean {e['mean']:.2f} mm"
        lines.append(f"robot {each['robot']:<11}{each['frames']} frames, max |replayed - "
                     f"logged| {each['max_command_diff']:.3g} rad/s, "
                     f"{each['safety_overrides']} safety overrides, tracking error {err}")
    if r["overrides"]:
        lines.append(f"overrides        {', '.join(r['overrides'])}")
    return "\n".join(lines)


def describe(r: dict[str, Any]) -> str:
    """The human-readable replay report."""
    e = r["tracking_error_mm"]
    err = "--" if e["mean"] is None else f"mean {e['mean']:.2f} mm, max {e['max']:.2f} mm"
    fps = r["replay_frames_per_s"]
    lines = [f"log              {r['log']}" + ("" if r["log_intact"] else
                                                f" ({r['log_problem']})"),
             f"frames           {r['frames']} replayed"
             + (f" at {fps:,.0f} frames/s" if fps else ""),
             f"commands         max |replayed - logged| {r['max_command_diff']:.3g} rad/s, "
             f"{r['pulse_mismatches']} frames with other pulses"
             + ("  (reproduces the log)" if r["reproduces_log"] else ""),
             f"tracking error   {err} ({r['tracking_error_source']})"]
    if "robot" in r:
        lines.insert(1, f"robot            {r['robot']} ({r['safety_overrides']} safety "
                        "overrides replayed)")
    if r["overrides"]:
        lines.append(f"overrides        {', '.join(r['overrides'])}")
    for key in ("plot", "export"):
        if key in r:
            lines.append(f"{key:<17}{r[key]}")
    return "\n".join(lines)
