"""`polypod servo` against the servo emulator: the real dynamixel-sdk over a pty.
Expected registers are computed here from the e-manual (AX-12A: 1023 ticks over
300 deg, centre 512, moving speed 0.111 rpm a count; XL430: 4095 over 360 deg,
centre 2048, profile velocity 0.229 rpm a count)."""
import io
import sys

import os

import pytest

from polypod.cli import main
from polypod.emulators import emulator_board_file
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


def typed(monkeypatch, text):
    monkeypatch.setattr(sys, "stdin", io.StringIO(text))


@pytest.mark.slow
def test_ping_and_info_name_the_servo_and_its_health(bus, capsys):
    assert servo(bus, "ping", "--id", "13") == 0
    assert capsys.readouterr().out.strip() == "ID 13 (AX-12A, protocol 1.0, 1000000 bps) answers"
    assert servo(bus, "info", "--id", "11") == 0
    rows = {line[:15].strip(): line[15:] for line in capsys.readouterr().out.splitlines()}
    assert rows["model"] == "2XL430-W250 (model 1090), firmware 46"
    assert rows["baud"] == "1000000 bps (register 3), protocol 2.0"
    assert rows["angle limits"] == "0..4095 ticks = -180.0..+179.9 deg from the centre"   # 2047 / 11.378
    assert rows["position"] == "2048 ticks = +0.0 deg from the centre, torque off"
    assert rows["voltage"].startswith("12.0 V") and rows["health"] == "no error"
    bus.servo(13).hardware_error = 0x20                       # overload
    assert servo(bus, "info", "--id", "13") == 1
    assert capsys.readouterr().out.splitlines()[-1].split(None, 1) == ["health", "overload"]
    assert servo(bus, "ping", "--id", "40") == 2
    refused(capsys, "no servo answers to ID 40", "calibrate scan")


@pytest.mark.slow
def test_read_and_write_items_by_name(bus, capsys):
    assert servo(bus, "read", "present_voltage", "--id", "13") == 0
    assert capsys.readouterr().out.strip() == "present_voltage = 120 (12 V)"
    bus.servo(11).table[116:120] = (2048 + 1024).to_bytes(4, "little")
    assert servo(bus, "read", "Goal Position", "--id", "11") == 0
    # the one convention of info and move: ticks, and degrees from the centre (1024 / 11.375 = 90.02)
    assert capsys.readouterr().out.strip() == "goal_position = 3072 ticks = +90.0 deg from the centre"
    assert servo(bus, "write", "led", "1", "--id", "13") == 0
    assert bus.servo(13).table[25] == 1
    assert servo(bus, "write", "return_delay_time", "0", "--id", "12", "--yes") == 0
    assert bus.servo(12).table[9] == 0 and bus.servo(11).table[9] == 250   # one axis only


@pytest.mark.slow
def test_writes_the_table_forbids_are_refused_before_anything_is_sent(bus, capsys):
    xl, ax = bus.servo(11), bus.servo(13)
    ax.table[6:8] = (400).to_bytes(2, "little")              # cw angle limit 400 ticks
    xl.table[64] = 1                                          # torque on
    writes = bus.count("write")
    assert servo(bus, "write", "model_number", "3", "--id", "13") == 2
    refused(capsys, "model_number of the AX-12A is read-only")
    assert servo(bus, "write", "led", "2", "--id", "13") == 2
    refused(capsys, "led of the AX-12A takes 0..1, not 2")
    assert servo(bus, "write", "return_delay_time", "0", "--id", "11", "--yes") == 2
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


@pytest.mark.slow
def test_an_eeprom_write_shows_old_and_new_and_asks_first(bus, capsys, monkeypatch):
    ax = bus.servo(13)
    writes = bus.count("write")
    typed(monkeypatch, "n\n")
    assert servo(bus, "write", "cw_angle_limit", "400", "--id", "13") == 1
    out = capsys.readouterr()
    # (0 - 512) / 3.41 = -150.1 and (400 - 512) / 3.41 = -32.8
    assert "cw_angle_limit 0 ticks = -150.1 deg from the centre -> 400 ticks = -32.8 deg from the centre" in out.err
    assert "kept in EEPROM" in out.err and "no --board given" in out.err
    assert "nothing written" in out.out and bus.count("write") == writes and ax._get(6, 2) == 0
    typed(monkeypatch, "")                                    # stdin closed: no is the answer
    assert servo(bus, "write", "baud_rate", "34", "--id", "13") == 1
    assert "baud_rate 1 (1000000 bps) -> 34 (57600 bps)" in capsys.readouterr().err and ax.baud == 1_000_000
    typed(monkeypatch, "y\n")
    assert servo(bus, "write", "cw_angle_limit", "400", "--id", "13") == 0
    assert ax._get(6, 2) == 400 and "Write?" in capsys.readouterr().err
    typed(monkeypatch, "")
    assert servo(bus, "write", "cw_angle_limit", "300", "--id", "13", "--yes") == 0   # --yes: no question
    assert ax._get(6, 2) == 300 and "Write?" not in capsys.readouterr().err


