"""The contacts backend of toe sensors on one I2C bus: what every sensor driver shares.

A driver (`hal.mpr121`, `hal.ads1115`) is its chip: how to configure it, read the
inputs in use, and tell whether it still runs as configured. This class does the rest,
the same for every chip: the legs and their thresholds, the counts-to-contact decision
(`contact_state`, with the sensor's polarity), the error budget, recovery, and, for a
chip whose configuration a reset would lose unseen, the check of one chip a tick,
each about once a second, for a reset behind our back.

I2C errors are retried once; then the chip's legs are UNKNOWN for the tick. A chip
failing past its error budget is a sensor fault (the firmware holds A_v). An error
that is not a chip's (the bus device gone: ENODEV, EBADF...) is a HalFault: safe stop.
A chip found reset (it answers but no longer runs as configured) is configured again
and its legs are UNKNOWN for that tick.
"""
from __future__ import annotations

import errno
from abc import ABC, abstractmethod
from dataclasses import dataclass, field

from polypod.hal.interfaces import UNKNOWN, ContactReading, HalConfigError, HalFault, contact_state

I2C_ERRNOS = (errno.EREMOTEIO, errno.EIO, errno.ENXIO, errno.ETIMEDOUT)   # 121, 5, 6, 110
MODE_CHECK_PERIOD_S = 1.0    # each chip's configuration is read back about this often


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


def retry_once(fn, *args, on_retry=None):
    """One transfer, retried once on an I2C error (a glitch); any other error is raised."""
    try:
        return fn(*args)
    except OSError as e:
        if e.errno not in I2C_ERRNOS:
            raise
        if on_retry:
            on_retry()
        return fn(*args)


@dataclass
class ChipState:
    name: str
    address: int
    legs: list[tuple[int, int, int]]   # (leg index, input, threshold)
    first: int                         # inputs in use: first..last
    last: int
    failing_since: float | None = None
    faulted: bool = False
    errors: int = 0
    unknown_ticks: int = 0
    counts: dict = field(default_factory=dict)   # input -> its last reading


