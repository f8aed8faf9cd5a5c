"""The floors under `bench`'s CPU a tick: what a tick costs on this machine without
polypod's drivers, and without its firmware.

Three loops at a rate on the wall clock, each in a process of its own, which counts its
own CPU (user + system) over `TICKS` ticks after a warm-up:
- `wake`: sleep to each absolute deadline, nothing else: what waking the interpreter
  costs here (on a virtual machine, a good part of it is the hypervisor's);
- `io`: the system calls of one hardware tick against a `polypod emulate`, with no
  driver around them: the first toe chip's data by one I2C block read over the
  emulator's socket, one AX-12A's present position by a 1.0 READ and its reply, and the
  goal frame's write;
- `firmware`: the firmware's own tick (gait, contact ratio, controller, safety) on a
  HAL that costs nothing (the loopback's: every toe on the ground).

A tick with drivers that cost nothing would take about io + firmware - wake: one wake-up
is in both.
"""
from __future__ import annotations

import json
import os
import resource
import select
import socket
import subprocess
import sys
import tempfile
import time

WARMUP_TICKS = 100
TICKS = 500


def _cpu_s() -> float:
    r = resource.getrusage(resource.RUSAGE_SELF)
    return r.ru_utime + r.ru_stime


def _paced(rate_hz: float, work) -> float:
    """CPU ms a tick of `work()` run once a period, after the warm-up."""
    period, t = 1.0 / rate_hz, time.monotonic()
    cpu0 = 0.0
    for k in range(WARMUP_TICKS + TICKS):
        if k == WARMUP_TICKS:
            cpu0 = _cpu_s()
        t += period
        delay = t - time.monotonic()
        if delay > 0:
            time.sleep(delay)
        work()
    return 1e3 * (_cpu_s() - cpu0) / TICKS


def _io_tick(board):
    """The bare system calls of a hardware tick against the emulator the board points at."""
    import termios
    import tty

    from polypod.boards.servos import MODELS
    from polypod.hal.dynamixel_wire import GoalFrame, read_request1
    from polypod.hal.mpr121 import REG_FILTERED_DATA
    bus, chip = board.buses[0], board.sensors.chips[0]
    ax = [j.id for j in board.joints if j.model == "ax12a"]
    if board.sensors.driver != "mpr121" or not ax:
        raise SystemExit(f"bench_floor: {board.name} needs MPR121 toes and an AX-12A")
    present, goal = MODELS["ax12a"].role("present"), MODELS["ax12a"].role("goal")
    fd = os.open(bus.device, os.O_RDWR | os.O_NOCTTY | os.O_NONBLOCK)
    tty.setraw(fd)
    attrs = termios.tcgetattr(fd)
    attrs[4] = attrs[5] = getattr(termios, f"B{bus.baud}")
    termios.tcsetattr(fd, termios.TCSANOW, attrs)
    i2c = socket.socket(socket.AF_UNIX)
    i2c.connect(board.sensors.i2c_bus)
    inputs = [leg.electrode for leg in board.legs if leg.chip == chip.name]
    block = json.dumps({"op": "read_block", "addr": chip.address, "reg": REG_FILTERED_DATA + 2 * min(inputs),
                        "length": 2 * (max(inputs) - min(inputs) + 1)}).encode() + b"\n"
    request = read_request1(ax[0], present.addr, present.size)
    frame = GoalFrame([(1, goal.addr, goal.size, ax)]).seal()

    def tick():
        i2c.sendall(block)
        if b'"data"' not in i2c.recv(4096):
            raise SystemExit(f"bench_floor: chip {chip.name} refused the block read")
        os.write(fd, request)
        got = b""
        while len(got) < 6 + present.size:
            if not select.select([fd], [], [], 0.1)[0]:
                raise SystemExit(f"bench_floor: ID {ax[0]} did not answer")
            got += os.read(fd, 64)
        os.write(fd, frame)
    return tick


def _firmware_cpu_ms(board) -> float:
    """The firmware's walk on the costless HAL, its CPU counted from tick WARMUP_TICKS on."""
    from polypod.firmware.runtime import Firmware
    from polypod.hal.interfaces import MonotonicClock
    from polypod.hal.loopback import LoopbackHal
    from polypod.lab.bench import _quiet
    fw = Firmware(board, LoopbackHal(board, clock=MonotonicClock()), log=_quiet())
    marks, tick = [], fw._tick

    def counted(*args):
        if fw.loop.ticks in (WARMUP_TICKS, WARMUP_TICKS + TICKS):
            marks.append(_cpu_s())
        return tick(*args)
    fw._tick = counted
    fw.run((WARMUP_TICKS + TICKS + 10) / board.loop.rate_hz / board.gait.period_s)
    return 1e3 * (marks[1] - marks[0]) / TICKS


def measure(kind: str, board) -> float:
    if kind == "wake":
        return _paced(board.loop.rate_hz, lambda: None)
    if kind == "io":
        return _paced(board.loop.rate_hz, _io_tick(board))
    return _firmware_cpu_ms(board)


def floors(board_name: str, rate_hz: int, env: dict | None = None) -> dict[str, float]:
    """{wake, io, firmware}: CPU ms a tick of each loop, each in its own process."""
    from polypod.lab.bench_footprint import emulated_board
    out = {}
    with tempfile.TemporaryDirectory(prefix="polypod-bench-floor-") as tmp:
        with emulated_board(board_name, tmp, env) as board_path:
            for kind in ("wake", "io", "firmware"):
                done = subprocess.run([sys.executable, "-m", "polypod.lab.bench_floor", kind, board_path,
                                       f"loop.rate_hz={rate_hz}"], env=env, capture_output=True, text=True)
                if done.returncode:
                    raise RuntimeError((done.stderr.strip().splitlines() or ["no output"])[-1])
                out[kind] = float(done.stdout)
    return out


def run(board_name: str, rate_hz: int = 50) -> list[str]:
    try:
        f = floors(board_name, rate_hz)
    except RuntimeError as e:
        return [f"floors under the CPU a tick: not measured ({e})"]
    return [f"floors under the CPU a tick at {rate_hz} Hz (CPU ms a tick, each loop its own process):",
            f"  waking to each deadline, nothing else: {f['wake']:.3f}",
            f"  the tick's system calls against polypod emulate, no driver: {f['io']:.3f}",
            f"  the firmware's tick on a HAL that costs nothing: {f['firmware']:.3f}",
            f"  a tick with drivers that cost nothing: about {f['io'] + f['firmware'] - f['wake']:.3f}"]


if __name__ == "__main__":
    from polypod import boards
    kind, path, *sets = sys.argv[1:]
    print(f"{measure(kind, boards.load_board(path, sets)):.4f}")
