"""What a system lacks is refused in one line naming the alternative, and the harness that
imitates Windows on Linux (tests/imitate_windows) imitates what it says it does."""

from __future__ import annotations

import importlib
import json
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest
from click.testing import CliRunner

from gpibot.cli import cli
from gpibot.errors import GpibotError
from gpibot.link.fakebot import FakeBot

ROOT = Path(__file__).resolve().parents[1]
HARNESS = ROOT / "tests" / "imitate_windows"


def test_a_fake_robot_on_a_pty_is_refused_where_there_is_none(
        monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setitem(sys.modules, "pty", None)  # `import pty` fails, as on Windows
    result = CliRunner().invoke(cli, ["fake-robot", "--pty"])
    assert result.exit_code == 2
    assert result.output.strip().splitlines() == [
        "Error: a fake robot on a pseudo-terminal needs a POSIX system (Linux, macOS); on "
        "Windows serve it over TCP (gpibot fake-robot --tcp 0) and give the host its "
        "socket:// URL"]


def test_the_pty_server_imports_where_there_are_no_pseudo_terminals(
        monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setitem(sys.modules, "pty", None)
    monkeypatch.delitem(sys.modules, "gpibot.link.ptyserver", raising=False)
    ptyserver = importlib.import_module("gpibot.link.ptyserver")
    with pytest.raises(GpibotError, match="needs a POSIX system"):
        ptyserver.PtyServer(FakeBot())


PROBE = """
import json, multiprocessing, os, time
import serial  # pyserial keeps its POSIX backend
def blocked(name):
    try:
        __import__(name)
    except ModuleNotFoundError:
        return True
    return False
class Timeout:  # as pyserial keeps it
    TIME = time.monotonic
ticks = [time.monotonic() / 0.015625 for _ in range(3)] + [Timeout().TIME() / 0.015625]
print(json.dumps({"pty": blocked("pty"), "tty": blocked("tty"),
                  "termios": blocked("termios"), "fork": hasattr(os, "fork"),
                  "openpty": hasattr(os, "openpty"),
                  "start": multiprocessing.get_start_method(),
                  "on_ticks": all(t == int(t) for t in ticks)}))
"""


def test_the_harness_imitates_windows(tmp_path: Path) -> None:
    probe = tmp_path / "probe.py"
    probe.write_text(PROBE, encoding="utf-8")
    env = {**os.environ, "GPIBOT_IMITATE_WINDOWS": "1", "PYTHONPATH": str(HARNESS)}
    imitated = subprocess.run([sys.executable, str(probe)], env=env, capture_output=True,
                              text=True, timeout=60, check=True)
    # The probe lies outside the project: tty and termios stay importable for it, as for
    # pyserial and click.
    assert json.loads(imitated.stdout) == {
        "pty": True, "tty": False, "termios": False, "fork": False, "openpty": False,
        "start": "spawn", "on_ticks": True}
    # Code of the project's own (as __file__ says) cannot import termios.
    as_gpibot = f"__file__ = {str(ROOT / 'gpibot' / 'any.py')!r}; import termios"
    in_project = subprocess.run([sys.executable, "-c", as_gpibot], env=env,
                                capture_output=True, text=True, timeout=60)
    assert "No module named 'termios' (imitated Windows)" in in_project.stderr
    off = {k: v for k, v in env.items() if k != "GPIBOT_IMITATE_WINDOWS"}
    plain = subprocess.run([sys.executable, str(probe)], env=off, capture_output=True,
                           text=True, timeout=60, check=True)
    assert json.loads(plain.stdout)["pty"] is False


def test_the_workflow_runs_the_readme_commands_of_each_system() -> None:
    readme = (ROOT / "README.md").read_text(encoding="utf-8")
    workflow = (ROOT / ".github" / "workflows" / "platforms.yml").read_text(encoding="utf-8")
    posix = re.findall(r"```\n(python3 -m venv .venv && [^\n]+)\n```", readme)
    powershell = re.findall(r"```powershell\n(py -m venv .venv; [^\n]+)\n```", readme)
    assert len(posix) == 2 and len(powershell) == 2
    for command in posix:
        assert f"run: {command}\n" in workflow
    for command in powershell:  # with the matrix's Python, failing on the last exit status
        chosen = command.replace("py -m venv", "py -${{ matrix.python }} -m venv", 1)
        assert f"run: {chosen}; if ($LASTEXITCODE) {{ exit $LASTEXITCODE }}\n" in workflow
