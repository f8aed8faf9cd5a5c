"""A virtual robot: one emulated servo per board joint behind a pseudo-terminal and one
toe-sensor chip model per board chip (MPR121 or ADS1115, as the board's sensors.driver
says) behind a Unix socket, with a copy of the board pointing at both. What `polypod
emulate` runs; the tests use it too.

The toes respond as the robot's would. An MPR121 toe on the ground reads
GROUNDED_COUNTS, in the air SUSPENDED_COUNTS (its untouched baseline: the filtered data
drops as the toe is pressed); an FSR toe's divider gives the ADS1115 FSR_LOADED_V on
the ground and FSR_UNLOADED_V in the air; each with the chip's noise on every
reading. A leg is in the air while its
module's lift servo holds it up: the cable drum lifts the left leg turning positive
and the right leg turning negative (firmware/CONVENTIONS.md), and the toe unloads
linearly over the drum's first LIFT_CLEAR_DEG, so a walk on the emulator senses the
gait's contact pattern. Every toe is in the air while the robot is `held` off the
ground (what `calibrate contacts` asks of its operator first). The servos and the
chip models are the emulators of this package, sharing no code with the drivers in
hal/ nor with the simulators.
"""
from __future__ import annotations

import os
import re
from pathlib import Path

from polypod.emulators.dynamixel_emulator import DynamixelEmulator, servos_for_board
from polypod.emulators.i2c_server import I2CSocketServer
from polypod.emulators.ads1115_model import ADS1115Model
from polypod.emulators.mpr121_model import MPR121Model

# The toe sensor's figures: the paper's robot reads above 200 counts suspended and
# below 5 grounded (docs/hardware.md); these are the levels and the noise the two
# simulators' toe sensor starts from (sim_hal/counts.py, ToeSensor), written again
# here because the emulators import no product code but the boards.
SUSPENDED_COUNTS = 220   # a toe in the air: the electrode's untouched baseline
GROUNDED_COUNTS = 3      # a toe carrying its share of the robot, pressed home
NOISE_COUNTS = 1.5       # ASSUMPTION (the simulators'): filtered-data noise, 1 sigma
# An FSR toe (Interlink FSR 402) from 3.3 V to the ADC input, 10 kOhm from there to GND:
# unloaded the FSR is above 1 MOhm, carrying its share of the robot (about 1-2 N) a few
# kOhm (docs/hardware.md, "FSR toes through an ADS1115").
FSR_UNLOADED_V = 0.005   # ASSUMPTION: 3.3 V x 10 k / (10 k + 6 MOhm)
FSR_LOADED_V = 2.25      # ASSUMPTION: 3.3 V x 10 k / (10 k + 4.7 k)
FSR_NOISE_V = 0.001      # ASSUMPTION: divider and ADC noise, 1 sigma
LIFT_CLEAR_DEG = 10.0    # ASSUMPTION: drum angle at which a lifted leg's toe leaves the ground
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


COPY_MARK = "# written by polypod emulate: a copy of a board pointing at the emulator, rewritten at each start\n"


def write_own(path: Path, text: str) -> None:
    """Write a file of the emulator's own: never through a link, never over a file it
    did not write (the user's board beside the copy, say)."""
    if os.path.islink(path):
        raise ValueError(f"{path} is a link: polypod emulate writes only its own files, never through a link; "
                         "remove it or give another --dir")
    if path.exists() and not path.read_text(encoding="utf-8", errors="replace").startswith(COPY_MARK):
        raise ValueError(f"{path} exists and polypod emulate did not write it (is it your board?); give --dir a "
                         "folder of the emulator's own")
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL | os.O_NOFOLLOW, 0o644)
    with os.fdopen(fd, "w", encoding="utf-8") as f:
        f.write(text)
    os.replace(tmp, path)          # replaces a file, never follows a link at `path`


class VirtualRobot:
    """Context manager. `board`: a loaded board (its file is copied, with its calibration
    if the folder has none yet); `directory`: where the copy and the socket go; `seed`:
    the toe sensors' noise. Set `held` to True while the robot is held off the ground
    (every toe in the air), back to False to stand it on the ground."""

    def __init__(self, board, directory, seed: int = 0):
        self.board = board
        self.directory = Path(directory)
        self.held = False
        self.servos = servos_for_board(board)
        self.fsr = board.sensors.driver == "ads1115"
        self.chips = {c.address: ADS1115Model(c.address, FSR_NOISE_V, seed + k) if self.fsr else
                      MPR121Model(c.address, NOISE_COUNTS, seed + k) for k, c in enumerate(board.sensors.chips)}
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
            write_own(self.board_path, COPY_MARK + emulated_board_text(text, self.emulator.path, str(self.socket_path)))
            cal = Path(self.board.calibration_path) if self.board.calibration_path else None
            mine = self.board_path.with_name(self.board_path.stem + ".calibration.toml")
            if not os.path.lexists(mine):
                write_own(mine, cal.read_text(encoding="utf-8") if cal and cal.is_file() else self.calibration_text())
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
        from polypod.boards import format_calibration
        sensor = self.board.sensors.model
        return format_calibration({j.name: 0.0 for j in self.board.joints},
                                  {leg.name: sensor.default_threshold_counts for leg in self.board.legs},
                                  {"board": self.board.name, "tool": "polypod emulate"}, sensor.contact_below)

    @property
    def port(self) -> str:
        return self.emulator.path

    def refresh(self) -> None:
        """Each toe's reading from how far it is off the ground (or the robot held up)."""
        with self.emulator.lock:
            for k, (chip, electrode, _, _, _) in enumerate(self._legs):
                up = 1.0 if self.held else self.toe_up(k)
                if self.fsr:
                    chip.set_input_v(electrode, FSR_LOADED_V + up * (FSR_UNLOADED_V - FSR_LOADED_V))
                else:
                    chip.set_filtered(electrode, round(GROUNDED_COUNTS + up * (SUSPENDED_COUNTS - GROUNDED_COUNTS)))

    def toe_up(self, k: int) -> float:
        """How far leg k's toe is off the ground, 0 (carrying its share) to 1 (in the air):
        here from where its module's lift servo holds it."""
        _, _, servo, side, orientation = self._legs[k]
        angle_deg = orientation * (servo.present_ticks - servo.centre_ticks) / servo.spec.ticks_per_deg
        return min(1.0, max(0.0, side * angle_deg / LIFT_CLEAR_DEG))
