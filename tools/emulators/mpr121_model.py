"""A register-level MPR121 and the smbus2 call surface the driver uses.

Written from the NXP datasheet (and the drivers listed in docs/hardware.md), independent of
`hal/mpr121.py`: reset values, stop-mode-only configuration, auto-incrementing block
reads of 10-bit little-endian filtered data, and a NACK (OSError 121) when unplugged.
`noise_counts` (default 0: the data is exactly `counts`) adds the measurement's noise,
drawn afresh for each transfer from a seeded generator.
"""
from __future__ import annotations

import errno
import random

TOUCH_STATUS, FILTERED, BASELINE = 0x00, 0x04, 0x1E
CONFIG_FIRST, AFE1, AFE2, ECR = 0x2B, 0x5C, 0x5D, 0x5E
GPIO_FIRST, GPIO_LAST = 0x73, 0x7A          # writable in run mode too
AUTOCONFIG_FIRST, AUTOCONFIG_LAST = 0x7B, 0x7F
SOFT_RESET, RESET_KEY = 0x80, 0x63
N_REGS = 0x81
RESET_VALUES = {AFE1: 0x10, AFE2: 0x24}     # everything else resets to 0


class MPR121Model:
    def __init__(self, address: int = 0x5A, noise_counts: float = 0.0, seed: int = 0):
        self.address = address
        self.noise_counts = noise_counts          # 1 sigma, counts, of each conversion
        self._rng = random.Random(seed)
        self._sample: list[int] = []              # the data of the transfer under way
        self.unplugged = False
        self.regs = bytearray(N_REGS)
        self.counts = [0] * 12            # what each electrode senses now (10-bit)
        self.ignored_writes: list[tuple[int, int]] = []   # (register, value) refused in run mode
        self.writes: list[tuple[int, int]] = []
        self.block_reads: list[tuple[int, int]] = []      # (register, length)
        self.resets = 0
        self._fail: list[int] = []
        self.reset()

    # ---- test controls
    def set_filtered(self, electrode: int, counts: int) -> None:
        if not 0 <= counts < 1024:
            raise ValueError("filtered data is 10-bit")
        self.counts[electrode] = counts

    def fail_next(self, n: int, err: int = errno.EREMOTEIO) -> None:
        """The next n transfers fail with OSError(err) (a glitch, not an unplug)."""
        self._fail.extend([err] * n)

    @property
    def run_mode(self) -> bool:
        return bool(self.regs[ECR] & 0x3F)   # ELEPROX_EN | ELE_EN; CL bits 7:6 do not count

    @property
    def enabled_electrodes(self) -> int:
        return self.regs[ECR] & 0x0F

    # ---- the chip
    def reset(self) -> None:
        self.regs[:] = bytes(N_REGS)
        for reg, v in RESET_VALUES.items():
            self.regs[reg] = v
        self.resets += 1

    def _check(self) -> None:
        if self.unplugged:
            raise OSError(errno.EREMOTEIO, "Remote I/O error")
        if self._fail:
            e = self._fail.pop(0)
            raise OSError(e, "I2C transfer failed")

    def _convert(self) -> None:
        """One conversion of every electrode: what a transfer reads (10-bit, noise added)."""
        sd = self.noise_counts
        self._sample = [c if not sd else min(1023, max(0, round(c + self._rng.gauss(0.0, sd)))) for c in self.counts]

    def _value(self, reg: int) -> int:
        if FILTERED <= reg < BASELINE:
            e, hi = divmod(reg - FILTERED, 2)
            # an electrode that is not enabled is not measured: its data reads 0
            c = self._sample[e] if e < self.enabled_electrodes else 0
            return (c >> 8) & 0x03 if hi else c & 0xFF
        return self.regs[reg] if reg < N_REGS else 0

    def read(self, reg: int) -> int:
        self._check()
        self._convert()
        return self._value(reg)

    def read_block(self, reg: int, n: int) -> list[int]:
        self._check()
        self.block_reads.append((reg, n))
        self._convert()
        return [self._value(reg + k) for k in range(n)]   # the register pointer auto-increments

    def write(self, reg: int, value: int) -> None:
        self._check()
        self.writes.append((reg, value))
        if reg == SOFT_RESET:
            if value == RESET_KEY:
                self.reset()
            return
        if reg < CONFIG_FIRST or reg >= N_REGS:
            self.ignored_writes.append((reg, value))   # status and data registers are read-only
            return
        run_ok = reg == ECR or GPIO_FIRST <= reg <= GPIO_LAST
        if self.run_mode and not run_ok:
            self.ignored_writes.append((reg, value))   # configuration only in stop mode
            return
        self.regs[reg] = value & 0xFF


class FakeSMBus:
    """smbus2.SMBus as far as the drivers use it, over chip models by address (MPR121Model,
    ADS1115Model)."""

    def __init__(self, models: dict[int, MPR121Model], bus=1):
        self.models = models
        self.bus = bus
        self.closed = False
        self.removed = False      # the bus adapter pulled out (a USB-I2C bridge): ENODEV on every transfer
        self.transfers = 0

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    def _chip(self, addr: int) -> MPR121Model:
        if self.closed:
            raise OSError(errno.EBADF, "Bad file descriptor")
        if self.removed:
            raise OSError(errno.ENODEV, "No such device")
        self.transfers += 1
        chip = self.models.get(addr)
        if chip is None:
            raise OSError(errno.EREMOTEIO, "Remote I/O error")   # nobody ACKs the address
        return chip

    def read_byte_data(self, i2c_addr: int, register: int, force=None) -> int:
        return self._chip(i2c_addr).read(register)

    def write_byte_data(self, i2c_addr: int, register: int, value: int, force=None) -> None:
        self._chip(i2c_addr).write(register, value)

    def read_i2c_block_data(self, i2c_addr: int, register: int, length: int, force=None) -> list[int]:
        if length > 32:
            raise ValueError("Desired block length over 32 bytes")   # smbus2's own limit
        return self._chip(i2c_addr).read_block(register, length)

    def write_i2c_block_data(self, i2c_addr: int, register: int, data, force=None) -> None:
        if len(data) > 32:
            raise ValueError("Data length cannot exceed 32 bytes")
        chip = self._chip(i2c_addr)
        if hasattr(chip, "write_block"):          # a chip of 16-bit registers (ADS1115)
            chip.write_block(register, list(data))
            return
        for k, v in enumerate(data):
            chip.write(register + k, v)

    def close(self) -> None:
        self.closed = True


def install(patcher, models: dict[int, MPR121Model], bus=1) -> list[FakeSMBus]:
    """Stand FakeSMBus in for smbus2.SMBus (patcher: pytest's monkeypatch or pytest-mock's
    mocker). Only bus `bus` exists; another raises FileNotFoundError as smbus2 does.
    Returns the list of buses opened, for inspection."""
    import smbus2

    opened: list[FakeSMBus] = []

    def factory(b=None, force=False):
        if b != bus:
            path = b if isinstance(b, str) else f"/dev/i2c-{b}"
            raise FileNotFoundError(errno.ENOENT, "No such file or directory", path)
        fake = FakeSMBus(models, b)
        opened.append(fake)
        return fake

    if hasattr(patcher, "setattr"):
        patcher.setattr(smbus2, "SMBus", factory)
    else:
        patcher.patch.object(smbus2, "SMBus", factory)
    return opened
