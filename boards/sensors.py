"""The toe-sensor catalogue: one record per sensor a board can name in `sensors.driver`.

A record is what the rest of polypod needs to know of a toe sensor without talking
to it: how many inputs a chip has and at which I2C addresses chips can sit, the range
of a reading, which way a reading moves when the toe is loaded (the polarity of the
counts-to-contact decision, `hal.interfaces.contact_state`), the default threshold,
the counts model the simulators and the virtual robot start from (a toe in the air,
pressed home, the reading's noise), and the schema of the driver's own keys in the
board's [sensors] table, which the loader checks as it checks every key. Sources:
docs/hardware.md, "Toe sensors". Data only, standard library only.
"""
from __future__ import annotations

from dataclasses import dataclass
from types import MappingProxyType


@dataclass(frozen=True)
class ToeSensorModel:
    name: str                      # as boards spell it in sensors.driver
    product: str
    channels: int                  # inputs a chip has (legs.NAME.electrode = 0..channels-1)
    addresses: tuple[int, ...]     # where a chip can sit on the bus (its address pins)
    counts_max: int                # the top of a reading
    contact_below: bool            # contact when counts < threshold (else when counts > threshold)
    default_threshold_counts: int  # until `polypod calibrate contacts` sets each toe's own
    unloaded_counts: float         # counts model: a toe in the air ...
    loaded_counts: float           # ... pressed home, carrying its share of the robot ...
    noise_counts: float            # ... and the reading's noise, 1 sigma
    min_separation_counts: int     # `calibrate contacts` refuses a toe whose two states are closer
    settings: MappingProxyType     # its own [sensors] keys: key -> (type, default, check, what is allowed)
    manual: str = ""

    @property
    def input_word(self) -> str:
        return "electrode" if self.contact_below else "input"


def _code(lo: int, hi: int, default: int, what: str) -> tuple:
    """A register code of lo..hi: (type, default, check, what is allowed)."""
    return int, default, lambda v: lo <= v <= hi, f"{what}, {lo}..{hi}"


MPR121_SETTINGS = MappingProxyType({
    # the analogue front end (AN3944, AN3890): NXP quick-start values by default
    "charge_current_ua": (int, 16, lambda v: 1 <= v <= 63, "a charge current of 1..63 uA (CDC)"),
    "first_filter_code": _code(0, 3, 0, "the first filter's sample count code (FFI; 0 = 6 samples)"),
    "charge_time_code": _code(1, 7, 1, "a charge time code (CDT; 1 = 0.5 us, doubling each step)"),
    "second_filter_code": _code(0, 3, 0, "the second filter's sample count code (SFI; 0 = 4 samples)"),
    "sample_interval_code": _code(0, 7, 0, "a sample interval code (ESI; 0 = 1 ms, doubling each step)"),
})
ADS1115_SETTINGS = MappingProxyType({
    # full-scale range of the programmable gain amplifier, and the conversion rate
    "full_scale_v": (float, 4.096, lambda v: v in ADS1115_FULL_SCALES_V,
                     "a full-scale range in volts: 6.144, 4.096, 2.048, 1.024, 0.512 or 0.256"),
    "data_rate_sps": (int, 860, lambda v: v in ADS1115_DATA_RATES_SPS,
                      "a data rate in samples a second: 8, 16, 32, 64, 128, 250, 475 or 860"),
})
ADS1115_FULL_SCALES_V = (6.144, 4.096, 2.048, 1.024, 0.512, 0.256)     # PGA codes 0..5
ADS1115_DATA_RATES_SPS = (8, 16, 32, 64, 128, 250, 475, 860)          # DR codes 0..7

SENSORS: dict[str, ToeSensorModel] = {s.name: s for s in (
    # The paper's toe: a capacitive electrode whose filtered data drops as the toe is
    # pressed (suspended > 200 counts, grounded < 5, contact below 50: the paper).
    ToeSensorModel("mpr121", "NXP MPR121 capacitive touch controller", channels=12,
                   addresses=(0x5A, 0x5B, 0x5C, 0x5D), counts_max=1023, contact_below=True,
                   default_threshold_counts=50, unloaded_counts=220.0, loaded_counts=3.0, noise_counts=1.5,
                   min_separation_counts=20,
                   settings=MPR121_SETTINGS, manual="NXP MPR121 datasheet rev. 4, AN3944"),
    # A force-sensing resistor in the toe, in a divider read by a 16-bit ADC: the
    # reading rises with the load (docs/hardware.md, "FSR toes through an ADS1115").
    ToeSensorModel("ads1115", "TI ADS1115 16-bit ADC with force-sensing resistors", channels=4,
                   addresses=(0x48, 0x49, 0x4A, 0x4B), counts_max=32767, contact_below=False,
                   default_threshold_counts=4000, unloaded_counts=40.0, loaded_counts=18000.0, noise_counts=8.0,
                   min_separation_counts=500,
                   settings=ADS1115_SETTINGS, manual="TI ADS1115 datasheet SBAS444D"),
)}
DEFAULT_SENSOR = "mpr121"
