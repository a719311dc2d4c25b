"""`gpibot run`: close the loop around the robot (or the simulated bench) and log it."""

from __future__ import annotations

import sys
from pathlib import Path
from typing import TYPE_CHECKING, Any

import click

from gpibot.commands.view import FOXGLOVE_HELP, PUBLIC_HELP, VIEW_HELP
from gpibot.control.trajectory_config import TRAJECTORIES

GROUP_CHOICES = ("phase", "formation", "swap")
ON_FAULT_CHOICES = ("hold", "stop-all")
"""--group and --on-fault: `gpibot.control.group`'s GROUP_KINDS (but none) and ON_FAULT,
spelt out so that `gpibot run --help` does not import scipy (tests/loop/test_group.py
checks they agree)."""

if TYPE_CHECKING:
    from gpibot.loop.metrics import RunSummary


@click.command("run")
@click.option("--config", "config_path", type=click.Path(dir_okay=False, path_type=Path),
              multiple=True,
              help="YAML run configuration (configs/bench_sim.yaml, boebot_serial.yaml, "
                   "boebot_bluetooth.yaml); default: the simulated bench. Repeat to merge "
                   "files in order (e.g. then a gpibot calibrate servos fragment).")
@click.option("--camera", metavar="SRC", help="Camera: 0, /dev/video2, a video file, an "
              "image folder, or sim://[?key=value...] (camera.source).")
@click.option("--port", metavar="URL", help="Robot port: /dev/ttyUSB0, /dev/rfcomm0, COM5, "
              "socket://host:port or fakebot:// (link.url).")
@click.option("--trajectory", type=click.Choice(TRAJECTORIES), help="Reference "
              "(trajectory.kind).")
@click.option("--robots", "robots", type=click.IntRange(min=1), metavar="N",
              help="Robots under the one camera: on the simulated bench N robots with "
                   "their own tags and fake robots; a config's robots: list must list N.")
@click.option("--group", "group_kind", type=click.Choice(GROUP_CHOICES),
              help="The group's references (group.kind): each robot on its own curve "
                   "phase-shifted, a formation, or robots swapping places round the centre "
                   "(group.swap.path).")
@click.option("--on-fault", "on_fault", type=click.Choice(ON_FAULT_CHOICES),
              help="When one robot of a group faults: hold (it stops, the others keep clear "
                   "of it) or stop-all (group.on_fault).")
@click.option("--duration", type=click.FloatRange(min=0), metavar="S",
              help="Seconds to drive after go; 0: the trajectory's horizon (duration_s).")
@click.option("--log", "log_path", metavar="PATH", help="Session log (.mcap); '' for none "
              "(log.path, default sessions/<UTC start>.mcap).")
@click.option("--video", is_flag=True, help="Store the camera frames in the log.")
@click.option("--set", "overrides", multiple=True, metavar="KEY=VALUE",
              help="Override any config value, e.g. --set controller.compensator.wn1=2.2.")
@click.option("--json", "as_json", is_flag=True, help="Print the summary as one JSON object.")
@click.option("--status/--no-status", default=None,
              help="Status line on stderr (default: when stderr is a terminal).")
@click.option("--quiet", "-q", is_flag=True, help="No progress messages on stderr.")
@click.option("--print-config", is_flag=True,
              help="Print the resolved configuration, every key documented, and exit.")
@click.option("--view", "view_address", metavar="[HOST:]PORT", help=VIEW_HELP)
@click.option("--view-public", is_flag=True, help=PUBLIC_HELP)
@click.option("--foxglove", metavar="[HOST:]PORT", is_flag=False, flag_value="127.0.0.1:8765",
              help=FOXGLOVE_HELP)
@click.option("--foxglove-public", is_flag=True, help="Allow --foxglove on a non-loopback "
              "address.")
@click.option("--foxglove-origin", "foxglove_origins", multiple=True, metavar="ORIGIN",
              help="A web page allowed to connect to --foxglove (repeatable), e.g. "
                   "http://localhost:8080 for a self-hosted Foxglove; default: "
                   "https://app.foxglove.dev. Clients that send no Origin always connect.")
