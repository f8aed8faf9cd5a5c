"""The bus budget, by hand from the e-manual's packet layouts, and against the wire."""
import re

import pytest

from polypod import boards
from polypod.hal.budget import (BusBudgetError, budget_table, check_rate, max_rate_hz, read_allowance_ms, transactions,
                               worst_tick_ms)
from polypod.hal.dynamixel import DynamixelJoints
from polypod.hal.interfaces import HalConfigError
from polypod.emulators import ManualClock, emulator_board
from polypod.emulators.dynamixel_emulator import DynamixelEmulator, servos_for_board


def by_what(board, **kw):
    return {t.what.strip(): t for t in transactions(board, **kw)}


def test_transactions_of_the_12_legged_board_by_hand(board12):
    t = by_what(board12)
    # 1.0 sync write: FF FF FE LEN 83 ADDR L (ID lo hi) x 12 CHK = 8 + 12 x 3
    assert (t["1.0 sync write, 12 AX-12A goals"].bytes_out, t["1.0 sync write, 12 AX-12A goals"].bytes_in) == (44, 0)
    # 2.0 sync write: FF FF FD 00 FE LEN LEN 83 A A L L (ID 4 bytes) x 12 CRC CRC = 14 + 12 x 5
    assert t["2.0 sync write, 12 2XL430-W250 goals"].bytes_out == 74
    assert t["2.0 sync write, 12 2XL430-W250 goals"].time_ms == pytest.approx(0.74)     # 740 bits at 1 Mbps
    ax = t["1.0 read, one AX-12A position (round-robin)"]
    assert (ax.bytes_out, ax.bytes_in, ax.time_ms) == (8, 8, pytest.approx(0.16 + 1.0))  # + 1 ms latency
    xl = t["2.0 sync read, 12 2XL430-W250 voltage and temperature"]
    # 14 + 12; 11 + 3 each; every 0.25 s: twice within the bus's 0.5 s error budget
    assert (xl.bytes_out, xl.bytes_in, xl.every_ticks) == (26, 12 * 14, 25)
    i2c = t["MPR121 a (0x5A) block read, 24 bytes"]
    assert i2c.time_ms == pytest.approx((30 + 9 * 24) / 100e3 * 1e3)               # 246 bits at 100 kHz
    ecr = t["MPR121 a ECR read-back (reset check)"]
    assert (ecr.time_ms, ecr.every_ticks) == (pytest.approx((30 + 9) / 100e3 * 1e3), 100)   # 39 bits, once a second


def test_worst_tick_and_highest_rate_by_hand(board12):
    worst = worst_tick_ms(board12)
    assert worst["dxl"] == pytest.approx(0.44 + 0.74 + 1.94 + 1.0)   # the XL health tick
    assert worst["i2c"] == pytest.approx(2.46 + 0.39)                # the tick that also checks ECR
    assert max_rate_hz(board12) == pytest.approx(0.75 * 1000 / 6.97)
    fast = boards.load_board("centipede12", ["sensors.i2c_clock_hz=400000"])
    assert max_rate_hz(fast) == pytest.approx(0.75 * 1000 / (4.12 + 2.85 / 4))


def test_a_tick_reads_within_its_reservation_and_the_slack(board12):
    # the worst tick (6.97 ms) leaves 7.5 - 6.97 = 0.53 ms of the bus share; the dxl
    # bus reserves 4.12 - 0.44 - 0.74 = 2.94 ms (the XL health sync read) for its reads
    assert read_allowance_ms(board12) == {"dxl": pytest.approx(2.94 + 0.53)}
    # at 50 Hz the bus share is 15 ms: 15 - 6.97 = 8.03 ms of slack
    assert read_allowance_ms(boards.load_board("centipede12", ["loop.rate_hz=50"])) == {
        "dxl": pytest.approx(2.94 + 8.03)}
    # with the XL positions read every tick (at 50 Hz: 100 Hz would not fit): the 0.44 +
    # 0.74 ms writes need no reply; the reads are 3.38 + 1.0 and 0.22 + 1.0 ms
    slow = boards.load_board("centipede12", ["loop.rate_hz=50"])
    assert read_allowance_ms(slow, sync_read_xl=True) == {
        "dxl": pytest.approx(4.38 + 1.22 + (15.0 - (0.44 + 0.74 + 4.38 + 1.22) - 2.85))}


def test_xl_position_sync_read_counts_when_asked(board12):
    t = by_what(board12, sync_read_xl=True)
    assert (t["2.0 sync read, 12 2XL430-W250 positions"].bytes_out, t["2.0 sync read, 12 2XL430-W250 positions"].bytes_in) \
        == (26, 12 * 15)
    assert worst_tick_ms(board12, sync_read_xl=True)["dxl"] == pytest.approx(
        0.44 + 0.74 + (26 + 12 * 26) / 100 + 1.0 + 0.22 + 1.0)


def test_check_rate_refuses_with_the_numbers(board12):
    check_rate(board12)                                   # 100 Hz fits
    fast = boards.load_board("centipede12", ["loop.rate_hz=200"])
    with pytest.raises(BusBudgetError) as e:
        check_rate(fast)
    msg = str(e.value)
    assert isinstance(e.value, ValueError) and isinstance(e.value, HalConfigError)
    assert "\n" not in msg and "loop.rate_hz = 200" in msg and "6.97 ms" in msg and "at most 108 Hz" in msg


def test_budget_table_shows_each_transaction(board12):
    text = budget_table(board12)
    assert "1.0 sync write, 12 AX-12A goals" in text and "highest loop rate: 108 Hz" in text
    assert "worst tick: dxl 4.12 ms, i2c 2.85 ms = 6.97 ms" in text
    assert "a tick's reads may take: dxl 3.47 ms" in text
    assert "reads may take" not in budget_table(boards.load_board("centipede12", ["loop.rate_hz=200"]))


@pytest.mark.slow
def test_the_backend_puts_on_the_wire_what_the_budget_counts(tmp_path):
    """100 ticks (one second) of the real backend: bytes the emulator receives = the budget's."""
    b12 = boards.load_board("centipede12")
    with DynamixelEmulator(servos_for_board(b12)) as emu:
        # one dropped reply would add a retry's bytes: on a loaded machine the emulator's
        # thread can answer late, so this test waits up to 100 ms a reply (the clock of the
        # budget is virtual: waiting costs no virtual time, and no bytes)
        board = emulator_board(tmp_path, emu.path, edit=lambda t: re.sub(r"latency_ms = [0-9.]+", "latency_ms = 100.0", t))
        assert board.buses[0].latency_ms == 100.0
        clock = ManualClock()
        j = DynamixelJoints(board, clock, lambda *a, **k: None)
        j.configure()
        j.activate()
        j.read()
        try:
            emu.drain()
            n0 = emu.bytes_received
            for _ in range(100):
                clock.advance(0.01)
                j.read()
                j.write([0.0] * 24)
            emu.drain()
            t = by_what(board)
            per_tick = t["1.0 sync write, 12 AX-12A goals"].bytes_out + t["2.0 sync write, 12 2XL430-W250 goals"].bytes_out
            # 96 AX reads and 4 XL health sync reads: every 0.25 s, half the 0.5 s error budget
            expected = 100 * per_tick + 96 * 8 + 4 * 26
            assert emu.bytes_received - n0 == expected == 12672
        finally:
            j.deactivate()
            j.close()
