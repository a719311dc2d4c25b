"""`gpibot bench` in miniature: the structure of its report, on few frames."""

from __future__ import annotations

import json

from click.testing import CliRunner

from gpibot.cli import cli


def test_bench_reports_every_stage_and_replay_speed() -> None:
    result = CliRunner().invoke(cli, ["bench", "--frames", "20", "--size", "160x120",
                                      "--replay-frames", "200", "--json"])
    assert result.exit_code == 0, result.output
    r = json.loads(result.stdout)
    (size,) = r["sizes"]
    assert (size["width"], size["height"], size["frames"], size["gap_ms"]) == (160, 120, 20, 0)
    for stage in ("decode", "track", "control", "send", "log", "host"):
        assert 0 < size[stage]["median_ms"] <= size[stage]["p99_ms"]
    assert r["replay"]["frames"] == 200 and r["replay"]["max_command_diff"] == 0.0
    assert r["replay"]["frames_per_s"] > 0 and "host_median_ms_le_1" in r["targets"]


def test_bench_rejects_a_bad_size_and_a_negative_gap() -> None:
    result = CliRunner().invoke(cli, ["bench", "--size", "big"])
    assert result.exit_code == 2 and "WIDTHxHEIGHT" in result.output
    result = CliRunner().invoke(cli, ["bench", "--gap-ms", "-1"])
    assert result.exit_code == 2 and "--gap-ms" in result.output


def test_bench_idles_between_frames_when_asked_and_says_so() -> None:
    args = ["bench", "--frames", "10", "--size", "160x120", "--replay-frames", "100"]
    result = CliRunner().invoke(cli, [*args, "--gap-ms", "1", "--json"])
    assert result.exit_code == 0, result.output
    assert json.loads(result.stdout)["sizes"][0]["gap_ms"] == 1.0
    text = CliRunner().invoke(cli, [*args, "--gap-ms", "1"]).stdout
    assert "1 ms idle between frames" in text.splitlines()[0]
    assert "frames back to back" in CliRunner().invoke(cli, args).stdout.splitlines()[0]
