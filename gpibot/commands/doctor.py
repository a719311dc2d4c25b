"""`gpibot doctor`: the first session's checklist, one verdict per step."""

from __future__ import annotations

import sys
from pathlib import Path

import click

from gpibot.config import overrides_from
from gpibot.jsonout import dumps
from gpibot.loop.config import check, load_run_config, with_robots


@click.command("doctor")
@click.option("--config", "config_path", multiple=True,
              type=click.Path(dir_okay=False, path_type=Path),
              help="YAML run configuration, as for gpibot run (repeat to merge: the robot's "
                   "config, then its servo calibration); default: the simulated bench.")
@click.option("--camera", metavar="SRC", help="Camera (camera.source), as for gpibot run.")
@click.option("--port", metavar="URL", help="Robot port (link.url), as for gpibot run.")
@click.option("--set", "overrides", multiple=True, metavar="KEY=VALUE",
              help="Override any config value, e.g. --set sim.faults.corrupt=0.01.")
@click.option("--robots", type=click.IntRange(1, 16), metavar="N",
              help="A group of N robots on the simulated bench (a config's robots: list "
                   "says how many on a real one): each robot's steps, every tag, and the "
                   "roll call (which port moves which tag).")
@click.option("--servos", "servos_path", type=click.Path(dir_okay=False, path_type=Path),
              help="The servo calibration to check (what gpibot calibrate servos --out "
                   "wrote); default: the configuration's link.trims.")
@click.option("--frames", default=300, show_default=True, type=click.IntRange(50, 5000),
              help="Frames of the receive test, back to back.")
@click.option("--json", "as_json", is_flag=True,
              help='Print {"ok": ..., "steps": [{"name", "ok", "detail", "fix"}, ...]}.')
def doctor_command(config_path: tuple[Path, ...], camera: str | None, port: str | None,
                   overrides: tuple[str, ...], robots: int | None, servos_path: Path | None,
                   frames: int, as_json: bool) -> None:
    """Walk the first session's checklist: port, eb500 status pin, firmware, a receive test,
    the watchdog seen by the camera, resets, camera, floor and servo calibrations. A group
    (a robots: list, or --robots N): each robot's steps, every tag seen, and a roll call
    (each port turns its robot: which port moves which tag).

    Prints a verdict per step and the fix for each failure; exits 1 if a step fails. With
    no hardware options: the simulated bench, in simulated time."""
    from gpibot.bringup.doctor import run_doctor

    given = overrides_from({"camera.source": camera, "link.url": port})
    cfg = load_run_config(config_path or None, given + overrides)
    if robots is not None:
        cfg = check(with_robots(cfg, robots), "--robots")
    servos: tuple[tuple[int, ...], str] | None = None
    if servos_path is not None and cfg.n_robots > 1:
        raise click.BadParameter("a group's robots each name their servo calibration "
                                 "(robots[i].servo)", param_hint="--servos")
    if servos_path is not None:
        servos = ((), str(servos_path))
        if servos_path.is_file():
            servos = (load_run_config(servos_path).link.trims, str(servos_path))
    say = (lambda msg: None) if as_json else (lambda msg: click.echo(msg, err=True))
    steps = run_doctor(cfg, frames=frames, servos=servos, say=say)
    ok = all(s.ok is not False for s in steps)
    if as_json:
        click.echo(dumps({"ok": ok, "steps": [s.as_dict() for s in steps]}))
    else:
        width = max(11, *(len(s.label) for s in steps))
        for s in steps:
            mark = {True: "ok  ", False: "FAIL", None: "--  "}[s.ok]
            click.echo(f"{mark} {s.label:<{width}} {s.detail}")
            if s.ok is False and s.fix:
                click.echo(f"     {'':<{width}} fix: {s.fix}")
        click.echo("all steps passed" if ok else "some steps failed")
    if not ok:
        sys.exit(1)
