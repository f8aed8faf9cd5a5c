"""A Dynamixel bus of AX (Protocol 1.0) and X / MX (2.0) servos behind a pseudo-terminal.

The real dynamixel-sdk opens `emulator.path` (the pty slave) as it would a USB
adapter; a thread serves the master side. Framing, checksum and CRC-16 below are
written from the ROBOTIS e-manual and share NO code with the SDK or with
`hal/dynamixel.py`, so a framing bug on either side shows up as a failed test.

A servo hears a packet only if the pty's current speed (tcgetattr on the slave,
set by whoever opened it) equals its baud and the packet is in its protocol: a
baud or protocol scan behaves as on a real bus.

The SDK busy-polls the port while holding the GIL; with Python's default 5 ms
switch interval this thread would answer 5 ms late. The emulator shortens the
interval while it runs (and restores it on exit).
"""
from __future__ import annotations

import os
import select
import sys
import termios
import threading
import time
import tty
from collections import Counter

from polypod.emulators import serve_promptly

# ------------------------------------------------------------------ framing (e-manual)
HEADER1 = b"\xff\xff"
HEADER2 = b"\xff\xff\xfd\x00"
BROADCAST = 0xFE

PING, READ, WRITE, REG_WRITE, ACTION, RESET, REBOOT = 0x01, 0x02, 0x03, 0x04, 0x05, 0x06, 0x08
STATUS2, SYNC_READ, SYNC_WRITE, BULK_READ = 0x55, 0x82, 0x83, 0x92
KIND = {PING: "ping", READ: "read", WRITE: "write", REG_WRITE: "reg_write", ACTION: "action",
        RESET: "reset", REBOOT: "reboot", SYNC_READ: "sync_read", SYNC_WRITE: "sync_write", BULK_READ: "bulk_read"}

# Protocol 1.0 status error bits
E1_VOLTAGE, E1_ANGLE, E1_OVERHEAT, E1_RANGE, E1_CHECKSUM, E1_OVERLOAD, E1_INSTRUCTION = (1 << b for b in range(7))
# Protocol 2.0 status error numbers (low 7 bits) and the alert bit
E2_RESULT, E2_INSTRUCTION, E2_CRC, E2_RANGE, E2_LENGTH, E2_LIMIT, E2_ACCESS = range(1, 8)
E2_ALERT = 0x80


def checksum1(body: bytes) -> int:
    """Protocol 1.0: ~(ID + LEN + INST/ERR + params) & 0xFF."""
    return ~sum(body) & 0xFF


def crc16(data: bytes) -> int:
    """Protocol 2.0 CRC-16: polynomial 0x8005, initial 0, MSB first, no final XOR (bitwise, not a table)."""
    crc = 0
    for byte in data:
        crc ^= byte << 8
        for _ in range(8):
            crc = ((crc << 1) ^ 0x8005) if crc & 0x8000 else (crc << 1)
            crc &= 0xFFFF
    return crc


def stuff(body: bytes) -> bytes:
    """FF FF FD -> FF FF FD FD inside instruction + parameters."""
    out = bytearray()
    for b in body:
        out.append(b)
        if b == 0xFD and out[-3:-1] == b"\xff\xff" and len(out) >= 3:
            out.append(0xFD)
    return bytes(out)


def unstuff(body: bytes) -> bytes:
    out = bytearray()
    i = 0
    while i < len(body):
        out.append(body[i])
        if body[i] == 0xFD and out[-3:-1] == b"\xff\xff" and len(out) >= 3 and i + 1 < len(body) and body[i + 1] == 0xFD:
            i += 1  # drop the stuffed FD
        i += 1
    return bytes(out)


def packet1(dxl_id: int, inst_or_error: int, params: bytes = b"") -> bytes:
    body = bytes([dxl_id, len(params) + 2, inst_or_error]) + bytes(params)
    return HEADER1 + body + bytes([checksum1(body)])


def packet2(dxl_id: int, inst: int, params: bytes = b"") -> bytes:
    payload = stuff(bytes([inst]) + bytes(params))
    n = len(payload) + 2
    head = HEADER2 + bytes([dxl_id, n & 0xFF, n >> 8])
    crc = crc16(head + payload)
    return head + payload + bytes([crc & 0xFF, crc >> 8])


def status2(dxl_id: int, error: int, params: bytes = b"") -> bytes:
    return packet2(dxl_id, STATUS2, bytes([error]) + bytes(params))


def parse(buf: bytes):
    """One packet from the front of `buf`: (protocol, id, inst, params, ok, consumed),
    None if more bytes are needed, or ("skip", n) to drop n garbage bytes."""
    if len(buf) < 2:
        return None
    if buf[0] != 0xFF or buf[1] != 0xFF:
        return ("skip", 1)
    if len(buf) >= 3 and buf[2] == 0xFD:
        if len(buf) < 7:
            return None
        if buf[3] != 0x00:
            return ("skip", 1)
        n = buf[5] | buf[6] << 8
        if n < 3:
            return ("skip", 1)
        total = 7 + n
        if len(buf) < total:
            return None
        crc = buf[total - 2] | buf[total - 1] << 8
        ok = crc16(bytes(buf[:total - 2])) == crc
        body = unstuff(bytes(buf[7:total - 2]))
        return (2, buf[4], body[0], body[1:], ok, total)
    if len(buf) < 4:
        return None
    n = buf[3]
    if n < 2 or buf[2] == 0xFF:
        return ("skip", 1)
    total = 4 + n
    if len(buf) < total:
        return None
    ok = checksum1(bytes(buf[2:total - 1])) == buf[total - 1]
    return (1, buf[2], buf[4], bytes(buf[5:total - 1]), ok, total)


