"""FSR toes through the ADS1115 driver, over the smbus2 call surface, against a
register-level model written from the datasheet; the FSR board; its bus budget."""
import errno

import pytest

from polypod import boards
from polypod.boards import BoardError
from polypod.emulators import Events, ManualClock
from polypod.emulators.ads1115_model import ADS1115Model
from polypod.emulators.mpr121_model import install
from polypod.hal.ads1115 import Ads1115Contacts
from polypod.hal.budget import transactions
from polypod.hal.interfaces import CONTACT, NO_CONTACT, UNKNOWN, HalConfigError

ADDRESSES = (0x48, 0x49, 0x4A)


class Time:
    """The chips' own clock: a conversion takes 1 / data rate of it."""

    def __init__(self):
        self.t = 0.0

    def __call__(self):
        return self.t


@pytest.fixture
def fsr_board():
    return boards.load_board("centipede12_fsr")


@pytest.fixture
def chips(monkeypatch):
    t = Time()
    models = {a: ADS1115Model(a, clock=t) for a in ADDRESSES}
    install(monkeypatch, models)
    return models, t


def contacts(board, clock=None):
    ev = Events()
    return Ads1115Contacts(board, clock or ManualClock(), ev), ev


def tick(c, t, dt=0.01):
    t.t += dt              # one loop period, on the chips' clock and the HAL's: every
    c.clock.t += dt        # conversion started has finished
    return c.read()


# ------------------------------------------------------------------ the model
def test_model_resets_and_converts_as_the_datasheet_says():
    t = Time()
    m = ADS1115Model(clock=t)
    assert [m.read_block(r, 2) for r in range(4)] == [[0, 0], [0x85, 0x83], [0x80, 0x00], [0x7F, 0xFF]]
    m.set_input_v(2, 1.0)
    # OS, MUX 110 (AIN2 - GND), PGA 001 (4.096 V), single-shot, DR 111 (860 SPS), comparator off
    m.write_block(1, [0xE3, 0xE3])
    assert m.read_block(1, 2)[0] & 0x80 == 0                 # OS reads 0: converting
    t.t += 1 / 860
    assert m.read_block(1, 2) == [0xE3, 0xE3]                # done: OS reads 1 again
    assert m.read_block(0, 2) == [0x1F, 0x40]                # 1.0 / 4.096 x 32768 = 8000 = 0x1F40
    m.set_input_v(2, 5.0)                                    # beyond the full scale: clipped
    m.write_block(1, [0xE3, 0xE3])
    t.t += 1 / 860
    assert m.read_block(0, 2) == [0x7F, 0xFF]


# ------------------------------------------------------------------ the driver
def test_configure_checks_presence_and_starts_the_first_input(fsr_board, chips):
    models, _ = chips
    c, _ = contacts(fsr_board)
    c.configure()
    # every chip: the first input (AIN0, MUX 100) at 4.096 V, 860 SPS, single-shot
    assert [m.conversions for m in models.values()] == [[0b100]] * 3
    assert models[0x48].regs[1] == 0x43E3                    # 0xC3E3 less the start bit


def test_round_robin_one_input_a_tick_and_contact_above_the_threshold(fsr_board, chips):
    models, t = chips
    for m in models.values():
        for ch in range(4):
            m.set_input_v(ch, 0.005)                         # every toe in the air: 40 counts
    models[0x48].set_input_v(1, 2.25)                        # L2 down: 2.25 / 4.096 x 32768 = 18000
    c, _ = contacts(fsr_board)
    c.configure()
    r = tick(c, t)                                           # AIN0 of each chip: L1, L5, R3
    legs = fsr_board.leg_names
    assert {legs[k]: r.counts[k] for k in range(12) if r.counts[k] is not None} == {"L1": 40, "L5": 40, "R3": 40}
    assert r.states[legs.index("L2")] == UNKNOWN             # not read yet
    r = tick(c, t)                                           # AIN1: L2, L6, R4
    assert r.counts[legs.index("L2")] == 18000 and r.states[legs.index("L2")] == CONTACT
    assert r.counts[legs.index("L1")] == 40 and r.states[legs.index("L1")] == NO_CONTACT   # held from the last
    for _ in range(2):
        r = tick(c, t)
    assert None not in r.counts and r.states.count(CONTACT) == 1
    assert models[0x48].conversions == [0b100, 0b101, 0b110, 0b111, 0b100]


def test_another_device_at_the_address_fails_the_presence_check(monkeypatch, fsr_board):
    t = Time()
    models = {a: ADS1115Model(a, clock=t) for a in ADDRESSES}
    models[0x49].regs[2] = 0x1234                           # not an ADS1115 at its reset thresholds
    install(monkeypatch, models)
    c, _ = contacts(fsr_board)
    with pytest.raises(HalConfigError) as e:
        c.configure()
    msg = str(e.value)
    assert "\n" not in msg and "ADS1115 b (sensors.chips.b.address = 0x49)" in msg and "0x1234" in msg


