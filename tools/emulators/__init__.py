"""Device emulators: a Dynamixel bus over a pseudo-terminal (`dynamixel_emulator`), a
register-level MPR121 behind the smbus2 call surface (`mpr121_model`) or a Unix socket
(`i2c_server`), and both as a virtual robot (`robot`, what `polypod emulate` runs).
The tests, `polypod emulate` and `polypod bench` use them. None shares code with the
drivers in hal/ or with the servo catalogue: their independence is what makes the
tests worth anything."""
from __future__ import annotations

import os
import re
from pathlib import Path

from polypod.hal import loopback


def board_file(directory, device: str, base: str = "centipede12", calibration: str | None = None,
               edit=None, filename: str = "hw.toml") -> Path:
    """A copy of a shipped board whose Dynamixel bus is `device` (e.g. an emulator's pty).

    `calibration`: text of a calibration file written beside it; `edit(text) -> text`
    for further changes."""
    from polypod import boards
    text = (boards.BOARDS_DIR / f"{base}.toml").read_text()
    text, n = re.subn(r'(?m)^device = "[^"]*"', f'device = "{device}"', text)
    if n == 0:
        raise ValueError(f"{base}.toml has no bus device line to replace")
    if edit:
        text = edit(text)
    path = Path(directory) / filename
    path.write_text(text)
    if calibration is not None:
        path.with_name(path.stem + ".calibration.toml").write_text(calibration)
    return path


class ManualClock(loopback.ManualClock):
    """A HAL clock the test moves by hand (budgets and health periods run on it); it
    starts at 100 s so that a budget measured from 0 instead of its start would show."""

    def __init__(self, start_s: float = 100.0):
        super().__init__(start_s)


class Events(list):
    """An `emit` callable that keeps the events for the test."""

    def __call__(self, kind, **data):
        self.append({"kind": kind, **data})

    def kinds(self, kind):
        return [e for e in self if e["kind"] == kind]


# The emulators stand for devices, which answer in bounded time whatever load the host
# carries. Where the system permits it (root, or CAP_SYS_NICE), their serving threads
# run at a low real-time priority: above every normal process (CPU hogs, a loaded CI
# machine), below the firmware's own loop (SCHED_FIFO 50 by default).
SERVE_PRIORITY = 10


def serve_promptly() -> None:
    """Called first in an emulator's serving thread: SCHED_FIFO for that thread (on
    Linux pid 0 is the calling thread) unless it already has a real-time policy (a
    process started at one, as `polypod bench` starts the virtual robot); where that is
    not permitted, nothing changes."""
    try:
        if os.sched_getscheduler(0) == os.SCHED_OTHER:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(SERVE_PRIORITY))
    except (AttributeError, OSError):          # not Linux, or not permitted
        pass


# A latency allowance for boards that point at the emulator: the emulator answers from
# a Python thread on a shared machine, so replies can be late by a scheduling slice.
EMULATOR_LATENCY_MS = 30.0


def emulator_board_file(directory, device: str, calibration: str | None = None, edit=None,
                        base: str = "centipede12", filename: str = "hw.toml") -> Path:
    """board_file() with the emulator's latency allowance (for the tools that talk to
    the servos one transaction at a time; a 100 Hz walk cannot afford it)."""
    def both(text):
        text = text.replace("latency_ms = 1.0", f"latency_ms = {EMULATOR_LATENCY_MS}")
        return edit(text) if edit else text
    return board_file(directory, device, base=base, calibration=calibration, edit=both, filename=filename)


def emulator_board(directory, device: str, calibration: str | None = None, edit=None, base: str = "centipede12",
                   filename: str = "hw.toml"):
    """emulator_board_file(), loaded."""
    from polypod import boards
    return boards.load_board(str(emulator_board_file(directory, device, calibration, edit, base, filename)))