# ------------------------------------------------------------------ control tables (e-manual)
AX_BAUD = {1: 1_000_000, 3: 500_000, 4: 400_000, 7: 250_000, 9: 200_000, 16: 115_200, 34: 57_600,
           103: 19_200, 207: 9_600}
XL_BAUD = {0: 9_600, 1: 57_600, 2: 115_200, 3: 1_000_000, 4: 2_000_000, 5: 3_000_000, 6: 4_000_000, 7: 4_500_000}


class AX:
    """The AX family's control table (AX-12A, AX-18A)."""
    MODEL, ID, BAUD, RETURN_DELAY, CW_LIMIT, CCW_LIMIT = 0, 3, 4, 5, 6, 8
    MIN_VOLTAGE, MAX_VOLTAGE, STATUS_RETURN, ALARM_LED, SHUTDOWN = 12, 13, 16, 17, 18
    PROTOCOL_1 = True
    TORQUE_ENABLE, GOAL, SPEED, TORQUE_LIMIT, PRESENT, VOLTAGE, TEMPERATURE = 24, 30, 32, 34, 36, 42, 43
    REGISTERED, MOVING, SIZE = 44, 46, 50
    MAX_TORQUE = 14             # EEPROM: the Torque Limit a power-up starts from
    SLOPE_CW, SLOPE_CCW, PRESENT_SPEED, PRESENT_LOAD = 28, 29, 38, 40
    SPEED_UNIT_RPM = 0.111      # Moving Speed and Present Speed
    READ_ONLY = set(range(0, 3)) | set(range(36, 47))
    EEPROM_END = 24
    RESET = {0: 12, 2: 24, 3: 1, 4: 1, 5: 250, 6: 0, 8: 0xFF, 9: 3, 11: 70, 12: 60, 13: 140, 14: 0xFF, 15: 3,
             16: 2, 17: 0x24, 18: 0x24, 26: 1, 27: 1, 28: 32, 29: 32, 34: 0xFF, 35: 3, 42: 120, 43: 30, 48: 32}


class XL:
    """The Protocol 2.0 control table of the X series (XL430-W250's layout), which MX-28 and
    MX-64 with 2.0 firmware share; per model, `ServoSpec` adds its size and factory values."""
    MODEL, ID, BAUD, RETURN_DELAY, DRIVE_MODE, OPERATING_MODE, PROTOCOL = 0, 7, 8, 9, 10, 11, 13
    HOMING, MAX_POS, MIN_POS, SHUTDOWN, TORQUE_ENABLE, STATUS_RETURN, HW_ERROR = 20, 48, 52, 63, 64, 68, 70
    REGISTERED = 69
    BUS_WATCHDOG = 98     # 1..127 x 20 ms without a packet for it: it stops, and reads -1 (0xFF)
    WATCHDOG_FIRED = 0xFF
    PROFILE_ACC, PROFILE_VEL, GOAL, MOVING, PRESENT, VOLTAGE, TEMPERATURE = 108, 112, 116, 122, 132, 144, 146
    MAX_VOLTAGE, MIN_VOLTAGE = 32, 34
    PWM_LIMIT, P_GAIN, PRESENT_LOAD, PRESENT_VELOCITY = 36, 84, 126, 128
    SPEED_UNIT_RPM = 0.229      # Profile Velocity and Present Velocity
    PROTOCOL_1 = False
    SIZE = 148           # up to Backup Ready (147); MX (2.0) ends at 146
    READ_ONLY = set(range(0, 7)) | {69, 70} | set(range(120, 148))
    EEPROM_END = 64
    RESET = {0: 0x24, 1: 0x04, 6: 46, 7: 1, 8: 1, 9: 250, 11: 3, 12: 255, 13: 2, 24: 10, 31: 72, 32: 140,
             34: 60, 36: 0x75, 37: 0x03, 44: 0x09, 45: 0x01, 48: 0xFF, 49: 0x0F, 63: 0x34, 68: 2, 76: 0xE8,
             77: 0x03, 78: 100, 80: 0xA0, 81: 0x0F, 84: 0x80, 85: 0x02, 144: 120, 146: 30}


class ServoSpec:
    """What one model is, from its e-manual page: its table family, model number, size of
    its table, position resolution, no-load speed, supply and its own factory values."""

    def __init__(self, family, number: int, ticks_per_deg: float, speed_deg_s: float, volts: float,
                 size: int | None = None, reset: dict | None = None):
        self.family, self.number, self.ticks_per_deg, self.speed_deg_s = family, number, ticks_per_deg, speed_deg_s
        self.size = size or family.SIZE
        self.reset = {**family.RESET, **(reset or {})}
        self.reset[0], self.reset[1] = number & 0xFF, number >> 8
        # the supply it runs from, in the present voltage register (0.1 V)
        voltage = family.VOLTAGE
        self.reset[voltage] = round(volts * 10)


