"""`gpibot sim boebot`: section 4 of the paper on the simulated bench, as numbers and figures."""

from __future__ import annotations

from pathlib import Path

import click

from gpibot.control.trajectory_config import TRAJECTORIES
from gpibot.jsonout import dumps
from gpibot.outputs import check_figure
from gpibot.sims import boebot as bench
from gpibot.sims.boebot import BoeBotRun, BoeBotScenario
from gpibot.vision.render import CAMERA_PRESETS
from gpibot.vision.synthetic_calibration import RenderedTracker


@click.command("boebot")
@click.option("--config", "config_path", type=click.Path(dir_okay=False, path_type=Path),
              help="YAML scenario (see configs/boebot.yaml); without it, the built-in "
                   "defaults, which that file documents.")
@click.option("--set", "overrides", multiple=True, metavar="KEY=VALUE",
              help="Override one scenario value, e.g. --set controller.min_speed_m_s=0.03 "
                   "(repeatable).")
@click.option("--trajectory", type=click.Choice(TRAJECTORIES),
              help="Reference to follow (default: the config's, a rose).")
@click.option("--fps", type=click.FloatRange(min=0, min_open=True), help="Camera frame rate.")
@click.option("--latency", type=click.FloatRange(min=0),
              help="Age of each pose when it reaches the controller (s).")
@click.option("--noise-px", type=click.FloatRange(min=0),
              help="Marker position noise, std in pixels (times camera.m_per_px).")
@click.option("--duration", type=click.FloatRange(min=0, min_open=True),
              help="Simulated time (s); default: one loop of the trajectory after its ramp.")
@click.option("--seed", type=int, default=0, show_default=True,
              help="Seed of every random stream (frames, pixel noise, slip).")
@click.option("--paper", is_flag=True,
              help="The paper's structure and gains: observers with v = 0, measured position "
                   "in eq. 33, |v_hat| in the gain matrix, no latency prediction, section "
                   "4.3's poles (applied before --set).")
@click.option("--compare-injection", is_flag=True,
              help="Run the integral and the plain observer on the same noise (Fig. 8).")
@click.option("--vision", type=click.Choice(["aruco", "apriltag", "disc"]), is_flag=False,
              flag_value="aruco", default=None,
              help="Measure from rendered 352x288 frames through the real tracker and floor "
                   "calibration (marker kind; default aruco) instead of the noise model.")
@click.option("--camera-preset", type=click.Choice(sorted(CAMERA_PRESETS)), default="default",
              show_default=True,
              help="With --vision: the rendered camera's conditions (hard: an ordinary indoor "
                   "webcam's noise, blur, uneven light, flicker and exposure smear).")
@click.option("--json", "as_json", is_flag=True, help="Print one JSON object on stdout.")
@click.option("--plot", "plot_path", type=click.Path(dir_okay=False, path_type=Path),
              help="Write a PNG: path and reference, errors, wheel commands (Figs. 6-8).")
def boebot(config_path: Path | None, overrides: tuple[str, ...], trajectory: str | None,
           fps: float | None, latency: float | None, noise_px: float | None,
           duration: float | None, seed: int, paper: bool, compare_injection: bool,
           vision: str | None, camera_preset: str, as_json: bool,
           plot_path: Path | None) -> None:
    """Boe-Bot: the flat GPI controller of section 4 on a simulated robot and camera."""
    for item in overrides:
        if "=" not in item:
            raise click.BadParameter(f"expected KEY=VALUE, got {item!r}", param_hint="--set")
    scenario = bench.build_scenario(config_path, overrides, trajectory, paper, fps, latency,
                                    noise_px, duration)
    _, feasibility = bench.prepare(scenario)  # refuses an impossible reference before any run
    head = {"trajectory": scenario.trajectory.kind, "fps": scenario.camera.fps,
             "latency_s": scenario.camera.latency_s, "noise_px": scenario.camera.noise_px,
             "m_per_px": scenario.camera.m_per_px, "seed": seed,
             "design": "paper" if paper else "default",
             "observer": scenario.controller.observer.injection,
             "reference_margin": feasibility.margin, "vision": vision,
             "camera_preset": camera_preset if vision else None}
    if plot_path:
        check_figure(plot_path, "--plot")  # before the runs
    if vision and compare_injection:
        raise click.UsageError("--vision runs one observer; drop --compare-injection")
    if camera_preset != "default" and not vision:
        raise click.UsageError("--camera-preset is for the rendered camera: add --vision")
    if compare_injection:
        runs = bench.compare_injection(scenario, seed)
        report = {**head, **bench.injection_summary(runs)}
        report.pop("observer")
    else:
        eyes = (RenderedTracker(scenario.arena_m, vision, seed=seed, preset=camera_preset)
                if vision else None)
        runs = {scenario.controller.observer.injection: bench.simulate(scenario, seed,
                                                                      eyes)}
        report = {**head, **next(iter(runs.values())).metrics()}
    if plot_path:
        plot(runs, scenario, plot_path)
        report["plot"] = str(plot_path)
    click.echo(dumps(report) if as_json else _text(report))


