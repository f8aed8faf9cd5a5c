"""`polypod bench`: the loop's lateness under CPU load, normal scheduling against SCHED_FIFO.

A real `polypod run --hardware` walks `polypod emulate` (the real dynamixel-sdk over a
pseudo-terminal, the MPR121 models over a socket) at 100 Hz while two CPU hogs per
core spin. The emulator stands for servos, which no CPU load slows: it runs at
SCHED_FIFO 60 where this process may give it that. The firmware runs twice each way,
alternating: `loop.realtime_priority = 0` (normal scheduling) and 50 (SCHED_FIFO,
memory locked). Per arm: the worst and the median of the cycles' p99 lateness (wall
clock), missed periods, dropped servo replies (none came within the tick's read
allowance), late ones (after their own timeout, taken within it). Also the cost of the
cycle-end garbage collection that keeps the collector out of the ticks.
"""
from __future__ import annotations

import json
import os
import signal
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

RATE_HZ = 100
CYCLES = 3
SETS = ["--set", f"loop.rate_hz={RATE_HZ}", "--set", "buses.dxl.latency_ms=1", "--set", "gait.period_s=2",
        "--set", "loop.ramp_s=0.5", "--set", "loop.stop_ramp_s=0.5"]


def _fifo(priority: int):
    def set_policy():
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
        except OSError:
            pass            # said in the output: the emulator then shares the load
    return set_policy


def _hogs(n: int) -> list[subprocess.Popen]:
    return [subprocess.Popen([sys.executable, "-c", "while True: pass"]) for _ in range(n)]


def _walk(board_path: str, priority: int, telemetry: Path) -> dict:
    done = subprocess.run([sys.executable, "-m", "polypod", "run", "--hardware", "--board", board_path, "--cycles",
                           str(CYCLES), "--telemetry", str(telemetry), "--live-socket", "off",
                           "--set", f"loop.realtime_priority={priority}", *SETS],
                          capture_output=True, text=True, timeout=300)
    from polypod.firmware.telemetry import read_telemetry
    if not telemetry.exists():
        return {"exit": done.returncode, "p99": [], "stderr": done.stderr.strip()[-300:]}
    header, cycles, summary = read_telemetry(str(telemetry))
    p99 = [c["loop"]["lateness_ms"]["p99"] for c in cycles if c["loop"]["lateness_ms"]["p99"] is not None]
    counters = cycles[-1]["health"]["counters"] if cycles else {}
    return {"exit": done.returncode, "p99": p99, "missed": (summary or {}).get("missed_periods"),
            "dropped": counters.get("dropped_replies", 0), "late": counters.get("late_replies", 0),
            "realtime": header.get("realtime"), "stderr": done.stderr[-300:]}


def gc_at_cycle_end_ms(board) -> float:
    """Median ms of the cycle-end collection (young and middle generations) of a walk."""
    from polypod.firmware.runtime import Firmware
    from polypod.hal.loopback import LoopbackHal
    from polypod.lab.bench import _quiet
    fw = Firmware(board, LoopbackHal(board), log=_quiet())
    times, collect = [], fw.collector.collect

    def timed():
        t0 = time.perf_counter()
        collect()
        times.append(time.perf_counter() - t0)
    fw.collector.collect = timed
    fw.run(5)
    return 1e3 * statistics.median(times)


def run(board_name: str) -> list[str]:
    from polypod import boards
    board = boards.load_board(board_name)
    out = [f"garbage collection at each cycle end: {gc_at_cycle_end_ms(board):.2f} ms median (automatic "
           "collection off while walking)"]
    if not hasattr(os, "sched_setscheduler"):
        return out + ["real-time scheduling: not on this system"]
    cores = os.cpu_count() or 1
    with tempfile.TemporaryDirectory(prefix="polypod-bench-rt-") as tmp:
        emu = subprocess.Popen([sys.executable, "-m", "polypod", "emulate", "--board", board_name, "--dir", tmp],
                               stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, stdin=subprocess.DEVNULL, text=True,
                               preexec_fn=_fifo(60))
        try:
            board_path = next(line.split()[1] for line in emu.stdout if line.startswith("board:"))
            emulator_rt = os.sched_getscheduler(emu.pid) == os.SCHED_FIFO
            hogs = _hogs(2 * cores)
            try:
                time.sleep(1.0)
                arms = {"normal": [], "SCHED_FIFO 50": []}
                for k in range(4):
                    name, prio = (("normal", 0), ("SCHED_FIFO 50", 50))[k % 2]
                    arms[name].append(_walk(board_path, prio, Path(tmp) / f"arm{k}.jsonl"))
            finally:
                for h in hogs:
                    h.kill()
                    h.wait()
        finally:
            emu.send_signal(signal.SIGINT)
            emu.wait(timeout=30)
    out.append(f"loop at {RATE_HZ} Hz against polypod emulate ({board_name}; emulator "
               f"{'at SCHED_FIFO 60' if emulator_rt else 'at normal priority: it shares the load'}), "
               f"{2 * cores} CPU hogs on {cores} cores, {CYCLES} cycles a run, 2 runs each, alternating:")
    for name, runs in arms.items():
        p99 = [v for r in runs for v in r["p99"]]
        got = {json.dumps(r["realtime"], sort_keys=True) for r in runs}
        line = (f"  {name:<14} lateness p99 per cycle: worst {max(p99):6.2f} ms, median {statistics.median(p99):6.2f} ms;"
                f" missed periods {sum(r['missed'] or 0 for r in runs)}, dropped replies "
                f"{sum(r['dropped'] for r in runs)}, late replies taken {sum(r['late'] for r in runs)}; "
                f"got {' / '.join(got)}") if p99 else \
            f"  {name:<14} no cycle walked: {runs[0]['stderr']}"
        out.append(line)
    return out