def _le16(addr: int, value: int) -> dict:
    return {addr: value & 0xFF, addr + 1: value >> 8}


_AX_TPD, _X_TPD = 1023 / 300, 4096 / 360      # AX: 0..1023 over 300 deg; X: 4096 pulses a revolution
# model name (as boards spell it) -> spec; no-load speeds at the supply given
SPECS = {
    "ax12a": ServoSpec(AX, 12, _AX_TPD, 354.0, 12.0),                                   # 59 rpm at 12 V
    "ax18a": ServoSpec(AX, 18, _AX_TPD, 582.0, 12.0),                                   # 97 rpm at 12 V
    "xl430": ServoSpec(XL, 1060, _X_TPD, 342.0, 12.0),                                  # 57 rpm at 11.1 V
    "2xl430": ServoSpec(XL, 1090, _X_TPD, 342.0, 12.0),
    "xl330_m288": ServoSpec(XL, 1200, _X_TPD, 618.0, 5.0,                               # 103 rpm at 5 V
                            reset={31: 70, **_le16(32, 70), **_le16(34, 35), **_le16(38, 1750), **_le16(44, 445)}),
    "xl330_m077": ServoSpec(XL, 1190, _X_TPD, 2298.0, 5.0,                              # 383 rpm at 5 V
                            reset={31: 70, **_le16(32, 70), **_le16(34, 35), **_le16(38, 1750), **_le16(44, 1620)}),
    "xm430_w350": ServoSpec(XL, 1020, _X_TPD, 276.0, 12.0,                              # 46 rpm at 12 V
                            reset={31: 80, **_le16(32, 160), **_le16(34, 95), **_le16(38, 1193), **_le16(44, 200)}),
    "xc430_w240": ServoSpec(XL, 1080, _X_TPD, 420.0, 12.0,                              # 70 rpm at 12 V
                            reset={31: 80, **_le16(32, 140), **_le16(34, 65), **_le16(44, 306)}),
    "mx28": ServoSpec(XL, 30, _X_TPD, 330.0, 12.0, size=147,                            # 55 rpm at 12 V
                      reset={31: 80, **_le16(32, 160), **_le16(34, 95), **_le16(44, 230)}),
    "mx64": ServoSpec(XL, 311, _X_TPD, 378.0, 12.0, size=147,                           # 63 rpm at 12 V
                      reset={31: 80, **_le16(32, 160), **_le16(34, 95), **_le16(38, 1941), **_le16(44, 285)}),
}


class _Case:
    """What the axes of one 2XL430 share: baud and protocol type (and the power input)."""

    def __init__(self, baud: int):
        self.baud = baud
        self.protocol = 2


