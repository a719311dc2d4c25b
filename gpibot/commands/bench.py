"""`gpibot bench`: host time per frame by stage, and replay throughput."""

from __future__ import annotations

from pathlib import Path

import click

from gpibot.jsonout import dumps
from gpibot.loop.config import load_run_config


@click.command("bench")
@click.option("--frames", default=600, show_default=True, type=click.IntRange(10, 100_000),
              help="Frames timed at each size (rendered first, not timed).")
@click.option("--size", "sizes", multiple=True, default=("352x288", "1280x720"),
              show_default=True, help="Frame sizes WIDTHxHEIGHT (repeatable).")
@click.option("--replay-frames", default=20_000, show_default=True,
              type=click.IntRange(100, 10_000_000), help="Length of the replayed session.")
@click.option("--gap-ms", default=0.0, show_default=True, type=click.FloatRange(0, 1000),
              help="Idle time between timed frames, ms. 0: back to back (the loop's own "
                   "work, warm); 33: idle between frames as at 30 fps, the live loop's case.")
@click.option("--config", "config_path", type=click.Path(dir_okay=False, path_type=Path),
              help="Run configuration whose controller and trajectory are timed.")
@click.option("--json", "as_json", is_flag=True, help="Print one JSON object.")
def bench_command(frames: int, sizes: tuple[str, ...], replay_frames: int, gap_ms: float,
                  config_path: Path | None, as_json: bool) -> None:
    """Host time per frame by stage (decode, track, control, send, log) and replay speed."""
    from gpibot.benchmark.timing import benchmark, parse_size, table

    try:
        dims = tuple(parse_size(s) for s in sizes)
    except ValueError as exc:
        raise click.BadParameter(str(exc), param_hint="--size") from None
    cfg = load_run_config(config_path)
    result = benchmark(cfg, dims, frames, replay_frames,
                       progress=lambda msg: click.echo(msg, err=True), gap_s=gap_ms / 1e3)
    click.echo(dumps(result) if as_json else table(result))
