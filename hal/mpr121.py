"""MPR121 backend over smbus2: the toe sensors, up to four chips on one I2C bus.

Configure, per chip: soft reset, presence check (0x5D reads 0x24 after a reset),
configuration in stop mode, electrodes enabled last (ECR). Per tick, per chip: ONE
block read of the filtered data of the electrodes in use; contact is decided by
`hal.interfaces.contact_state` against each leg's threshold (the paper's method:
filtered counts drop when the toe is grounded). The chip's own touch detection is
not used, so its baseline-tracking pitfall (a toe grounded at start-up absorbed
into the baseline, docs/hardware.md "Baseline tracking pitfall") cannot bite:
baseline tracking is switched off.

I2C errors are retried once; then the chip's legs are UNKNOWN for the tick. A chip
failing past its error budget is a sensor fault (the firmware holds A_v). An error
that is not a chip's (the bus device gone: ENODEV, EBADF...) is a HalFault: safe stop. A chip
reset by a brown-out answers without an error but sits in stop mode reading 0 counts
(every toe "in contact"): so about once a second, one chip a tick, its ECR is read
back; if it is not what configure wrote, the chip is configured again and its legs
are UNKNOWN for that tick. smbus2 is imported inside functions so the simulator runs
on any machine. A `sensors.i2c_bus` that is the path of a Unix socket is `polypod
emulate`'s I2C stand-in (hal/i2c_socket.py).
"""
from __future__ import annotations

import errno
from dataclasses import dataclass, field

from polypod.hal.interfaces import UNKNOWN, ContactReading, HalConfigError, HalFault, contact_state

# ------------------------------------------------------------------ registers (NXP datasheet, AN3944)
REG_FILTERED_DATA = 0x04     # 2 bytes per electrode, 10-bit little endian
REG_MHD_RISING = 0x2B        # filter block 0x2B..0x40: MHD/NHD/NCL/FDL rising, falling, touched
REG_TOUCH_THRESHOLD = 0x41   # pairs (touch, release) per electrode, 0x41..0x58
REG_DEBOUNCE = 0x5B
REG_AFE_CONFIG1 = 0x5C       # FFI (bits 7:6), CDC charge current uA (bits 5:0)
REG_AFE_CONFIG2 = 0x5D       # CDT charge time (7:5), SFI (4:3), ESI sample interval (2:0)
REG_ECR = 0x5E               # electrode configuration: 0 = stop mode
REG_AUTOCONFIG0 = 0x7B
REG_SOFT_RESET = 0x80
SOFT_RESET_KEY = 0x63
AFE_CONFIG2_RESET = 0x24     # what 0x5D reads after a reset: the presence check
ECR_BASELINE_TRACKING_OFF = 0b01 << 6   # CL bits
N_ELECTRODES = 12
MODE_CHECK_PERIOD_S = 1.0    # each chip's ECR is read back about this often
I2C_ERRNOS = (errno.EREMOTEIO, errno.EIO, errno.ENXIO, errno.ETIMEDOUT)   # 121, 5, 6, 110

# Filter values from the NXP quick-start (and the Adafruit/Linux drivers): they shape
# baseline tracking only, which the contact decision does not use; kept sane anyway.
FILTER_VALUES = (0x01, 0x01, 0x0E, 0x00,      # rising: MHD, NHD, NCL, FDL
                 0x01, 0x05, 0x01, 0x00,      # falling
                 0x00, 0x00, 0x00)            # touched: NHD, NCL, FDL


