"""A register-level TI ADS1115 16-bit ADC, behind the smbus2 call surface of `mpr121_model`'s
FakeSMBus and the I2C socket server.

Written from the TI datasheet (SBAS444D, 9.6 "Register Map"), independent of
`hal/ads1115.py`: four 16-bit big-endian registers behind a pointer (conversion,
config, Lo_thresh, Hi_thresh) at their reset values (config 0x8583, thresholds 0x8000
and 0x7FFF); a config write with OS set in single-shot mode starts one conversion of
the input its MUX selects, done 1 / data rate later (OS reads 0 meanwhile, the
conversion register keeps the last result); the result is the input voltage over the
PGA's full scale in two's complement, clipped to -32768..32767; a NACK (OSError 121)
when unplugged. `set_input_v` is what the four inputs see; `noise_v` (default 0) is
the measurement's noise, 1 sigma, drawn for each conversion from a seeded generator.
"""
from __future__ import annotations

import errno
import random
import time

CONVERSION, CONFIG, LO_THRESH, HI_THRESH = 0, 1, 2, 3
RESET = {CONVERSION: 0x0000, CONFIG: 0x8583, LO_THRESH: 0x8000, HI_THRESH: 0x7FFF}
FULL_SCALE_V = (6.144, 4.096, 2.048, 1.024, 0.512, 0.256, 0.256, 0.256)   # PGA 000..111
DATA_RATE_SPS = (8, 16, 32, 64, 128, 250, 475, 860)                        # DR 000..111
# MUX 000..111: (positive input, negative input or None for GND)
MUX_INPUTS = ((0, 1), (0, 3), (1, 3), (2, 3), (0, None), (1, None), (2, None), (3, None))


class ADS1115Model:
    def __init__(self, address: int = 0x48, noise_v: float = 0.0, seed: int = 0, clock=time.monotonic):
        self.address = address
        self.noise_v = noise_v
        self._rng = random.Random(seed)
        self.clock = clock
        self.inputs_v = [0.0] * 4
        self.unplugged = False
        self.regs = dict(RESET)
        self.pointer = CONVERSION
        self.conversions: list[int] = []       # the MUX code of each conversion started
        self._done_at: float | None = None     # when the conversion under way ends
        self._fail: list[int] = []
        self.resets = 0

    # ---- test controls
    def set_input_v(self, channel: int, volts: float) -> None:
        self.inputs_v[channel] = float(volts)

    def fail_next(self, n: int, err: int = errno.EREMOTEIO) -> None:
        self._fail.extend([err] * n)

    def reset(self) -> None:
        """Power-on reset (a brown-out): every register back to its reset value."""
        self.regs = dict(RESET)
        self.pointer = CONVERSION
        self._done_at = None
        self.resets += 1

    # ---- the chip
    def _check(self) -> None:
        if self.unplugged:
            raise OSError(errno.EREMOTEIO, "Remote I/O error")
        if self._fail:
            raise OSError(self._fail.pop(0), "I2C transfer failed")

    def _finish(self) -> None:
        if self._done_at is not None and self.clock() >= self._done_at:
            self._done_at = None
            config = self.regs[CONFIG]
            pos, neg = MUX_INPUTS[config >> 12 & 0x7]
            v = self.inputs_v[pos] - (self.inputs_v[neg] if neg is not None else 0.0)
            if self.noise_v:
                v += self._rng.gauss(0.0, self.noise_v)
            code = round(v / FULL_SCALE_V[config >> 9 & 0x7] * 32768)
            code = max(-32768, min(32767, code))
            self.regs[CONVERSION] = code & 0xFFFF

    def _value(self, reg: int) -> int:
        self._finish()
        value = self.regs[reg]
        if reg == CONFIG:     # OS reads 1 when no conversion is under way
            value = value & 0x7FFF | (0 if self._done_at is not None else 0x8000)
        return value

    def read_block(self, reg: int, n: int) -> list[int]:
        """A pointer write then a read: the register's two bytes, most significant first
        (a longer read repeats them, as the chip does)."""
        self._check()
        if reg > 3:
            raise OSError(errno.EREMOTEIO, "Remote I/O error")   # the pointer takes 0..3: NACK
        self.pointer = reg
        v = self._value(reg)
        return [(v >> 8 if k % 2 == 0 else v) & 0xFF for k in range(n)]

    def read(self, reg: int) -> int:
        return self.read_block(reg, 1)[0]

    def write_block(self, reg: int, data) -> None:
        self._check()
        if reg > 3:
            raise OSError(errno.EREMOTEIO, "Remote I/O error")
        self.pointer = reg
        if len(data) < 2 or reg == CONVERSION:
            return                                  # a pointer write, or the read-only conversion register
        value = data[0] << 8 | data[1]
        if reg != CONFIG:
            self.regs[reg] = value
            return
        self._finish()
        self.regs[CONFIG] = value & 0x7FFF
        single_shot = value & 0x0100
        if value & 0x8000 and single_shot and self._done_at is None:
            self.conversions.append(value >> 12 & 0x7)
            self._done_at = self.clock() + 1.0 / DATA_RATE_SPS[value >> 5 & 0x7]

    def write(self, reg: int, value: int) -> None:
        """A one-byte write: the pointer and one data byte, which the chip ignores (16-bit registers)."""
        self._check()
        self.pointer = reg