@pytest.mark.slow
def test_a_board_keeps_limits_and_moves_within_its_joint_limits_unless_forced(bus, capsys, tmp_path):
    path = emulator_board_file(tmp_path, bus.path)                    # centipede12 on the emulator's port
    ax = bus.servo(13)                                        # leg_yaw_1: -45..45 deg, orientation 1, no offset
    b = ["--board", str(path), "--id", "13"]                  # no --port: the board's bus says where
    writes = bus.count("write")
    # 512 - 45 x 3.41 = 358.55 -> 359 and 512 + 153.45 -> 665 (what calibrate setup writes)
    assert main(["servo", "write", "ccw_angle_limit", "1023", "--yes", *b]) == 2
    refused(capsys, "ccw_angle_limit 1023 = +149.9 deg is beyond leg_yaw_1's joint limits", "-45..45 deg joint angle",
            "359..665 ticks", "--force")
    assert main(["servo", "write", "cw_angle_limit", "300", "--yes", *b]) == 2
    refused(capsys, "cw_angle_limit 300")
    assert bus.count("write") == writes
    assert main(["servo", "move", "--deg", "140", *b]) == 2   # 512 + 477.4 = 989 ticks
    refused(capsys, "--deg 140 (989 ticks) is beyond leg_yaw_1's joint limits")
    assert bus.count("write") == writes and ax.goal_ticks == 512
    assert main(["servo", "write", "cw_angle_limit", "400", "--yes", *b]) == 0   # tighter than the board: fine
    assert main(["servo", "move", "--deg", "30", "--speed-deg-s", "300", *b]) == 0
    assert ax.goal_ticks == 614                               # 512 + 102.3
    assert main(["servo", "write", "ccw_angle_limit", "1023", "--yes", "--force", *b]) == 0
    assert main(["servo", "move", "--deg", "60", "--no-wait", "--force", *b]) == 0
    assert ax._get(8, 2) == 1023 and ax.goal_ticks == 717     # 512 + 204.6
    capsys.readouterr()
    assert main(["servo", "ping", "--board", str(path), "--id", "99"]) == 2
    refused(capsys, "--id 99 is no joint of")


@pytest.mark.slow
def test_status_return_level_0_is_confirmed_with_the_way_back_and_is_no_cable_fault(bus, capsys, monkeypatch):
    ax, xl = bus.servo(13), bus.servo(11)
    typed(monkeypatch, "n\n")
    assert servo(bus, "write", "status_return_level", "0", "--id", "13") == 1
    err = capsys.readouterr().err
    assert "status_return_level 2 (every instruction) -> 0 (ping only)" in err
    assert "The way back: polypod servo write status_return_level 2 --id 13 --yes" in err and ax.table[16] == 2
    assert servo(bus, "write", "status_return_level", "0", "--id", "13", "--yes") == 0   # the write is not answered
    out = capsys.readouterr().out
    assert ax.table[16] == 0 and "now answers pings only" in out and "status_return_level 2 --id 13 --yes" in out
    assert servo(bus, "info", "--id", "13") == 2              # it still pings: said so, not a cable fault
    refused(capsys, "ID 13", "answers Protocol 1.0 pings but no reads", "status return level is 0",
            "polypod servo write status_return_level 2 --id 13 --yes")
    xl.table[68] = 0                                          # an XL430 at 0: its 2.0 ping still names it
    assert servo(bus, "read", "present_input_voltage", "--id", "11") == 2
    refused(capsys, "answers pings but not the read of present_input_voltage", "status return level may be 0",
            "status_return_level 2 --id 11 --yes")
    assert servo(bus, "write", "status_return_level", "2", "--id", "11", "--yes") == 0
    assert xl.table[68] == 2
    assert servo(bus, "write", "status_return_level", "2", "--id", "13", "--yes") == 0    # the way back
    assert ax.table[16] == 2 and servo(bus, "info", "--id", "13") == 0
    # the XL430's is RAM, confirmed too; at 1 writes go unanswered, the read back says it took
    assert servo(bus, "write", "status_return_level", "1", "--id", "11", "--yes") == 0
    assert xl.table[68] == 1 and "pings and reads only" in capsys.readouterr().out


