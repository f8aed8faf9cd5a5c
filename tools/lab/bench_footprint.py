"""`polypod bench`: the firmware's footprint on the robot's computer.

A real `polypod run --hardware` walks a real `polypod emulate` (the board's emulated
servos over a pseudo-terminal, the toe chips over a socket) and is watched from outside
through /proc: CPU per tick (the process's user + system time over a window of walking,
divided by the ticks the loop made in it) at 50 and 100 Hz, resident and locked memory,
and the first tick after the process was spawned. Beside it, the firmware with the
kinematic simulator in simulated seconds per wall second (centipede12 at its 100 Hz).

`against` (a folder holding another polypod source tree, e.g. `git worktree add
/tmp/old d2ec892`) installs that tree into a temporary folder and measures it
alternately with this one, in the same run, so the ratios compare like with like.
Figures only, no pass or fail.
"""
from __future__ import annotations

import contextlib
import json
import os
import signal
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from polypod.firmware.realtime import process_memory_mib

WARMUP_S = 3.0          # past start-up and the start ramp
WINDOW_S = 8.0
RATES_HZ = (50, 100)
FAST = ("--set", "buses.dxl.latency_ms=1")     # as the real-time bench at 100 Hz: the emulator's allowance
SIM_SPEED = ("from polypod import boards; from polypod.lab.bench import sim_speed; "
             "print(sim_speed(boards.load_board('centipede12')))")


def _cpu_s(pid: int) -> float:
    with open(f"/proc/{pid}/stat") as f:
        fields = f.read().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")   # utime, stime


@contextlib.contextmanager
def emulated_board(board_name: str, folder: str, env: dict | None = None):
    """A `polypod emulate` of the board running in `folder`: yields the board file that
    points at it; the emulator stops on leaving."""
    emu = subprocess.Popen([sys.executable, "-m", "polypod", "emulate", "--board", board_name, "--dir", folder],
                           env=env, text=True, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL,
                           stdin=subprocess.DEVNULL)
    try:
        yield next(line.split()[1] for line in emu.stdout if line.startswith("board:"))
    finally:
        emu.send_signal(signal.SIGINT)
        emu.wait(timeout=30)


def walk(env: dict, board_name: str, rate_hz: int, window_s: float = WINDOW_S) -> dict:
    """One `run --hardware` against its own `polypod emulate`, watched from outside."""
    py = [sys.executable, "-m", "polypod"]
    with tempfile.TemporaryDirectory(prefix="polypod-bench-fp-") as tmp:
        with emulated_board(board_name, tmp, env) as board_path:
            sets = ("--set", f"loop.rate_hz={rate_hz}", *(FAST if rate_hz > 50 else ()))
            t_spawn = time.time()
            fw = subprocess.Popen([*py, "run", "--hardware", "--board", board_path, "--cycles", "0", "--json",
                                   "--live-socket", "off", *sets], env=env, text=True,
                                  stdout=subprocess.PIPE, stderr=subprocess.PIPE, stdin=subprocess.DEVNULL)
            time.sleep(WARMUP_S)
            cpu0, w0 = _cpu_s(fw.pid), time.monotonic()
            time.sleep(window_s)
            cpu1, w1 = _cpu_s(fw.pid), time.monotonic()
            memory = process_memory_mib(fw.pid)
            fw.send_signal(signal.SIGINT)
            out, err = fw.communicate(timeout=60)
    try:
        summary = json.loads(out)["summary"]
    except (ValueError, KeyError):
        return {"error": (err.strip().splitlines() or ["no output"])[-1]}
    ticks = rate_hz * (w1 - w0)
    return {"cpu_per_tick_ms": 1e3 * (cpu1 - cpu0) / ticks, "cpu_share": (cpu1 - cpu0) / (w1 - w0),
            "rss_mib": memory.get("resident"), "locked_mib": memory.get("locked"),
            "first_tick_s": summary["first_tick_unix_s"] - t_spawn, "missed": summary.get("missed_periods")}