class Servo:
    """One servo (one axis of a 2XL430). Tests read and poke `.table` directly."""

    def __init__(self, model: str, dxl_id: int, baud: int, case: _Case | None = None):
        if model not in SPECS:
            raise ValueError(f"unknown model {model!r}; emulated: {', '.join(SPECS)}")
        self.model = model
        self.spec = SPECS[model]
        self.t = self.spec.family
        self.ax = self.t.PROTOCOL_1           # the AX family: Protocol 1.0 only, its own table
        self.model_number = self.spec.number
        self.table = bytearray(self.spec.size)
        for addr, v in self.spec.reset.items():
            self.table[addr] = v
        self.table[self.t.ID] = dxl_id
        self._case = case or _Case(baud)
        self._set_baud_register(baud)
        self.silent = False
        self._drops = 0
        self._late = (0, 0.0)      # (replies left, seconds each reaches the host late)
        self._hw_error = 0
        self._registered: tuple[int, bytes] | None = None
        self.goal_history: list[tuple[float, int]] = []
        self.refused_goals: list[int] = []     # goals outside the servo's limits (not applied)
        self.torque_history: list[tuple[float, int]] = []   # (time, torque enable written)
        # a body model that moves it (emulators/physics_robot.py): told of every change to
        # the table (`table_changed(servo)`) and asked for the present state before each
        # read (`present(servo)` sets `_pos` and the present registers); None: the servo
        # runs to its goal at its no-load speed
        self.body = None
        self._pos = float(self.centre_ticks)
        self._t_last = self._heard_t = time.monotonic()
        self._set(self.t.GOAL, self.psize, self.centre_ticks)
        self._store_present()

    # ---- identity
    @property
    def id(self) -> int:
        return self.table[self.t.ID]

    @property
    def protocol(self) -> int:
        return 1 if self.ax else (1 if self._case.protocol == 1 else 2)

    @property
    def baud(self) -> int:
        return self._case.baud

    @baud.setter
    def baud(self, value: int) -> None:
        self._set_baud_register(value)

    def _set_baud_register(self, baud: int) -> None:
        codes = AX_BAUD if self.ax else XL_BAUD
        for code, bps in codes.items():
            if bps == baud:
                self.table[self.t.BAUD] = code
                self._case.baud = baud
                return
        raise ValueError(f"{self.model} has no baud code for {baud}")

    @property
    def psize(self) -> int:
        return 2 if self.ax else 4

    @property
    def centre_ticks(self) -> int:
        return 512 if self.ax else 2048

    # ---- test controls
    def drop_replies(self, n: int) -> None:
        """Execute the next n instructions addressed to this servo but send no reply."""
        self._drops += n

    def delay_replies(self, n: int, by_s: float) -> None:
        """The next n replies of this servo reach the host `by_s` late (the host's tty
        layer held them: the servo itself is never late)."""
        self._late = (n, by_s)

    @property
    def hardware_error(self) -> int:
        """AX: status error bits (0 voltage, 2 overheat, 5 overload). XL: hardware error
        status bits (0 voltage, 2 overheat, 3 encoder, 4 shock, 5 overload)."""
        return self._hw_error

    @hardware_error.setter
    def hardware_error(self, bits: int) -> None:
        self._hw_error = bits
        if self.ax:
            if bits & self.table[AX.SHUTDOWN]:
                self._set(AX.TORQUE_LIMIT, 2, 0)   # alarm shutdown zeroes the torque limit
        else:
            self.table[XL.HW_ERROR] = bits
            if bits & self.table[XL.SHUTDOWN]:
                self.table[XL.TORQUE_ENABLE] = 0
        self._changed()

    def _changed(self) -> None:
        if self.body is not None:
            self.body.table_changed(self)

    @property
    def present_ticks(self) -> int:
        self._advance()
        return int(round(self._pos))

    @present_ticks.setter
    def present_ticks(self, ticks: int) -> None:
        self._pos = float(ticks)
        self._t_last = time.monotonic()
        self._store_present()

    @property
    def goal_ticks(self) -> int:
        return self._get(self.t.GOAL, self.psize)

    @property
    def torque_on(self) -> bool:
        return bool(self.table[self.t.TORQUE_ENABLE])

    # ---- table helpers
    def _get(self, addr: int, size: int) -> int:
        return int.from_bytes(self.table[addr:addr + size], "little")

    def _set(self, addr: int, size: int, value: int) -> None:
        self.table[addr:addr + size] = (value & ((1 << 8 * size) - 1)).to_bytes(size, "little")

    def heard(self) -> None:
        """A packet for this servo came (its ID, a broadcast, a sync instruction naming it)."""
        self._advance()                 # up to now, under the watchdog as it was
        self._heard_t = time.monotonic()

    def _advance(self) -> None:
        """Move toward the goal at the no-load speed while torque is on; a 2.0 servo whose
        Bus Watchdog ran out (no packet for it that long) stops where it was then."""
        now = time.monotonic()
        if not self.ax and 0 < self.table[XL.BUS_WATCHDOG] < 0x80:
            fires = self._heard_t + self.table[XL.BUS_WATCHDOG] * 0.020
            if fires <= now:
                self._move(fires)
                self.table[XL.BUS_WATCHDOG] = XL.WATCHDOG_FIRED
                self._set(XL.GOAL, 4, int(round(self._pos)))
                self._changed()
        self._move(now)

    def _move(self, now: float) -> None:
        dt, self._t_last = max(0.0, now - self._t_last), max(self._t_last, now)
        moving = self.torque_on and (not self.ax or self._get(AX.TORQUE_LIMIT, 2) > 0)
        if self.body is not None:
            self.body.present(self)
        elif moving:
            goal = self._get(self.t.GOAL, self.psize)
            step = self.spec.speed_deg_s * self.spec.ticks_per_deg * dt
            delta = goal - self._pos
            self._pos = goal if abs(delta) <= step else self._pos + step * (1 if delta > 0 else -1)
        self._store_present()

    def _store_present(self) -> None:
        self._set(self.t.PRESENT, self.psize, int(round(self._pos)))
        if self.ax:
            self.table[AX.MOVING] = int(self._get(AX.GOAL, 2) != int(round(self._pos)))
        else:
            self.table[XL.MOVING] = int(self._get(XL.GOAL, 4) != int(round(self._pos)))

    def _voltage_error(self) -> bool:
        if self.ax:
            v = self.table[AX.VOLTAGE]
            return not self.table[AX.MIN_VOLTAGE] <= v <= self.table[AX.MAX_VOLTAGE]
        v = self._get(XL.VOLTAGE, 2)
        return not self._get(XL.MIN_VOLTAGE, 2) <= v <= self._get(XL.MAX_VOLTAGE, 2)

    def status_error(self) -> int:
        """Error byte of a status packet (before instruction-specific errors)."""
        if self.ax:
            return self._hw_error | (E1_VOLTAGE if self._voltage_error() else 0)
        if self._voltage_error():
            self.table[XL.HW_ERROR] |= 0x01
        return E2_ALERT if self.table[XL.HW_ERROR] else 0

    def replies_to(self, inst: int) -> bool:
        level = self.table[self.t.STATUS_RETURN]
        if inst == PING:
            return True
        if inst == READ or inst == SYNC_READ:
            return level >= 1
        return level >= 2

    # ---- instructions: each returns an error code (protocol 1: bits, protocol 2: number)
    def read(self, addr: int, size: int) -> tuple[int, bytes]:
        self._advance()
        if addr + size > self.spec.size or size == 0:
            return (E1_RANGE if self.protocol == 1 else E2_ACCESS), b""
        return 0, bytes(self.table[addr:addr + size])

    def write(self, addr: int, data: bytes) -> int:
        """Apply a write as the servo does; returns 0 or the error (protocol's encoding)."""
        p1 = self.protocol == 1
        end = addr + len(data)
        if not data or end > self.spec.size or any(a in self.t.READ_ONLY for a in range(addr, end)):
            return E1_RANGE if p1 else E2_ACCESS
        if not self.ax and addr < XL.EEPROM_END and self.table[XL.TORQUE_ENABLE]:
            return E2_ACCESS  # EEPROM is locked while torque is on (2.0 servos)
        goal = self.t.GOAL
        if not self.ax and self.table[XL.BUS_WATCHDOG] == XL.WATCHDOG_FIRED and addr <= goal < end:
            return E2_RANGE   # stopped by its Bus Watchdog: no goal until Bus Watchdog is written 0
        if addr <= goal < end or addr < goal + self.psize <= end:
            new = bytearray(self.table[goal:goal + self.psize])
            for k, b in enumerate(data):
                if goal <= addr + k < goal + self.psize:
                    new[addr + k - goal] = b
            value = int.from_bytes(new, "little")
            lo, hi = self._limits()
            if not lo <= value <= hi:
                self.refused_goals.append(value)
                return E1_ANGLE if p1 else E2_LIMIT
        if not self.ax and addr <= XL.TORQUE_ENABLE < end and data[XL.TORQUE_ENABLE - addr] \
                and self.table[XL.HW_ERROR] & self.table[XL.SHUTDOWN]:
            return E2_RESULT  # shut down by a hardware error: only a reboot clears it
        self._advance()
        self.table[addr:end] = data
        if addr <= goal < end:
            self.goal_history.append((time.monotonic(), self._get(goal, self.psize)))
        if addr <= self.t.TORQUE_ENABLE < end:
            self.torque_history.append((time.monotonic(), self.table[self.t.TORQUE_ENABLE]))
        self._changed()
        return 0

    def _limits(self) -> tuple[int, int]:
        if self.ax:
            lo, hi = self._get(AX.CW_LIMIT, 2), self._get(AX.CCW_LIMIT, 2)
            return (lo, hi) if (lo or hi) else (0, 1023)   # both 0: wheel mode, any goal
        return self._get(XL.MIN_POS, 4), self._get(XL.MAX_POS, 4)

    def after_write(self, addr: int, data: bytes) -> None:
        """Effects that follow the status reply: baud and protocol changes (shared by a 2XL430's axes)."""
        end = addr + len(data)
        siblings = getattr(self._case, "members", (self,))
        if addr <= self.t.BAUD < end:
            bps = (AX_BAUD if self.ax else XL_BAUD).get(self.table[self.t.BAUD])
            if bps:
                self._case.baud = bps
                for s in siblings:
                    s.table[s.t.BAUD] = self.table[self.t.BAUD]
        if not self.ax and addr <= XL.PROTOCOL < end:
            self._case.protocol = 1 if self.table[XL.PROTOCOL] == 1 else 2
            for s in siblings:
                s.table[XL.PROTOCOL] = self.table[XL.PROTOCOL]

    def factory_reset(self, keep_id: bool, keep_baud: bool) -> None:
        """The RESET instruction: the factory table (ID 1 and the factory baud unless kept),
        torque off, holding where it is."""
        dxl_id, baud_code = self.id, self.table[self.t.BAUD]
        self._advance()
        self.table[:] = bytes(self.spec.size)
        for addr, v in self.spec.reset.items():
            self.table[addr] = v
        if keep_id:
            self.table[self.t.ID] = dxl_id
        code = baud_code if keep_baud else self.t.RESET[self.t.BAUD]
        for s in getattr(self._case, "members", (self,)):
            s.table[s.t.BAUD] = code
        self._case.baud = (AX_BAUD if self.ax else XL_BAUD)[code]
        if not self.ax:
            self._case.protocol = 2
        self._hw_error = 0
        self._set(self.t.GOAL, self.psize, int(round(self._pos)))
        self._store_present()
        self._changed()

    def reboot(self) -> None:
        self.table[XL.HW_ERROR] = 0
        self.table[XL.BUS_WATCHDOG] = 0
        self._hw_error = 0
        self.table[XL.TORQUE_ENABLE] = 0
        self._advance()
        self._set(XL.GOAL, 4, int(round(self._pos)))
        self._changed()