@pytest.mark.parametrize("argv, option", [
    (["move", "--deg", "nan"], "--deg"), (["move", "--deg", "inf"], "--deg"), (["move", "--deg", "200"], "--deg"),
    (["move", "--deg", "10", "--speed-deg-s", "0"], "--speed-deg-s"),
    (["move", "--deg", "10", "--speed-deg-s", "nan"], "--speed-deg-s"),
    (["watch", "--rate-hz", "0"], "--rate-hz"), (["watch", "--samples", "1.5"], "--samples"),
    (["ping", "--id", "254"], "--id"), (["ping", "--baud", "12345"], "--baud"),
])
def test_numbers_out_of_range_are_refused_naming_the_option(bus, capsys, argv, option):
    assert servo(bus, *argv) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and f"argument {option}" in err and "Traceback" not in err, err
    assert not bus.log                                        # refused before the port was opened


@pytest.mark.slow
def test_move_with_a_speed_limit(bus, capsys):
    assert servo(bus, "move", "--deg", "20", "--speed-deg-s", "30", "--id", "13") == 0
    ax = bus.servo(13)
    assert ax.goal_ticks == 580                               # 512 + 20 x 1023/300 = 580.2
    assert int.from_bytes(ax.table[32:34], "little") == 45    # 30 deg/s / (0.111 rpm = 0.666 deg/s)
    assert ax.torque_on and "at 580 ticks = +19.9 deg from the centre" in capsys.readouterr().out
    assert servo(bus, "move", "--deg", "-45", "--speed-deg-s", "60", "--id", "11", "--no-wait") == 0
    xl = bus.servo(11)
    assert xl.goal_ticks == 1536                              # 2048 - 45 x 4095/360 = 1536.1
    assert int.from_bytes(xl.table[112:116], "little") == 44  # 60 / (0.229 rpm = 1.374 deg/s) = 43.7
    ax.table[6:8] = (400).to_bytes(2, "little")
    assert servo(bus, "move", "--deg", "-50", "--id", "13") == 2          # 342 ticks < 400
    refused(capsys, "outside the servo's own angle limits 400..1023")
    assert servo(bus, "move", "--deg", "10", "--speed-deg-s", "355", "--id", "13") == 2
    refused(capsys, "no-load 354 deg/s")
    assert servo(bus, "torque", "off", "--id", "13") == 0 and not ax.torque_on


def dump_rows(text):
    """{item: (addr, area, access, raw, value)} from `servo dump`'s table."""
    rows = {}
    for line in text.splitlines()[2:]:
        addr, name, area, access, raw, *value = line.split(None, 5)
        rows[name] = (int(addr), area, access, int(raw), value[0] if value else "")
    return rows


def test_dump_names_every_item_with_its_raw_value_and_units(bus, capsys):
    from polypod.boards.servos import MODELS
    ax, xl = bus.servo(13), bus.servo(11)
    ax.table[38:40] = (1024 + 100).to_bytes(2, "little")      # present speed 100, bit 10: clockwise
    ax.table[6:8] = (359).to_bytes(2, "little")
    assert servo(bus, "dump", "--id", "13") == 0
    rows = dump_rows(capsys.readouterr().out)
    assert list(rows) == list(MODELS["ax12a"].items)                        # every item, in address order
    assert rows["present_voltage"] == (42, "RAM", "R", 120, "12 V")
    assert rows["return_delay_time"] == (5, "EEPROM", "RW", 250, "500 us")
    assert rows["baud_rate"] == (4, "EEPROM", "RW", 1, "1000000 bps")                 # the factory's: no note
    assert rows["ccw_angle_limit"][4] == "+149.9 deg from the centre"      # 511 / 3.41, at the factory 1023
    assert rows["cw_angle_limit"] == (6, "EEPROM", "RW", 359, "-44.9 deg from the centre  [factory 0]")  # -153 / 3.41
    assert rows["present_speed"] == (38, "RAM", "R", 1124, "-11.1 rpm")                       # 100 x 0.111
    assert rows["status_return_level"][3:] == (2, "every instruction")
    assert rows["alarm_led"][3:] == (0x24, "overheat, overload")
    xl.table[20:24] = (-100).to_bytes(4, "little", signed=True)   # homing offset
    xl.table[126:128] = (-50).to_bytes(2, "little", signed=True)  # present load
    reads = bus.count("read")
    assert servo(bus, "dump", "--id", "11") == 0
    assert bus.count("read") - reads == 2                      # EEPROM by one read, RAM by another
    rows = dump_rows(capsys.readouterr().out)
    assert list(rows) == list(MODELS["2xl430"].items)
    assert rows["homing_offset"] == (20, "EEPROM", "RW", 2**32 - 100, "-8.8 deg  [factory 0]")  # -100 x 0.088
    assert rows["present_load"] == (126, "RAM", "R", 2**16 - 50, "-5 %")
    assert rows["operating_mode"][3:] == (3, "position") and rows["goal_position"][4] == "+0.0 deg from the centre"
    assert rows["shutdown"][3:] == (0x34, "overload, overheat, electrical shock")


