"""Faults end in a named safe stop (exit 3), whatever raises: the serial adapter pulled
out mid-run (the emulator closes the pty's master side), the I2C bus gone, telemetry
that cannot be written; a stop request is honoured in every phase."""
import json
import threading
import time

import pytest

from polypod import boards
from polypod.emulators import board_file
from polypod.emulators.dynamixel_emulator import DynamixelEmulator, servos_for_board
from polypod.emulators.mpr121_model import MPR121Model, install
from polypod.firmware.telemetry import read_telemetry

SHORT = ["gait.period_s=1", "loop.rate_hz=50", "loop.ramp_s=0.2", "loop.stop_ramp_s=0.2"]


@pytest.fixture
def robot(tmp_path, monkeypatch):
    chip = MPR121Model(0x5A)
    buses = install(monkeypatch, {0x5A: chip})
    for e in range(12):
        chip.set_filtered(e, 20 if e % 2 else 240)
    with DynamixelEmulator(servos_for_board(boards.load_board("centipede12"))) as emu:
        path = board_file(tmp_path, emu.path, edit=lambda t: t.replace("latency_ms = 1.0", "latency_ms = 5.0"))
        yield emu, buses, path


def when_walking(emu, action, sync_writes=30):
    """Run `action` once the loop has sent `sync_writes` goal frames (past the ramp-in)."""
    def watch():
        t_end = time.monotonic() + 20
        while emu.transactions["sync_write"] < sync_writes and time.monotonic() < t_end:
            time.sleep(0.002)
        action()
    threading.Thread(target=watch, daemon=True).start()


def run_hardware(path, tmp_path, capsys, cycles="4"):
    from polypod.cli import main
    tele = tmp_path / "run.jsonl"
    argv = ["run", "--hardware", "--board", str(path), "--cycles", cycles, "--controller", "open:10",
            "--telemetry", str(tele)]
    for s in SHORT:
        argv += ["--set", s]
    code = main(argv)
    out = capsys.readouterr()
    return code, out, read_telemetry(str(tele))


@pytest.mark.parametrize("kind", ["read", "sync_write"])
def test_the_usb_adapter_pulled_out_mid_run_is_a_fault_naming_the_device(robot, tmp_path, capsys, kind):
    emu, _, path = robot
    # a read: the SDK meets EIO flushing or reading the port (termios.error, SerialException);
    # a sync write: the write itself fails
    when_walking(emu, lambda: emu.unplug_at(kind, 1))
    code, out, (_, cycles, summary) = run_hardware(path, tmp_path, capsys)
    assert emu.unplugged.is_set()
    assert code == 3, out.err
    assert "Traceback" not in out.err and "stopping (fault)" in out.out and "torque off" in out.out
    assert summary["exit_code"] == 3 and summary["stop_reason"].startswith("fault: ")
    assert emu.path in summary["stop_reason"] and len(cycles) < 4
    fault = [line for line in out.err.splitlines() if "safe stop" in line]
    assert len(fault) == 1 and emu.path in fault[0]


def test_the_i2c_bus_gone_mid_run_is_a_fault_naming_the_bus(robot, tmp_path, capsys):
    emu, buses, path = robot

    def remove():
        buses[0].removed = True       # ENODEV on every transfer: not one chip's NACK
    when_walking(emu, remove)
    code, out, (_, cycles, summary) = run_hardware(path, tmp_path, capsys)
    assert code == 3, out.err
    assert "/dev/i2c-1" in summary["stop_reason"] and "Traceback" not in out.err
    emu.drain()
    assert not any(s.torque_on for s in emu.servos)          # the servo bus still worked: torque off
    assert summary["final_goal_deg"] == [0.0] * 24           # ramped to neutral first