def run_command(config_path: tuple[Path, ...], camera: str | None, port: str | None,
                trajectory: str | None, robots: int | None, group_kind: str | None,
                on_fault: str | None, duration: float | None, log_path: str | None,
                video: bool, overrides: tuple[str, ...], as_json: bool, status: bool | None,
                quiet: bool, print_config: bool, view_address: str | None = None,
                view_public: bool = False, foxglove: str | None = None,
                foxglove_public: bool = False, foxglove_origins: tuple[str, ...] = ()) -> None:
    """Drive the robot along a trajectory with the GPI controller, at the camera rate.

    With no options: the simulated bench in real time (the synthetic camera filming the
    simulated Boe-Bot, driven by the fake robot through the real byte protocol). Ends with a
    summary; exits 1 if a safety rule stopped the robot, 2 on a configuration or device
    error.
    """
    from gpibot.config import overrides_from
    from gpibot.jsonout import dumps
    from gpibot.loop.config import check, documented_yaml, load_run_config, with_robots
    from gpibot.loop.status import StatusLine
    from gpibot.process import prompt_thread_switches, stop_on_signals
    from gpibot.shell import invocation
    from gpibot.view.serve import run_viewed

    options = {"camera.source": camera, "link.url": port, "trajectory.kind": trajectory,
               "duration_s": duration, "log.path": log_path, "log.video": video or None,
               "group.kind": group_kind, "group.on_fault": on_fault}
    cfg = load_run_config(config_path or None, overrides_from(options) + overrides)
    if robots is not None:
        cfg = check(with_robots(cfg, robots), "--robots")
    if print_config:
        names = ", ".join(map(str, config_path)) or "defaults"
        click.echo(documented_yaml(cfg, f"gpibot run configuration ({names})"), nl=False)
        return
    if status is None:
        status = sys.stderr.isatty()

    def say(msg: str) -> None:
        if not quiet:
            click.echo(msg, err=True)

    with stop_on_signals() as stop, prompt_thread_switches():
        result = run_viewed(cfg, view_address, view_public, stop=stop,
                            status=StatusLine(status), say=say, foxglove=foxglove,
                            foxglove_public=foxglove_public,
                            foxglove_origins=foxglove_origins or None,
                            command_line=invocation())
    if as_json:
        click.echo(dumps(result.summary))
    else:
        click.echo(describe(result.summary))
    if result.safety_stop:
        sys.exit(1)


def _ms(value: float | None) -> str:
    return "--" if value is None else f"{value:.1f}"


def _robot_line(r: dict[str, Any]) -> str:
    e = r["tracking_error_mm"]
    err = "--" if e["mean"] is None else f"mean {e['mean']:.2f} mm, max {e['max']:.2f} mm"
    fault = f"; stopped: {r['fault']}" if r["fault"] else ""
    return (f"  robot {r['robot']:<3}     marker {r['marker_id']}: {err}, "
            f"{r['frames_tracked']} of {r['frames']} frames tracked{fault}")


def _group_line(g: dict[str, Any]) -> str:
    dist = ("--" if g["min_distance_m"] is None else
            f"{g['min_distance_m']:.3f} m ({g['min_distance_source']})")
    reached = ("" if g["reached"] is None else
               f", {g['reached']} of {g['n']} robots at their goal"
               + ("" if g["time_to_goal_s"] is None else f" by {g['time_to_goal_s']:.1f} s"))
    return (f"group            {g['kind']}, {g['n']} robots: closest centres {dist}, safety "
            f"distance {g['safety_distance_m']:g} m ({g['safety_method']}), "
            f"{g['interventions']} interventions{reached}; on a fault: {g['on_fault']}")


def describe(s: RunSummary) -> str:
    """The human-readable summary of a run."""
    e, lat, host, link = s.tracking_error_mm, s.latency_ms, s.host_ms, s.link
    err = (f"-- (no frame after settle_s = {s.tracking_error_after_s:g} s)"
           if e["mean"] is None else
           f"mean {e['mean']:.2f} mm, rms {e['rms']:.2f} mm, max {e['max']:.2f} mm")
    repeats = link.sends_per_ack
    lines = [
        f"ended            {s.ended}",
        f"frames           {s.frames} processed, {s.dropped_frames} dropped "
        f"({s.dropped_by_camera} by the camera, {s.skipped_by_loop} skipped by the "
        f"loop), {s.frames_tracked} tracked, {s.frames_late} too old",
        f"tracking error   {err}" + ("" if e["mean"] is None else
                                         f" ({s.tracking_error_source}, after "
                                         f"{s.tracking_error_after_s:g} s)"),
        f"latency          capture -> applied by the robot: p50 {_ms(lat['p50'])} ms, "
        f"p95 {_ms(lat['p95'])} ms",
        f"host time        frame available -> command to the link: p50 "
        f"{_ms(host['p50'])} ms, p99 {_ms(host['p99'])} ms; scheduling {s.scheduling}",
        f"link             {link.frames_acked} commands acknowledged"
        + ("" if repeats is None else f", each sent {repeats:.1f} times on average (the "
                                      "stream's repeats, not losses)")
        + f"; {link.frames_lost} lost, {link.check_failures} check failures, "
        f"{link.robot_resets} robot resets, rtt p50 "
        f"{_ms(link.rtt_ms['p50'])} ms",
        f"log              {s.log or 'none'}",
    ]
    if s.group is not None and s.group["n"] > 1:
        lines[2:3] = [f"tracking error   worst robot: {err}"] + [_robot_line(r)
                                                               for r in s.robots]
        lines.insert(-1, _group_line(s.group))
    if s.log:
        from gpibot.shell import join

        replay = ["gpibot", "replay", s.log, "--plot", str(Path(s.log).with_suffix(".png"))]
        lines.append(f"replay it        {join(replay)}")
    return "\n".join(lines)
