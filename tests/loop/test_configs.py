"""The example run configurations and the documented dump of a configuration."""

from __future__ import annotations

from datetime import datetime, timezone
from pathlib import Path

import pytest
import yaml
from click.testing import CliRunner

from gpibot.cli import cli
from gpibot.config import ConfigError, build, load_yaml
from gpibot.loop.config import RunConfig, apply_overrides, documented_yaml, load_run_config
from gpibot.loop.session import log_path_for

CONFIGS = Path(__file__).resolve().parents[2] / "configs"


def test_bench_sim_yaml_is_exactly_the_defaults() -> None:
    assert load_run_config(CONFIGS / "bench_sim.yaml") == RunConfig(), \
        "a default changed: regenerate the file with `python tools/bench_config.py`"


@pytest.mark.parametrize("name", ["boebot_serial.yaml", "boebot_bluetooth.yaml"])
def test_hardware_configs_parse_and_name_a_robot_port(name: str) -> None:
    cfg = build(RunConfig, load_yaml(CONFIGS / name), name)
    assert not cfg.simulated and cfg.camera.floor and cfg.camera.tracker
    assert cfg.link.url.startswith("/dev/")
    # They need a floor calibration that only the user can make: the error says so.
    with pytest.raises(ConfigError, match="camera.floor: no such file"):
        load_run_config(CONFIGS / name)


def test_the_commands_before_the_floor_calibration_take_a_config_without_one(
        tmp_path: Path) -> None:
    """README's order: flash the firmware and print the tags before calibrating the floor;
    the hardware config names a floor file that does not exist yet."""
    config = str(CONFIGS / "boebot_bluetooth.yaml")
    runner = CliRunner()
    flashed = runner.invoke(cli, ["firmware", "flash", "/dev/ttyUSB0", "--config", config,
                                  "--dry-run"])
    assert flashed.exit_code == 0, flashed.output
    assert "dry run: nothing sent" in flashed.output
    printed = runner.invoke(cli, ["print", "tags", "--config", config,
                                  "--out", str(tmp_path / "tags.pdf")])
    assert printed.exit_code == 0, printed.output
    assert (tmp_path / "tags.pdf").stat().st_size > 0
    refused = runner.invoke(cli, ["run", "--config", config])
    assert refused.exit_code == 2 and "camera.floor: no such file" in refused.output


def test_a_fake_robot_is_flashed_from_the_command_line_as_docs_flash_md_says() -> None:
    """The default config's sim:// camera films only the bench's own fake robots, which a
    run must drive; flashing drives nothing under the camera, so a named one is fine."""
    flashed = CliRunner().invoke(cli, ["firmware", "flash", "fakebot://cfg?port=programming",
                                       "--set", "link.url=fakebot://cfg",
                                       "--set", "link.wiring=bluetooth"])
    assert flashed.exit_code == 0, flashed.output
    assert "handshake on fakebot://cfg: protocol version" in flashed.output


def test_documented_dump_loads_back_to_the_same_config() -> None:
    cfg = apply_overrides(RunConfig(), ("trajectory.kind=line", "sim.placement_error=[0, 0, 0.1]",
                                        "camera.source='sim://?noise_sigma=3'"))
    text = documented_yaml(cfg, "a header")
    assert text.startswith("# a header\n")
    assert build(RunConfig, yaml.safe_load(text)) == cfg
    assert "# run this long after go (s)" in text


def test_overrides_are_validated_like_the_file() -> None:
    with pytest.raises(ConfigError, match="safety.lost_link_s: expected a number > 0"):
        load_run_config(None, ("safety.lost_link_s=0",))
    with pytest.raises(ConfigError, match="expected KEY=VALUE"):
        load_run_config(None, ("duration_s",))


def test_realtime_priority_stays_below_the_interrupt_threads_and_is_whole() -> None:
    assert load_run_config(None, ("realtime_priority=0",)).realtime_priority == 0
    with pytest.raises(ConfigError, match="realtime_priority: expected a number <= 49, got 50"):
        load_run_config(None, ("realtime_priority=50",))
    with pytest.raises(ConfigError, match="realtime_priority: expected a whole number"):
        load_run_config(None, ("realtime_priority=2.5",))


def test_timestamped_log_names_never_overwrite(tmp_path: Path) -> None:
    started = datetime(2026, 12, 12, 8, 0, 0, tzinfo=timezone.utc)
    pattern = str(tmp_path / "{start}.mcap")
    first = log_path_for(pattern, started)
    assert first is not None and first.name == "20261212T080000Z.mcap"
    first.write_bytes(b"")
    second = log_path_for(pattern, started)
    assert second is not None and second.name == "20261212T080000Z-1.mcap"
    assert log_path_for("", started) is None
    explicit = tmp_path / "mine.mcap"
    explicit.write_bytes(b"")
    assert log_path_for(str(explicit), started) == explicit


@pytest.mark.parametrize(("settings", "says"), [
    (["camera.latency_s=0.05", "camera.latency_source=flash"],
     "Error: --set: camera.latency_source: expected one of config, robot step, screen flash, "
     "got 'flash'"),
    (["camera.latency_source='screen flash'"],
     "Error: command line: camera.latency_source: 'screen flash' says how a number in "
     "camera.latency_s was found, but camera.latency_s is auto"),
])
def test_a_latency_source_is_one_of_the_runs_and_needs_a_number(settings: list[str],
                                                                 says: str) -> None:
    result = CliRunner().invoke(cli, ["run", "--duration", "1", "--log", "",
                                      *(a for s in settings for a in ("--set", s))])
    assert result.exit_code == 2
    lines = result.output.strip().splitlines()
    assert lines[-1].startswith(says), lines
    assert "Traceback" not in result.output


def test_two_robots_ports_naming_one_device_are_refused(tmp_path: Path) -> None:
    device = tmp_path / "ttyUSB0"
    device.write_text("")  # stands in for the device node
    link = tmp_path / "usb-FTDI_FT232R-if00-port0"
    try:
        link.symlink_to(device)
    except OSError:
        pytest.skip("no symbolic links here (Windows without the privilege)")
    (tmp_path / "floor.yaml").write_text("{}\n")
    lab = tmp_path / "lab.yaml"
    lab.write_text(yaml.safe_dump({"camera": {"source": "0", "floor": str(tmp_path / "floor.yaml")},
                                   "robots": [{"marker_id": 0, "port": str(device)},
                                              {"marker_id": 1, "port": str(link)}]}))
    with pytest.raises(ConfigError) as err:
        load_run_config(lab)
    assert str(err.value) == (f"{lab}: robots[1].port: {str(link)!r} is the same as "
                              f"robots[0].port ({device.resolve()}) (robots 1 and 2); each "
                              "robot needs its own")
    com = tmp_path / "com.yaml"
    com.write_text(yaml.safe_dump({"camera": {"source": "0", "floor": str(tmp_path / "floor.yaml")},
                                   "robots": [{"marker_id": 0, "port": "COM3"},
                                              {"marker_id": 1, "port": "com3"}]}))
    with pytest.raises(ConfigError, match=r"robots\[1\].port: 'com3' is the same as "
                                          r"robots\[0\].port \(COM3\)"):
        load_run_config(com)
