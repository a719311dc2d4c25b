"""`gpibot sim generator`: reproduce section 3 of the paper, as numbers and as a figure."""

from __future__ import annotations

from pathlib import Path

import click

from gpibot import config
from gpibot.jsonout import dumps
from gpibot.outputs import check_figure
from gpibot.sims.generator import GeneratorScenario, summary


@click.command("generator")
@click.option("--config", "config_path", type=click.Path(dir_okay=False, path_type=Path),
              help="YAML scenario (see configs/generator.yaml); defaults are the paper's.")
@click.option("--set", "overrides", multiple=True, metavar="KEY=VALUE",
              help="Override one scenario value, e.g. --set observer.wn=30 (repeatable).")
@click.option("--no-sweep", is_flag=True, help="Skip the gain-mismatch sweep (faster).")
@click.option("--json", "as_json", is_flag=True, help="Print one JSON object on stdout.")
@click.option("--plot", "plot_path", type=click.Path(dir_okay=False, path_type=Path),
              help="Write a PNG with the paper's panels (Figs. 1 and 2, and the sweep).")
def generator(config_path: Path | None, overrides: tuple[str, ...], no_sweep: bool,
              as_json: bool, plot_path: Path | None) -> None:
    """Synchronous generator: 1 -> 0.6 rad manoeuvre, gain-mismatch sweep, short circuit."""
    scenario = (config.load(GeneratorScenario, config_path) if config_path
                else GeneratorScenario())
    for item in overrides:
        key, sep, value = item.partition("=")
        if not sep:
            raise click.BadParameter(f"expected KEY=VALUE, got {item!r}", param_hint="--set")
        scenario = config.replace_path(scenario, key.strip(), value.strip())
    if plot_path:
        check_figure(plot_path, "--plot")
    result = summary(scenario, sweep=not no_sweep,
                     progress=lambda msg: click.echo(f"simulating {msg} ...", err=True))
    report = result["summary"]
    if plot_path:
        from gpibot.sims.generator_plot import plot

        plot(result["runs"], scenario, plot_path)
        report["plot"] = str(plot_path)
    if as_json:
        click.echo(dumps(report))
        return
    click.echo(_table(report))


def _fmt(value: float | None) -> str:
    return "none" if value is None else f"{value:.3f}"


def _table(r: dict) -> str:
    sc = r["short_circuit"]
    lines = [
        f"final angle            {r['final_angle_rad']:.4f} rad (target {r['target_angle_rad']})",
        f"max tracking error     {r['max_tracking_error_rad']:.4f} rad after the clutch "
        f"closes (t >= {r['clutch_eps_s']} s)",
        f"short circuit          max deviation {sc['max_deviation_rad']:.3f} rad, back within "
        f"{sc['settled_below_rad']} rad {sc['recovery_s']:.2f} s after the fault",
    ]
    if "kappa_stable_min" in r:
        ti = r["kappa_tracking_interval"]
        sep = r["separate_mismatch"]
        lines += [
            f"stable for kappa       >= {r['kappa_stable_min']:.3f} "
            f"(tried up to {r['kappa_stable_max_tried']:g}; paper: [0.95, inf))",
            f"tracks within {r['tracked_error_rad']} rad for kappa in "
            + (f"[{ti[0]:.3f}, {ti[1]:.3f}]" if ti else "no tried value"),
            f"separate b2, b3 errors  on a {sep['points']}-point grid the smallest stable "
            f"kappa_b2 kappa_b3 is {_fmt(sep['min_stable_product'])}, the largest unstable "
            f"{_fmt(sep['max_unstable_product'])}",
        ]
    if "plot" in r:
        lines.append(f"plot                   {r['plot']}")
    return "\n".join(lines)
