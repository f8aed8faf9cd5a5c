"""Force-sensing resistors read by TI ADS1115 ADCs over smbus2 (`sensors.driver = "ads1115"`).

Each toe's FSR is one arm of a divider from the supply; the ADC reads the divider's
mid point single-ended on one of its four inputs (AIN0..AIN3 = legs.NAME.electrode
0..3), so the reading rises with the load (docs/hardware.md, "FSR toes through an
ADS1115"). Up to four chips on one bus, at 0x48..0x4B (the ADDR pin).

The chip converts one input at a time. Per tick and chip, round-robin over the inputs
in use: ONE read of the conversion register (the input started the tick before) and
ONE write of the config register that starts the next input's single-shot conversion,
so each toe is read every k ticks (k = its chip's inputs in use, 1..4) and its last
reading holds in between. A conversion takes 1 / data rate (1.16 ms at 860 SPS), less
than a loop period: the board's data rate is refused if it is not.

Presence check: the comparator's threshold registers read their reset values (Lo
0x8000, Hi 0x7FFF), which polypod never writes. A chip reset by a brown-out goes back
to its reset config (input pair AIN0-AIN1, 2.048 V, 128 SPS) and its conversion
register to 0; since every tick writes the whole config again with the conversion it
starts, a reset is undone at the next tick, and costs at most one reading of 0 (an
unloaded toe) for one toe: no read-back is needed. The contacts backend is
`hal.i2c_contacts`'. Registers: TI ADS1115 datasheet SBAS444D, section 9.6.
"""
from __future__ import annotations

from dataclasses import dataclass

from polypod.boards.sensors import ADS1115_DATA_RATES_SPS, ADS1115_FULL_SCALES_V
from polypod.hal.i2c_contacts import ChipState, I2CContacts
from polypod.hal.interfaces import HalConfigError

PRODUCT = "ADS1115"
# ------------------------------------------------------------------ registers (datasheet 9.6)
REG_CONVERSION, REG_CONFIG, REG_LO_THRESH, REG_HI_THRESH = 0x00, 0x01, 0x02, 0x03
LO_THRESH_RESET, HI_THRESH_RESET = 0x8000, 0x7FFF     # the presence check
CONFIG_OS = 1 << 15            # write: start a single conversion; read: 1 = no conversion under way
MUX_SINGLE = 0b100             # MUX 100..111: AIN0..AIN3 against GND
MODE_SINGLE_SHOT = 1 << 8
COMPARATOR_OFF = 0b11          # COMP_QUE: comparator disabled, ALERT/RDY high-impedance
CONVERSION_MARGIN = 1.1        # the data rate's tolerance (datasheet: +-10 %)


def config_word(channel: int, full_scale_v: float, data_rate_sps: int, start: bool = True) -> int:
    """The config register that converts `channel` (AIN0..3 single-ended) once."""
    pga = ADS1115_FULL_SCALES_V.index(full_scale_v)
    dr = ADS1115_DATA_RATES_SPS.index(data_rate_sps)
    return ((CONFIG_OS if start else 0) | (MUX_SINGLE | channel) << 12 | pga << 9 | MODE_SINGLE_SHOT | dr << 5
            | COMPARATOR_OFF)


def _word(data) -> int:
    return data[0] << 8 | data[1]                      # registers are big endian


def identify(bus, address: int, io=None) -> str:
    """"" if an ADS1115 answers at `address` (its threshold registers at their reset
    values), else what was found; OSError if nothing answers."""
    io = io or (lambda fn, *a: fn(*a))
    lo = _word(io(bus.read_i2c_block_data, address, REG_LO_THRESH, 2))
    hi = _word(io(bus.read_i2c_block_data, address, REG_HI_THRESH, 2))
    if (lo, hi) == (LO_THRESH_RESET, HI_THRESH_RESET):
        return ""
    return f"threshold registers read 0x{lo:04X}, 0x{hi:04X}, not 0x8000, 0x7FFF"


