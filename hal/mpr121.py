"""MPR121 toe sensors over smbus2: up to four chips on one I2C bus (`sensors.driver = "mpr121"`).

The chip (`Mpr121Chip`): soft reset, presence check (0x5D reads 0x24 after a reset),
configuration in stop mode from the board's front-end keys, electrodes enabled last
(ECR), and per tick ONE block read of the filtered data of the electrodes in use.
The contacts backend (`Mpr121Contacts`) is `hal.i2c_contacts`' for these chips:
contact is decided by `hal.interfaces.contact_state` against each leg's threshold
(the paper's method: filtered counts drop when the toe is grounded). The chip's own
touch detection is not used, so its baseline-tracking pitfall (a toe grounded at
start-up absorbed into the baseline, docs/hardware.md "Baseline tracking pitfall")
cannot bite: baseline tracking is switched off.

A chip reset by a brown-out answers without an error but sits in stop mode reading 0
counts (every toe "in contact"): so about once a second, one chip a tick, its ECR is
read back; if it is not what configure wrote, the chip is configured again and its
legs are UNKNOWN for that tick. smbus2 is imported inside functions so the simulator
runs on any machine. A `sensors.i2c_bus` that is the path of a Unix socket is
`polypod emulate`'s I2C stand-in (hal/i2c_socket.py).
"""
from __future__ import annotations

from dataclasses import dataclass

from polypod.hal.i2c_contacts import MODE_CHECK_PERIOD_S, ChipState, I2CContacts
from polypod.hal.interfaces import HalConfigError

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
PRODUCT = "MPR121"

# Filter values from the NXP quick-start (and the Adafruit/Linux drivers): they shape
# baseline tracking only, which the contact decision does not use; kept sane anyway.
FILTER_VALUES = (0x01, 0x01, 0x0E, 0x00,      # rising: MHD, NHD, NCL, FDL
                 0x01, 0x05, 0x01, 0x00,      # falling
                 0x00, 0x00, 0x00)            # touched: NHD, NCL, FDL


@dataclass(frozen=True)
class Mpr121Settings:
    """Analogue front end: the board's [sensors] keys of the mpr121 driver (their
    defaults, the NXP quick-start's, and ranges: polypod.boards.sensors)."""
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


def identify(bus, address: int) -> str:
    """"" if an MPR121 answers at `address` (after a soft reset, 0x5D reads 0x24), else
    what was found; OSError if nothing answers."""
    ident = reset_and_identify(bus, address)
    return "" if ident == AFE_CONFIG2_RESET else f"register 0x5D reads 0x{ident:02X} after reset, not 0x24"


def i2c_transactions(board, timing) -> list[tuple]:
    """The bus budget's I2C transactions of these chips (hal.budget): per chip, ONE block
    read of the electrodes in use every tick, and its ECR read-back about once a second
    (one chip a tick). (what, bytes out, bytes in, ms, every ticks, slot)."""
    out = []
    rate = board.loop.rate_hz
    for chip in board.sensors.chips:
        es = [leg.electrode for leg in board.legs if leg.chip == chip.name]
        if not es:
            continue
        n = 2 * (max(es) - min(es) + 1)
        out.append((f"MPR121 {chip.name} (0x{chip.address:02X}) block read, {n} bytes", 2, n, timing.read_ms(n), 1, ""))
        out.append((f"MPR121 {chip.name} ECR read-back (reset check)", 2, 1, timing.read_ms(1),
                    max(1.0, MODE_CHECK_PERIOD_S * rate), "sensorcheck"))
    return out


@dataclass
class _Chip(ChipState):
    ecr: int = 0                       # what configure wrote to ECR (run mode)


class Mpr121Contacts(I2CContacts):
    """The `Contacts` part of the hardware HAL: the board's MPR121 chips."""

    product = PRODUCT

    def __init__(self, board, clock, emit):
        super().__init__(board, clock, emit)
        self.front_end = Mpr121Settings(**self.settings)

    def new_chip(self, name, address, legs, first, last) -> _Chip:
        return _Chip(name, address, legs, first, last)

    def configure_chip(self, chip: _Chip) -> None:
        bus, a, st = self.bus, chip.address, self.front_end
        try:
            ident = reset_and_identify(bus, a, self.io)
        except OSError:
            raise HalConfigError(f"{self.where(chip)} does not answer: check its wiring and ADDR pin, "
                                 "or the address in the board (i2cdetect -y shows what answers)") from None
        if ident != AFE_CONFIG2_RESET:
            raise HalConfigError(f"{self.where(chip)}: register 0x5D reads 0x{ident:02X} after reset, not 0x24: "
                                 "not an MPR121, or another device has that address")
        try:
            # configuration is accepted only in stop mode (ECR = 0, as after the reset)
            self.io(bus.write_byte_data, a, REG_ECR, 0x00)
            for k, v in enumerate(FILTER_VALUES):
                self.io(bus.write_byte_data, a, REG_MHD_RISING + k, v)
            for e in range(N_ELECTRODES):
                self.io(bus.write_byte_data, a, REG_TOUCH_THRESHOLD + 2 * e, st.touch_threshold)
                self.io(bus.write_byte_data, a, REG_TOUCH_THRESHOLD + 2 * e + 1, st.release_threshold)
            self.io(bus.write_byte_data, a, REG_DEBOUNCE, 0x00)
            self.io(bus.write_byte_data, a, REG_AFE_CONFIG1, st.afe1())
            self.io(bus.write_byte_data, a, REG_AFE_CONFIG2, st.afe2())
            self.io(bus.write_byte_data, a, REG_AUTOCONFIG0, 0x00)   # fixed CDC/CDT: counts comparable over runs
            # last: enable electrodes 0..last (ELE_EN counts from 0), baseline tracking off
            chip.ecr = ECR_BASELINE_TRACKING_OFF | (chip.last + 1)
            self.io(bus.write_byte_data, a, REG_ECR, chip.ecr)
        except OSError as e:
            raise HalConfigError(f"{self.where(chip)}: configuration failed ({e}): check its wiring") from None

    def still_running(self, chip: _Chip) -> tuple[bool, str]:
        ecr = self.io(self.bus.read_byte_data, chip.address, REG_ECR)
        return ecr == chip.ecr, f"ECR reads 0x{ecr:02X}, not 0x{chip.ecr:02X}"

    def read_chip(self, chip: _Chip) -> dict[int, int]:
        n = 2 * (chip.last - chip.first + 1)
        data = self.io(self.bus.read_i2c_block_data, chip.address, REG_FILTERED_DATA + 2 * chip.first, n)
        base = chip.first
        out = {}
        for _, e, _ in chip.legs:
            i = 2 * (e - base)
            out[e] = data[i] | (data[i + 1] & 0x03) << 8
        return out