def watch_rows(text):
    return [line.split() for line in text.splitlines()[1:] if line.strip()]


@pytest.mark.slow
def test_watch_reads_several_servos_at_a_rate_without_a_board(bus, capsys):
    xl = bus.servo(11)
    xl.present_ticks = 2048 + 1024
    reads = bus.count("read")
    assert servo(bus, "watch", "--id", "13", "--id", "11", "--samples", "3", "--rate-hz", "20") == 0
    rows = watch_rows(capsys.readouterr().out)
    assert [r[1] for r in rows] == ["13", "11"] * 3
    assert rows[0][2:] == ["512", "+0.0", "+0.0", "+0.0", "12.0", "30"]
    assert rows[1][2:] == ["3072", "+90.0", "+0.0", "+0.0", "12.0", "30"]       # 1024 / 11.375 = 90.02
    times = [float(r[0]) for r in rows]
    assert times == sorted(times) and times[-1] >= 0.1         # the third reading two periods of 50 ms on
    # one read per servo and reading, and one more for the AX-12A's ping (1.0 pings by reading)
    assert bus.count("read") - reads == 3 * 2 + 1


@pytest.mark.slow
def test_watch_plots_live_what_it_prints(bus, capsys):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    bus.servo(13).present_ticks = 512 + 341                    # +100.0 deg
    assert servo(bus, "watch", "--id", "13", "--id", "12", "--samples", "2", "--rate-hz", "50", "--plot") == 0
    out = capsys.readouterr()
    assert "no window to show it in" in out.err
    fig = plt.figure("polypod servo watch")
    position, speed, load, voltage, temperature = fig.axes
    by_id = {line.get_label(): list(line.get_ydata()) for line in position.lines}
    assert by_id["ID 13"] == pytest.approx([341 / 3.41] * 2) and by_id["ID 12"] == [0.0, 0.0]
    assert [list(line.get_ydata()) for line in voltage.lines] == [[12.0, 12.0], [12.0, 12.0]]
    assert len(position.lines[0].get_xdata()) == 2
    plt.close(fig)


def test_find_port_names_the_port_that_vanished(capsys, monkeypatch):
    from polypod.cli import calibrate
    listings = iter([["/dev/ttyS0", "/dev/ttyUSB0", "/dev/ttyUSB1"], ["/dev/ttyS0", "/dev/ttyUSB0"]])
    monkeypatch.setattr(calibrate, "list_ports", lambda: next(listings))
    typed(monkeypatch, "\n")
    assert main(["servo", "find-port", "--settle-s", "0"]) == 0
    out = capsys.readouterr()
    assert "Unplug the USB adapter" in out.err
    assert out.out.splitlines() == ["serial ports now: /dev/ttyS0, /dev/ttyUSB0, /dev/ttyUSB1",
                                    "the adapter is /dev/ttyUSB1; plug it back in"]
    monkeypatch.setattr(calibrate, "list_ports", lambda: ["/dev/ttyUSB0"])
    typed(monkeypatch, "\n")
    assert main(["servo", "find-port", "--settle-s", "0"]) == 1
    assert "no port vanished" in capsys.readouterr().out
    typed(monkeypatch, "")                                     # stdin closed before the unplugging
    assert main(["servo", "find-port", "--settle-s", "0"]) == 1
    assert "stopped" in capsys.readouterr().out
    monkeypatch.setattr(calibrate, "list_ports", lambda: [])
    assert main(["servo", "find-port"]) == 1 and "plug the USB adapter in first" in capsys.readouterr().out


