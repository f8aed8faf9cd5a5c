"""The whole firmware loop on the real backends: the real dynamixel-sdk over a pty to
the servo emulator, the MPR121 driver over the smbus2 call surface to the register
model, the real clock, a short gait (1 s period, 50 Hz) so several cycles run in seconds.
"""
import json
import logging
import math

import pytest

from polypod import boards
from polypod.firmware.controllers import make_controller
from polypod.firmware.gait import Gait
from polypod.firmware.runtime import Firmware
from polypod.firmware.telemetry import Telemetry
from polypod.hal.robot import HardwareHal
from polypod.emulators import board_file
from polypod.emulators.dynamixel_emulator import DynamixelEmulator, servos_for_board
from polypod.emulators.mpr121_model import MPR121Model, install

# the board's 60 deg lift: the emulated AX-12A crosses 120 deg in 0.34 s of each 0.5 s
# half cycle, which the tracking monitor expects of a servo at its no-load speed
SHORT = ["gait.period_s=1", "loop.rate_hz=50", "loop.ramp_s=0.2", "loop.stop_ramp_s=0.2"]
CALIBRATION = "[offsets_deg]\nbody_yaw_2 = 2.5\nleg_yaw_4 = -4.0\n[thresholds_counts]\nL1 = 60\n"
# The reply allowance for the emulator (a Python thread on a shared machine); the
# budget counts it per reply, and 5 ms still lets 50 Hz through (polypod budget).
LATENCY_MS = 5.0
RAMP_STEPS = 10            # ceil(0.2 s x 50 Hz), in and out
TICKS_PER_DEG = {"ax12a": 1023 / 300, "xl430": 4096 / 360, "2xl430": 4096 / 360}
CENTRE = {"ax12a": 512, "xl430": 2048, "2xl430": 2048}


LOG = logging.getLogger("tests.hardware_run")   # not the CLI's "polypod" logger and its streams


def flip(text):
    """leg_lift_2 mounted the other way round (orientation -1)."""
    return text.replace('[joints.leg_lift_2]\nmodel = "ax12a"\nbus = "dxl"\nid = 24\norientation = 1',
                        '[joints.leg_lift_2]\nmodel = "ax12a"\nbus = "dxl"\nid = 24\norientation = -1')


def expected_ticks(board, angles_rad):
    """By the issue's formula, written here independently of hal/dynamixel.py."""
    out = []
    for j, a in zip(board.joints, angles_rad):
        a = min(j.max_rad, max(j.min_rad, a))
        deg = math.degrees(a + j.offset_rad)
        out.append(CENTRE[j.model] + j.orientation * deg * TICKS_PER_DEG[j.model])
    return out


@pytest.fixture
def robot(tmp_path, monkeypatch):
    b12 = boards.load_board("centipede12")
    chip = MPR121Model(0x5A)
    install(monkeypatch, {0x5A: chip})
    for e in range(12):
        chip.set_filtered(e, 20 if e % 2 else 240)
    with DynamixelEmulator(servos_for_board(b12)) as emu:
        path = board_file(tmp_path, emu.path, calibration=CALIBRATION,
                          edit=lambda t: flip(t.replace("latency_ms = 1.0", f"latency_ms = {LATENCY_MS}")))
        yield emu, chip, path


def walking_writes(emu, board, a_v_rad):
    """Match each recorded sync write against the gait at tick k's time k T; returns the ks."""
    gait = Gait(board)
    dt = board.loop.period_s
    servos = [emu.servo(j.id, 1 if j.model == "ax12a" else 2) for j in board.joints]
    n = len(servos[0].goal_history)
    assert all(len(s.goal_history) == n for s in servos)
    frames = [[s.goal_history[i][1] for s in servos] for i in range(n)]
    ks, k = [], -1
    for frame in frames[1 + RAMP_STEPS:n - RAMP_STEPS]:     # after activate + ramp in, before the stop ramp
        for cand in range(k + 1, k + 12):                   # the loop may skip periods, never go back
            want = expected_ticks(board, gait.targets(cand * dt, a_v_rad)[0])
            if all(abs(f - w) <= 0.5 + 1e-6 for f, w in zip(frame, want)):
                k = cand
                break
        else:
            raise AssertionError(f"sync write after tick {k} matches no gait tick: {frame}")
        ks.append(k)
    return ks