def _line(name: str, m: dict) -> str:
    e = m["tracking_error_mm"]
    state = "bounded" if m["bounded"] else "NOT BOUNDED"
    return (f"{name:<9} error mean {e['mean']:.2f} mm, rms {e['rms']:.2f} mm, max "
            f"{e['max']:.2f} mm after {m['settling_s']:g} s; roughness "
            f"{m['control_roughness']:.3f} rad/s per frame; saturated "
            f"{100 * m['saturation_fraction']:.1f} %; {m['frames']} frames "
            f"({m['frames_dropped']} lost); {state}")


def _text(r: dict) -> str:
    head = (f"{r['trajectory']} at {r['fps']:g} fps, latency {1e3 * r['latency_s']:g} ms, "
            f"noise {r['noise_px']:g} px x {1e3 * r['m_per_px']:g} mm/px, seed {r['seed']}, "
            f"{r['design']} design; reference uses 1/{r['reference_margin']:.2f} of its "
            "wheel-speed allowance")
    lines = [head]
    if "integral" in r and isinstance(r["integral"], dict):
        lines += [_line("integral", r["integral"]), _line("plain", r["plain"]),
                  f"plain / integral: roughness x{r['roughness_ratio_plain_over_integral']:.2f}"
                  f", mean error x{r['error_ratio_plain_over_integral']:.2f}"]
    else:
        lines.append(_line(r["observer"], r))
    g = r.get("gains") or r.get("integral", {}).get("gains")
    if g:
        lines.append(_gains_line(g))
    if "plot" in r:
        lines.append(f"plot      {r['plot']}")
    return "\n".join(lines)


def _gains_line(g: dict) -> str:
    """The gains in force and, for auto, the rule's figures and conditions."""
    c = g["conditions"]
    comp = ", ".join(f"{k:.4g}" for k in g["compensator_gains"])
    obs = ", ".join(f"{k:.4g}" for k in g["observer_gains"])
    text = f"gains     {g['mode']}: compensator k0..k3 {comp}; observer {obs}"
    rule = g.get("rule")
    if rule:
        text += (f"\n          scale {rule['scale']:.3g} (delay cap {rule['scale_delay']:.3g}, "
                 f"noise cap {rule['scale_noise']:.3g}) from {1 / c['frame_interval_s']:.3g} "
                 f"fps, {1e3 * c['latency_s']:.0f} ms, {1e3 * c['noise_m']:.2g} mm noise; "
                 f"crossover {rule['crossover_rad_s']:.3g} rad/s, phase margin "
                 f"{rule['phase_margin_deg']:.0f} deg with {1e3 * rule['delay_s']:.0f} ms "
                 f"unpredicted delay")
    return text


def plot(runs: dict[str, BoeBotRun], scenario: BoeBotScenario, path: Path) -> None:
    """Path vs reference, error vs time, wheel commands (paper Figs. 6 and 7); with two runs
    the commands of both observers over one window (Fig. 8)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    first = next(iter(runs.values()))
    fig, ax = plt.subplots(2, 2, figsize=(12, 9), constrained_layout=True)
    a = ax[0, 0]
    a.plot(first.reference[:, 0], first.reference[:, 1], "k--", lw=1, label="reference")
    for name, run in runs.items():
        a.plot(run.pose[:, 0], run.pose[:, 1], lw=1, label=f"robot ({name})")
    x0, x1, y0, y1 = scenario.arena_m
    a.plot([x0, x1, x1, x0, x0], [y0, y0, y1, y1, y0], color="0.6", lw=0.8)
    a.set(xlabel="x1 (m)", ylabel="x2 (m)", title="path (Fig. 7)", aspect="equal")
    a.legend(loc="upper right", fontsize=8)
    a = ax[0, 1]
    for name, run in runs.items():
        a.plot(run.t, 1e3 * run.error_m(), lw=0.8, label=name)
    a.axvline(first.settle_s, color="0.5", ls=":", label="settling")
    a.set(xlabel="t (s)", ylabel="|error| (mm)", title="tracking error")
    a.legend(fontsize=8)
    a = ax[1, 0]
    a.plot(first.t, first.wheels[:, 0], lw=0.6, label="left")
    a.plot(first.t, first.wheels[:, 1], lw=0.6, label="right")
    limit = scenario.controller.wheel_limit()
    for s in (-limit, limit):
        a.axhline(s, color="0.5", ls=":")
    a.set(xlabel="t (s)", ylabel="wheel speed command (rad/s)",
          title=f"wheel commands, {next(iter(runs))} observer (Fig. 6)")
    a.legend(fontsize=8)
    a = ax[1, 1]
    t0 = first.settle_s
    for name, run in runs.items():
        win = (run.t >= t0) & (run.t <= t0 + 15)
        a.plot(run.t[win], run.wheels[win, 0], lw=0.8, label=f"left, {name}")
    a.set(xlabel="t (s)", ylabel="rad/s", title="left wheel command, 15 s window (Fig. 8)")
    a.legend(fontsize=8)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