@pytest.mark.slow
def test_without_port_every_dynamixel_adapter_is_tried_and_no_other_port(capsys, monkeypatch, tmp_path):
    from polypod.cli import calibrate
    modem = tmp_path / "ttyACM0"                   # a port that is no Dynamixel adapter: never opened
    modem.write_text("")
    os.chmod(modem, 0)                             # (opening it at all would fail loudly)
    with DynamixelEmulator([ax12a(13)]) as a, DynamixelEmulator([ax12a(21), ax12a(13)]) as b:
        monkeypatch.setattr(calibrate, "serial_ports", lambda: [(str(tmp_path / "ttyUSB9"), "FTDI FT232H (ROBOTIS U2D2)"),
                                                                (a.path, "FTDI FT232H (ROBOTIS U2D2)"),
                                                                (b.path, "FTDI FT232R (USB2Dynamixel)"),
                                                                (str(modem), "")])
        assert main(["servo", "ping", "--id", "21"]) == 0
        out = capsys.readouterr()
        assert out.out.strip() == "ID 21 (AX-12A, protocol 1.0, 1000000 bps) answers"
        assert f"(ID 21 answers on {b.path})" in out.err
        assert main(["servo", "ping", "--id", "13"]) == 2
        refused(capsys, f"ID 13 answers at 1000000 bps on {a.path} and on {b.path}", "give --port")
        assert main(["servo", "ping", "--id", "7", "--protocol", "1"]) == 2
        refused(capsys, "ID 7 answers at 1000000 bps on none of", "find-port")
        # and the scan: every port, each listed under its name (the missing device said, not fatal)
        # (a wire answers a ping within 1-2 ms; an emulator on a busy machine can take longer)
        assert main(["calibrate", "scan", "--baud", "1000000", "--protocol", "1", "--max-id", "25",
                     "--timeout-ms", "20"]) == 0
        out = capsys.readouterr()
        text = out.out.split(f"{a.path}:\n")[1]
        mine, theirs = text.split(f"{b.path}:\n")
        assert [line.split()[0] for line in mine.splitlines()[1:]] == ["13"]
        assert [line.split()[0] for line in theirs.splitlines()[1:]] == ["13", "21"]
        assert "ttyUSB9: not scanned" in out.err and "ttyACM0" not in out.out + out.err
    monkeypatch.setattr(calibrate, "serial_ports", lambda: [("/dev/ttyS0", ""), ("/dev/ttyACM0", "")])
    assert main(["servo", "info", "--id", "1"]) == 2
    refused(capsys, "no Dynamixel USB adapter found (serial ports that are none: /dev/ttyS0, /dev/ttyACM0, not opened")
    monkeypatch.setattr(calibrate, "serial_ports", lambda: [])
    assert main(["calibrate", "scan"]) == 2 and "no Dynamixel USB adapter found: plug" in capsys.readouterr().err


def test_the_known_adapters_by_usb_id(monkeypatch):
    from types import SimpleNamespace
    from serial.tools import list_ports as lp
    from polypod.cli import calibrate
    ports = [SimpleNamespace(device="/dev/ttyUSB0", vid=0x0403, pid=0x6014), SimpleNamespace(device="/dev/ttyACM0",
             vid=0x1546, pid=0x01A8), SimpleNamespace(device="/dev/ttyS0", vid=None, pid=None),
             SimpleNamespace(device="/dev/ttyACM1", vid=0x2F5D, pid=0x2202)]
    monkeypatch.setattr(lp, "comports", lambda: ports)        # a U2D2, a u-blox GPS, a UART, an OpenRB-150
    assert calibrate.serial_ports() == [("/dev/ttyACM0", ""), ("/dev/ttyACM1", "ROBOTIS (OpenRB, OpenCR, U2D2 PHB)"),
                                        ("/dev/ttyS0", ""), ("/dev/ttyUSB0", "FTDI FT232H (ROBOTIS U2D2)")]


