"""Every crafted log and config of the review, and their siblings, given to gpibot in a child
process: its wall time, peak memory and exit status, and whether it printed a traceback.

Usage: python tools/crafted_files_bench.py [--keep DIR] [--json]

The files are `gpibot.testing.crafted.CRAFTED`, built from one short `gpibot run` on the
simulated bench. Each is given to ``gpibot replay FILE --json`` (or ``gpibot run --config
FILE``) in a fresh `python -m gpibot.cli` process. The peak resident memory is the child's own
(``os.wait4`` where the system has it; else psutil, polled every 10 ms). The bounds the
acceptance sets: 10 s and 500 MB each, one clear line, no traceback, and an exit status of 3
for a replay that was not whole (2 for a file refused outright). docs/replay.md quotes the
table.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path
from typing import Any

from gpibot.clock import now
from gpibot.testing.crafted import CRAFTED

GPIBOT = [sys.executable, "-m", "gpibot.cli"]
LIMIT_S, LIMIT_MB = 10.0, 500.0


def base_log(folder: Path) -> Path:
    """A short session log of the simulated bench (2 s after go, no video)."""
    path = folder / "base.mcap"
    subprocess.run([*GPIBOT, "run", "--duration", "2", "--log", str(path), "--quiet",
                    "--set", "camera.latency_s=0.03", "--set", "sim.calibration=exact"],
                   check=True, stdout=subprocess.DEVNULL)
    return path


def measure(argv: list[str]) -> dict[str, Any]:
    """Run `argv`; its wall time and CPU time (s; None where the system does not say), peak
    RSS (MB), exit status and the line that says what happened."""
    t0 = now()
    with tempfile.TemporaryFile() as out:
        proc = subprocess.Popen(argv, stdout=out, stderr=subprocess.STDOUT)
        if hasattr(os, "wait4"):
            _, status, usage = os.wait4(proc.pid, 0)
            proc.returncode = os.waitstatus_to_exitcode(status)
            # ru_maxrss is in kB on Linux, in bytes on macOS.
            peak_mb = usage.ru_maxrss / (1 << 20 if sys.platform == "darwin" else 1 << 10)
            cpu: float | None = usage.ru_utime + usage.ru_stime
        else:
            peak_mb, cpu = _polled_peak_mb(proc), None
        wall = now() - t0
        out.seek(0)
        text = out.read().decode(errors="replace")
    lines = [line for line in text.splitlines() if line.strip()]
    said = next((line for line in lines if line.startswith(("warning:", "Error:"))),
                lines[-1] if lines else "")
    return {"wall_s": wall, "cpu_s": cpu, "peak_mb": peak_mb, "status": proc.returncode,
            "traceback": "Traceback" in text, "said": said}


def _polled_peak_mb(proc: subprocess.Popen) -> float:
    import psutil

    peak, child = 0, psutil.Process(proc.pid)
    while proc.poll() is None:
        try:
            peak = max(peak, child.memory_info().rss)
        except psutil.NoSuchProcess:
            break
        with contextlib.suppress(subprocess.TimeoutExpired):
            proc.wait(timeout=0.01)
    return peak / (1 << 20)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--keep", type=Path, metavar="DIR", help="build the files in DIR and keep them")
    ap.add_argument("--json", action="store_true", help="print one JSON list")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        folder = args.keep or Path(tmp)
        folder.mkdir(parents=True, exist_ok=True)
        base = base_log(folder)
        rows = []
        for i, (name, command, build) in enumerate(CRAFTED):
            suffix = ".yaml" if command == "run --config" else ".mcap"
            path = build(base, folder / f"crafted{i:02d}{suffix}")
            argv = ([*GPIBOT, "run", "--config", str(path), "--log", ""]
                    if command == "run --config" else [*GPIBOT, "replay", str(path), "--json"])
            row = {"file": name, "command": command, "bytes": path.stat().st_size,
                   **measure(argv)}
            row["within"] = (row["wall_s"] <= LIMIT_S and row["peak_mb"] <= LIMIT_MB
                             and not row["traceback"] and row["status"] in (2, 3))
            rows.append(row)
            print(f"{name}: {row['wall_s']:.2f} s, {row['peak_mb']:.0f} MB, status "
                  f"{row['status']}", file=sys.stderr)
    if args.json:
        print(json.dumps(rows, indent=2))
        return
    print("| crafted file | size | command | wall | CPU | peak RSS | status | traceback | says |")
    print("|---|---:|---|---:|---:|---:|---:|---|---|")
    for r in rows:
        cpu = "--" if r["cpu_s"] is None else f"{r['cpu_s']:.2f} s"
        print(f"| {r['file']} | {r['bytes']:,} B | `{r['command']}` | {r['wall_s']:.2f} s | "
              f"{cpu} | {r['peak_mb']:.0f} MB | {r['status']} | "
              f"{'yes' if r['traceback'] else 'no'} | "
              f"{r['said'][:90].replace('|', '/')} |")
    bad = [r["file"] for r in rows if not r["within"]]
    print(f"\n{len(rows) - len(bad)} of {len(rows)} within {LIMIT_S:g} s and {LIMIT_MB:g} MB, "
          f"one line, status 2 or 3" + (f"; not: {', '.join(bad)}" if bad else ""))


if __name__ == "__main__":
    main()
