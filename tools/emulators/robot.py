"""A virtual robot: one emulated servo per board joint behind a pseudo-terminal and one
MPR121 model per board chip behind a Unix socket, with a copy of the board pointing
at both. What `polypod emulate` runs; the tests use it too.

The toes follow the lift motors: a leg reads `lifted_counts` while its module's lift
servo holds it up (left: the lift joint above `lift_up_deg`, right: below minus it)
and `grounded_counts` otherwise, so a walk on the emulator senses the gait's contact
pattern. The servos and the chip models are the emulators of this package, sharing
no code with the drivers in hal/.
"""
from __future__ import annotations

import re
import shutil
from pathlib import Path

from polypod.emulators.dynamixel_emulator import DynamixelEmulator, servos_for_board
from polypod.emulators.i2c_server import I2CSocketServer
from polypod.emulators.mpr121_model import MPR121Model

GROUNDED_COUNTS = 3      # the paper's robot: standing below 5
LIFTED_COUNTS = 220      # suspended above 200
LIFT_UP_DEG = 10.0
# The emulator answers from a Python thread of another process on a shared machine,
# so a reply can be late by a scheduling slice: the copy of the board allows 5 ms a
# reply and, to fit that in the bus budget, loops at 50 Hz.
EMULATED_LATENCY_MS = 5.0
EMULATED_RATE_HZ = 50.0


def emulated_board_text(text: str, device: str, i2c_path: str) -> str:
    """A board file's text with every Dynamixel bus on `device` and the I2C bus on
    `i2c_path`, the emulator's reply allowance and loop rate."""
    subs = ((r'^device\s*=\s*"[^"]*"', f'device = "{device}"'),
            (r'^i2c_bus\s*=\s*[^#\n]*', f'i2c_bus = "{i2c_path}"   '),
            (r'^latency_ms\s*=\s*[^#\n]*', f"latency_ms = {EMULATED_LATENCY_MS}   "),
            (r'^rate_hz\s*=\s*[^#\n]*', f"rate_hz = {EMULATED_RATE_HZ}   "))
    for pattern, new in subs:
        text, n = re.subn("(?m)" + pattern, new, text)
        if not n:
            key = pattern.split("\\")[0].lstrip("^")
            raise ValueError(f"the board file has no `{key} = ...` line to point at the emulator")
    return text


class VirtualRobot:
    """Context manager. `board`: a loaded board (its file is copied, with its calibration
    if the folder has none yet); `directory`: where the copy and the socket go."""

    def __init__(self, board, directory):
        self.board = board
        self.directory = Path(directory)
        self.servos = servos_for_board(board)
        self.chips = {c.address: MPR121Model(c.address) for c in board.sensors.chips}
        self.emulator = DynamixelEmulator(self.servos)
        self.server = None
        self.board_path = self.directory / Path(board.path).name
        self.socket_path = self.directory / "i2c.sock"
        self._legs = []      # (chip model, electrode, lift servo, +1 left | -1 right, orientation)
        address = {c.name: c.address for c in board.sensors.chips}
        for leg in board.legs:
            lift = board.joint(f"leg_lift_{leg.module}")
            servo = next(s for s in self.servos if s.id == lift.id)
            self._legs.append((self.chips[address[leg.chip]], leg.electrode, servo,
                               1 if leg.side == "L" else -1, lift.orientation))

    def __enter__(self) -> "VirtualRobot":
        self.directory.mkdir(parents=True, exist_ok=True)
        self.emulator.__enter__()
        try:
            self.refresh()
            self.server = I2CSocketServer(self.socket_path, self.chips, before=lambda op: self.refresh()).__enter__()
            text = Path(self.board.path).read_text(encoding="utf-8")
            self.board_path.write_text(emulated_board_text(text, self.emulator.path, str(self.socket_path)))
            cal = Path(self.board.calibration_path) if self.board.calibration_path else None
            mine = self.board_path.with_name(self.board_path.stem + ".calibration.toml")
            if cal and cal.is_file() and not mine.exists():
                shutil.copyfile(cal, mine)
            elif not mine.exists():
                mine.write_text(self.calibration_text())
        except BaseException:
            self.__exit__(None, None, None)
            raise
        return self

    def __exit__(self, *exc) -> None:
        if self.server is not None:
            self.server.__exit__(*exc)
            self.server = None
        self.emulator.__exit__(*exc)

    def calibration_text(self) -> str:
        """What `calibrate zero` and `contacts` would find on this robot: every horn exactly
        centred (offset 0), every toe's threshold between the two readings."""
        from polypod.boards import DEFAULT_THRESHOLD_COUNTS, format_calibration
        return format_calibration({j.name: 0.0 for j in self.board.joints},
                                  {leg.name: DEFAULT_THRESHOLD_COUNTS for leg in self.board.legs},
                                  {"board": self.board.name, "tool": "polypod emulate"})

    @property
    def port(self) -> str:
        return self.emulator.path

    def refresh(self) -> None:
        """Each toe's counts from where its lift servo is now."""
        with self.emulator.lock:
            for chip, electrode, servo, side, orientation in self._legs:
                angle_deg = orientation * (servo.present_ticks - servo.centre_ticks) / servo.t.TICKS_PER_DEG
                up = side * angle_deg > LIFT_UP_DEG
                chip.set_filtered(electrode, LIFTED_COUNTS if up else GROUNDED_COUNTS)
