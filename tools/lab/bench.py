"""Performance figures for `polypod bench`, measured side by side in one run (medians).

Never timing assertions in tests: this prints what the machine does.
"""
from __future__ import annotations

import json
import math
import statistics
import subprocess
import sys
import time

EXTRA_BENCHES = (  # (title, "module:function", in --quick); each function(board_name) -> list[str]
    ("models", "polypod.lab.bench_models:bench", False),
    ("hardware (real dynamixel-sdk over a pty to the package's servo emulator)", "polypod.lab.bench_hardware:run",
     True),
    ("physics", "polypod.lab.sim_study:bench", False),
    ("studies at scale", "polypod.lab.bench_scale:run", False),
    ("live page and video", "polypod.lab.bench_live:run", False),
    ("real-time loop under CPU load", "polypod.lab.bench_realtime:run", False),
    ("the virtual robot in physics", "polypod.lab.bench_physics_robot:run", False),
)


class WallClock:
    """Real time for compute, virtual time for sleeps: tick compute is measured for real
    while the loop never waits."""

    def __init__(self):
        self.skew = 0.0

    def now_s(self) -> float:
        return time.perf_counter() + self.skew

    def sleep_until(self, deadline_s: float) -> None:
        self.skew += max(0.0, deadline_s - self.now_s())


def ideal_loopback(board, clock=None):
    """The loopback HAL whose toes read the gait's ideal stance: a backend that costs nothing."""
    from polypod.firmware.gait import Gait
    from polypod.hal.loopback import LoopbackHal
    gait = Gait(board)
    return LoopbackHal(board, pattern=lambda t: [int(s) for s in gait.targets(t, 0.0)[1]], clock=clock)


def firmware_tick(board) -> tuple[float, float]:
    """Median and p99 (ms) of the firmware's own work per tick: gait, contact ratio,
    controller, safety, telemetry, with a backend that costs nothing."""
    from polypod.firmware.runtime import Firmware
    hal = ideal_loopback(board, WallClock())
    res = Firmware(board, hal, log=_quiet()).run(20)
    p50 = statistics.median(c["loop"]["compute_ms"]["p50"] for c in res.cycles)
    p99 = statistics.median(c["loop"]["compute_ms"]["p99"] for c in res.cycles)
    return p50, p99


class NappingClock(WallClock):
    """WallClock that sleeps `nap_s` for real between ticks, as the robot's loop sleeps
    till its next deadline: another thread (the recorder's writer) runs then, outside the
    tick's compute, as it would on the robot."""

    def __init__(self, nap_s: float = 0.0002):
        super().__init__()
        self.nap_s = nap_s

    def sleep_until(self, deadline_s: float) -> None:
        time.sleep(self.nap_s)
        super().sleep_until(deadline_s)


def recording_cost(board, rounds: int = 2, cycles: int = 10) -> dict[str, tuple[float, float]]:
    """The firmware's tick without and with `run --record` (its writer thread running in
    the naps between ticks), `rounds` times in turn: (without, with) medians over the
    cycles of the p99 tick compute (us), and the process's CPU time per tick (us, the
    writer thread's included)."""
    import os
    import resource
    import tempfile
    from polypod.firmware.runtime import Firmware, Hooks
    from polypod.firmware.telemetry import Telemetry
    from polypod.record import Recorder
    p99, cpu = ([], []), ([], [])
    with tempfile.TemporaryDirectory() as tmp:
        for r in range(rounds):
            for recording in ((False, True) if r % 2 == 0 else (True, False)):   # neither always first
                log, telemetry, rec = _quiet(), Telemetry(None), None
                if recording:
                    rec = Recorder(os.path.join(tmp, "bench.mcap"), board)
                    telemetry = rec.attach(telemetry, log)
                hal = ideal_loopback(board, NappingClock())
                fw = Firmware(board, hal, telemetry=telemetry, log=log, hooks=Hooks(recorder=rec))
                before = resource.getrusage(resource.RUSAGE_SELF)
                res = fw.run(cycles)
                if rec is not None:
                    rec.close()
                after = resource.getrusage(resource.RUSAGE_SELF)
                used_s = after.ru_utime + after.ru_stime - before.ru_utime - before.ru_stime
                p99[recording].extend(1e3 * c["loop"]["compute_ms"]["p99"] for c in res.cycles)
                cpu[recording].append(1e6 * used_s / res.summary["ticks"])
    return {"compute_p99_us": (statistics.median(p99[0]), statistics.median(p99[1])),
            "cpu_per_tick_us": (statistics.median(cpu[0]), statistics.median(cpu[1]))}


