"""The MPR121 backend through the smbus2 call surface, against a register-level model."""
import errno

import pytest

from polypod import boards
from polypod.hal.interfaces import CONTACT, NO_CONTACT, UNKNOWN, HalConfigError
from polypod.hal.mpr121 import Mpr121Contacts
from polypod.emulators import Events, ManualClock
from polypod.emulators.mpr121_model import FakeSMBus, MPR121Model, install


@pytest.fixture
def chip(monkeypatch):
    model = MPR121Model(0x5A)
    opened = install(monkeypatch, {0x5A: model})
    model.opened = opened
    return model


def contacts(board, clock=None):
    ev = Events()
    c = Mpr121Contacts(board, clock or ManualClock(), ev)
    return c, ev


# ------------------------------------------------------------------ the model itself
def test_model_resets_as_the_datasheet_says():
    m = MPR121Model()
    m.regs[0x5D] = 0x00
    m.regs[0x41] = 9
    m.write(0x80, 0x63)
    assert (m.read(0x5D), m.read(0x5C), m.read(0x41), m.read(0x5E)) == (0x24, 0x10, 0, 0)


def test_model_refuses_configuration_in_run_mode_and_packs_10_bit_data():
    m = MPR121Model()
    m.write(0x5E, 0x0C)
    m.write(0x41, 20)
    assert m.read(0x41) == 0 and m.ignored_writes == [(0x41, 20)]
    m.set_filtered(3, 0x2F1)
    assert m.read_block(0x04 + 6, 2) == [0xF1, 0x02]


def test_model_unplugged_nacks_like_the_kernel():
    m = MPR121Model()
    bus = FakeSMBus({0x5A: m})
    m.unplugged = True
    with pytest.raises(OSError) as e:
        bus.read_byte_data(0x5A, 0x5D)
    assert e.value.errno == errno.EREMOTEIO == 121


# ------------------------------------------------------------------ configure
def test_configure_resets_checks_configures_then_enables_electrodes_last(board12, chip):
    c, _ = contacts(board12)
    c.configure()
    assert chip.writes[0] == (0x80, 0x63)                    # soft reset first
    assert chip.writes[-1] == (0x5E, 0x4C)                   # ECR last: tracking off, electrodes 0..11
    assert chip.ignored_writes == []                         # everything else in stop mode
    assert list(chip.regs[0x2B:0x36]) == [0x01, 0x01, 0x0E, 0x00, 0x01, 0x05, 0x01, 0x00, 0x00, 0x00, 0x00]
    assert list(chip.regs[0x41:0x59]) == [12, 6] * 12        # the chip's own touch/release: sane values
    assert (chip.regs[0x5B], chip.regs[0x5C], chip.regs[0x5D]) == (0x00, 0x10, 0x20)  # 16 uA; 0.5 us, 4, 1 ms
    assert chip.opened[0].bus == 1


def test_a_missing_i2c_bus_is_one_line(monkeypatch, board12):
    install(monkeypatch, {}, bus=3)
    c, _ = contacts(board12)
    with pytest.raises(HalConfigError) as e:
        c.configure()
    msg = str(e.value)
    assert "\n" not in msg and "I2C bus /dev/i2c-1 not found" in msg and "sensors.i2c_bus" in msg


def test_permission_denied_on_the_i2c_bus(monkeypatch, board12):
    import smbus2

    def denied(bus, force=False):
        raise PermissionError(errno.EACCES, "Permission denied", f"/dev/i2c-{bus}")
    monkeypatch.setattr(smbus2, "SMBus", denied)
    c, _ = contacts(board12)
    with pytest.raises(HalConfigError) as e:
        c.configure()
    assert "i2c group" in str(e.value) and "/dev/i2c-1" in str(e.value)


def test_an_absent_chip_is_one_line(monkeypatch, board12):
    install(monkeypatch, {0x5B: MPR121Model(0x5B)})
    c, _ = contacts(board12)
    with pytest.raises(HalConfigError) as e:
        c.configure()
    msg = str(e.value)
    assert "\n" not in msg and "0x5A" in msg and "does not answer" in msg and "sensors.chips.a.address" in msg


def test_another_device_at_the_address_fails_the_presence_check(monkeypatch, board12):
    class NotMpr121(MPR121Model):
        def reset(self):
            super().reset()
            self.regs[0x5D] = 0x00
    install(monkeypatch, {0x5A: NotMpr121(0x5A)})
    c, _ = contacts(board12)
    with pytest.raises(HalConfigError, match="0x5D reads 0x00 after reset, not 0x24"):
        c.configure()


# ------------------------------------------------------------------ reading
def test_one_block_read_per_tick_and_contact_below_threshold(board12, chip):
    c, _ = contacts(board12)
    c.configure()
    for e, counts in enumerate([3, 49, 50, 51, 230, 1023, 0, 10, 200, 300, 40, 60]):
        chip.set_filtered(e, counts)
    chip.block_reads.clear()
    r = c.read()
    assert chip.block_reads == [(0x04, 24)]
    assert r.counts == [3, 49, 50, 51, 230, 1023, 0, 10, 200, 300, 40, 60]
    assert r.states == [CONTACT, CONTACT, NO_CONTACT, NO_CONTACT, NO_CONTACT, NO_CONTACT,
                        CONTACT, CONTACT, NO_CONTACT, NO_CONTACT, CONTACT, NO_CONTACT]
    assert r.sensor_fault is None


