"""Bad inputs across commands get one clear line naming the file, key, flag or byte, and exit
status 2: output paths, figure formats, duplicate YAML keys, a damaged stored config, tracker
files, unknown keys."""

from __future__ import annotations

import json
import shutil
from pathlib import Path
from typing import Any

import pytest
from click.testing import CliRunner

from gpibot.cli import cli
from gpibot.config import ConfigError, load_yaml, parse_yaml, unknown_key
from gpibot.log import SessionWriter, read_session
from gpibot.testing import crafted
from gpibot.vision.calibration import load_camera, load_floor
from gpibot.vision.marker import aruco_dictionary
from gpibot.vision.pipeline import load_tracker

REPO = Path(__file__).resolve().parents[1]


def _fails(args: list[str], *parts: str) -> str:
    result = CliRunner().invoke(cli, [str(a) for a in args])
    assert result.exit_code == 2, result.output
    assert result.exception is None or isinstance(result.exception, SystemExit), result.output
    line = result.output.strip().splitlines()[-1]
    for part in parts:
        assert part in line, line
    return line


@pytest.fixture
def afile(tmp_path: Path) -> Path:
    """A plain file where a folder would be."""
    path = tmp_path / "afile"
    path.write_text("")
    return path


# -- output paths ------------------------------------------------------------------------

@pytest.mark.parametrize("args", [
    ["--export", "csv", "--out", "{afile}/steps.csv"],
    ["--export", "mat", "--out", "{afile}/steps.mat"],
    ["--plot", "{afile}/x.png"],
])
def test_replay_output_under_a_file_is_named_before_replaying(afile: Path, args: list[str]
                                                              ) -> None:
    # The check comes before the log is read: any existing file serves as LOG.
    args = [a.format(afile=afile) for a in args]
    _fails(["replay", afile, *args], args[-1], f"{afile} is a file, not a folder")


def test_replay_export_default_path_under_a_file(tmp_path: Path) -> None:
    log = tmp_path / "s.mcap"
    log.write_bytes(b"")
    (tmp_path / "s.csv").mkdir()
    _fails(["replay", log, "--export", "csv"], "--export", "is a folder")


@pytest.mark.parametrize("name,message", [
    ("figs.docx", ".docx is not a figure format; use .png, .pdf or .svg"),
    ("figs", "no suffix names the format"),
])
@pytest.mark.parametrize("command", [["replay", "{log}"], ["sim", "generator"],
                                     ["sim", "boebot"]])
def test_plot_in_an_unknown_format_fails_first(tmp_path: Path, command: list[str], name: str,
                                               message: str) -> None:
    log = tmp_path / "s.mcap"
    log.write_bytes(b"")
    _fails([c.format(log=log) for c in command] + ["--plot", tmp_path / name], "--plot",
           message)


@pytest.mark.parametrize("command", [["sim", "generator"], ["sim", "boebot"]])
def test_sim_plot_under_a_file_fails_first(afile: Path, command: list[str]) -> None:
    _fails([*command, "--plot", afile / "x.png"], "--plot", "is a file, not a folder")


def test_replay_outputs_into_missing_folders_are_made(sim_session, tmp_path: Path) -> None:
    log, _ = sim_session
    plot, table = tmp_path / "new" / "x.png", tmp_path / "newer" / "deeper" / "steps.csv"
    result = CliRunner().invoke(cli, ["replay", str(log), "--plot", str(plot), "--export",
                                      "csv", "--out", str(table)])
    assert result.exit_code == 0, result.output
    assert plot.stat().st_size > 0 and table.read_text().startswith("frame,")


def test_session_log_under_a_file(afile: Path) -> None:
    _fails(["run", "--log", afile / "s.mcap"], "session log", "is a file, not a folder")


# -- the stored config of a log -----------------------------------------------------------

def test_a_flipped_bit_in_the_stored_config_names_the_byte(sim_session, tmp_path: Path
                                                           ) -> None:
    path = crafted.flipped_config_bit(sim_session[0], tmp_path / "flipped.mcap")
    _fails(["replay", path], str(path), "config.yaml attachment: byte", "(0xf4) is not UTF-8",
           "the log is damaged")


def test_a_stored_config_with_a_duplicate_key_is_refused(tmp_path: Path) -> None:
    path = crafted.duplicate_key_config(tmp_path / "dup.mcap")
    _fails(["replay", path], f"{path}: config.yaml: line 2", "duplicate key 'settle_s'")


# -- duplicate keys, in every YAML the project reads ---------------------------------------

def test_duplicate_keys_are_refused_with_file_line_and_key(tmp_path: Path) -> None:
    cfg = tmp_path / "run.yaml"
    cfg.write_text("camera:\n  width: 352\nlink:\n  baud: 9600\ncamera:\n  height: 288\n")
    _fails(["run", "--config", cfg], f"{cfg}: line 5, column 1",
           "duplicate key 'camera' (first on line 1)")
    with pytest.raises(ConfigError, match=r"line 1, column 11: .*duplicate key 'b'"):
        parse_yaml("a: {b: 1, b: 2}", "f")
    with pytest.raises(ConfigError, match=r"line 4, column 5: .*duplicate key 'x'"):
        parse_yaml("- a: 1\n- b:\n    x: 1\n    x: 2\n", "f")
    # Merge keys are meant to be overridden, and aliases repeat values, not keys.
    assert parse_yaml("b: &b {a: 1}\nc:\n  <<: *b\n  a: 2\nd: *b\n", "f") == {
        "b": {"a": 1}, "c": {"a": 2}, "d": {"a": 1}}