@dataclass(frozen=True)
class Mpr121Settings:
    """Analogue front end. The board has no keys for these yet: defaults of the NXP
    quick-start; `HardwareHal(board, mpr121=Mpr121Settings(...))` overrides them."""
    charge_current_ua: int = 16      # CDC, 1..63 uA
    first_filter_code: int = 0       # FFI: 0 = 6 samples
    charge_time_code: int = 1        # CDT: 1 = 0.5 us
    second_filter_code: int = 0      # SFI: 0 = 4 samples
    sample_interval_code: int = 0    # ESI: 0 = 1 ms (fresh data every loop tick)
    touch_threshold: int = 12        # the chip's own touch status (unused by polypod)
    release_threshold: int = 6

    def afe1(self) -> int:
        return (self.first_filter_code & 0x3) << 6 | (self.charge_current_ua & 0x3F)

    def afe2(self) -> int:
        return ((self.charge_time_code & 0x7) << 5 | (self.second_filter_code & 0x3) << 3
                | (self.sample_interval_code & 0x7))


def reset_and_identify(bus, address: int, io=None) -> int:
    """Soft-reset one chip and read back its AFE configuration 2 register: an MPR121
    reads AFE_CONFIG2_RESET (0x24) there after a reset. OSError when nothing answers."""
    io = io or (lambda fn, *a: fn(*a))
    io(bus.write_byte_data, address, REG_SOFT_RESET, SOFT_RESET_KEY)
    return io(bus.read_byte_data, address, REG_AFE_CONFIG2)


def bus_path(i2c_bus) -> str:
    return i2c_bus if isinstance(i2c_bus, str) else f"/dev/i2c-{i2c_bus}"


def open_bus(i2c_bus):
    """smbus2.SMBus (or, for the path of a Unix socket, `polypod emulate`'s stand-in),
    or one HalConfigError line naming the bus and the fix."""
    from polypod.hal.i2c_socket import SocketI2CBus, is_socket
    path = bus_path(i2c_bus)
    if is_socket(i2c_bus):
        try:
            return SocketI2CBus(i2c_bus)
        except OSError as e:
            raise HalConfigError(f"I2C socket {path}: {e.strerror or e}: is polypod emulate still running? "
                                 "(or set sensors.i2c_bus in the board)") from None
    import smbus2
    try:
        return smbus2.SMBus(i2c_bus)
    except FileNotFoundError:
        raise HalConfigError(f"I2C bus {path} not found: enable I2C (Raspberry Pi: sudo raspi-config, Interface "
                             "Options, I2C; or dtparam=i2c_arm=on) or set sensors.i2c_bus in the board") from None
    except PermissionError:
        raise HalConfigError(f"permission denied on I2C bus {path}: add yourself to the i2c group "
                             "(sudo usermod -aG i2c $USER, then log in again)") from None
    except OSError as e:
        raise HalConfigError(f"cannot open I2C bus {path}: {e}; check sensors.i2c_bus in the board") from None


@dataclass
class _Chip:
    name: str
    address: int
    legs: list[tuple[int, int, int]]   # (leg index, electrode, threshold)
    first: int                         # electrodes read: first..last
    last: int
    failing_since: float | None = None
    faulted: bool = False
    errors: int = 0
    unknown_ticks: int = 0
    ecr: int = 0                       # what configure wrote to ECR (run mode)
    counts: dict = field(default_factory=dict)