def gait_plain_vs_numpy(board, ticks: int = 20000) -> tuple[float, float]:
    """us per gait sample: the shipped plain-Python Gait.sample vs the same law in numpy
    (Gait.grid, one time a call, as a tick would ask it)."""
    import numpy as np
    from polypod.firmware.gait import Gait
    g = Gait(board)
    out, st = [0.0] * (4 * g.modules), [False] * (2 * g.modules)
    t0 = time.perf_counter()
    for k in range(ticks):
        g.sample(k * 0.01, 0.3, out, st)
    plain = (time.perf_counter() - t0) / ticks * 1e6
    t0 = time.perf_counter()
    for k in range(ticks):
        law = g.grid(np.full((1, 1), k * 0.01), 0.3)
        law.joints().ravel().tolist()
        law.stance().ravel().tolist()
    vec = (time.perf_counter() - t0) / ticks * 1e6
    return plain, vec


def sim_speed(board, cycles: int = 10) -> float:
    """Simulated seconds per wall second: firmware + kinematic simulator, R_g 0.32."""
    from polypod.firmware.runtime import Firmware
    from polypod.sim.kinematic import KinematicSim
    from polypod.sim.terrain import make_terrain
    hal = KinematicSim(board, terrain=make_terrain("rugose:0.32", seed=1), seed=1)
    t0 = time.perf_counter()
    Firmware(board, hal, log=_quiet()).run(cycles)
    return hal.clock.now_s() / (time.perf_counter() - t0)


def startup_s() -> float:
    """Wall time from spawning `polypod run` to its first tick."""
    t0 = time.time()
    out = subprocess.run([sys.executable, "-m", "polypod", "run", "--cycles", "1", "--json"],
                         capture_output=True, text=True, check=True).stdout
    return json.loads(out)["summary"]["first_tick_unix_s"] - t0


def rss_over_hour(board) -> tuple[float, float, float]:
    """RSS (MiB) after 1/10 and all of a simulated hour of a run until stopped (as the
    service runs), and the wall time it took."""
    from polypod.firmware.realtime import process_memory_mib
    from polypod.firmware.runtime import Firmware
    from polypod.firmware.telemetry import Telemetry
    from polypod.sim.kinematic import KinematicSim
    from polypod.sim.terrain import make_terrain

    cycles = round(3600 / board.gait.period_s)
    marks: dict[int, float] = {}

    class Probe(Telemetry):
        def write(self, kind, record):
            if kind == "cycle" and record["cycle"] in (cycles // 10, cycles):
                marks[record["cycle"]] = process_memory_mib()["resident"]
                if record["cycle"] == cycles:
                    fw.request_stop("simulated hour done")

    hal = KinematicSim(board, terrain=make_terrain("rugose:0.32", seed=2), seed=2)
    fw = Firmware(board, hal, telemetry=Probe(None), log=_quiet())
    t0 = time.perf_counter()
    fw.run(None)
    return marks.get(cycles // 10, math.nan), marks.get(cycles, math.nan), time.perf_counter() - t0


def _quiet():
    import logging
    log = logging.getLogger("polypod.bench")
    log.setLevel(logging.ERROR)
    return log