@pytest.mark.parametrize("loader,text", [
    (load_yaml, "a: 1\na: 2\n"),
    (load_tracker, "tracker:\n  roi_half_px: 40\n  roi_half_px: 50\n"),
    (load_floor, "floor: {}\nfloor: {}\n"),
    (load_camera, "camera: {}\ncamera: {}\n"),
    # OpenCV's own files, which OpenCV reads keeping the first key silently.
    (load_camera, "%YAML:1.0\n---\nimage_width: 640\nimage_height: 480\nimage_width: 320\n"),
    (aruco_dictionary, "%YAML:1.0\nnmarkers: 1\nmarkersize: 4\nnmarkers: 2\n"),
])
def test_every_yaml_reader_refuses_duplicate_keys(tmp_path: Path, loader, text: str) -> None:
    path = tmp_path / "dup.yml"
    path.write_text(text)
    with pytest.raises(ConfigError, match=rf"^{path}: line \d+, column \d+: invalid YAML: "
                                          rf"duplicate key"):
        loader(str(path))


def test_duplicate_keys_in_a_sim_generator_config(tmp_path: Path) -> None:
    cfg = tmp_path / "gen.yaml"
    cfg.write_text("dt: 0.001\ndt: 0.002\n")
    _fails(["sim", "generator", "--config", cfg], str(cfg), "duplicate key 'dt'")


# -- files the run configuration points to -------------------------------------------------

@pytest.mark.parametrize("content", ["", "controller: {}\n"])
def test_a_tracker_file_without_a_tracker_section_is_refused(tmp_path: Path, content: str
                                                             ) -> None:
    tracker = tmp_path / "empty.yaml"
    tracker.write_text(content)
    _fails(["run", "--set", f"camera.tracker={tracker}"], f"{tracker}: no tracker section")


def test_the_bench_config_is_not_a_tracker_file() -> None:
    bench = REPO / "configs" / "bench_sim.yaml"
    _fails(["run", "--set", f"camera.tracker={bench}"], f"{bench}: no tracker section")


def test_missing_tracker_file_is_named_at_config_time(tmp_path: Path) -> None:
    _fails(["run", "--set", f"camera.tracker={tmp_path / 'no.yaml'}"],
           "camera.tracker: no such file")


def test_a_floor_file_with_the_simulated_camera_is_refused(tmp_path: Path) -> None:
    floor = tmp_path / "floor.yaml"
    shutil.copy(REPO / "configs" / "tracker_aruco.yaml", floor)
    _fails(["run", "--set", f"camera.floor={floor}"], "camera.floor: the sim:// camera brings "
                                                      "its own floor calibration")


# -- unknown keys ---------------------------------------------------------------------------

def test_an_unknown_sim_key_names_the_key_and_the_closest() -> None:
    line = _fails(["run", "--camera", "sim://?fov=2"],
                  "sim://?fov=2: fov: unknown key; did you mean field_of_view_m?")
    assert len(line) < 100, line


def test_unknown_key_messages() -> None:
    keys = ["width", "height", "fps", "field_of_view_m", "marker", "marker_supersample"]
    assert unknown_key("fsp", keys) == "unknown key; did you mean fps?"
    assert unknown_key("heigth", keys) == "unknown key; did you mean height?"
    assert unknown_key("marker_size", keys) == ("unknown key; did you mean marker or "
                                                "marker_supersample?")
    assert unknown_key("zzz", keys) == f"unknown key; expected one of: {', '.join(keys)}"
    many = [f"key_{i}" for i in range(40)]
    assert unknown_key("zzz", many).startswith("unknown key; expected one of 40 keys: key_0,")


def test_a_bad_file_behind_a_sim_key_names_the_item_not_the_bench_scene(tmp_path: Path) -> None:
    missing = tmp_path / "no.yml"
    line = _fails(["run", "--camera", f"sim://?marker.dictionary={missing}"],
                  f"sim://?marker.dictionary={missing}: marker.dictionary: {missing}: no such "
                  f"dictionary file")
    assert "field_of_view_m" not in line  # the bench's scene, which the user did not type


# -- crafted logs: bounds, payloads that do not fit their schema, deep nesting ------------

def _replay(path: Path) -> tuple[int, str]:
    result = CliRunner().invoke(cli, ["replay", str(path), "--json"])
    assert result.exception is None or isinstance(result.exception, SystemExit), result.output
    assert "Traceback" not in result.output
    return result.exit_code, result.output


