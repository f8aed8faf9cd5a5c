"""`polypod bench`: the virtual robot in physics (`polypod emulate --physics`): how fast
its MuJoCo world steps against the wall clock, and the firmware's lateness walking it,
idle and with two CPU hogs per core.

Each arm starts its own emulator at SCHED_FIFO 40, as polypod-virtual.service runs it
(below the firmware's 50, where this process may give it that), walks one `polypod run
--hardware` at SCHED_FIFO 50 on flat ground, and stops the emulator, which reports its
real-time factor (simulated seconds per second of stepping) and how far its world lagged
behind the wall clock.
"""
from __future__ import annotations

import signal
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from polypod.lab.bench_realtime import CYCLES, RATE_HZ, _fifo, _hogs, _walk


def _arm(board_name: str, hogs: int) -> tuple[dict, dict]:
    import re
    with tempfile.TemporaryDirectory(prefix="polypod-bench-physics-") as tmp:
        emu = subprocess.Popen([sys.executable, "-m", "polypod", "emulate", "--board", board_name, "--physics",
                                "--dir", tmp], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                               stdin=subprocess.DEVNULL, text=True, preexec_fn=_fifo(40))
        spinning = []
        try:
            board_path = next(line.split()[1] for line in emu.stdout if line.startswith("board:"))
            spinning = _hogs(hogs)
            time.sleep(1.0)
            walk = _walk(board_path, 50, Path(tmp) / "walk.jsonl")
        finally:
            for h in spinning:
                h.kill()
                h.wait()
            emu.send_signal(signal.SIGINT)
            _, err = emu.communicate(timeout=30)
    m = re.search(r"real-time factor ([\d.]+), .* p99 ([\d.]+) ms .*max ([\d.]+) ms", err)
    world = {"rtf": float(m[1]), "lag_p99": float(m[2]), "lag_max": float(m[3])} if m else {"said": err[-200:]}
    return walk, world


def run(board_name: str, rounds: int = 2) -> list[str]:
    import importlib.util
    import os
    if not importlib.util.find_spec("mujoco"):
        return ["not measured: the physics virtual robot needs the 'physics' extra (MuJoCo)"]
    cores = os.cpu_count() or 1
    arms = {"idle": 0, f"{2 * cores} CPU hogs": 2 * cores}
    got = {name: [] for name in arms}
    for _ in range(rounds):                      # alternating, so drift in the machine falls on both
        for name, hogs in arms.items():
            got[name].append(_arm(board_name, hogs))
    out = [f"polypod emulate --physics ({board_name}, flat) at SCHED_FIFO 40 against run --hardware at SCHED_FIFO "
           f"50, {RATE_HZ} Hz, {CYCLES} cycles a walk, {rounds} walks an arm, alternating (medians; worst):"]
    for name, runs in got.items():
        worlds = [w for _, w in runs if "rtf" in w]
        p99 = [v for walk, _ in runs for v in walk["p99"]]
        world = (f"world real-time factor {statistics.median(w['rtf'] for w in worlds):.1f}, lag behind the wall "
                 f"clock p99 {statistics.median(w['lag_p99'] for w in worlds):.1f} ms (worst "
                 f"{max(w['lag_max'] for w in worlds):.1f})") if worlds else f"world: {runs[0][1]['said']}"
        firmware = (f"firmware lateness p99 per cycle median {statistics.median(p99):.2f} ms (worst {max(p99):.2f}), "
                    f"missed periods {sum(w['missed'] or 0 for w, _ in runs)}, dropped replies "
                    f"{sum(w['dropped'] for w, _ in runs)}") if p99 else f"no cycle walked: {runs[0][0]['stderr']}"
        out.append(f"  {name:<12} {world}; {firmware}")
    return out