def test_a_chip_reset_behind_our_back_costs_one_reading_of_one_toe(fsr_board, chips):
    models, t = chips
    for m in models.values():
        for ch in range(4):
            m.set_input_v(ch, 2.25)                         # every toe down
    c, _ = contacts(fsr_board)
    c.configure()
    for _ in range(4):
        tick(c, t)
    models[0x49].reset()                                    # a brown-out: config 0x8583, conversion 0
    r = tick(c, t)                                           # AIN0 of chip b (L5) reads the reset's 0
    legs = fsr_board.leg_names
    assert r.counts[legs.index("L5")] == 0 and r.states[legs.index("L5")] == NO_CONTACT
    assert models[0x49].regs[1] & 0x7000 == 0x5000          # the next input started: configured again
    for _ in range(4):
        r = tick(c, t)
    assert set(r.states) == {CONTACT} and c.counters["i2c_errors"] == 0


def test_an_unplugged_chip_is_unknown_then_a_fault_past_its_budget(fsr_board, chips):
    models, t = chips
    clock = ManualClock()
    c, ev = contacts(fsr_board, clock)
    c.configure()
    models[0x4A].unplugged = True
    r = tick(c, t)
    assert r.states[fsr_board.leg_names.index("R3")] == UNKNOWN and r.sensor_fault is None
    clock.t += 0.6                                           # past the 0.5 s budget (the HAL's clock)
    r = tick(c, t)
    assert r.sensor_fault and "ADS1115 c" in r.sensor_fault and ev.kinds("sensor_fault")


def test_a_data_rate_too_slow_for_the_loop_is_refused(write_board):
    path = write_board(lambda s: s.replace("data_rate_sps = 860", "data_rate_sps = 64"), name="centipede12_fsr")
    board = boards.load_board(str(path))
    with pytest.raises(HalConfigError) as e:
        contacts(board)
    # 1.1 / 64 = 17.2 ms > the 10 ms period; 1.1 / 128 = 8.6 ms fits
    assert "sensors.data_rate_sps" in str(e.value) and "at least 128" in str(e.value)


def test_the_bus_budget_by_hand(fsr_board):
    t = {x.what: x for x in transactions(fsr_board)}
    read = t["ADS1115 a (0x48) conversion read, 2 bytes"]
    write = t["ADS1115 a (0x48) config write, next input"]
    assert read.time_ms == pytest.approx(48 / 100e3 * 1e3)                   # 1+9+9+1+9+18+1 bits
    assert write.time_ms == pytest.approx(38 / 100e3 * 1e3)                  # 1+9+9+18+1 bits
    assert len(t) == 2 * 3 + 5                  # two a chip, and the Dynamixel bus's five


# ------------------------------------------------------------------ the board
@pytest.mark.parametrize("edit, key, hint", [
    (lambda s: s.replace("address = 0x48", "address = 0x5A"), "sensors.chips.a.address", "use 0x48, 0x49, 0x4A, 0x4B"),
    (lambda s: s.replace('L1 = { chip = "a", electrode = 0 }', 'L1 = { chip = "a", electrode = 4 }'),
     "legs.L1.electrode", "0..3"),
    (lambda s: s.replace("data_rate_sps = 860", "data_rate_sps = 900"), "sensors.data_rate_sps", "8, 16, 32"),
    (lambda s: s.replace("full_scale_v = 4.096", "charge_current_ua = 16"), "sensors.charge_current_ua",
     "unknown key"),
    (lambda s: s.replace('driver = "ads1115"', 'driver = "hx711"'), "sensors.driver", "mpr121, ads1115"),
])
def test_the_sensor_driver_checks_its_own_section(write_board, edit, key, hint):
    path = write_board(edit, name="centipede12_fsr")
    with pytest.raises(BoardError) as e:
        boards.load_board(str(path))
    msg = str(e.value)
    assert "\n" not in msg and f"{key}:" in msg and hint in msg, msg


def test_thresholds_take_the_sensors_range(write_board):
    path = write_board(lambda s: s, name="centipede12_fsr")
    path.with_name(path.stem + ".calibration.toml").write_text("[thresholds_counts]\nL1 = 20000\nL2 = 40000\n")
    with pytest.raises(BoardError) as e:
        boards.load_board(str(path))
    assert "thresholds_counts.L2" in str(e.value) and "1..32767" in str(e.value)
    assert boards.load_board("centipede12_fsr").legs[0].threshold_counts == 4000      # the sensor's default


def test_a_read_sooner_than_a_conversion_brings_nothing_new(fsr_board, chips):
    models, t = chips
    c, _ = contacts(fsr_board)
    c.configure()
    r = c.read()                                             # at once: AIN0 is still converting
    assert set(r.counts) == {None} and models[0x48].conversions == [0b100]
    assert c.reads_per_refresh == 4                          # four inputs a chip, one a read


def test_an_i2c_error_is_retried_once(fsr_board, chips):
    models, t = chips
    c, _ = contacts(fsr_board)
    c.configure()
    models[0x48].fail_next(1, errno.EREMOTEIO)
    r = tick(c, t)
    assert c.counters["i2c_retries"] == 1 and r.counts[0] is not None