def ax12a(dxl_id: int, baud: int = 1_000_000) -> Servo:
    return Servo("ax12a", dxl_id, baud)


def xl430(dxl_id: int, baud: int = 1_000_000) -> Servo:
    return Servo("xl430", dxl_id, baud)


def two_xl430(id_a: int, id_b: int, baud: int = 1_000_000) -> tuple[Servo, Servo]:
    """The two axes of one 2XL430-W250: one case, shared baud and protocol type."""
    case = _Case(baud)
    a, b = Servo("2xl430", id_a, baud, case), Servo("2xl430", id_b, baud, case)
    case.members = (a, b)
    return a, b


def servos_for_board(board, baud: int | None = None) -> list[Servo]:
    """One emulated servo per board joint (2XL430 axes paired within a module)."""
    out, pending = [], {}
    for j in board.joints:
        bps = baud or board.bus(j.bus).baud
        if j.model != "2xl430":
            out.append(Servo(j.model, j.id, bps))
        elif j.module in pending:
            first = pending.pop(j.module)
            out.extend(two_xl430(first.id, j.id, bps))
        else:
            pending[j.module] = j
    for j in pending.values():           # an unpaired 2XL430 axis: the other axis is unused
        out.append(two_xl430(j.id, 252 if j.id != 252 else 251, baud or board.bus(j.bus).baud)[0])
    return out


