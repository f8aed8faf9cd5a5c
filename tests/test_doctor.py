"""`polypod doctor` against the Dynamixel emulator, the MPR121 model and a small
sysfs tree (the USB latency timer), each problem seen with its fix."""
from __future__ import annotations

import argparse

import pytest

from polypod import boards
from polypod.emulators import board_file
from polypod.emulators.dynamixel_emulator import DynamixelEmulator, servos_for_board
from polypod.emulators.mpr121_model import MPR121Model, install
from polypod.cli import doctor as doctor_cmd


def doctor(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(prog="polypod")
    doctor_cmd.register(parser.add_subparsers(dest="command"))
    args = parser.parse_args(["doctor", *argv])
    return args.func(args)


class Robot:
    """A robot on the bench: servos behind /dev/ttyUSB0 (a link to the emulator's
    pty), its FTDI latency timer in sysfs, an I2C bus with one MPR121."""

    def __init__(self, tmp_path, monkeypatch, emu, latency_ms=1, calibration=True, edit=None):
        self.tmp = tmp_path
        self.board8 = boards.load_board("centipede8")
        dev = tmp_path / "dev"
        dev.mkdir()
        self.device = dev / "ttyUSB0"
        self.device.symlink_to(emu.path)
        self.sysfs = tmp_path / "sys"
        timer = self.sysfs / "bus/usb-serial/devices/ttyUSB0/latency_timer"
        timer.parent.mkdir(parents=True)
        timer.write_text(f"{latency_ms}\n")
        self.i2c = dev / "i2c-1"
        self.i2c.write_text("")
        self.chip = MPR121Model(0x5A)
        install(monkeypatch, {0x5A: self.chip}, bus=str(self.i2c))
        cal = None
        if calibration:
            cal = boards.format_calibration({j.name: 0.0 for j in self.board8.joints},
                                            {leg.name: 50 for leg in self.board8.legs}, {"board": "centipede8"})

        def edits(text):
            text = text.replace("i2c_bus = 1 ", f'i2c_bus = "{self.i2c}" ')
            return edit(text) if edit else text
        self.path = board_file(tmp_path, str(self.device), base="centipede8", calibration=cal, edit=edits)

    def doctor(self, *extra) -> int:
        return doctor(["--board", str(self.path), "--sysfs-root", str(self.sysfs), *extra])


def findings(out: str) -> list[tuple[str, str, str]]:
    """(level, what, fix) from doctor's output."""
    rows = []
    for line in out.splitlines():
        if line.startswith("      fix: "):
            level, what, _ = rows[-1]
            rows[-1] = (level, what, line[len("      fix: "):])
        elif line.split(" ", 1)[0] in ("ok", "warn", "FAIL"):
            level, what = line.split(None, 1)
            rows.append((level, what, ""))
    return rows


def failing(out: str) -> list[tuple[str, str]]:
    return [(what, fix) for level, what, fix in findings(out) if level == "FAIL"]


def test_a_healthy_robot(tmp_path, monkeypatch, capsys):
    b8 = boards.load_board("centipede8")
    with DynamixelEmulator(servos_for_board(b8)) as emu:
        robot = Robot(tmp_path, monkeypatch, emu)
        assert robot.doctor() == 0
    out = capsys.readouterr().out
    assert failing(out) == [] and out.strip().endswith("ready to walk")
    whats = " | ".join(what for _, what, _ in findings(out))
    for expect in ("serial device", "latency timer 1 ms", "16 of 16 servos answer at 1000000", "MPR121 a at 0x5A",
                   "calibration", "fits the bus budget"):
        assert expect in whats


@pytest.mark.slow
def test_problems_each_with_its_fix(tmp_path, monkeypatch, capsys):
    b8 = boards.load_board("centipede8")
    servos = [s for s in servos_for_board(b8) if s.id != 23]
    for s in servos:
        if s.id == 34:
            s.baud = 57_600                       # never set up: still at a factory baud
        if s.id == 41:
            s.hardware_error = 0x04               # overheating
        if s.id == 14:
            s.table[42] = 88                      # 8.8 V: a flat battery
    with DynamixelEmulator(servos) as emu:
        robot = Robot(tmp_path, monkeypatch, emu, latency_ms=16)
        cal = boards.calibration_path_for(robot.path)
        cal.write_text(boards.format_calibration({j.name: 0.0 for j in b8.joints}, {"L1": 50}, {}))
        robot.chip.unplugged = True
        assert robot.doctor() == 1
    out = capsys.readouterr().out
    problems = failing(out)

    def problem(*words):
        hits = [(w, f) for w, f in problems if all(x in w for x in words)]
        assert len(hits) == 1, (words, problems)
        return hits[0]

    what, fix = problem("latency timer is 16 ms")
    assert "udev rule" in fix and "latency_timer" in fix
    what, fix = problem("leg_yaw_2 (ID 23")
    assert "does not answer" in what and "calibrate scan" in fix
    what, fix = problem("leg_lift_3 (ID 34)")
    assert "57600" in what and "calibrate setup" in fix
    what, fix = problem("body_yaw_4 (ID 41)", "overheat")
    assert "power-cycle" in fix
    what, fix = problem("leg_lift_1 (ID 14)", "8.8 V")
    assert "battery" in fix
    what, fix = problem("MPR121 a at 0x5A", "does not answer")
    assert "ADDR" in fix
    what, fix = problem("no threshold for")
    assert "L2" in what and "L1," not in what and "calibrate contacts" in fix
    assert out.strip().endswith(f"{len(problems)} problems")


def test_no_device_no_i2c_no_calibration_too_fast(tmp_path, monkeypatch, capsys):
    path = board_file(tmp_path, str(tmp_path / "ttyUSB7"), base="centipede8",
                      edit=lambda t: t.replace("i2c_bus = 1 ", f'i2c_bus = "{tmp_path}/i2c-9" '))
    assert doctor(["--board", str(path), "--set", "loop.rate_hz=1000"]) == 1
    problems = failing(capsys.readouterr().out)
    assert len(problems) == 4
    (dev, dev_fix), (i2c, i2c_fix), (cal, cal_fix), (rate, _) = problems
    assert "ttyUSB7 not found" in dev and "buses.dxl.device" in dev_fix
    assert "i2c-9 not found" in i2c and "i2c_arm" in i2c_fix
    assert "no calibration file" in cal and "calibrate zero" in cal_fix
    assert "loop.rate_hz = 1000" in rate and "lower loop.rate_hz" in rate


def test_a_broken_calibration_file_does_not_stop_the_other_checks(tmp_path, monkeypatch, capsys):
    b8 = boards.load_board("centipede8")
    with DynamixelEmulator(servos_for_board(b8)) as emu:
        robot = Robot(tmp_path, monkeypatch, emu)
        cal = boards.calibration_path_for(robot.path)
        cal.write_text(cal.read_text().replace("leg_yaw_3 = 0.000", "leg_yaw_3 = 45.0"))
        assert robot.doctor() == 1
    out = capsys.readouterr().out
    [(what, fix)] = failing(out)
    assert str(cal) in what and "offsets_deg.leg_yaw_3" in what and "calibrate zero" in fix
    assert "16 of 16 servos answer" in out


def test_the_port_held_by_the_service(tmp_path, monkeypatch, capsys):
    from polypod.hal.dynamixel_port import open_port
    b8 = boards.load_board("centipede8")
    with DynamixelEmulator(servos_for_board(b8)) as emu:
        robot = Robot(tmp_path, monkeypatch, emu)
        held = open_port(str(robot.device), 1_000_000, 1.0)   # as the running firmware holds it
        try:
            assert robot.doctor() == 1
        finally:
            held.close()
    [(what, fix)] = failing(capsys.readouterr().out)
    assert "busy" in what and "systemctl stop polypod" in fix


def test_an_unknown_board_is_one_finding(capsys):
    assert doctor(["--board", "no_such_board"]) == 1
    [(what, _)] = failing(capsys.readouterr().out)
    assert "unknown board 'no_such_board'" in what


def test_doctor_says_whether_the_loop_gets_real_time(tmp_path, monkeypatch, board12):
    from polypod.cli import doctor
    from polypod.firmware import realtime
    sysfs = tmp_path / "sys"
    (sysfs / "kernel").mkdir(parents=True)
    (sysfs / "kernel/realtime").write_text("1\n")
    unit = tmp_path / "polypod.service"
    unit.write_text("[Service]\nCPUSchedulingPolicy=fifo\nCPUSchedulingPriority=50\nLimitRTPRIO=50\n"
                    "LimitMEMLOCK=infinity\n")
    monkeypatch.setattr(realtime, "permitted", lambda prio: (False, False, "RLIMIT_RTPRIO 0, RLIMIT_MEMLOCK 8388608"))
    found = doctor.realtime_findings(board12, str(sysfs), str(unit))
    assert [(f.level, f.what.split(":")[0] if f.what.startswith("kernel") else f.what[:28]) for f in found] == [
        ("ok", "kernel"), ("ok", "polypod.service grants SCHED"), ("warn", "from this shell run --hardwa")]
    assert "normal scheduling, memory not locked (RLIMIT_RTPRIO 0" in found[2].what
    (sysfs / "kernel/realtime").write_text("0\n")
    unit.write_text("[Service]\nRestrictRealtime=yes\n")          # a unit from before: grants nothing
    found = doctor.realtime_findings(board12, str(sysfs), str(unit))
    assert found[0].level == "warn" and "not PREEMPT_RT" in found[0].what
    assert found[1].level == "warn" and "does not grant SCHED_FIFO priority 50" in found[1].what
    assert "service install" in found[1].fix


def test_doctor_finds_the_running_loops_and_their_memory(tmp_path):
    from polypod.cli.doctor import memory_findings
    proc = tmp_path / "proc"
    for pid, argv, status in [
            (101, [".venv/bin/polypod", "run", "--hardware"], "VmLck:\t   30720 kB\nVmRSS:\t   31744 kB\n"),
            (102, ["/usr/bin/python3", "-m", "polypod", "--quiet", "run"], "VmRSS:\t  2048 kB\n"),
            (103, ["/usr/bin/python3", "-m", "polypod", "doctor"], "VmRSS:\t  1024 kB\n"),
            (104, ["/usr/bin/vim", "run"], "VmRSS:\t  1024 kB\n")]:
        (proc / str(pid)).mkdir(parents=True)
        (proc / str(pid) / "cmdline").write_bytes(b"\0".join(a.encode() for a in argv) + b"\0")
        (proc / str(pid) / "status").write_text("Name:\tpython3\n" + status)
    (proc / "self").mkdir()
    lines = [f.what for f in memory_findings(str(proc))]
    assert lines == ["polypod run (process 101): resident 31 MiB, locked 30 MiB",
                     "polypod run (process 102): resident 2 MiB, locked 0 MiB"]
    (proc / "101" / "cmdline").write_bytes(b"")
    (proc / "102" / "cmdline").write_bytes(b"")
    assert [f.what for f in memory_findings(str(proc))] == [
        "no polypod run on this machine now (while one walks, its memory shows here)"]


def test_doctor_shows_a_real_runs_memory(cli_env):
    import subprocess
    import sys
    import time

    from polypod.cli.doctor import memory_findings
    walk = subprocess.Popen([sys.executable, "-m", "polypod", "run", "--cycles", "0", "--realtime", "--live-socket",
                             "off"], env=cli_env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline:
            found = [f.what for f in memory_findings() if f"process {walk.pid})" in f.what]
            resident = int(found[0].split("resident ")[1].split(" MiB")[0]) if found else 0
            if resident >= 10:          # the interpreter and the firmware's modules loaded
                break
            time.sleep(0.2)
        assert found and found[0].startswith(f"polypod run (process {walk.pid}): resident ")
        assert 10 <= resident <= 500
    finally:
        walk.terminate()
        walk.wait(timeout=60)