class Mpr121Contacts:
    """The `Contacts` part of the hardware HAL."""

    def __init__(self, board, clock, emit, settings: Mpr121Settings | None = None):
        self.board, self.clock, self.emit = board, clock, emit
        self.settings = settings or Mpr121Settings()
        s = board.sensors
        self.path = bus_path(s.i2c_bus)
        self.budget_s = s.error_budget_s
        self.chips: list[_Chip] = []
        for c in s.chips:
            legs = [(k, leg.electrode, leg.threshold_counts) for k, leg in enumerate(board.legs) if leg.chip == c.name]
            if legs:
                es = [e for _, e, _ in legs]
                self.chips.append(_Chip(c.name, c.address, legs, min(es), max(es)))
        self.bus = None
        self.n_legs = len(board.legs)
        self.counters = {"i2c_errors": 0, "i2c_retries": 0, "unknown_readings": 0, "resets_found": 0}
        self._checks = 0                   # run-mode checks done: the next chip is chips[checks % n]
        self._next_check_s: float | None = None

    # ---------------------------------------------------------- lifecycle
    def configure(self) -> None:
        self.bus = open_bus(self.board.sensors.i2c_bus)
        try:
            for chip in self.chips:
                self._configure_chip(chip)
        except BaseException:
            self.close()
            raise

    def _where(self, chip: _Chip) -> str:
        return f"MPR121 {chip.name} (sensors.chips.{chip.name}.address = 0x{chip.address:02X}) on {self.path}"

    def _configure_chip(self, chip: _Chip) -> None:
        bus, a, st = self.bus, chip.address, self.settings
        try:
            ident = reset_and_identify(bus, a, self._io)
        except OSError:
            raise HalConfigError(f"{self._where(chip)} does not answer: check its wiring and ADDR pin, "
                                 "or the address in the board (i2cdetect -y shows what answers)") from None
        if ident != AFE_CONFIG2_RESET:
            raise HalConfigError(f"{self._where(chip)}: register 0x5D reads 0x{ident:02X} after reset, not 0x24: "
                                 "not an MPR121, or another device has that address")
        try:
            # configuration is accepted only in stop mode (ECR = 0, as after the reset)
            self._io(bus.write_byte_data, a, REG_ECR, 0x00)
            for k, v in enumerate(FILTER_VALUES):
                self._io(bus.write_byte_data, a, REG_MHD_RISING + k, v)
            for e in range(N_ELECTRODES):
                self._io(bus.write_byte_data, a, REG_TOUCH_THRESHOLD + 2 * e, st.touch_threshold)
                self._io(bus.write_byte_data, a, REG_TOUCH_THRESHOLD + 2 * e + 1, st.release_threshold)
            self._io(bus.write_byte_data, a, REG_DEBOUNCE, 0x00)
            self._io(bus.write_byte_data, a, REG_AFE_CONFIG1, st.afe1())
            self._io(bus.write_byte_data, a, REG_AFE_CONFIG2, st.afe2())
            self._io(bus.write_byte_data, a, REG_AUTOCONFIG0, 0x00)   # fixed CDC/CDT: counts comparable over runs
            # last: enable electrodes 0..last (ELE_EN counts from 0), baseline tracking off
            chip.ecr = ECR_BASELINE_TRACKING_OFF | (chip.last + 1)
            self._io(bus.write_byte_data, a, REG_ECR, chip.ecr)
        except OSError as e:
            raise HalConfigError(f"{self._where(chip)}: configuration failed ({e}): check its wiring") from None

    def _io(self, fn, *args):
        """One transfer, retried once on an I2C error."""
        try:
            return fn(*args)
        except OSError as e:
            if e.errno not in I2C_ERRNOS:
                raise
            self.counters["i2c_retries"] += 1
            return fn(*args)

    def close(self) -> None:
        if self.bus is not None:
            try:
                self.bus.close()
            except OSError:
                pass
            self.bus = None

    # ---------------------------------------------------------- per tick
    def read(self) -> ContactReading:
        states = [UNKNOWN] * self.n_legs
        counts: list[int | None] = [None] * self.n_legs
        now = self.clock.now_s()
        fault = None
        checked = self._due_for_check(now)
        for chip in self.chips:
            if chip is checked and not chip.faulted and not self._still_running(chip):
                continue                  # reset behind our back: reconfigured, UNKNOWN this tick
            data = self._read_chip(chip)
            if data is None:
                self._failed(chip, now)
                if chip.faulted and fault is None:
                    fault = self._fault_text(chip, now)
                continue
            if chip.faulted:
                # this tick's data may predate a reset: UNKNOWN once more, fault cleared if it took
                if not self._recover(chip):
                    fault = fault or self._fault_text(chip, now)
                continue
            chip.failing_since = None
            base = chip.first
            for k, e, th in chip.legs:
                i = 2 * (e - base)
                c = data[i] | (data[i + 1] & 0x03) << 8
                counts[k] = c
                chip.counts[e] = c
                states[k] = contact_state(c, th)
        return ContactReading(states, counts, fault)

    def _due_for_check(self, now: float) -> _Chip | None:
        """The chip whose run mode is checked this tick, if any: one a tick, each about
        once every MODE_CHECK_PERIOD_S."""
        if not self.chips:
            return None
        every = MODE_CHECK_PERIOD_S / len(self.chips)
        if self._next_check_s is None:
            self._next_check_s = now + every
        if now < self._next_check_s:
            return None
        self._next_check_s = max(self._next_check_s + every, now)
        chip = self.chips[self._checks % len(self.chips)]
        self._checks += 1
        return chip

    def _still_running(self, chip: _Chip) -> bool:
        try:
            ecr = self._io(self.bus.read_byte_data, chip.address, REG_ECR)
        except OSError as e:
            self._bus_gone(e)
            return True                   # the block read that follows meets the error and counts it
        if ecr == chip.ecr:
            return True
        self.counters["resets_found"] += 1
        self.emit("sensor_reset", chip=chip.name,
                  message=f"{self._where(chip)}: ECR reads 0x{ecr:02X}, not 0x{chip.ecr:02X} (reset by a "
                          "brown-out?): configured again, its legs unknown for this tick")
        try:
            self._configure_chip(chip)
        except HalConfigError as e:
            self.emit("sensor_fault", chip=chip.name, message=str(e))
        return False

    def _read_chip(self, chip: _Chip):
        n = 2 * (chip.last - chip.first + 1)
        try:
            return self._io(self.bus.read_i2c_block_data, chip.address, REG_FILTERED_DATA + 2 * chip.first, n)
        except OSError as e:
            self._bus_gone(e)
            self.counters["i2c_errors"] += 1
            return None

    def _bus_gone(self, e: OSError) -> None:
        """A chip's NACK or timeout is that chip's error (its legs unknown, A_v held
        past its budget); any other error is the bus itself gone: a fault."""
        if e.errno not in I2C_ERRNOS:
            raise HalFault(f"I2C bus {self.path}: {e.strerror or e} (errno {e.errno}): the bus itself failed, "
                           "not one chip: check the I2C adapter or the i2c-dev driver", self.path) from e

    def _failed(self, chip: _Chip, now: float) -> None:
        chip.errors += 1
        chip.unknown_ticks += 1
        self.counters["unknown_readings"] += 1
        if chip.failing_since is None:
            chip.failing_since = now
        if not chip.faulted and now - chip.failing_since >= self.budget_s:
            chip.faulted = True
            self.emit("sensor_fault", chip=chip.name, legs=[self.board.legs[k].name for k, _, _ in chip.legs],
                      message=self._fault_text(chip, now))

    def _fault_text(self, chip: _Chip, now: float) -> str:
        t = now - chip.failing_since if chip.failing_since is not None else 0.0
        return (f"{self._where(chip)}: no valid reading for {t:.2f} s (budget {self.budget_s:g} s): "
                "check its cable; A_v is held")

    def _recover(self, chip: _Chip) -> bool:
        """A faulted chip answers again: it may have been reset (power glitch, replug),
        so configure it again before trusting its data."""
        try:
            self._configure_chip(chip)
        except HalConfigError as e:
            self.emit("sensor_fault", chip=chip.name, message=str(e))
            return False
        chip.faulted = False
        chip.failing_since = None
        self.emit("sensor_recovered", chip=chip.name, message=f"{self._where(chip)} answers again, reconfigured")
        return True

    # ---------------------------------------------------------- telemetry
    def health(self) -> dict:
        return {
            "counts_by_electrode": {c.name: dict(sorted(c.counts.items())) for c in self.chips},
            "chips": {c.name: {"faulted": c.faulted, "errors": c.errors, "unknown_ticks": c.unknown_ticks}
                      for c in self.chips},
            "counters": dict(self.counters),
        }
