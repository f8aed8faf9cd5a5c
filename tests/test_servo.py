"""`polypod servo` against the servo emulator: the real dynamixel-sdk over a pty.
Expected registers are computed here from the e-manual (AX-12A: 1023 ticks over
300 deg, centre 512, moving speed 0.111 rpm a count; XL430: 4095 over 360 deg,
centre 2048, profile velocity 0.229 rpm a count)."""
import io
import sys

import pytest

from polypod.cli import main
from polypod.emulators.dynamixel_emulator import DynamixelEmulator, ax12a, two_xl430


@pytest.fixture
def bus():
    a, b = two_xl430(11, 12)
    with DynamixelEmulator([a, b, ax12a(13)]) as emu:
        yield emu


def servo(emu, *argv):
    return main(["servo", *argv, "--port", emu.path])


def refused(capsys, *words):
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and err.startswith("polypod: error: "), err
    for w in words:
        assert w in err, err


def test_ping_and_info_name_the_servo_and_its_health(bus, capsys):
    assert servo(bus, "ping", "--id", "13") == 0
    assert capsys.readouterr().out.strip() == "ID 13 (AX-12A, protocol 1.0, 1000000 bps) answers"
    assert servo(bus, "info", "--id", "11") == 0
    rows = {line[:15].strip(): line[15:] for line in capsys.readouterr().out.splitlines()}
    assert rows["model"] == "2XL430-W250 (model 1090), firmware 46"
    assert rows["baud"] == "1000000 bps (register 3), protocol 2.0"
    assert rows["angle limits"] == "0..4095 ticks = -180.0..+180.0 deg from the centre"
    assert rows["voltage"].startswith("12.0 V") and rows["health"] == "no error"
    bus.servo(13).hardware_error = 0x20                       # overload
    assert servo(bus, "info", "--id", "13") == 1
    assert capsys.readouterr().out.splitlines()[-1].split(None, 1) == ["health", "overload"]
    assert servo(bus, "ping", "--id", "40") == 2
    refused(capsys, "no servo answers to ID 40", "calibrate scan")


def test_read_and_write_items_by_name(bus, capsys):
    assert servo(bus, "read", "present_voltage", "--id", "13") == 0
    assert capsys.readouterr().out.strip() == "present_voltage = 120 (12 V)"
    assert servo(bus, "read", "Goal Position", "--id", "11") == 0
    assert capsys.readouterr().out.startswith("goal_position = 2048")
    assert servo(bus, "write", "led", "1", "--id", "13") == 0
    assert bus.servo(13).table[25] == 1
    assert servo(bus, "write", "return_delay_time", "0", "--id", "12") == 0
    assert bus.servo(12).table[9] == 0 and bus.servo(11).table[9] == 250   # one axis only


def test_writes_the_table_forbids_are_refused_before_anything_is_sent(bus, capsys):
    xl, ax = bus.servo(11), bus.servo(13)
    ax.table[6:8] = (400).to_bytes(2, "little")              # cw angle limit 400 ticks
    xl.table[64] = 1                                          # torque on
    writes = bus.count("write")
    assert servo(bus, "write", "model_number", "3", "--id", "13") == 2
    refused(capsys, "model_number of the AX-12A is read-only")
    assert servo(bus, "write", "led", "2", "--id", "13") == 2
    refused(capsys, "led of the AX-12A takes 0..1, not 2")
    assert servo(bus, "write", "return_delay_time", "0", "--id", "11") == 2
    refused(capsys, "EEPROM", "torque off")
    assert servo(bus, "write", "goal_position", "300", "--id", "13") == 2
    refused(capsys, "outside the servo's own angle limits 400..1023", "cw_angle_limit")
    assert servo(bus, "write", "id", "20", "--id", "13") == 2
    refused(capsys, "polypod calibrate set-id")
    assert servo(bus, "write", "baud_rate", "2", "--id", "13") == 2      # no dynamixel-sdk rate has code 2
    refused(capsys, "baud_rate code 2")
    assert servo(bus, "read", "voltage", "--id", "13") == 2
    refused(capsys, "has no item 'voltage'", "present_voltage")
    assert bus.count("write") == writes and xl.table[9] == 250


def test_move_with_a_speed_limit(bus, capsys):
    assert servo(bus, "move", "--deg", "20", "--speed-deg-s", "30", "--id", "13") == 0
    ax = bus.servo(13)
    assert ax.goal_ticks == 580                               # 512 + 20 x 1023/300 = 580.2
    assert int.from_bytes(ax.table[32:34], "little") == 45    # 30 deg/s / (0.111 rpm = 0.666 deg/s)
    assert ax.torque_on and "at +19.9 deg" in capsys.readouterr().out   # 580 ticks
    assert servo(bus, "move", "--deg", "-45", "--speed-deg-s", "60", "--id", "11", "--no-wait") == 0
    xl = bus.servo(11)
    assert xl.goal_ticks == 1536                              # 2048 - 45 x 4095/360 = 1536.1
    assert int.from_bytes(xl.table[112:116], "little") == 44  # 60 / (0.229 rpm = 1.374 deg/s) = 43.7
    ax.table[6:8] = (400).to_bytes(2, "little")
    assert servo(bus, "move", "--deg", "-50", "--id", "13") == 2          # 342 ticks < 400
    refused(capsys, "outside the servo's own angle limits 400..1023")
    assert servo(bus, "move", "--deg", "10", "--speed-deg-s", "400", "--id", "13") == 2
    refused(capsys, "no-load 354 deg/s")
    assert servo(bus, "torque", "off", "--id", "13") == 0 and not ax.torque_on


def test_reboot_clears_an_xl430_error_and_the_ax12a_has_none(bus, capsys):
    xl = bus.servo(11)
    xl.hardware_error = 0x04                                  # overheat: torque shut down
    assert servo(bus, "reboot", "--id", "11") == 0
    assert xl.table[70] == 0 and "rebooted" in capsys.readouterr().out
    assert servo(bus, "reboot", "--id", "13") == 2
    refused(capsys, "Protocol 1.0 has no reboot instruction", "power-cycle")


@pytest.mark.slow
def test_factory_reset_asks_first_and_keeps_the_id_and_baud(bus, capsys, monkeypatch):
    ax, xl = bus.servo(13), bus.servo(12)
    ax.table[5] = xl.table[9] = 7                             # return delays changed
    monkeypatch.setattr(sys, "stdin", io.StringIO("n\n"))
    assert servo(bus, "factory-reset", "--id", "13") == 1
    assert ax.table[5] == 7 and bus.count("reset") == 0 and "nothing changed" in capsys.readouterr().out
    monkeypatch.setattr(sys, "stdin", io.StringIO("y\n"))
    assert servo(bus, "factory-reset", "--id", "13") == 0
    assert (ax.id, ax.baud, ax.table[5]) == (13, 1_000_000, 250)          # factory return delay, ID and baud kept
    assert servo(bus, "factory-reset", "--id", "12", "--yes") == 0
    assert (xl.id, xl.baud, xl.table[9]) == (12, 1_000_000, 250)
    assert servo(bus, "factory-reset", "--id", "12", "--yes", "--all") == 0
    assert (xl.id, xl.baud) == (1, 57_600)                    # the XL430's factory ID and baud


def test_an_ax12a_reset_that_would_land_on_a_taken_id_1_is_refused(capsys):
    with DynamixelEmulator([ax12a(1), ax12a(13)]) as emu:
        assert main(["servo", "factory-reset", "--id", "13", "--yes", "--port", emu.path]) == 2
        refused(capsys, "already answers as ID 1")
        assert emu.count("reset") == 0