@pytest.mark.parametrize(("topic", "k", "payload", "says"), crafted.BAD_PAYLOADS)
def test_a_payload_that_does_not_fit_its_schema_ends_the_replay_there(
        sim_session, tmp_path: Path, topic: str, k: int, payload: Any, says: str) -> None:
    path = tmp_path / "bad.mcap"
    crafted.copy_with(sim_session[0], path, replace={(topic, k): payload})
    code, output = _replay(path)
    assert code == 3, output  # replayed, not whole
    warning = next(line for line in output.splitlines() if line.startswith("warning:"))
    assert says in warning and "replaying the" in warning, warning
    report = json.loads(output[output.index("{"):])
    assert not report["log_intact"] and 0 < report["frames"] <= k + 1


def test_json_nested_100000_deep_is_a_reason_not_a_traceback(tmp_path: Path) -> None:
    s = read_session(crafted.deep_json(tmp_path / "deep.mcap"))
    assert s.problem is not None and "on /event is nested too deep to decode" in s.problem


def test_a_chunk_claiming_a_tebibyte_is_refused(sim_session, tmp_path: Path) -> None:
    path = crafted.chunk_claiming(sim_session[0], tmp_path / "tib.mcap", 1 << 40)
    s = read_session(path)
    assert s.problem is not None and "claims 1,099,511,627,776 bytes decompressed" in s.problem
    assert _replay(path)[0] == 3


def test_a_zstd_bomb_is_read_no_further_than_it_claims(tmp_path: Path) -> None:
    """256 MiB of zeros in a few kB, in a chunk that claims 100 bytes: the stream is read to
    101 bytes and the chunk refused, with no memory spent on the rest."""
    s = read_session(crafted.zstd_bomb(tmp_path / "bomb.mcap", mib=256, claims=100))
    assert s.damaged_chunks == 1 and "decompresses to more than the 100 bytes" in (s.problem or "")


def test_a_log_with_more_messages_than_the_bound_stops_there(sim_session, tmp_path: Path,
                                                             monkeypatch: pytest.MonkeyPatch
                                                             ) -> None:
    from gpibot.log import reader

    path = crafted.many_messages(sim_session[0], tmp_path / "many.mcap", 2000)
    total = sum(len(v) for v in read_session(path).messages.values())
    monkeypatch.setattr(reader, "MAX_MESSAGES", total - 1000)
    s = reader.read_session(path)
    assert s.problem is not None and f"more than {total - 1000:,} messages" in s.problem
    assert sum(len(v) for v in s.messages.values()) == total - 1000


def test_a_message_larger_than_the_bound_stops_there(sim_session, tmp_path: Path,
                                                     monkeypatch: pytest.MonkeyPatch) -> None:
    from gpibot.log import reader

    path = crafted.large_message(sim_session[0], tmp_path / "big.mcap", 5000)
    monkeypatch.setattr(reader, "MAX_MESSAGE_BYTES", 4096)
    s = reader.read_session(path)
    assert s.problem is not None and "more than the 4,096 of any gpibot message" in s.problem


# -- deep nesting in configs --------------------------------------------------------------

def test_a_config_nested_500_deep_is_one_line(tmp_path: Path) -> None:
    cfg = crafted.deep_config(tmp_path / "deep.yaml", 500)
    _fails(["run", "--config", cfg], f"{cfg}: line 1", "nested deeper than 32 levels")
    with pytest.raises(ConfigError, match="nested deeper than 32"):
        parse_yaml("a:\n" + "".join("  " * i + f"k{i}:\n" for i in range(1, 40)) + "  " * 40
                   + "x: 1\n", "block.yaml")
    assert parse_yaml("a: " + "[" * 30 + "]" * 30, "ok.yaml")["a"] is not None


def test_a_stored_config_nested_500_deep_is_one_line(tmp_path: Path) -> None:
    path = crafted.deep_stored_config(tmp_path / "deep.mcap", 500)
    _fails(["replay", path], f"{path}: config.yaml: line 1", "nested deeper than 32 levels")


# -- a full disk --------------------------------------------------------------------------

FULL = Path("/dev/full")


@pytest.mark.skipif(not FULL.exists(), reason="/dev/full (a disk that is always full) is Linux's")
def test_a_full_disk_stops_the_robot_and_still_prints_the_summary() -> None:
    result = CliRunner().invoke(cli, ["run", "--log", str(FULL), "--json", "--quiet",
                                      "--duration", "3", "--set", "safety.clutch_s=0.2",
                                      "--set", "safety.detect_frames=3",
                                      "--set", "sim.calibration=exact"])
    assert result.exception is None or isinstance(result.exception, SystemExit), result.output
    assert result.exit_code == 1 and "Traceback" not in result.output  # docs/run.md: a safety stop
    summary = json.loads(result.stdout)
    assert summary["safety_stop"] and summary["ended"].startswith("cannot keep the log")
    assert "No space left on device" in summary["log_error"]


@pytest.mark.skipif(not FULL.exists(), reason="/dev/full (a disk that is always full) is Linux's")
def test_closing_a_writer_on_a_full_disk_says_why_and_does_not_raise() -> None:
    w = SessionWriter(FULL)
    w.attach("config.yaml", b"x: 1\n")
    error = w.close()
    assert error is not None and "No space left on device" in error
    assert w.close() == error  # idempotent
