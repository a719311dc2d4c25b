"""`gpibot camera`: what a camera offers, the mode to use, and its latency."""

from __future__ import annotations

import functools
from pathlib import Path

import click

from gpibot.jsonout import dumps
from gpibot.loop.config import load_run_config
from gpibot.vision.probe import describe, probe


@click.group("camera")
def camera_group() -> None:
    """Cameras: their modes, open time, measured rate and latency."""


@camera_group.command("probe")
@click.argument("source", required=False)
@click.option("--config", "config_path", type=click.Path(dir_okay=False, path_type=Path),
              multiple=True, help="Run configuration whose camera.* settings to probe "
                                  "with (mode, backend, exposure); default: the defaults.")
@click.option("--seconds", default=3.0, show_default=True, type=click.FloatRange(min=0.5),
              help="How long to read each mode, s.")
@click.option("--json", "as_json", is_flag=True, help="Print the report as one JSON object.")
def probe_command(source: str | None, config_path: tuple[Path, ...], seconds: float,
                  as_json: bool) -> None:
    """Describe SOURCE (default: camera.source): a camera's modes (format, size, rate) as far
    as its backend tells, the time it took to open, the rate measured in each format at the
    loop's size, and the mode recommended for the loop; a video file, an image folder or the
    synthetic camera as it is."""
    cam = load_run_config(list(config_path) or None, bench=False).camera
    report = probe(source or cam.source, width=cam.width, height=cam.height, fps=cam.fps,
                   seconds=seconds, options=cam.options)
    click.echo(dumps(report) if as_json else describe(report))


@camera_group.command("latency")
@click.argument("source", required=False)
@click.option("--config", "config_path", type=click.Path(dir_okay=False, path_type=Path),
              multiple=True, help="Run configuration whose camera.* settings to open the "
                                  "camera with, as gpibot run does; default: the defaults.")
@click.option("--out", "out_path", type=click.Path(dir_okay=False, path_type=Path),
              help="Write the config fragment with camera.latency_s (gpibot run --config "
                   "FILE takes it).")
@click.option("--flips", default=50, show_default=True, type=click.IntRange(10, 1000),
              help="How many times the square flips.")
@click.option("--interval", "interval_s", default=0.6, show_default=True,
              type=click.FloatRange(0.25, 5.0), help="Mean time between flips, s.")
@click.option("--view", "address", default="127.0.0.1:0", show_default=True,
              metavar="[HOST:]PORT", help="Where to serve the flashing page.")
@click.option("--view-public", "public", is_flag=True,
              help="Allow --view on an address other than loopback (the page of another "
                   "machine's screen).")
@click.option("--json", "as_json", is_flag=True, help="Print the result as one JSON object.")
def latency_command(source: str | None, config_path: tuple[Path, ...], out_path: Path | None,
                    flips: int, interval_s: float, address: str, public: bool,
                    as_json: bool) -> None:
    """Measure the camera's latency with a flash on a screen: a page flips a square between
    black and white at known times, the camera films it, and the delay from each flip to
    the first frame that shows it gives the median and spread over the flips. SOURCE
    (default: camera.source) is opened as gpibot run opens it. The screen's own delay is
    included, so the figure is an upper bound."""
    from gpibot.outputs import check_writable
    from gpibot.process import stop_on_signals
    from gpibot.view.flash import FlashSession, serve
    from gpibot.view.server import parse_address
    from gpibot.vision.camera import DeviceSource, open_source
    from gpibot.vision.flash_latency import fragment_text

    parse_address(address, public=public)  # before a camera that takes seconds to open
    if out_path is not None:
        check_writable(out_path, "--out")
    cam = load_run_config(list(config_path) or None, bench=False).camera
    url = source or cam.source
    say = functools.partial(click.echo, err=True)
    session = FlashSession(flips, interval_s)
    with stop_on_signals() as stop, open_source(url, width=cam.width, height=cam.height,
                                                fps=cam.fps, clock=session.clock,
                                                options=cam.options) as camera:
        stamps = camera.stamp if isinstance(camera, DeviceSource) else "host"
        result, paints = serve(camera, session, address, public, stop=stop, say=say)
    if out_path is not None:
        out_path.parent.mkdir(parents=True, exist_ok=True)
        out_path.write_text(fragment_text(result, url, out_path.name, stamps),
                            encoding="utf-8")
    e = result.estimate
    if as_json:
        click.echo(dumps({
            "latency_s": e.latency_s, "latency_spread_s": e.spread_s,
            "latency_source": e.source, "samples_s": list(e.samples),
            "flips": result.flips, "seen": result.seen, "levels": list(result.levels),
            "noise": result.noise, "patch_share": result.patch_share,
            "frame_interval_s": result.frame_interval_s, "stamps": stamps,
            "painted_late_s": (paints.painted - paints.due).tolist(),
            "out": str(out_path) if out_path else None}))
        return
    click.echo(result.describe())
    click.echo(f"  {paints.describe()}")
    click.echo(f"  the frames' age at their {stamps} stamps, as gpibot run stamps them")
    if out_path is not None:
        click.echo(f"out    {out_path} (gpibot run --config {out_path})")