def i2c_transactions(board, timing) -> list[tuple]:
    """The bus budget's I2C transactions of these chips (hal.budget): per chip and tick,
    the conversion read and the config write that starts the next input."""
    out = []
    for chip in board.sensors.chips:
        if not any(leg.chip == chip.name for leg in board.legs):
            continue
        where = f"ADS1115 {chip.name} (0x{chip.address:02X})"
        out.append((f"{where} conversion read, 2 bytes", 2, 2, timing.read_ms(2), 1, ""))
        out.append((f"{where} config write, next input", 4, 0, timing.write_ms(2), 1, ""))
    return out


@dataclass
class _Chip(ChipState):
    inputs: tuple[int, ...] = ()       # the inputs in use, in the order they are converted
    next: int = 0                      # index into inputs of the conversion under way
    ready_s: float = 0.0               # when it is done (on the HAL's clock)


class Ads1115Contacts(I2CContacts):
    """The `Contacts` part of the hardware HAL: the board's ADS1115 chips and their FSRs."""

    product = PRODUCT
    reset_check = False       # every tick writes the whole config again

    def __init__(self, board, clock, emit):
        super().__init__(board, clock, emit)
        self.full_scale_v = self.settings["full_scale_v"]
        self.data_rate_sps = self.settings["data_rate_sps"]
        self.conversion_s = conversion_s = CONVERSION_MARGIN / self.data_rate_sps
        if conversion_s > board.loop.period_s:
            fast = [r for r in ADS1115_DATA_RATES_SPS if CONVERSION_MARGIN / r <= board.loop.period_s]
            raise HalConfigError(f"{board.path}: sensors.data_rate_sps: a conversion at {self.data_rate_sps} SPS "
                                 f"takes {conversion_s * 1e3:.1f} ms, longer than the {board.loop.period_s * 1e3:.1f} ms "
                                 "loop period; use " + (f"at least {fast[0]}" if fast else "a lower loop.rate_hz"))

    def new_chip(self, name, address, legs, first, last) -> _Chip:
        return _Chip(name, address, legs, first, last, inputs=tuple(sorted({e for _, e, _ in legs})))

    def _start(self, chip: _Chip) -> None:
        word = config_word(chip.inputs[chip.next], self.full_scale_v, self.data_rate_sps)
        self.io(self.bus.write_i2c_block_data, chip.address, REG_CONFIG, [word >> 8, word & 0xFF])
        chip.ready_s = self.clock.now_s() + self.conversion_s

    def configure_chip(self, chip: _Chip) -> None:
        try:
            found = identify(self.bus, chip.address, self.io)
        except OSError:
            raise HalConfigError(f"{self.where(chip)} does not answer: check its wiring and ADDR pin, "
                                 "or the address in the board (i2cdetect -y shows what answers)") from None
        if found:
            raise HalConfigError(f"{self.where(chip)}: {found}: not an ADS1115, or another device has that address")
        chip.next = 0
        try:
            self._start(chip)
        except OSError as e:
            raise HalConfigError(f"{self.where(chip)}: configuration failed ({e}): check its wiring") from None

    @property
    def reads_per_refresh(self) -> int:
        return max(len(c.inputs) for c in self.chips) if self.chips else 1

    def read_chip(self, chip: _Chip) -> dict[int, int]:
        if self.clock.now_s() < chip.ready_s:
            return {}          # asked sooner than a loop period after the last (calibrate): nothing new yet
        value = _word(self.io(self.bus.read_i2c_block_data, chip.address, REG_CONVERSION, 2))
        value -= (value & 0x8000) << 1                  # two's complement
        done = chip.inputs[chip.next]
        chip.next = (chip.next + 1) % len(chip.inputs)
        self._start(chip)
        return {done: max(0, value)}                   # single-ended: below 0 V is noise about 0