def _install(tree: str, into: str) -> None:
    done = subprocess.run([sys.executable, "-m", "pip", "install", "-q", "--no-deps", "--no-build-isolation",
                           "--target", into, tree], capture_output=True, text=True)
    if done.returncode:
        why = (done.stderr.strip().splitlines() or ["no output"])[-1]
        raise ValueError(f"--against {tree}: pip could not install it ({why}); give a polypod checkout")
    if not os.path.isfile(os.path.join(into, "polypod", "__init__.py")):
        raise ValueError(f"--against {tree}: it installs no polypod package; give a polypod checkout")


def _sim_speed(env: dict) -> float:
    return float(subprocess.run([sys.executable, "-c", SIM_SPEED], env=env, capture_output=True, text=True,
                                check=True).stdout)


def _fmt(runs: list[dict], key: str, scale: float = 1.0, digits: int = 2) -> str:
    values = [r[key] * scale for r in runs if r.get(key) is not None]
    return f"{statistics.median(values):.{digits}f}" if values else "-"


def run(board_name: str, against: str | None = None, rounds: int = 2, rates_hz=RATES_HZ,
        window_s: float = WINDOW_S) -> list[str]:
    sides = {"this tree": dict(os.environ)}
    with tempfile.TemporaryDirectory(prefix="polypod-bench-ref-") as ref:
        if against:
            _install(against, ref)
            env = dict(os.environ)
            env["PYTHONPATH"] = os.pathsep.join([ref, *filter(None, [env.get("PYTHONPATH")])])
            sides = {f"against {Path(against).name}": env, **sides}
        walks = {(side, rate): [] for side in sides for rate in rates_hz}
        speeds = {side: [] for side in sides}
        for _ in range(rounds):                       # alternating, so the machine's load falls on both
            for side, env in sides.items():
                for rate in rates_hz:
                    walks[side, rate].append(walk(env, board_name, rate, window_s))
                speeds[side].append(_sim_speed(env))
    lines = [f"run --hardware against polypod emulate ({board_name}), watched through /proc, medians of "
             f"{rounds} runs each, alternating ({window_s:g} s windows after {WARMUP_S:g} s):"]
    for side in sides:
        for rate in rates_hz:
            errors = [r["error"] for r in walks[side, rate] if "error" in r]
            runs = [r for r in walks[side, rate] if "error" not in r]
            if errors:
                lines.append(f"  {side}, {rate} Hz: {len(errors)} of {rounds} runs did not walk: {errors[0]}")
            if not runs:
                continue
            lines.append(f"  {side}, {rate} Hz: CPU {_fmt(runs, 'cpu_per_tick_ms', digits=3)} ms a tick "
                         f"({_fmt(runs, 'cpu_share', 100, 1)} % of a core), RSS {_fmt(runs, 'rss_mib', digits=0)} MiB,"
                         f" locked {_fmt(runs, 'locked_mib', digits=0)} MiB, first tick "
                         f"{_fmt(runs, 'first_tick_s')} s after spawn, missed periods "
                         f"{sum(r['missed'] or 0 for r in runs)}")
        lines.append(f"  {side}: firmware + kinematic simulator, centipede12 at 100 Hz: "
                     f"{statistics.median(speeds[side]):.0f} simulated s per wall s (target >= 100)")
    if against:
        old, new = sides
        for rate in rates_hz:
            a, b = ([r["cpu_per_tick_ms"] for r in walks[side, rate] if "error" not in r] for side in (old, new))
            if a and b:
                lines.append(f"  CPU a tick at {rate} Hz, this tree / {old.split()[-1]}: "
                             f"{statistics.median(b) / statistics.median(a):.2f}x (target <= 0.33x)")
        lines.append(f"  kinematic simulator, this tree / {old.split()[-1]}: "
                     f"{statistics.median(speeds[new]) / statistics.median(speeds[old]):.2f}x")
    return lines


if __name__ == "__main__":
    import argparse
    p = argparse.ArgumentParser()
    p.add_argument("--board", default="centipede12")
    p.add_argument("--against")
    p.add_argument("--rounds", type=int, default=2)
    a = p.parse_args()
    for line in run(a.board, a.against, a.rounds):
        print(line)