# ------------------------------------------------------------------ the bus
_SPEEDS = {getattr(termios, f"B{b}"): b for b in (9600, 19200, 38400, 57600, 115200, 230400, 460800, 500000,
                                                   576000, 921600, 1000000, 1152000, 2000000, 2500000, 3000000,
                                                   3500000, 4000000) if hasattr(termios, f"B{b}")}


# Two servos never start a reply at the same instant: their clocks and response
# times differ by a few microseconds, a few bit times at 1 Mbps.
COLLISION_SKEW_BITS = 3


def collide(frames: list[tuple[int, bytes]]) -> bytes:
    """What a UART receives when the frames (start bit offset, bytes) overlap on an
    idle-high line whose drivers pull it low: the AND of their bit streams (8N1, LSB
    first), re-framed from each falling start bit. One frame: itself."""
    if len(frames) == 1 and frames[0][0] == 0:
        return frames[0][1]
    n = max(start + 10 * len(data) for start, data in frames) + 10
    line = [1] * n
    for start, data in frames:
        for j, byte in enumerate(data):
            at = start + 10 * j
            bits = [0] + [(byte >> b) & 1 for b in range(8)] + [1]
            for b, v in enumerate(bits):
                line[at + b] &= v
    out, i = bytearray(), 0
    while i + 9 < n:
        if line[i]:
            i += 1
            continue
        out.append(sum(line[i + 1 + b] << b for b in range(8)))   # a framing error still delivers a byte
        i += 10
    return bytes(out)


# What drain() sends behind the driver's bytes: a 2.0 packet with an unassigned
# instruction to ID 252, never dispatched to a servo nor counted.
DRAIN_MARKER = packet2(0xFC, 0x7E, b"drain")