@pytest.mark.slow
def test_polypod_run_hardware_walks_the_gait_on_the_emulator(robot, tmp_path, capsys):
    from polypod.cli import main
    emu, chip, path = robot
    tele, rec = tmp_path / "run.jsonl", tmp_path / "run.mcap"
    argv = ["run", "--hardware", "--board", str(path), "--cycles", "3", "--controller", "open:20",
            "--telemetry", str(tele), "--record", str(rec)]
    for s in SHORT:
        argv += ["--set", s]
    assert main(argv) == 0, capsys.readouterr().err
    board = boards.load_board(str(path), SHORT)
    ks = walking_writes(emu, board, math.radians(20.0))
    assert ks[0] == 0 and ks[-1] >= 3 * 50 - 2             # three 1 s cycles at 50 Hz, from t = 0
    assert len(ks) == len(set(ks))
    # the servos end at the neutral pose, torque off
    emu.drain()
    assert not any(s.torque_on for s in emu.servos)
    assert emu.servo(21).goal_ticks == round(2048 + 2.5 * 4096 / 360)      # body_yaw_2 neutral, offset 2.5 deg
    assert emu.transactions["write"] >= 24 and emu.transactions["sync_write"] >= 2 * len(ks)
    lines = [json.loads(line) for line in tele.read_text().splitlines()]
    cycles = [r for r in lines if r["type"] == "cycle"]
    assert len(cycles) == 3
    h = cycles[-1]["health"]
    assert h["servos"]["leg_yaw_1"]["voltage_v"] == 12.0 and h["counts_by_electrode"]["a"]["1"] == 20
    assert cycles[-1]["counts"]["L1"] == [240, 240] and cycles[-1]["counts"]["L2"] == [20, 20]

    # the recording's diagnostics, about once a second, read by a decoder not ours: every
    # servo (its ID, the voltage the emulator reports), the chip, the buses' counters
    from mcap.reader import make_reader
    from mcap_ros1.decoder import DecoderFactory
    with open(rec, "rb") as f:
        arrays = [m for _, _, _, m in make_reader(f, decoder_factories=[DecoderFactory()])
                  .iter_decoded_messages(topics=["/diagnostics"])]
    assert 3 <= len(arrays) <= 5                                   # 3 s and more of walking at 1 Hz
    status = {s.name: s for s in arrays[-1].status}
    assert set(status) == {f"servo {j.name}" for j in board.joints} | {"contact chip a", "buses"}
    yaw = status["servo leg_yaw_1"]
    assert (yaw.level, yaw.message, yaw.hardware_id) == (0, "ok", "dynamixel ID 13")
    assert {v.key: v.value for v in yaw.values}["voltage_v"] == "12.0"
    assert status["contact chip a"].level == 0
    assert int({v.key: v.value for v in status["buses"].values}["transactions"]) > 0
    # and for ROS 2, read back by rosbags as diagnostic_msgs/msg/DiagnosticArray
    from test_record import read_ros2
    assert main(["record", "export", "--ros2", str(rec)]) == 0
    kind, arrays2 = read_ros2(tmp_path / "run.ros2.mcap")["/diagnostics"]
    assert kind == "diagnostic_msgs/msg/DiagnosticArray" and len(arrays2) == len(arrays)
    yaw2 = next(s for s in arrays2[-1].status if s.name == "servo leg_yaw_1")
    assert (yaw2.level, yaw2.hardware_id, yaw2.values[0].key, yaw2.values[0].value) == \
        (0, "dynamixel ID 13", "voltage_v", "12.0")


@pytest.mark.slow
def test_a_servo_falling_silent_stops_the_robot_safely_and_is_named(robot):
    emu, chip, path = robot
    board = boards.load_board(str(path), SHORT)

    class Silencer(Telemetry):
        def write(self, kind, record):
            if kind == "cycle" and record["cycle"] == 1:
                emu.servo(33).silent = True                 # leg_yaw_3's cable pulled after a cycle
    hal = HardwareHal(board)
    res = Firmware(board, hal, controller=make_controller(board, "open:10"), telemetry=Silencer(None),
                   log=LOG).run(cycles=6)
    assert res.exit_code == 3 and "leg_yaw_3" in res.stop_reason and "ID 33" in res.stop_reason
    assert "has not answered" in res.stop_reason and 1 <= len(res.cycles) < 6
    emu.drain()
    others = [s for s in emu.servos if s.id != 33]
    assert not any(s.torque_on for s in others)              # torque off after the stop ramp
    assert emu.servo(13).goal_ticks == 512                   # leg_yaw_1 ramped to neutral first


@pytest.mark.slow
def test_an_unplugged_mpr121_holds_a_v_and_the_loop_goes_on(robot):
    emu, chip, path = robot
    board = boards.load_board(str(path), SHORT + ["controller.a_v_start_deg=15"])

    class Unplug(Telemetry):
        def write(self, kind, record):
            if kind == "cycle" and record["cycle"] == 1:
                chip.unplugged = True
    hal = HardwareHal(board)
    res = Firmware(board, hal, controller=make_controller(board, "feedback"), telemetry=Unplug(None),
                   log=LOG).run(cycles=4)
    assert res.exit_code == 0 and len(res.cycles) == 4
    later = res.cycles[2:]                                   # cycles wholly after the unplug
    for prev, cyc in zip(res.cycles[1:], later):
        assert cyc["a_v_next_deg"] == pytest.approx(prev["a_v_next_deg"])   # A_v held
    events = [e for c in res.cycles[1:] for e in c["events"]]
    assert any(e["kind"] == "sensor_fault" and e["chip"] == "a" for e in events)
    assert later[-1]["health"]["chips"]["a"]["faulted"] is True


def test_polypod_run_refuses_a_rate_the_buses_cannot_carry(robot, capsys):
    from polypod.cli import main
    emu, chip, path = robot
    assert main(["run", "--hardware", "--board", str(path), "--set", "loop.rate_hz=400", "--cycles", "1"]) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and "loop.rate_hz = 400" in err and "at most" in err and "Hz" in err
    assert emu.transactions["ping"] == 0                    # refused before touching the bus


def test_polypod_run_hardware_with_a_missing_serial_device_says_which_and_the_fix(tmp_path, monkeypatch, capsys):
    from polypod.cli import main
    install(monkeypatch, {0x5A: MPR121Model(0x5A)})
    path = board_file(tmp_path, str(tmp_path / "ttyUSB3"))
    code = main(["run", "--hardware", "--board", str(path), "--cycles", "1"])
    out = capsys.readouterr()
    assert code == 2                                        # misconfiguration: nothing moved
    lines = out.err.strip().splitlines()
    assert len(lines) == 1 and "ttyUSB3" in lines[0] and "not found" in lines[0] and "buses.dxl.device" in lines[0]
    assert "torque off" not in out.out                      # no safe-stop sequence: nothing was on