def test_calibrated_thresholds_and_two_chips_read_only_the_electrodes_in_use(monkeypatch, write_board):
    def two_chips(text):
        text = text.replace("[sensors.chips.a]\naddress = 0x5A",
                            "[sensors.chips.a]\naddress = 0x5A\n\n[sensors.chips.b]\naddress = 0x5C")
        for k, leg in enumerate(["R1", "R2", "R3", "R4", "R5", "R6"]):
            text = text.replace(f'{leg} = {{ chip = "a", electrode = {6 + k} }}',
                                f'{leg} = {{ chip = "b", electrode = {2 + k} }}')
        return text
    path = write_board(two_chips)
    path.with_name(path.stem + ".calibration.toml").write_text("[thresholds_counts]\nL1 = 100\nR6 = 20\n")
    board = boards.load_board(str(path))
    a, b = MPR121Model(0x5A), MPR121Model(0x5C)
    install(monkeypatch, {0x5A: a, 0x5C: b})
    c, _ = contacts(board)
    c.configure()
    assert a.writes[-1] == (0x5E, 0x46) and b.writes[-1] == (0x5E, 0x48)   # electrodes 0..5 and 0..7
    a.set_filtered(0, 80)           # L1: contact under its calibrated 100
    b.set_filtered(7, 30)           # R6: no contact over its calibrated 20
    b.set_filtered(2, 10)           # R1
    r = c.read()
    assert a.block_reads[-1] == (0x04, 12) and b.block_reads[-1] == (0x04 + 4, 12)
    assert (r.states[0], r.counts[0]) == (CONTACT, 80)
    assert (r.states[11], r.counts[11]) == (NO_CONTACT, 30)
    assert (r.states[6], r.counts[6]) == (CONTACT, 10)


@pytest.mark.parametrize("err", [121, 5, 6, 110])
def test_an_i2c_error_is_retried_once(board12, chip, err):
    c, _ = contacts(board12)
    c.configure()
    chip.set_filtered(0, 7)
    chip.fail_next(1, err)
    r = c.read()
    assert r.counts[0] == 7 and c.counters["i2c_retries"] == 1 and c.counters["i2c_errors"] == 0


def test_two_errors_make_the_chips_legs_unknown_for_the_tick(board12, chip):
    c, _ = contacts(board12)
    c.configure()
    chip.set_filtered(0, 7)
    chip.fail_next(2)
    r = c.read()
    assert r.states == [UNKNOWN] * 12 and r.counts == [None] * 12 and r.sensor_fault is None
    assert c.counters["unknown_readings"] == 1 and c.counters["i2c_errors"] == 1
    assert c.read().states[0] == CONTACT


def test_an_unplugged_chip_is_a_sensor_fault_past_its_budget_then_recovers(board12, chip):
    clock = ManualClock()
    c, ev = contacts(board12, clock)
    c.configure()
    chip.unplugged = True
    faults = []
    for _ in range(10):
        clock.advance(0.0625)
        faults.append(c.read().sensor_fault is not None)
    # first failure at tick 1; the 0.5 s budget runs out 8 ticks (0.5 s) later
    assert faults == [False] * 8 + [True, True]
    assert len(ev.kinds("sensor_fault")) == 1 and ev.kinds("sensor_fault")[0]["chip"] == "a"
    assert "0x5A" in ev.kinds("sensor_fault")[0]["message"]
    chip.unplugged = False
    chip.reset()                    # plugged back in: a fresh chip in stop mode
    chip.set_filtered(0, 7)
    r = c.read()
    assert r.sensor_fault is None and r.states == [UNKNOWN] * 12   # reconfigured, data not trusted yet
    assert chip.regs[0x5E] == 0x4C and len(ev.kinds("sensor_recovered")) == 1
    assert c.read().states[0] == CONTACT


def test_a_chip_reset_behind_our_back_is_found_within_a_second_and_reconfigured(board12, chip):
    # a brown-out resets the chip: no I2C error, stop mode, every filtered count 0
    # ("all toes in contact"); only ECR, read back once a second, tells
    clock = ManualClock()
    c, ev = contacts(board12, clock)
    c.configure()
    for e in range(12):
        chip.set_filtered(e, 220)                      # every toe in the air
    clock.advance(0.01)
    assert c.read().states == [NO_CONTACT] * 12
    chip.reset()
    assert chip.regs[0x5E] == 0x00
    seen = []
    for _ in range(100):                               # one second of ticks at 100 Hz
        clock.advance(0.01)
        seen.append(c.read().states)
    reset_tick = next(k for k, st in enumerate(seen) if st == [UNKNOWN] * 12)
    assert all(st == [CONTACT] * 12 for st in seen[:reset_tick])   # the reset's false contacts, until found
    assert reset_tick < 100                                        # found within the second
    assert len(ev.kinds("sensor_reset")) == 1 and "ECR reads 0x00, not 0x4C" in ev.kinds("sensor_reset")[0]["message"]
    assert chip.regs[0x5E] == 0x4C                                 # configured again, electrodes enabled last
    for e in range(12):
        chip.set_filtered(e, 220)
    clock.advance(0.01)
    assert c.read().states == [NO_CONTACT] * 12
    assert c.health()["counters"]["resets_found"] == 1


def test_the_reset_check_costs_one_byte_read_a_second(board12, chip):
    clock = ManualClock()
    c, _ = contacts(board12, clock)
    c.configure()
    reads = []
    real = chip.read
    chip.read = lambda reg: (reads.append(reg), real(reg))[1]
    for _ in range(350):                               # 3.5 s of ticks: checks 1, 2 and 3 s in
        clock.advance(0.01)
        c.read()
    assert reads.count(0x5E) == 3 and set(reads) == {0x5E}   # nothing else is read byte by byte


def test_health_reports_raw_counts_per_electrode(board12, chip):
    c, _ = contacts(board12)
    c.configure()
    chip.set_filtered(4, 321)
    c.read()
    h = c.health()
    assert h["counts_by_electrode"]["a"][4] == 321 and h["chips"]["a"]["faulted"] is False
