"""`polypod calibrate` against the Dynamixel emulator (a real pty, the real SDK) and
the MPR121 model standing in for smbus2.SMBus. Every step is driven through its
argparse handler, stdin fed as a user would type."""
from __future__ import annotations

import argparse
import math
import json
import os
import sys

import pytest

from polypod import boards
from polypod.emulators import board_file, emulator_board_file
from polypod.emulators.dynamixel_emulator import DynamixelEmulator, ax12a, servos_for_board, two_xl430
from polypod.emulators.mpr121_model import MPR121Model, install
from polypod.cli import calibrate as calibrate_cmd
from polypod.cli.calibrate import CalibrationError
from polypod.boards.files import write_atomic

AX_TPD, XL_TPD = 1023 / 300, 4096 / 360   # ticks per degree (e-manual), written here independently


def cli(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(prog="polypod")
    calibrate_cmd.register(parser.add_subparsers(dest="command"))
    args = parser.parse_args(["calibrate", *argv])
    return args.func(args)


class Keyboard:
    """stdin as a user types it: one line per prompt; `before[k]` runs before the
    k-th line is handed over (the user moving the robot); KeyboardInterrupt stands
    for Ctrl-C at that prompt."""

    def __init__(self, lines, before=None):
        self.lines, self.before, self.asked = list(lines), before or {}, 0

    def readline(self):
        k, self.asked = self.asked, self.asked + 1
        if k in self.before:
            self.before[k]()
        if k >= len(self.lines):
            return ""
        line = self.lines[k]
        if line is KeyboardInterrupt:
            raise KeyboardInterrupt
        return line + "\n"


@pytest.fixture
def keyboard(monkeypatch):
    def feed(lines, before=None):
        kb = Keyboard(lines, before)
        monkeypatch.setattr(sys, "stdin", kb)
        return kb
    return feed


@pytest.fixture
def b8():
    return boards.load_board("centipede8")


def no_temp_files(folder) -> bool:
    return not [p for p in os.listdir(folder) if p.endswith(".tmp")]


# ---------------------------------------------------------------- scan
@pytest.mark.slow
def test_scan_lists_every_servo_at_every_baud_and_protocol(capsys):
    servos = [ax12a(1, baud=1_000_000), ax12a(3, baud=57_600), *two_xl430(1, 2, baud=57_600),
              two_xl430(2, 4, baud=115_200)[1]]
    with DynamixelEmulator(servos) as emu:
        rc = cli(["scan", "--port", emu.path, "--max-id", "4", "--timeout-ms", "20"])
    out = capsys.readouterr()
    rows = [line.split() for line in out.out.splitlines() if line.strip()[:1].isdigit()]
    table = {(int(r[0]), r[-2], int(r[-1])) for r in rows}
    assert table == {(1, "1.0", 1_000_000), (3, "1.0", 57_600), (1, "2.0", 57_600), (2, "2.0", 57_600),
                     (4, "2.0", 115_200)}
    assert any("AX-12A" in line and line.split()[0] == "3" for line in out.out.splitlines())
    # ID 1 is an AX at 1 Mbps and a 2XL430 axis at 57600: two servos, one ID
    assert rc == 1 and "ID 1 answers as" in out.out and "two servos" in out.out
    assert "57600 bps, protocol 2.0" in out.err  # progress


@pytest.mark.slow
def test_scan_uses_the_2_0_broadcast_ping_for_the_whole_range(capsys):
    with DynamixelEmulator([*two_xl430(31, 200, baud=57_600)]) as emu:
        rc = cli(["scan", "--port", emu.path, "--protocol", "2", "--baud", "57600"])
        # one broadcast ping for the range, one for the second look at the 252 silent IDs; the
        # two servos heard, each pinged twice on its own (no twin behind its reply): 2 x 2
        assert emu.count("broadcast_ping") == 2 and emu.count("ping") == 4
    out = capsys.readouterr().out
    assert rc == 0
    assert {int(line.split()[0]) for line in out.splitlines() if line.strip()[:1].isdigit()} == {31, 200}


def scanned_ids(out: str) -> list[int]:
    return [int(line.split()[0]) for line in out.splitlines() if line.strip()[:1].isdigit()]


@pytest.mark.slow
def test_scan_asks_again_what_did_not_answer(capsys):
    lost = ax12a(5)
    with DynamixelEmulator([ax12a(3), lost]) as emu:
        lost.drop_replies(1)                 # its first reply lost, as on a loaded machine
        rc = cli(["scan", "--port", emu.path, "--baud", "1000000", "--protocol", "1", "--max-id", "8",
                  "--timeout-ms", "10"])                  # (a margin for the emulator on a busy machine)
        emu.drain()                          # the last pings, unanswered, handled too
        pings = [i for _, _, kind, i in emu.log if kind == "ping"]
    out = capsys.readouterr()
    assert rc == 0 and scanned_ids(out.out) == [3, 5]
    # ID 5: the lost ping, then the second look's (and its twin check's); 0..8 but 3: once more each
    assert pings.count(5) == 3 and pings.count(3) == 2 and pings.count(7) == 2
    assert "again: 1000000 bps, protocol 1.0: ID 5" in out.err


@pytest.mark.slow
def test_scan_with_a_board_names_its_servos_not_found(tmp_path, b8, capsys):
    servos = [s for s in servos_for_board(b8) if s.id != 23]
    alone = next(s for s in servos if s.id == 44)            # leg_lift_4, at a baud no other servo has
    alone.baud = 57_600
    with DynamixelEmulator(servos) as emu:
        path = emulator_board_file(tmp_path, emu.path, base="centipede8")
        alone.drop_replies(1)
        # no --port: the board's bus (10 ms a ping: a margin for an emulator on a busy machine)
        rc = cli(["scan", "--board", str(path), "--baud", "1000000", "--baud", "57600", "--max-id", "44",
                  "--timeout-ms", "10"])
    out = capsys.readouterr().out
    assert rc == 1 and sorted(scanned_ids(out)) == sorted(j.id for j in b8.joints if j.id != 23)
    assert f"not found on {emu.path}, of board {path}: leg_yaw_2 (ID 23)" in out


def test_scan_with_nothing_on_the_bus_says_what_to_check(capsys):
    with DynamixelEmulator([ax12a(9, baud=57_600)]) as emu:
        rc = cli(["scan", "--port", emu.path, "--baud", "1000000", "--max-id", "10"])
    assert rc == 1 and "power" in capsys.readouterr().out


def test_scan_of_a_missing_device_is_one_line(capsys, tmp_path):
    assert cli(["scan", "--port", str(tmp_path / "ttyUSB9")]) == 1
    err = capsys.readouterr().err.strip()
    assert "ttyUSB9" in err and "not found" in err and "\n" not in err


# ---------------------------------------------------------------- set-id
@pytest.mark.slow
def test_set_id_renumbers_one_servo_after_confirmation(keyboard, capsys):
    new = ax12a(1, baud=57_600)
    with DynamixelEmulator([new, ax12a(14)]) as emu:
        keyboard(["n"])
        assert cli(["set-id", "--port", emu.path, "--from", "1", "--to", "13"]) == 1
        assert new.id == 1
        keyboard(["y"])
        assert cli(["set-id", "--port", emu.path, "--from", "1", "--to", "13"]) == 0
        assert new.id == 13 and new.baud == 57_600
    assert "ID 1 -> 13" in capsys.readouterr().out


@pytest.mark.slow
def test_set_id_renumbers_a_2xl430_axis_at_its_factory_baud(capsys):
    a, b = two_xl430(1, 2, baud=57_600)
    with DynamixelEmulator([a, b]) as emu:
        assert cli(["set-id", "--port", emu.path, "--from", "2", "--to", "12", "--yes"]) == 0
        assert cli(["set-id", "--port", emu.path, "--from", "1", "--to", "11", "--yes"]) == 0
    assert (a.id, b.id) == (11, 12)


@pytest.mark.slow
def test_set_id_refuses_an_id_another_servo_has(capsys):
    new, old = ax12a(1, baud=57_600), ax12a(13, baud=1_000_000)   # at another baud: still a clash later
    with DynamixelEmulator([new, old]) as emu:
        assert cli(["set-id", "--port", emu.path, "--from", "1", "--to", "13", "--yes"]) == 1
    assert (new.id, old.id) == (1, 13)
    out = capsys.readouterr().out
    assert "ID 13 is already taken" in out and "1000000" in out


@pytest.mark.slow
def test_set_id_refuses_when_two_servos_answer_to_from(capsys):
    ax, xl = ax12a(1, baud=1_000_000), two_xl430(1, 2, baud=57_600)
    with DynamixelEmulator([ax, *xl]) as emu:
        assert cli(["set-id", "--port", emu.path, "--from", "1", "--to", "13", "--yes"]) == 1
    assert ax.id == 1 and xl[0].id == 1
    assert "two servos" in capsys.readouterr().out


@pytest.mark.slow
def test_set_id_of_an_id_nobody_has(capsys):
    with DynamixelEmulator([ax12a(5)]) as emu:
        assert cli(["set-id", "--port", emu.path, "--from", "7", "--to", "13", "--yes"]) == 1
    assert "no servo answers to ID 7" in capsys.readouterr().out


# ---------------------------------------------------------------- setup
def _factory(board, baud=57_600):
    """The board's servos, renumbered but still at a factory baud and factory settings."""
    return servos_for_board(board, baud=baud)


@pytest.mark.slow
def test_setup_moves_every_servo_to_the_board_settings(tmp_path, b8, capsys):
    servos = _factory(b8)
    servos[0].baud = 1_000_000          # one 2XL430 (both axes) already moved, by hand
    servos[1].baud = 1_000_000
    with DynamixelEmulator(servos) as emu:
        path = board_file(tmp_path, emu.path, base="centipede8")
        assert cli(["setup", "--board", str(path), "--yes"]) == 0
    by_id = {s.id: s for s in servos}
    for j in b8.joints:
        s = by_id[j.id]
        assert s.baud == 1_000_000 and s.table[s.t.RETURN_DELAY] == 0 and s.table[s.t.STATUS_RETURN] == 2
        lo = int.from_bytes(s.table[s.t.CW_LIMIT if j.model == "ax12a" else s.t.MIN_POS:][:s.psize], "little")
        hi = int.from_bytes(s.table[s.t.CCW_LIMIT if j.model == "ax12a" else s.t.MAX_POS:][:s.psize], "little")
        tpd, centre = (AX_TPD, 512) if j.model == "ax12a" else (XL_TPD, 2048)
        assert lo == math.floor(centre + math.degrees(j.min_rad) * tpd + 0.5)
        assert hi == math.floor(centre + math.degrees(j.max_rad) * tpd + 0.5)
    assert "16 servos set up at 1000000" in capsys.readouterr().out


@pytest.mark.slow
def test_setup_refuses_a_missing_servo_and_writes_nothing(tmp_path, b8, capsys):
    servos = [s for s in _factory(b8) if s.id != 23]
    with DynamixelEmulator(servos) as emu:
        path = board_file(tmp_path, emu.path, base="centipede8")
        assert cli(["setup", "--board", str(path), "--yes"]) == 1
        assert emu.count("write") == 0
    assert all(s.baud == 57_600 and s.table[s.t.RETURN_DELAY] == 250 for s in servos)
    out = capsys.readouterr().out
    assert "leg_yaw_2 (ID 23" in out and "does not answer" in out


@pytest.mark.slow
def test_setup_refuses_two_servos_with_one_id(tmp_path, b8, capsys):
    servos = _factory(b8) + [ax12a(33, baud=1_000_000)]   # a second ID 33, at the board's baud
    with DynamixelEmulator(servos) as emu:
        path = board_file(tmp_path, emu.path, base="centipede8")
        assert cli(["setup", "--board", str(path), "--yes"]) == 1
        assert emu.count("write") == 0
    out = capsys.readouterr().out
    assert "ID 33 (leg_yaw_3) answers as" in out and "two servos have one ID" in out


@pytest.mark.slow
def test_setup_names_the_way_back_for_a_servo_at_status_return_level_0(tmp_path, b8, capsys):
    servos = _factory(b8, baud=1_000_000)
    silent = next(s for s in servos if s.id == 23)
    silent.table[16] = 0                     # answers bare pings only: the SDK's 1.0 ping reads too
    with DynamixelEmulator(servos) as emu:
        path = board_file(tmp_path, emu.path, base="centipede8")
        assert cli(["setup", "--board", str(path), "--yes"]) == 1
        assert emu.count("write") == 0
    out = capsys.readouterr().out
    assert "leg_yaw_2: ID 23 answers Protocol 1.0 pings but no reads (status return level 0)" in out
    assert f"polypod servo write status_return_level 2 --id 23 --yes --port {emu.path}" in out


@pytest.mark.slow
def test_setup_stopped_half_way_finishes_when_run_again(tmp_path, b8, monkeypatch):
    """Ctrl-C after some servos took the new baud: a second run finds them at both rates."""
    AX_BAUD = 4                        # the AX-12A's baud rate register (e-manual), written here independently
    from polypod.hal.dynamixel_port import DxlPort
    servos = _factory(b8)
    real, baud_writes = DxlPort.write, []

    def ctrl_c_at_the_fifth_baud_write(self, dxl_id, protocol, addr, size, value, retries=0):
        if addr == AX_BAUD and protocol == 1:
            baud_writes.append(dxl_id)
            if len(baud_writes) == 5:
                raise KeyboardInterrupt
        return real(self, dxl_id, protocol, addr, size, value, retries)

    with DynamixelEmulator(servos) as emu:
        path = board_file(tmp_path, emu.path, base="centipede8")
        monkeypatch.setattr(DxlPort, "write", ctrl_c_at_the_fifth_baud_write)
        with pytest.raises(KeyboardInterrupt):
            cli(["setup", "--board", str(path), "--yes"])
        monkeypatch.setattr(DxlPort, "write", real)
        assert {s.baud for s in servos} == {57_600, 1_000_000}   # stopped half way
        assert cli(["setup", "--board", str(path), "--yes"]) == 0
    assert all(s.baud == 1_000_000 and s.table[s.t.RETURN_DELAY] == 0 for s in servos)


# ---------------------------------------------------------------- zero
def _cal_text(offsets=None, thresholds=None):
    return boards.format_calibration(offsets or {}, thresholds or {}, {"board": "centipede8"})


def hold(servo, ticks: int) -> None:
    """The servo at `ticks`, torque on, its goal there too (so it stays)."""
    servo.table[servo.t.GOAL:servo.t.GOAL + servo.psize] = ticks.to_bytes(servo.psize, "little")
    servo.present_ticks = ticks
    servo.table[servo.t.TORQUE_ENABLE] = 1


def test_zero_records_each_joints_offset(tmp_path, b8, keyboard, capsys):
    servos = servos_for_board(b8)
    by_id = {s.id: s for s in servos}
    shift_deg = {j.name: (k % 7 - 3) * 2.5 for k, j in enumerate(b8.joints)}   # -7.5 .. +7.5 deg
    flip = lambda text: text.replace('id = 23\norientation = 1', 'id = 23\norientation = -1')
    with DynamixelEmulator(servos) as emu:
        path = emulator_board_file(tmp_path, emu.path, base="centipede8", edit=flip,
                          calibration=_cal_text(thresholds={"L1": 77}))
        for j in b8.joints:   # the user's neutral pose, held with torque on until zero turns it off
            s = by_id[j.id]
            tpd, centre = (AX_TPD, 512) if j.model == "ax12a" else (XL_TPD, 2048)
            hold(s, round(centre + shift_deg[j.name] * tpd))
        kb = keyboard([""])
        assert cli(["zero", "--board", str(path)]) == 0
        assert kb.asked == 1 and not any(s.torque_on for s in servos)
    cal = boards.load_board(str(path))
    for j in cal.joints:
        orientation = -1 if j.name == "leg_yaw_2" else 1
        tpd = AX_TPD if j.model == "ax12a" else XL_TPD
        expect = orientation * round(shift_deg[j.name] * tpd) / tpd   # the servo's reading, in joint degrees
        assert math.degrees(j.offset_rad) == pytest.approx(expect, abs=1e-3), j.name
    assert cal.legs[0].threshold_counts == 77   # the other step's results are kept
    assert "zeroed" in open(cal.calibration_path).read()


def test_zero_refuses_a_joint_far_from_centre(tmp_path, b8, capsys):
    servos = servos_for_board(b8)
    with DynamixelEmulator(servos) as emu:
        path = emulator_board_file(tmp_path, emu.path, base="centipede8", calibration=_cal_text({"leg_yaw_1": 2.0}))
        before = open(boards.calibration_path_for(path)).read()
        emu.servo(43).present_ticks = 512 + 150       # 150 ticks = 44.0 deg
        assert cli(["zero", "--board", str(path), "--yes"]) == 1
    assert open(boards.calibration_path_for(path)).read() == before
    out = capsys.readouterr().out
    assert "leg_yaw_4 (ID 43) is +44.0 deg" in out and "nothing written" in out


def test_zero_with_a_missing_servo_writes_nothing(tmp_path, b8, capsys):
    servos = [s for s in servos_for_board(b8) if s.id != 34]
    with DynamixelEmulator(servos) as emu:
        path = emulator_board_file(tmp_path, emu.path, base="centipede8")
        assert cli(["zero", "--board", str(path), "--yes"]) == 1
    assert not boards.calibration_path_for(path).exists()
    assert "leg_lift_3 (ID 34)" in capsys.readouterr().out


def test_zero_stopped_at_the_prompt_keeps_the_old_file(tmp_path, b8, keyboard):
    with DynamixelEmulator(servos_for_board(b8)) as emu:
        path = emulator_board_file(tmp_path, emu.path, base="centipede8", calibration=_cal_text({"leg_yaw_1": 2.0}))
        before = boards.calibration_path_for(path).read_bytes()
        keyboard([KeyboardInterrupt])
        with pytest.raises(KeyboardInterrupt):
            cli(["zero", "--board", str(path)])
        keyboard([])   # end of input: the user never confirmed the pose
        assert cli(["zero", "--board", str(path)]) == 1
    assert boards.calibration_path_for(path).read_bytes() == before


def test_zero_when_the_replace_fails_keeps_the_old_file(tmp_path, b8, monkeypatch):
    with DynamixelEmulator(servos_for_board(b8)) as emu:
        path = emulator_board_file(tmp_path, emu.path, base="centipede8", calibration=_cal_text({"leg_yaw_1": 2.0}))
        before = boards.calibration_path_for(path).read_bytes()
        emu.servo(13).present_ticks = 512 + 30

        def broken_replace(src, dst):
            raise OSError(28, "No space left on device")
        monkeypatch.setattr(os, "replace", broken_replace)
        with pytest.raises(boards.BoardError) as e:
            cli(["zero", "--board", str(path), "--yes"])
    assert boards.calibration_path_for(path).read_bytes() == before
    assert no_temp_files(tmp_path)
    msg = str(e.value)
    assert "hw.calibration.toml" in msg and "No space left" in msg and "old file is unchanged" in msg
    assert "\n" not in msg


def test_write_atomic_interrupted_mid_write_leaves_the_old_file(tmp_path, monkeypatch):
    target = tmp_path / "x.calibration.toml"
    target.write_text("old\n")
    target.chmod(0o640)

    def ctrl_c(fd):
        raise KeyboardInterrupt
    monkeypatch.setattr(os, "fsync", ctrl_c)
    with pytest.raises(KeyboardInterrupt):
        write_atomic(target, "new\n")
    assert target.read_text() == "old\n" and no_temp_files(tmp_path)
    monkeypatch.undo()
    write_atomic(target, "new\n")
    assert target.read_text() == "new\n" and (target.stat().st_mode & 0o777) == 0o640 and no_temp_files(tmp_path)


# ---------------------------------------------------------------- contacts
@pytest.fixture
def toes(monkeypatch, tmp_path):
    """One MPR121 at 0x5A behind smbus2.SMBus; bus 1 exists."""
    chip = MPR121Model(0x5A)
    install(monkeypatch, {0x5A: chip}, bus=1)
    return chip


def _set(chip, board, counts: dict[str, int]):
    for leg in board.legs:
        chip.set_filtered(leg.electrode, counts[leg.name])


def test_contacts_thresholds_from_lifted_and_standing(tmp_path, b8, toes, keyboard, capsys):
    lifted = {leg.name: 210 + 5 * k for k, leg in enumerate(b8.legs)}
    standing = {leg.name: 2 + k for k, leg in enumerate(b8.legs)}
    path = board_file(tmp_path, "/dev/null", base="centipede8", calibration=_cal_text({"leg_yaw_1": 2.0}))
    kb = keyboard(["", ""], before={0: lambda: _set(toes, b8, lifted), 1: lambda: _set(toes, b8, standing)})
    assert cli(["contacts", "--board", str(path), "--samples", "5"]) == 0
    assert kb.asked == 2
    cal = boards.load_board(str(path))
    for leg in cal.legs:
        gap = lifted[leg.name] - standing[leg.name]
        assert leg.threshold_counts == round(standing[leg.name] + gap / 4), leg.name
        assert standing[leg.name] < leg.threshold_counts < lifted[leg.name]
    assert math.degrees(cal.joint("leg_yaw_1").offset_rad) == pytest.approx(2.0)   # zero's result kept


def test_contacts_refuses_an_electrode_that_does_not_separate(tmp_path, b8, toes, keyboard, capsys):
    lifted = {leg.name: 230 for leg in b8.legs}
    standing = {leg.name: 3 for leg in b8.legs}
    lifted["R2"], standing["R2"] = 120, 110            # a broken toe wire: both states alike
    path = board_file(tmp_path, "/dev/null", base="centipede8", calibration=_cal_text(thresholds={"R2": 60}))
    before = boards.calibration_path_for(path).read_bytes()
    keyboard(["", ""], before={0: lambda: _set(toes, b8, lifted), 1: lambda: _set(toes, b8, standing)})
    assert cli(["contacts", "--board", str(path), "--samples", "3"]) == 1
    out = capsys.readouterr().out
    assert "R2 (chip a, electrode 5)" in out and "do not separate" in out and "nothing written" in out
    assert "L1" not in out
    assert boards.calibration_path_for(path).read_bytes() == before


def test_contacts_stopped_between_the_two_states_keeps_the_old_file(tmp_path, b8, toes, keyboard):
    path = board_file(tmp_path, "/dev/null", base="centipede8", calibration=_cal_text(thresholds={"L1": 60}))
    before = boards.calibration_path_for(path).read_bytes()
    keyboard(["", KeyboardInterrupt], before={0: lambda: _set(toes, b8, {leg.name: 230 for leg in b8.legs})})
    with pytest.raises(KeyboardInterrupt):
        cli(["contacts", "--board", str(path), "--samples", "3"])
    assert boards.calibration_path_for(path).read_bytes() == before and no_temp_files(tmp_path)


def test_contacts_with_a_missing_chip_is_one_line(tmp_path, toes, capsys):
    toes.unplugged = True
    path = board_file(tmp_path, "/dev/null", base="centipede8")
    assert cli(["contacts", "--board", str(path)]) == 1
    err = capsys.readouterr().err.strip()
    assert "MPR121 a" in err and "0x5A" in err and "\n" not in err
    assert not boards.calibration_path_for(path).exists()


def test_contacts_cannot_be_answered_by_yes(tmp_path, toes):
    path = board_file(tmp_path, "/dev/null", base="centipede8")
    with pytest.raises(CalibrationError, match="without --yes"):
        cli(["contacts", "--board", str(path), "--yes"])


# ---------------------------------------------------------------- check
def test_check_once_shows_angles_contacts_and_health_and_writes_nothing(tmp_path, b8, toes, capsys):
    servos = servos_for_board(b8)
    with DynamixelEmulator(servos) as emu:
        path = emulator_board_file(tmp_path, emu.path, base="centipede8", calibration=_cal_text({"leg_yaw_1": 3.0}))
        emu.servo(13).present_ticks = 512 + round(10 * AX_TPD)     # leg_yaw_1 at 10 - 3 = +7 deg
        emu.servo(21).present_ticks = 2048 - round(20 * XL_TPD)    # body_yaw_2 at -20 deg
        _set(toes, b8, {leg.name: 3 if leg.name == "R3" else 230 for leg in b8.legs})
        assert cli(["check", "--board", str(path), "--once"]) == 0
        first = capsys.readouterr().out
        emu.servo(44).silent = True
        emu.servo(31).table[146] = 75  # temperature register
        assert cli(["check", "--board", str(path), "--once"]) == 1
        second = capsys.readouterr().out
        assert emu.count("write") == 0 and emu.count("sync_write") == 0
    rows = {line.split()[0]: line.split() for line in first.splitlines() if line.split()}
    assert rows["leg_yaw_1"][2] == "+7.0" and rows["body_yaw_2"][2] == "-20.0"
    assert rows["leg_yaw_1"][-1] == "ok" and rows["leg_yaw_1"][3] == "12.0V"
    assert rows["R3"][-1] == "CONTACT" and rows["L1"][-1] == "-"
    rows = {line.split()[0]: line for line in second.splitlines() if line.split()}
    assert "no reply" in rows["leg_lift_4"] and "75C" in rows["body_yaw_3"]


@pytest.mark.slow
def test_scan_json_lists_the_servos_the_duplicates_and_the_missing(tmp_path, b8, capsys):
    servos = [s for s in servos_for_board(b8) if s.id != 23]
    with DynamixelEmulator(servos + [ax12a(44, baud=57_600)]) as emu:     # a second ID 44, at another baud
        path = emulator_board_file(tmp_path, emu.path, base="centipede8")
        rc = cli(["scan", "--board", str(path), "--baud", "1000000", "--baud", "57600", "--max-id", "44",
                  "--timeout-ms", "10", "--json"])
    out = capsys.readouterr().out
    got = json.loads(out)                                   # one JSON object, nothing else on stdout
    assert rc == 1 and got["ok"] is False and len(got["ports"]) == 1
    port = got["ports"][0]
    assert port["device"] == emu.path and port["not_a_bus"] is None
    assert port["missing"] == [{"joint": "leg_yaw_2", "id": 23}] and port["duplicate_ids"] == [44]
    assert {"id": 44, "model": "AX-12A (model 12)", "protocol": 1, "baud": 57_600} in port["servos"]
    assert sorted({s["id"] for s in port["servos"]}) == sorted(j.id for j in b8.joints if j.id != 23)