class I2CContacts(ABC):
    """The `Contacts` part of the hardware HAL for a board's toe-sensor chips. Subclasses
    say what their chip is (`product`), and do `configure_chip`, `read_chip` (input ->
    counts for this tick, or None on an I2C error) and `still_running`."""

    product = ""

    def __init__(self, board, clock, emit):
        self.board, self.clock, self.emit = board, clock, emit
        s = board.sensors
        self.sensor = s.model
        self.settings = s.settings
        self.path = bus_path(s.i2c_bus)
        self.budget_s = s.error_budget_s
        self.chips: list[ChipState] = []
        for c in s.chips:
            legs = [(k, leg.electrode, leg.threshold_counts) for k, leg in enumerate(board.legs) if leg.chip == c.name]
            if legs:
                es = [e for _, e, _ in legs]
                self.chips.append(self.new_chip(c.name, c.address, legs, min(es), max(es)))
        self.bus = None
        self.n_legs = len(board.legs)
        self.counters = {"i2c_errors": 0, "i2c_retries": 0, "unknown_readings": 0, "resets_found": 0}
        self._checks = 0                   # run-mode checks done: the next chip is chips[checks % n]
        self._next_check_s: float | None = None

    def new_chip(self, name, address, legs, first, last) -> ChipState:
        return ChipState(name, address, legs, first, last)

    # ---------------------------------------------------------- what a driver does
    @abstractmethod
    def configure_chip(self, chip: ChipState) -> None:
        """Reset, identify and configure one chip; HalConfigError (one line) if it cannot be."""

    @abstractmethod
    def read_chip(self, chip: ChipState) -> dict[int, int]:
        """This tick's readings, input -> counts (OSError on an I2C error)."""

    def still_running(self, chip: ChipState) -> tuple[bool, str]:
        """(runs as configured, what was found if not), by reading its configuration back;
        checked one chip a tick, each about once a second, where `reset_check` is set."""
        return True, ""

    reset_check = True       # False: a chip that is configured anew every tick needs no check

    @property
    def reads_per_refresh(self) -> int:
        """Reads until every leg has a fresh reading (1: a chip reads all its inputs at once)."""
        return 1

    # ---------------------------------------------------------- lifecycle
    def configure(self) -> None:
        self.bus = open_bus(self.board.sensors.i2c_bus)
        try:
            for chip in self.chips:
                self.configure_chip(chip)
        except BaseException:
            self.close()
            raise

    def where(self, chip: ChipState) -> str:
        return f"{self.product} {chip.name} (sensors.chips.{chip.name}.address = 0x{chip.address:02X}) on {self.path}"

    def io(self, fn, *args):
        """One transfer, retried once on an I2C error."""
        return retry_once(fn, *args, on_retry=self._retried)

    def _retried(self) -> None:
        self.counters["i2c_retries"] += 1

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
        below = self.sensor.contact_below
        checked = self._due_for_check(now)
        for chip in self.chips:
            if chip is checked and not chip.faulted and not self._check(chip):
                continue                  # reset behind our back: reconfigured, UNKNOWN this tick
            try:
                data = self.read_chip(chip)
            except OSError as e:
                self.bus_gone(e)
                self.counters["i2c_errors"] += 1
                data = None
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
            chip.counts.update(data)
            for k, e, th in chip.legs:
                c = chip.counts.get(e)
                counts[k] = c
                states[k] = contact_state(c, th, below)
        return ContactReading(states, counts, fault)

    def _due_for_check(self, now: float) -> ChipState | None:
        """The chip whose configuration is checked this tick, if any: one a tick, each
        about once every MODE_CHECK_PERIOD_S."""
        if not self.chips or not self.reset_check:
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

    def _check(self, chip: ChipState) -> bool:
        """Still running as configured? If not: counted, said, configured again (False)."""
        try:
            running, found = self.still_running(chip)
        except OSError as e:
            self.bus_gone(e)
            return True                   # the read that follows meets the error and counts it
        if running:
            return True
        self.counters["resets_found"] += 1
        self.emit("sensor_reset", chip=chip.name,
                  message=f"{self.where(chip)}: {found} (reset by a brown-out?): configured again, its legs unknown "
                          "for this tick")
        try:
            self.configure_chip(chip)
        except HalConfigError as e:
            self.emit("sensor_fault", chip=chip.name, message=str(e))
        chip.counts.clear()
        return False

    def bus_gone(self, e: OSError) -> None:
        """A chip's NACK or timeout is that chip's error (its legs unknown, A_v held
        past its budget); any other error is the bus itself gone: a fault."""
        if e.errno not in I2C_ERRNOS:
            raise HalFault(f"I2C bus {self.path}: {e.strerror or e} (errno {e.errno}): the bus itself failed, "
                           "not one chip: check the I2C adapter or the i2c-dev driver", self.path) from e

    def _failed(self, chip: ChipState, now: float) -> None:
        chip.errors += 1
        chip.unknown_ticks += 1
        self.counters["unknown_readings"] += 1
        if chip.failing_since is None:
            chip.failing_since = now
        if not chip.faulted and now - chip.failing_since >= self.budget_s:
            chip.faulted = True
            self.emit("sensor_fault", chip=chip.name, legs=[self.board.legs[k].name for k, _, _ in chip.legs],
                      message=self._fault_text(chip, now))

    def _fault_text(self, chip: ChipState, now: float) -> str:
        t = now - chip.failing_since if chip.failing_since is not None else 0.0
        return (f"{self.where(chip)}: no valid reading for {t:.2f} s (budget {self.budget_s:g} s): "
                "check its cable; A_v is held")

    def _recover(self, chip: ChipState) -> bool:
        """A faulted chip answers again: it may have been reset (power glitch, replug),
        so configure it again before trusting its data."""
        try:
            self.configure_chip(chip)
        except HalConfigError as e:
            self.emit("sensor_fault", chip=chip.name, message=str(e))
            return False
        chip.faulted = False
        chip.failing_since = None
        chip.counts.clear()
        self.emit("sensor_recovered", chip=chip.name, message=f"{self.where(chip)} answers again, reconfigured")
        return True

    # ---------------------------------------------------------- telemetry
    def health(self) -> dict:
        return {
            "counts_by_electrode": {c.name: dict(sorted(c.counts.items())) for c in self.chips},
            "chips": {c.name: {"faulted": c.faulted, "errors": c.errors, "unknown_ticks": c.unknown_ticks}
                      for c in self.chips},
            "counters": dict(self.counters),
        }
