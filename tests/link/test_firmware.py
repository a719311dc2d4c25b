"""The firmware compiles with Parallax's tokenizer, fits the Stamp, and agrees with the host."""

from __future__ import annotations

import json
import re
import shutil
import subprocess
from pathlib import Path

import pytest

from gpibot.link import fakebot
from gpibot.link import protocol as p

ROOT = Path(__file__).resolve().parents[2]
FIRMWARE = ROOT / "firmware" / "gpibot.bs2"
TOKENIZE = Path(__file__).with_name("tokenize.js")
RAM_BYTES = 26  # 13 words of variable space on a BS2
EEPROM_BYTES = 2048


def tokenize(path: Path) -> dict:
    node = shutil.which("node")
    assert node, "node is not on PATH; the firmware tests need Node.js (see .ci/run)"
    run = subprocess.run([node, str(TOKENIZE), str(path)], capture_output=True, text=True,
                         cwd=ROOT, timeout=60, check=False)
    assert run.returncode == 0, run.stderr
    result = json.loads(run.stdout)
    assert "missing" not in result, (
        "pbasic-tokenizer is not installed: npm install --no-save pbasic-tokenizer@0.3.0 "
        f"({result.get('missing')})")
    return result


def ram_bytes(counts: dict) -> int:
    """Variable RAM used: the tokenizer packs words, then bytes, nibbles and bits."""
    bits = 16 * counts["words"] + 8 * counts["bytes"] + 4 * counts["nibbles"] + counts["bits"]
    return -(-bits // 8)


def test_firmware_compiles_and_fits_with_room(record_property: pytest.RecordProperty) -> None:
    r = tokenize(FIRMWARE)
    assert r["succeeded"], f"tokenizer error at offset {r['errorStart']}: {r['error']}"
    assert r["module"] == "BS2"
    assert r["language"] == 250  # PBASIC 2.5
    ram = ram_bytes(r["varCounts"])
    used = r["programBytes"] + r["dataBytes"]
    record_property("ram_bytes", ram)
    record_property("eeprom_bytes", used)
    print(f"\ngpibot.bs2: variable RAM {ram} of {RAM_BYTES} bytes ({r['varCounts']}); "
          f"EEPROM {used} of {EEPROM_BYTES} bytes (program {r['programBytes']}, "
          f"data {r['dataBytes']}); tokenizer {r['tokenizerVersion']}")
    assert ram <= RAM_BYTES * 3 // 4, "keep a quarter of the variable RAM free"
    assert used <= EEPROM_BYTES // 2, "keep half of the EEPROM free"


def test_tokenizer_harness_reports_errors(tmp_path: Path) -> None:
    broken = tmp_path / "broken.bs2"
    broken.write_text(FIRMWARE.read_text().replace("GOTO Main", "GOTO Nowhere"))
    r = tokenize(broken)
    assert not r["succeeded"]
    assert "Undefined label" in r["error"]
    assert broken.read_text()[r["errorStart"]:].startswith("Nowhere")


# ---- constants --------------------------------------------------------------------------

_CON = re.compile(r"^\s*(\w+)\s+CON\s+([^']+?)\s*(?:'.*)?$", re.MULTILINE)


def _literal(text: str) -> int | None:
    text = text.strip()
    if re.fullmatch(r"-?\d+", text):
        return int(text)
    if re.fullmatch(r"\$[0-9A-Fa-f]+", text):
        return int(text[1:], 16)
    if re.fullmatch(r"%[01]+", text):
        return int(text[1:], 2)
    if re.fullmatch(r'"."', text):
        return ord(text[1])
    return None


def firmware_constants(source: str) -> dict[str, int]:
    """The firmware's CON declarations whose value is a literal."""
    out = {}
    for name, value in _CON.findall(source):
        number = _literal(value)
        if number is not None:
            out[name] = number
    return out


HOST = {
    "SyncByte": p.SYNC, "CmdType": p.TYPE_COMMAND, "ReplyType": p.TYPE_STATUS,
    "HelloType": p.TYPE_VERSION, "FrameLen": p.COMMAND_LEN, "ReplyLen": p.REPLY_LEN,
    "Baud": p.BAUDMODE, "PulseMin": p.PULSE_MIN, "PulseStop": p.PULSE_STOP,
    "PulseMax": p.PULSE_MAX, "Version": p.VERSION, "SeqMask": p.SEQ_MASK,
    "SeqWindow": p.SEQ_WINDOW, "SerinMs": p.SERIN_TIMEOUT_MS,
    "WatchdogLoops": p.WATCHDOG_LOOPS, "FlagHello": p.FLAG_HELLO,
    "OutApplied": p.OUT_APPLIED, "OutTimeout": p.OUT_TIMEOUT, "OutBadCheck": p.OUT_BAD_CHECK,
    "OutStale": p.OUT_STALE, "OutBadFlags": p.OUT_BAD_FLAGS, "OutHello": p.OUT_HELLO,
}


def drift(source: str) -> list[str]:
    """Every way the firmware `source` disagrees with the host's protocol constants."""
    fw = firmware_constants(source)
    problems = [f"{name}: firmware {fw.get(name)!r}, host {value!r}"
                for name, value in HOST.items() if fw.get(name) != value]
    if f"STR frame\\{p.COMMAND_LEN - 2}]" not in source:
        problems.append("SERIN must take COMMAND_LEN - 2 bytes after the sync")
    if "WAIT(SyncByte, CmdType)" not in source:
        problems.append("SERIN must WAIT for SyncByte, CmdType")
    bits = dict(re.findall(r"^(\w+)\s+VAR\s+status\.BIT(\d)", source, re.MULTILINE))
    for name, mask in (("stopped", p.ST_STOPPED), ("boot", p.ST_BOOT),
                       ("clamped", p.ST_CLAMPED)):
        if name not in bits or 1 << int(bits[name]) != mask:
            problems.append(f"status bit {name}: firmware BIT{bits.get(name)}, host {mask:#x}")
    return problems


def test_firmware_constants_match_the_host() -> None:
    assert drift(FIRMWARE.read_text()) == []
    baudmode = int(1_000_000 / p.BAUD) - 20  # the BS2 manual's formula
    assert baudmode == p.BAUDMODE
    assert p.PULSE_SPAN == p.PULSE_MAX - p.PULSE_MIN == 200


def test_drift_is_detected() -> None:
    source = FIRMWARE.read_text()
    for old, new in (("Baud            CON     84", "Baud            CON     32"),
                     ("PulseMax        CON     850", "PulseMax        CON     900"),
                     ("Version         CON     1", "Version         CON     2"),
                     ("SyncByte        CON     $FF", "SyncByte        CON     $AA"),
                     ("FrameLen        CON     8", "FrameLen        CON     9"),
                     ("STR frame\\6]", "STR frame\\7]"),
                     ("status.BIT5", "status.BIT7")):
        assert old in source
        assert drift(source.replace(old, new)), f"{old} -> {new} went unnoticed"


def test_fake_robot_runs_the_firmware_defaults() -> None:
    fw = firmware_constants(FIRMWARE.read_text())
    defaults = fakebot.Firmware()
    assert (defaults.trim_left, defaults.trim_right) == (fw["TrimL"], fw["TrimR"])
    assert defaults.serin_timeout_ms == fw["SerinMs"]
    assert defaults.watchdog_loops == fw["WatchdogLoops"]
    assert defaults.version == fw["Version"]