@pytest.mark.slow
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
    typed(monkeypatch, "n\n")
    assert servo(bus, "factory-reset", "--id", "13") == 1
    assert ax.table[5] == 7 and bus.count("reset") == 0 and "nothing changed" in capsys.readouterr().out
    typed(monkeypatch, "y\n")
    assert servo(bus, "factory-reset", "--id", "13") == 0
    assert (ax.id, ax.baud, ax.table[5]) == (13, 1_000_000, 250)          # factory return delay, ID and baud kept
    assert servo(bus, "factory-reset", "--id", "12", "--yes") == 0
    assert (xl.id, xl.baud, xl.table[9]) == (12, 1_000_000, 250)
    capsys.readouterr()
    # --all on a bus of three: ID 1 for every servo so reset; refused unless forced
    assert servo(bus, "factory-reset", "--id", "12", "--yes", "--all") == 2
    refused(capsys, "2 other servos answer", "(ID 11, 13)", "ID 1 at 57600 bps", "alone on the bus", "--force")
    assert bus.count("reset") == 2 and xl.id == 12
    assert servo(bus, "factory-reset", "--id", "12", "--yes", "--all", "--force") == 0
    assert (xl.id, xl.baud) == (1, 57_600)                    # the XL430's factory ID and baud


@pytest.mark.slow
@pytest.mark.parametrize("shared_id", ["wired_and", "interleave"])
def test_a_reset_that_would_land_on_a_taken_id_1_is_refused(capsys, shared_id):
    # one servo at ID 1, then two (the aftermath of two --all resets): never "ID 1 is free"
    for twins in ([ax12a(1)], [ax12a(1), ax12a(1)]):
        with DynamixelEmulator([*twins, ax12a(43)], shared_id=shared_id) as emu:
            assert main(["servo", "factory-reset", "--id", "43", "--yes", "--port", emu.path]) == 2
            refused(capsys, "already answers as ID 1")
            assert main(["servo", "factory-reset", "--id", "43", "--all", "--force", "--yes", "--port", emu.path]) == 2
            refused(capsys, "already answers as ID 1")
            assert emu.count("reset") == 0


def test_a_baud_code_out_of_polypods_reach_is_refused(bus, capsys):
    """AX-12A code 9 is 200 kbps: the servo can, dynamixel-sdk cannot open a port at it,
    so a servo moved there could not be reached again (hostile input 8)."""
    assert servo(bus, "write", "baud_rate", "9", "--id", "13", "--yes") == 2
    err = capsys.readouterr().err
    assert "baud_rate code 9 (200000 bps) is not one dynamixel-sdk can talk at" in err and "out of polypod's reach" in err
    assert bus.servo(13).table[4] == 1                        # still 1 Mbps


def test_the_sdks_baud_rates_are_what_polypod_says():
    from dynamixel_sdk import PortHandler
    from polypod.hal.dynamixel_port import SDK_BAUDS
    port = PortHandler("/dev/null")
    rates = {9_600, 19_200, 38_400, 57_600, 115_200, 200_000, 230_400, 250_000, 400_000, 460_800, 500_000, 576_000,
             921_600, 1_000_000, 1_152_000, 1_500_000, 2_000_000, 2_500_000, 3_000_000, 3_500_000, 4_000_000, 4_500_000}
    assert {b for b in rates if port.getCFlagBaud(b) > 0} == SDK_BAUDS


@pytest.mark.slow
def test_info_dump_and_read_as_json(bus, capsys):
    import json
    bus.servo(13).hardware_error = 0x20                       # overload
    assert servo(bus, "info", "--id", "13", "--json") == 1
    info = json.loads(capsys.readouterr().out)
    assert (info["id"], info["model"], info["protocol"], info["baud_bps"]) == (13, "AX-12A", 1, 1_000_000)
    assert info["present_ticks"] == 512 and info["present_deg"] == 0.0 and info["torque_on"] is False
    assert info["voltage_v"] == 12.0 and info["errors"] == ["overload"] and info["limits_ticks"] == [0, 1023]
    assert servo(bus, "dump", "--id", "11", "--json") == 0
    dump = json.loads(capsys.readouterr().out)
    rows = {r["item"]: r for r in dump["items"]}
    assert rows["operating_mode"] == {"addr": 11, "item": "operating_mode", "area": "EEPROM", "access": "RW",
                                      "raw": 3, "value": 3, "meaning": "position", "factory": 3}
    assert servo(bus, "read", "present_voltage", "--id", "13", "--json") == 0
    assert json.loads(capsys.readouterr().out) == {"id": 13, "item": "present_voltage", "addr": 42, "value": 120,
                                                   "shown": "120 (12 V)"}