class DynamixelEmulator:
    """Context manager: `with DynamixelEmulator([...]) as emu: PortHandler(emu.path)`."""

    STALE_S = 0.05  # an incomplete packet older than this is garbage: resynchronise

    def __init__(self, servos, switch_interval_s: float = 1e-4, shared_id: str = "wired_and"):
        """`shared_id`: how the replies of two servos with one ID meet on the line.
        "wired_and": as on a real bus, the AND of both bit streams, computed (`collide`).
        "interleave": each servo writes its own reply onto the pty after its own return
        delay, byte by byte at the baud's pace, so where both send at once their bytes
        interleave, and replies far enough apart arrive whole, one after the other (the
        second as extra bytes after a valid reply)."""
        if shared_id not in ("wired_and", "interleave"):
            raise ValueError(f"shared_id {shared_id!r}: use 'wired_and' or 'interleave'")
        self.shared_id = shared_id
        flat = []
        for s in servos:
            flat.extend(s if isinstance(s, (tuple, list)) else [s])
        self.servos: list[Servo] = flat
        self.transactions: Counter = Counter()
        self.log: list[tuple[float, int, str, int]] = []   # (time, protocol, kind, id)
        self.bytes_received = 0
        self.bytes_sent = 0
        self.lock = threading.RLock()
        self._switch = switch_interval_s
        self._old_switch = None
        self._thread = None
        self._drained = threading.Event()
        self._stop = threading.Event()
        self.master = self.slave = None
        self.path = ""
        self._unplug_at: tuple[str, int] | None = None
        self._pending: list[tuple[Servo, bytes]] = []
        self.unplugged = threading.Event()

    # ---- lifecycle
    def __enter__(self) -> "DynamixelEmulator":
        self.master, self.slave = os.openpty()
        tty.setraw(self.slave)   # no echo or newline translation before the SDK sets raw mode itself
        self.path = os.ttyname(self.slave)
        self._old_switch = sys.getswitchinterval()
        sys.setswitchinterval(self._switch)
        self._thread = threading.Thread(target=self._serve, name="dxl-emulator", daemon=True)
        self._thread.start()
        return self

    def __exit__(self, *exc) -> None:
        self._stop.set()
        if self._thread:
            self._thread.join(timeout=2)
        for fd in (self.master, self.slave):
            if fd is None:
                continue
            try:
                os.close(fd)
            except OSError:
                pass
        self.master = self.slave = None
        if self._old_switch is not None:
            sys.setswitchinterval(self._old_switch)

    def unplug_at(self, kind: str, n: int) -> None:
        """Pull the USB adapter out when the n-th instruction of `kind` (counted from
        now) arrives, before any servo answers it: the pty's master side closes and
        the port's reads and writes then fail with EIO, as a vanished ttyUSB does."""
        self._unplug_at = (kind, self.transactions[kind] + n)

    def _unplug(self) -> None:
        self._stop.set()
        os.close(self.master)
        self.master = None
        self.unplugged.set()

    def servo(self, dxl_id: int, protocol: int | None = None) -> Servo:
        for s in self.servos:
            if s.id == dxl_id and (protocol is None or s.protocol == protocol):
                return s
        raise KeyError(dxl_id)

    def baud_now(self) -> int:
        """The speed whoever opened the slave set, as the line would carry it."""
        attrs = termios.tcgetattr(self.slave)
        return _SPEEDS.get(attrs[5], 0)

    def drain(self, timeout_s: float = 2.0) -> None:
        """Wait until every byte written to the port so far has been handled (broadcasts
        get no reply, so a test cannot otherwise know they arrived). A marker packet
        goes down the same tty queue behind them; when it is parsed, they were too."""
        self._drained.clear()
        os.write(self.slave, DRAIN_MARKER)
        if not self._drained.wait(timeout_s):
            raise TimeoutError("emulator did not drain")

    def count(self, kind: str, protocol: int | None = None, since: int = 0) -> int:
        """Instruction packets of a kind (and protocol) in the log from index `since`."""
        return sum(1 for _, p, k, _ in self.log[since:] if k == kind and (protocol is None or p == protocol))

    # ---- serving
    def _serve(self) -> None:
        serve_promptly()
        buf = bytearray()
        last_rx = time.monotonic()
        while not self._stop.is_set():
            r, _, _ = select.select([self.master], [], [], 0.02)
            now = time.monotonic()
            if r:
                try:
                    data = os.read(self.master, 4096)
                except OSError:
                    data = b""
                if data:
                    self.bytes_received += len(data)
                    buf += data
                    last_rx = now
            elif buf and now - last_rx > self.STALE_S:
                del buf[0]
            while buf:
                res = parse(buf)
                if res is None:
                    break
                if res[0] == "skip":
                    del buf[:res[1]]
                    continue
                proto, dxl_id, inst, params, ok, n = res
                if bytes(buf[:n]) == DRAIN_MARKER:
                    del buf[:n]
                    self.bytes_received -= n
                    self._drained.set()
                    continue
                del buf[:n]
                with self.lock:
                    self._pending = []
                    self._dispatch(proto, dxl_id, inst, params, ok)
                    if self.master is not None:
                        self._flush()
                if self.master is None:
                    return

    def _send(self, servo: Servo, data: bytes) -> None:
        """Queue a status packet; `_flush` puts the instruction's replies on the line."""
        if servo._drops > 0:
            servo._drops -= 1
            return
        self._pending.append((servo, data))

    def _flush(self) -> None:
        """Replies go out in turn (a servo answers after its return delay; different IDs
        answer one after another). Two servos with one ID answer the same instruction at
        once: where their replies overlap on the wire they corrupt each other, as on a
        real half-duplex bus (the line is the wired AND of both, a few bits apart)."""
        pending, self._pending = self._pending, []
        by_id: dict[int, list[tuple[Servo, bytes]]] = {}
        for servo, data in pending:
            by_id.setdefault(servo.id, []).append((servo, data))
        baud = self.baud_now() or 1_000_000
        for replies in by_id.values():
            late_s = 0.0
            for servo, _ in replies:
                n, by_s = servo._late
                if n:
                    servo._late = (n - 1, by_s)
                    late_s = max(late_s, by_s)
            if late_s:
                time.sleep(late_s)
            if len(replies) > 1 and self.shared_id == "interleave":
                self._interleave(replies, baud)
                continue
            replies.sort(key=lambda r: r[0].table[r[0].t.RETURN_DELAY])
            delay_s = replies[0][0].table[replies[0][0].t.RETURN_DELAY] * 2e-6
            if delay_s:
                time.sleep(delay_s)
            frames, end_bits = [], 0
            for k, (servo, data) in enumerate(replies):
                start = round((servo.table[servo.t.RETURN_DELAY] * 2e-6 - delay_s) * baud) + k * COLLISION_SKEW_BITS
                if frames and start >= end_bits:        # after the others: heard whole, in turn
                    self._write(collide(frames))
                    frames, end_bits = [], 0
                    start = 0
                frames.append((start, data))
                end_bits = max(end_bits, start + 10 * len(data))
            self._write(collide(frames))

    def _interleave(self, replies: list[tuple[Servo, bytes]], baud: int) -> None:
        """Each reply's bytes at their own times (its servo's return delay, then one byte
        every 10 bit times; a twin starts COLLISION_SKEW_BITS later), put on the pty in
        time order as each falls due: waits of the real length, not one synthetic answer."""
        bit_s = 1.0 / baud
        schedule = sorted((servo.table[servo.t.RETURN_DELAY] * 2e-6 + (k * COLLISION_SKEW_BITS + 10 * j) * bit_s, k, b)
                          for k, (servo, data) in enumerate(replies) for j, b in enumerate(data))
        t0, due = time.perf_counter(), bytearray()
        for at, _, b in schedule:
            wait = t0 + at - time.perf_counter()
            if wait > 2e-4:                   # a gap on the line: what is due goes out first
                if due:
                    self._write(bytes(due))
                    due.clear()
                if wait > 2e-3:
                    time.sleep(wait - 1e-3)
                while time.perf_counter() < t0 + at:   # the last stretch spun: a sleep can overshoot
                    pass
            due.append(b)
        self._write(bytes(due))

    def _write(self, data: bytes) -> None:
        self.bytes_sent += len(data)
        os.write(self.master, data)

    def _hearing(self, proto: int) -> list[Servo]:
        baud = self.baud_now()
        return [s for s in self.servos if s.baud == baud and s.protocol == proto and not s.silent]

    def _dispatch(self, proto: int, dxl_id: int, inst: int, params: bytes, ok: bool) -> None:
        kind = KIND.get(inst, f"inst_{inst:#x}")
        if not ok:
            kind = "bad_checksum"
        if dxl_id == BROADCAST and inst == PING and proto == 2:
            kind = "broadcast_ping"
        self.transactions[kind] += 1
        self.log.append((time.monotonic(), proto, kind, dxl_id))
        if self._unplug_at and self._unplug_at == (kind, self.transactions[kind]):
            self._unplug()
            return
        hearing = self._hearing(proto)
        if dxl_id == BROADCAST:
            targets = hearing
        else:
            targets = [s for s in hearing if s.id == dxl_id]
        if ok and inst not in (SYNC_WRITE, SYNC_READ):
            for s in targets:
                s.heard()
        if not ok:
            for s in targets if dxl_id != BROADCAST else ():
                self._reply(s, proto, E1_CHECKSUM if proto == 1 else E2_CRC, b"", force=True)
            return
        if inst == SYNC_WRITE:
            self._sync_write(proto, params, hearing)
        elif inst == SYNC_READ and proto == 2:
            self._sync_read(params, hearing)
        elif inst == PING:
            if dxl_id == BROADCAST and proto == 1:
                return  # Protocol 1.0 never answers a broadcast
            for s in sorted(targets, key=lambda s: s.id):
                self._reply(s, proto, s.status_error(), self._ping_data(s, proto), force=True)
        elif inst == ACTION:
            for s in targets:
                if s._registered:
                    addr, data = s._registered
                    s._registered = None
                    s.table[s.t.REGISTERED] = 0
                    s.write(addr, data)
                if dxl_id != BROADCAST:
                    self._reply(s, proto, s.status_error(), b"")
        elif dxl_id == BROADCAST:
            for s in targets:
                if inst == WRITE:
                    addr, data = self._addr_data(proto, params)
                    if not s.write(addr, data):
                        s.after_write(addr, data)
                elif inst == REBOOT and proto == 2:
                    s.reboot()
        else:
            for s in targets:
                self._unicast(s, proto, inst, params)

    @staticmethod
    def _addr_data(proto: int, params: bytes) -> tuple[int, bytes]:
        if proto == 1:
            return params[0], params[1:]
        return params[0] | params[1] << 8, params[2:]

    @staticmethod
    def _ping_data(s: Servo, proto: int) -> bytes:
        if proto == 1:
            return b""
        return bytes([s.model_number & 0xFF, s.model_number >> 8, s.table[6]])

    def _reply(self, s: Servo, proto: int, error: int, data: bytes, inst: int = WRITE, force: bool = False) -> None:
        if not force and not s.replies_to(inst):
            return
        if proto == 1:
            self._send(s, packet1(s.id, error, data))
        else:
            self._send(s, status2(s.id, error, data))

    def _unicast(self, s: Servo, proto: int, inst: int, params: bytes) -> None:
        base = s.status_error()
        if inst == READ:
            if proto == 1:
                addr, size = (params[0], params[1]) if len(params) == 2 else (0, 0)
            else:
                addr, size = (params[0] | params[1] << 8, params[2] | params[3] << 8) if len(params) == 4 else (0, 0)
            err, data = s.read(addr, size)
            self._reply(s, proto, base | err, b"" if err and proto == 2 else data, READ)
        elif inst in (WRITE, REG_WRITE):
            addr, data = self._addr_data(proto, params)
            if inst == REG_WRITE:
                s._registered = (addr, bytes(data))
                s.table[s.t.REGISTERED] = 1
                err = 0
            else:
                err = s.write(addr, data)
            self._reply(s, proto, base | err, b"", WRITE)
            if not err and inst == WRITE:
                s.after_write(addr, data)
        elif inst == REBOOT and proto == 2:
            self._reply(s, proto, 0, b"", WRITE)
            s.reboot()
        elif inst == RESET:
            # 1.0: everything; 2.0 option 0xFF everything, 0x01 all but the ID, 0x02 all but ID and baud
            option = params[0] if proto == 2 and params else 0xFF
            self._reply(s, proto, base, b"", WRITE)
            s.factory_reset(keep_id=option in (0x01, 0x02), keep_baud=option == 0x02)
        else:
            err = E1_INSTRUCTION if proto == 1 else E2_INSTRUCTION
            self._reply(s, proto, base | err, b"", WRITE)

    def _sync_write(self, proto: int, params: bytes, hearing: list[Servo]) -> None:
        if proto == 1:
            addr, size, rest = params[0], params[1], params[2:]
        else:
            addr, size, rest = params[0] | params[1] << 8, params[2] | params[3] << 8, params[4:]
        by_id = {s.id: s for s in hearing}
        step = 1 + size
        for k in range(0, len(rest) - step + 1, step):
            s = by_id.get(rest[k])
            if s is not None:
                s.heard()
                data = rest[k + 1:k + step]
                if not s.write(addr, data):
                    s.after_write(addr, data)

    def _sync_read(self, params: bytes, hearing: list[Servo]) -> None:
        addr, size = params[0] | params[1] << 8, params[2] | params[3] << 8
        by_id = {s.id: s for s in hearing}
        for dxl_id in params[4:]:            # replies in the order the instruction lists the IDs
            s = by_id.get(dxl_id)
            if s is None:
                continue
            s.heard()
            err, data = s.read(addr, size)
            self._reply(s, 2, s.status_error() | err, b"" if err else data, SYNC_READ)
