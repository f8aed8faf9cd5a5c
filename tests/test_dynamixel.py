"""The Dynamixel backend through the real dynamixel-sdk over a real pseudo-terminal,
against the emulator (which shares no packet code with the driver).

Expected tick values are worked out by hand from the e-manual's scales:
AX-12A 1023 ticks over 300 deg (3.41 a degree), centre 512; XL430 4095 ticks over
360 deg (4096 pulses a turn: 11.378 a degree), centre 2048; ticks = centre + orientation x (angle + offset).
"""
import errno
import math
import time
import os

import pytest

from polypod import boards
from polypod.boards.servos import MODELS
from polypod.hal.dynamixel import DynamixelJoints
from polypod.hal.dynamixel_port import open_port
from polypod.hal.dynamixel_table import joint_to_ticks, ticks_to_joint
from polypod.hal.interfaces import HalConfigError, HalFault
from polypod.emulators import EMULATOR_LATENCY_MS, Events, ManualClock, emulator_board
from polypod.emulators.dynamixel_emulator import DynamixelEmulator, ax12a, servos_for_board, two_xl430, xl430

# offsets chosen so that no limit falls on a half tick
CALIBRATION = """
[offsets_deg]
body_yaw_1 = 1.0
leg_yaw_2 = -3.0
"""
BOARD12 = boards.load_board("centipede12")
AX_IDS = [j.id for j in BOARD12.joints if j.model == "ax12a"]
XL_IDS = [j.id for j in BOARD12.joints if j.model != "ax12a"]


def flip_leg_lift_1(text):
    return text.replace('[joints.leg_lift_1]\nmodel = "ax12a"\nbus = "dxl"\nid = 14\norientation = 1',
                        '[joints.leg_lift_1]\nmodel = "ax12a"\nbus = "dxl"\nid = 14\norientation = -1')


@pytest.fixture
def emu():
    with DynamixelEmulator(servos_for_board(BOARD12)) as e:
        yield e


@pytest.fixture
def board(emu, tmp_path):
    return emulator_board(tmp_path, emu.path, calibration=CALIBRATION, edit=flip_leg_lift_1)


def make_joints(board, clock=None, **kw):
    ev = Events()
    j = DynamixelJoints(board, clock or ManualClock(), ev, **kw)
    return j, ev


@pytest.fixture
def configured(board, emu):
    """configured(board=the `board` fixture, **options) -> (joints, events, clock): a
    backend on a manual clock, configured against `emu` (set a servo's state before the
    call to have configure meet it); each one is deactivated and closed after the test,
    before the emulator goes."""
    made = []

    def configure(b=None, **options):
        clock = ManualClock()
        j, ev = make_joints(b or board, clock, **options)
        j.configure()
        made.append(j)
        return j, ev, clock
    yield configure
    for j in made:
        j.deactivate()
        j.close()


@pytest.fixture
def live(configured):
    """Configured and activated backend on a manual clock; deactivated and closed after the test."""
    j, ev, clock = configured()
    j.activate()
    j.read()                       # the whole pose, once
    return j, ev, clock


def tick(j, clock, goals=None, dt=0.01):
    clock.advance(dt)
    present = j.read()
    j.write(goals or [0.0] * 24)
    return present


# ------------------------------------------------------------------ angles and ticks
def joint(model, orientation=1, offset_deg=0.0, lo=-45.0, hi=45.0):
    return boards.Joint("j", "leg_yaw", 1, model, "dxl", 1, orientation, math.radians(lo), math.radians(hi),
                        math.radians(offset_deg))


@pytest.mark.parametrize("model, orientation, offset_deg, angle_deg, ticks, clamped", [
    ("ax12a", 1, 0.0, 0.0, 512, False),
    ("ax12a", 1, 0.0, 30.0, 614, False),        # 512 + 102.3
    ("ax12a", 1, 0.0, -45.0, 359, False),       # 512 - 153.45 = 358.55
    ("ax12a", -1, -3.0, 20.0, 454, False),      # 512 - 17 x 3.41 = 454.03
    ("ax12a", 1, 0.0, 60.0, 665, True),         # clamped to 45: 665.45
    ("xl430", 1, 0.0, 0.0, 2048, False),
    ("xl430", -1, 1.0, 10.0, 1923, False),      # 2048 - 11 x 11.378 = 1922.84
    ("2xl430", 1, 0.0, -30.0, 1707, False),     # 2048 - 341.25 = 1706.75
    ("2xl430", 1, 0.0, -90.0, 1536, True),      # clamped to -45: 2048 - 511.875
])
def test_joint_angles_to_ticks_by_hand(model, orientation, offset_deg, angle_deg, ticks, clamped):
    j = joint(model, orientation, offset_deg)
    assert joint_to_ticks(j, math.radians(angle_deg)) == (ticks, clamped)


def test_ticks_back_to_joint_angles():
    j = joint("ax12a", -1, -3.0)
    assert math.degrees(ticks_to_joint(j, 454)) == pytest.approx(58 / 3.41 + 3.0, abs=1e-9)   # 20.01 deg
    assert math.degrees(ticks_to_joint(joint("xl430"), 2048 + 1024)) == pytest.approx(90.0, abs=1e-9)


def test_model_table():
    assert (MODELS["ax12a"].number, MODELS["xl430"].number, MODELS["2xl430"].number) == (12, 1060, 1090)
    assert (MODELS["ax12a"].protocol, MODELS["2xl430"].protocol) == (1, 2)
    assert (MODELS["ax12a"].role("goal").addr, MODELS["xl430"].role("goal").addr) == (30, 116)
    assert (MODELS["ax12a"].centre_ticks, MODELS["xl430"].centre_ticks) == (512, 2048)
    # the e-manuals' model numbers, written here by hand
    numbers = {"ax18a": 18, "xl330_m288": 1200, "xl330_m077": 1190, "xm430_w350": 1020, "xc430_w240": 1080,
               "mx28": 30, "mx64": 311}
    assert {k: MODELS[k].number for k in numbers} == numbers
    # roles by family: 1.0 limits are the angle limits, 2.0 the position limits; load or current
    assert (MODELS["ax18a"].role("min_limit").addr, MODELS["mx28"].role("min_limit").addr) == (6, 52)
    assert MODELS["ax12a"].role("hardware_error") is None and MODELS["xl330_m288"].role("hardware_error").addr == 70
    assert MODELS["xl330_m288"].role("present_load").name == "present_current"
    assert MODELS["xc430_w240"].role("present_load").name == "present_load"
    assert MODELS["xm430_w350"].role("bus_watchdog").addr == 98
    # corrections from the e-manuals: 4096 pulses a turn; the AX-12A's temperature and punch ranges
    assert MODELS["xl430"].ticks_per_deg == 4096 / 360
    assert (MODELS["ax12a"].item("temperature_limit").hi, MODELS["ax12a"].item("punch").lo) == (100, 32)
    assert (MODELS["xl430"].item("drive_mode").hi, MODELS["2xl430"].item("drive_mode").hi) == (13, 5)
    assert "backup_ready" in MODELS["xl330_m288"].items and "backup_ready" not in MODELS["mx64"].items


# ------------------------------------------------------------------ opening the port
def test_missing_serial_device_is_one_line(tmp_path):
    with pytest.raises(HalConfigError) as e:
        open_port(str(tmp_path / "ttyUSB9"), 1_000_000, 1.0, "dxl")
    msg = str(e.value)
    assert "\n" not in msg and "ttyUSB9 not found" in msg and "buses.dxl.device" in msg


def test_permission_denied_names_the_dialout_group(monkeypatch, tmp_path):
    import serial
    dev = tmp_path / "ttyUSB0"
    dev.write_text("")

    def denied(*a, **k):   # what pyserial raises for a device the user may not open
        raise serial.SerialException(errno.EACCES, f"could not open port {dev}: [Errno 13] Permission denied")
    monkeypatch.setattr(serial, "Serial", denied)
    with pytest.raises(HalConfigError) as e:
        open_port(str(dev), 1_000_000, 1.0, "dxl")
    msg = str(e.value)
    assert "\n" not in msg and "permission denied" in msg and "dialout" in msg and str(dev) in msg


def test_busy_port_is_one_line(emu):
    first = open_port(emu.path, 1_000_000, 1.0, "dxl")
    try:
        with pytest.raises(HalConfigError) as e:
            open_port(emu.path, 1_000_000, 1.0, "dxl")
        assert "busy" in str(e.value) and emu.path in str(e.value) and "\n" not in str(e.value)
    finally:
        first.close()


def test_packet_timeouts_come_from_baud_and_latency(emu):
    port = open_port(emu.path, 1_000_000, 1.0)
    try:
        port.port.setPacketTimeout(8)            # an AX read of 2 bytes: 8-byte reply
        # 2 x 8 bytes x 10 us + unconfigured return delay 0.508 ms + 1 ms latency
        assert port.port.packet_timeout == pytest.approx(0.16 + 0.508 + 1.0)
        port.port.return_delay_ms = 0.0
        port.port.setPacketTimeout(8)
        assert port.port.packet_timeout == pytest.approx(1.16)
        port.set_baud(57_600)
        port.port.setPacketTimeout(8)
        assert port.port.packet_timeout == pytest.approx(2 * 8 * 10 / 57.6 + 1.0)
    finally:
        port.close()


@pytest.mark.slow
def test_dxlport_for_the_calibration_tool(emu):
    port = open_port(emu.path, 1_000_000, EMULATOR_LATENCY_MS)
    try:
        assert port.ping(13, 1) == 12 and port.ping(11, 2) == 1090 and port.ping(99, 2) is None
        assert port.broadcast_ping() == {i: 1090 for i in sorted(XL_IDS)}
        assert port.read(13, 1, 36, 2) == 512
        assert port.write(13, 1, 25, 1, 1) is True and emu.servo(13).table[25] == 1
        assert port.read(11, 2, 132, 4) == 2048
        # an error reply has no data: the SDK would hand back its CRC as the value
        assert port.read_status(11, 2, 150, 2) == (None, 7)
        with pytest.raises(ValueError, match="stuffing"):
            port.write(11, 2, 20, 4, 0xFDFFFF00)    # bytes 00 FF FF FD: the SDK would send it unstuffed
        port.set_timeout_ms(5.0)
        port.port.setPacketTimeout(100)
        assert port.port.packet_timeout == 5.0
    finally:
        port.close()


@pytest.mark.slow
def test_one_retrying_transaction_asks_again_only_when_no_reply_came(emu):
    ax, xl = emu.servo(13), emu.servo(11)
    port = open_port(emu.path, 1_000_000, EMULATOR_LATENCY_MS)
    try:
        def asked(kind, dxl_id, since):
            return sum(1 for _, _, k, i in emu.log[since:] if k == kind and i == dxl_id)
        n = len(emu.log)
        ax.drop_replies(2)
        assert port.read(13, 1, 36, 2, retries=2) == 512 and asked("read", 13, n) == 3
        n = len(emu.log)
        ax.drop_replies(3)
        assert port.read(13, 1, 36, 2, retries=2) is None and asked("read", 13, n) == 3
        n = len(emu.log)
        assert port.read_status(11, 2, 150, 2, retries=2) == (None, 7) and asked("read", 11, n) == 1  # it answered
        n = len(emu.log)
        ax.drop_replies(1)
        assert port.write(13, 1, 25, 1, 1, retries=1) and asked("write", 13, n) == 2
        xl.drop_replies(1)
        assert port.ping(11, 2, retries=1) == 1090
        n = len(emu.log)
        emu.servo(12).drop_replies(1)            # one sync read more, for the one that did not answer
        got = port.sync_read(132, 4, [11, 12, 21], retries=2)
        assert {i: v for i, (v, _) in got.items()} == {11: 2048, 12: 2048, 21: 2048}
        assert emu.count("sync_read", since=n) == 2
    finally:
        port.close()


# ------------------------------------------------------------------ configure
@pytest.mark.slow
def test_configure_brings_back_a_servo_below_status_return_level_2_or_names_the_way_back(board, emu):
    ax, xl = emu.servo(23), emu.servo(21)
    xl.table[68] = 1                              # pings and reads only: its writes go unanswered
    j, _ = make_joints(board)
    j.configure()
    j.close()
    assert (xl.table[68], xl.table[9]) == (2, 0)  # its level first, read back; then the rest
    ax.table[16] = 0                              # pings only: the SDK's 1.0 ping (and a read) cannot see it
    j, _ = make_joints(board)
    with pytest.raises(HalConfigError) as e:
        j.configure()
    assert "\n" not in str(e.value) and "ID 23 answers Protocol 1.0 pings but no reads (status return level 0)" in \
        str(e.value) and "polypod servo write status_return_level 2 --id 23 --yes" in str(e.value)


@pytest.mark.slow
def test_missing_servos_listed_in_one_error(tmp_path):
    servos = [s for s in servos_for_board(BOARD12) if s.id not in (23, 54)]
    with DynamixelEmulator(servos) as emu:
        b = emulator_board(tmp_path, emu.path, filename="missing.toml")
        j, _ = make_joints(b)
        with pytest.raises(HalConfigError) as e:
            j.configure()
    msg = str(e.value)
    assert "\n" not in msg
    assert "no answer from ID 23 (leg_yaw_2), ID 54 (leg_lift_5)" in msg
    assert "answered: 11, 12, 13, 14, 21, 22, 24, 31" in msg and "53, 61, 62, 63, 64" in msg


@pytest.mark.slow
@pytest.mark.parametrize("joint_name, fitted, said, number", [
    ("body_yaw_3", "xl430", "2xl430", 1060),
    ("body_pitch_3", "2xl430", "xl430", 1090),
    ("leg_yaw_3", "ax18a", "ax12a", 18),
])
def test_model_mismatch_names_the_joint_and_both_models(tmp_path, joint_name, fitted, said, number):
    jt = BOARD12.joint(joint_name)
    servos = [s for s in servos_for_board(BOARD12) if s.id != jt.id]
    if fitted == "ax18a":
        other = ax12a(jt.id)
        other.model_number = 18
        other.table[0] = 18
    elif fitted == "xl430":
        other = xl430(jt.id)
    else:
        other = two_xl430(jt.id, 250)[0]
    servos.append(other)

    def declare(text):
        if said == "xl430":
            return text.replace(f'[joints.{joint_name}]\nmodel = "2xl430"', f'[joints.{joint_name}]\nmodel = "xl430"')
        return text
    with DynamixelEmulator(servos) as emu:
        b = emulator_board(tmp_path, emu.path, edit=declare)
        assert b.joint(joint_name).model == said
        j, _ = make_joints(b)
        with pytest.raises(HalConfigError) as e:
            j.configure()
    msg = str(e.value)
    assert "\n" not in msg and joint_name in msg and f"model {number}" in msg
    assert f"board says {said} (" in msg and "fix joints" in msg


def test_configure_writes_the_board_settings(configured, emu):
    xl11 = emu.servo(11)
    xl11.table[64] = 1                            # torque left on: EEPROM locked until torque off
    xl11.table[11] = 4                            # extended position mode from an earlier tool
    xl11.table[20:24] = (100).to_bytes(4, "little")
    configured()
    ax = emu.servo(23)                            # leg_yaw_2, offset -3 deg: -48..42 deg
    assert (ax.table[5], ax.table[16], ax.table[24]) == (0, 2, 0)
    assert (ax._get(6, 2), ax._get(8, 2), ax._get(32, 2)) == (348, 655, 0)   # 512 - 163.68, 512 + 143.22
    lift1 = emu.servo(14)                         # orientation -1, +-75 deg: 256.25 and 767.75
    assert (lift1._get(6, 2), lift1._get(8, 2)) == (256, 768)
    yaw1 = emu.servo(11)                          # offset +1: -59..61 deg
    assert (yaw1.table[9], yaw1.table[68], yaw1.table[64], yaw1.table[11], yaw1.table[10]) == (0, 2, 0, 3, 0)
    assert yaw1._get(20, 4) == 0
    assert (yaw1._get(52, 4), yaw1._get(48, 4)) == (1377, 2742)              # 2048 - 671.125, + 693.875
    assert (yaw1._get(108, 4), yaw1._get(112, 4)) == (0, 0)
    pitch = emu.servo(32)                         # +-55 deg: 2048 -+ 625.78
    assert (pitch._get(52, 4), pitch._get(48, 4)) == (1422, 2674)


@pytest.mark.slow
def test_usb_latency_timer_above_1ms_is_warned_with_the_fix(configured, emu, tmp_path):
    link = tmp_path / "ttyUSB7"
    os.symlink(emu.path, link)
    sysfs = tmp_path / "sys"
    timer = sysfs / "bus" / "usb-serial" / "devices" / "ttyUSB7" / "latency_timer"
    timer.parent.mkdir(parents=True)
    timer.write_text("16\n")
    b = emulator_board(tmp_path, str(link), filename="usb.toml")
    j, ev, _ = configured(b, sysfs_root=str(sysfs))
    j.close()                                     # the port is opened exclusively: free it for the next
    warn = ev.kinds("warning")
    assert len(warn) == 1 and "16 ms" in warn[0]["message"] and f"echo 1 | sudo tee {timer}" in warn[0]["message"]
    timer.write_text("1\n")
    _, ev, _ = configured(b, sysfs_root=str(sysfs))
    assert not ev.kinds("warning")


# ------------------------------------------------------------------ activate, write, read
def test_activate_holds_the_present_pose_then_turns_torque_on(configured, board, emu):
    ax, xl = emu.servo(13), emu.servo(21)
    ax.present_ticks = 614                        # leg_yaw_1 at +29.9 deg
    ax._set(30, 2, 900)                           # a stale goal from an earlier run
    xl.present_ticks = 2162                       # body_yaw_2 at +10.0 deg
    j, _, _ = configured()
    j.activate()
    assert all(s.torque_on for s in emu.servos)
    assert ax.goal_ticks == 614 and xl.goal_ticks == 2162
    for s in (ax, xl):                            # the goal was in place before torque came on
        t_goal, _ = s.goal_history[-1]
        t_on, on = s.torque_history[-1]
        assert on == 1 and t_goal < t_on
    assert ax.present_ticks == 614                # nothing moved at torque on
    pose = j.read()                               # the whole pose, at once, for the start-up ramp
    assert all(p is not None for p in pose)
    assert math.degrees(pose[board.joint_names.index("leg_yaw_1")]) == pytest.approx(102 / 3.41, abs=1e-6)
    assert math.degrees(pose[board.joint_names.index("body_yaw_2")]) == pytest.approx(114 * 360 / 4096, abs=1e-6)
    assert j.read().count(None) == 24             # then: the XL health sync read (no positions) ...
    assert j.read().count(None) == 23             # ... and one AX a tick


@pytest.mark.slow
def test_a_joint_outside_its_limits_refuses_to_activate(configured, emu):
    emu.servo(13).present_ticks = 800             # leg_yaw_1 at +84 deg, limits +-45
    j, _, _ = configured()
    with pytest.raises(HalFault) as e:
        j.activate()
    assert e.value.source == "leg_yaw_1" and "outside its limits" in str(e.value)
    assert not any(s.torque_on for s in emu.servos)


def test_one_sync_write_per_protocol_with_goals_by_hand(live, emu, board):
    j, ev, clock = live
    emu.drain()                                     # the activation's last broadcast logged first
    n0 = len(emu.log)
    goals = [math.radians(10.0)] * 24
    for _ in range(5):
        j.write(goals)
    emu.drain()
    assert emu.count("sync_write", 1, since=n0) == 5 and emu.count("sync_write", 2, since=n0) == 5
    assert len(emu.log) - n0 == 10                  # and nothing else
    assert emu.servo(13).goal_ticks == 546        # AX: 512 + 34.1
    assert emu.servo(23).goal_ticks == 536        # leg_yaw_2, offset -3: 512 + 7 x 3.41 = 535.87
    assert emu.servo(14).goal_ticks == 478        # orientation -1: 512 - 34.1
    assert emu.servo(21).goal_ticks == 2162       # XL: 2048 + 113.78
    assert emu.servo(11).goal_ticks == 2173       # offset +1: 2048 + 125.125
    assert j.counters["clamps"] == 0


@pytest.mark.slow
def test_targets_outside_limits_are_clamped_and_counted(live, emu, board):
    j, ev, clock = live
    goals = [0.0] * 24
    goals[board.joint_names.index("leg_yaw_1")] = math.radians(80.0)
    for _ in range(3):
        j.write(goals)
    emu.drain()
    assert emu.servo(13).goal_ticks == 665        # at +45 deg
    assert emu.servo(13).refused_goals == []
    assert j.counters["clamps"] == 3 and j.clamps_by_joint["leg_yaw_1"] == 3
    assert [e["joint"] for e in ev.kinds("clamp")] == ["leg_yaw_1"]


def test_round_robin_one_ax_per_tick_and_xl_health_once_a_second(live, emu, board):
    j, ev, clock = live
    n0 = len(emu.log)
    reads_by_tick = []
    for _ in range(25):
        present = tick(j, clock)
        reads_by_tick.append([board.joint_names[k] for k, p in enumerate(present) if p is not None])
    reads = [(p, kind, i) for _, p, kind, i in emu.log[n0:] if kind != "sync_write"]
    ax_order = [(1, "read", i) for i in AX_IDS]
    assert reads[0] == (2, "sync_read", 254)       # XL health: due at the first tick
    assert reads[1:13] == ax_order and reads[13:25] == ax_order
    assert len(reads) == 25                         # exactly one other transaction a tick
    assert reads_by_tick[0] == [] and reads_by_tick[1] == ["leg_yaw_1"] and reads_by_tick[2] == ["leg_lift_1"]
    clock.advance(1.0)
    j.read()
    assert emu.log[-1][1:3] == (2, "sync_read")     # a second later: the XL health again
    h = j.health()["servos"]
    assert all(h[n]["voltage_v"] == 12.0 and h[n]["temperature_c"] == 30.0 for n in board.joint_names)


@pytest.mark.slow
def test_xl_positions_by_one_sync_read_when_asked(configured, board, emu):
    emu.servo(22).present_ticks = 2048 + 91       # body_pitch_2 at 91 / 11.378 = +7.998 deg (held at activate)
    j, _, clock = configured(sync_read_xl=True)
    j.activate()
    j.read()
    n0 = len(emu.log)
    present = tick(j, clock)
    xl_names = [jt.name for jt in board.joints if jt.model == "2xl430"]
    got = {board.joint_names[k] for k, p in enumerate(present) if p is not None}
    assert got == set(xl_names) | {"leg_yaw_1"}
    assert math.degrees(present[board.joint_names.index("body_pitch_2")]) == pytest.approx(91 * 360 / 4096, abs=1e-9)
    kinds = [k for _, _, k, _ in emu.log[n0:]]
    assert kinds.count("sync_read") == 1 and kinds.count("read") == 1


# ------------------------------------------------------------------ faults
@pytest.mark.slow
def test_one_dropped_reply_rides_through(live, emu, board):
    j, ev, clock = live
    for _ in range(2):                             # past the XL health and leg_yaw_1
        tick(j, clock)
    emu.servo(14).drop_replies(1)                  # leg_lift_1, read on the next tick
    goals = [math.radians(5.0)] * 24
    seen = []
    for _ in range(3):
        present = tick(j, clock, goals)
        seen.append([board.joint_names[k] for k, p in enumerate(present) if p is not None])
    assert seen == [[], ["leg_lift_1"], ["leg_yaw_2"]]   # re-read on the next tick, then on with the round
    assert j.counters["dropped_replies"] == 1
    assert [e["joint"] for e in ev.kinds("dropped_reply")] == ["leg_lift_1"]
    emu.drain()
    assert emu.servo(14).goal_ticks == 495         # orientation -1: 512 - 17.05: goals unaffected
    assert all(s.goal_ticks == s.goal_history[-1][1] for s in emu.servos)


@pytest.mark.parametrize("allowed", [True, False])
def test_a_reply_later_than_its_own_timeout_is_taken_within_the_ticks_read_allowance(configured, emu, tmp_path,
                                                                                      allowed):
    from polypod.hal.budget import read_allowance_ms
    # at 5 Hz a tick's reads may take 31.94 + 150 - 35.97 = 145.97 ms (hal.budget)
    board = emulator_board(tmp_path, emu.path, edit=lambda t: t.replace("rate_hz = 100.0", "rate_hz = 5.0"))
    j, ev, clock = configured(board, read_allowance_ms=read_allowance_ms(board) if allowed else None)
    j.activate()
    j.read()
    tick(j, clock)                                 # the XL health; leg_yaw_1 (ID 13) is next
    port = j.buses[0].port
    port.port.latency_ms = 0.1                     # an AX read's own timeout: 0.16 + 0.1 ms
    emu.servo(13).delay_replies(1, 0.05)           # its reply reaches the port 50 ms late
    present = tick(j, clock)
    got = [board.joint_names[k] for k, p in enumerate(present) if p is not None]
    if allowed:
        assert got == ["leg_yaw_1"]
        assert (j.counters["late_replies"], j.counters["dropped_replies"]) == (1, 0)
    else:
        assert got == [] and (j.counters["late_replies"], j.counters["dropped_replies"]) == (0, 1)
    assert port.port.replies_until_ms is None      # outside a tick's reads: each reply its own timeout
    port.port.setPacketTimeout(8)
    assert port.port.packet_timeout == pytest.approx(0.26)


def test_a_read_sent_ahead_is_taken_after_the_toes_whatever_the_time_and_asked_once(live, emu, board):
    j, ev, clock = live
    tick(j, clock)                                 # the XL health; leg_yaw_1 (ID 13) is next
    emu.drain()
    since, before = len(emu.log), j.counters["transactions"]
    clock.advance(0.01)
    j.request()                                    # its READ goes out now...
    time.sleep(0.05)                               # ... and the toes take 50 ms: past its timeout and allowance
    present = j.read()
    k = board.joint_names.index("leg_yaw_1")
    assert [board.joint_names[i] for i, p in enumerate(present) if p is not None] == ["leg_yaw_1"]
    assert present[k] == ticks_to_joint(board.joints[k], emu.servo(13).present_ticks)
    assert emu.count("read", since=since) == 1
    assert (j.counters["transactions"] - before, j.counters["late_replies"], j.counters["dropped_replies"]) == (1, 0, 0)


def test_a_sync_read_sent_ahead_is_taken_after_the_toes(live, emu, board):
    j, ev, clock = live
    emu.drain()
    since, before = len(emu.log), j.counters["transactions"]
    clock.advance(0.01)
    j.request()                                    # the XL430s' health, due at the first tick: out now
    time.sleep(0.05)
    j.read()
    assert [e[1:] for e in emu.log[since:]] == [(2, "sync_read", 254)]
    assert (j.counters["transactions"] - before, j.counters["late_replies"], j.counters["dropped_replies"]) == (1, 0, 0)
    h = j.health()["servos"]
    xl = [joint.name for joint in board.joints if joint.model != "ax12a"]
    assert all(h[n]["voltage_v"] == 12.0 and h[n]["temperature_c"] == 30.0 for n in xl)


def test_another_read_than_the_one_sent_ahead_never_takes_its_reply(emu):
    port = open_port(emu.path, 1_000_000, 1.0)
    try:
        emu.servo(13).present_ticks = 300
        emu.servo(13).write(30, bytes([0x58, 0x02]))         # goal position 600
        port.ask(13, 36, 2)                                   # its present position, on its way...
        assert port.read(13, 1, 30, 2) == 600                 # ... is not the goal asked for next
        assert port.read(13, 1, 36, 2) == 300
    finally:
        port.close()


def test_the_hardware_hals_read_sends_the_servos_request_before_reading_the_toes(mocker):
    from polypod.hal.robot import HardwareHal
    hal = HardwareHal.__new__(HardwareHal)
    parts = mocker.Mock()
    hal.joints, hal.contacts = parts.joints, parts.contacts
    assert hal.read() == (parts.contacts.read.return_value, parts.joints.read.return_value)
    assert parts.mock_calls == [mocker.call.joints.request(), mocker.call.contacts.read(), mocker.call.joints.read()]


def test_a_ticks_read_allowance_lengthens_only_a_shorter_timeout(emu):
    port = open_port(emu.path, 1_000_000, 1.0)
    try:
        port.port.return_delay_ms = 0.0
        port.await_replies_for(1000.0)
        port.port.setPacketTimeout(8)
        assert 900.0 < port.port.packet_timeout <= 1000.0 and port.port.own_timeout_ms == pytest.approx(1.16)
        port.await_replies_for(0.5)
        port.port.setPacketTimeout(8)
        assert port.port.packet_timeout == pytest.approx(1.16)     # never shorter than its own
        port.await_replies_for(None)
        port.port.setPacketTimeout(8)
        assert port.port.packet_timeout == pytest.approx(1.16)
    finally:
        port.close()


@pytest.mark.slow
def test_a_servo_silent_past_its_budget_stops_and_is_named(live, emu, board):
    j, ev, clock = live
    emu.servo(33).silent = True                    # leg_yaw_3
    budget = board.bus("dxl").error_budget_s
    ticks, first_fail = 0, None
    with pytest.raises(HalFault) as e:
        for _ in range(200):
            clock.advance(0.0625)                  # 1/16 s: exact in binary
            ticks += 1
            try:
                j.read()
            finally:
                if first_fail is None and j.counters["dropped_replies"]:
                    first_fail = clock.t
            j.write([0.0] * 24)
    assert e.value.source == "leg_yaw_3" and "ID 33" in str(e.value) and "\n" not in str(e.value)
    assert clock.t - first_fail == budget          # eight retries, one a tick, after the first miss
    assert j.counters["dropped_replies"] == 9
    # the loop's safe stop: goals still go out, then torque off everywhere
    j.write([0.0] * 24)
    j.deactivate()
    j.deactivate()
    emu.drain()
    assert not any(s.torque_on for s in emu.servos if not s.silent)


@pytest.mark.slow
@pytest.mark.parametrize("policy", ["stop", "log"])
def test_an_overloaded_ax_is_named_and_handled_per_policy(configured, emu, tmp_path, policy):
    b = emulator_board(tmp_path, emu.path, filename="policy.toml",
                       edit=lambda t: t.replace('on_servo_error = "stop"', f'on_servo_error = "{policy}"'))
    assert b.safety.on_servo_error == policy
    j, ev, clock = configured(b)
    j.activate()
    j.read()
    tick(j, clock)                                 # XL health
    emu.servo(13).hardware_error = 0x20            # leg_yaw_1: overload
    if policy == "stop":
        with pytest.raises(HalFault) as e:
            tick(j, clock)
        assert e.value.source == "leg_yaw_1" and "overload" in str(e.value)
    else:
        tick(j, clock)
        tick(j, clock)
    errs = ev.kinds("servo_error")
    assert len(errs) == 1 and errs[0]["joint"] == "leg_yaw_1" and errs[0]["errors"] == ["overload"]
    assert j.health()["servos"]["leg_yaw_1"]["errors"] == ["overload"]


def test_an_overheated_xl_is_named_from_its_hardware_error_register(live, emu):
    j, ev, clock = live
    emu.servo(31).hardware_error = 0x04            # body_yaw_3: overheat
    with pytest.raises(HalFault) as e:
        tick(j, clock)                             # the XL health sync read sees the alert bit
    assert e.value.source == "body_yaw_3" and "overheat" in str(e.value)


@pytest.mark.slow
def test_input_voltage_below_the_board_minimum(live, emu):
    j, ev, clock = live
    emu.servo(14).table[42] = 91                   # leg_lift_1 at 9.1 V (its own limit is 6.0 V)
    tick(j, clock)
    tick(j, clock)
    with pytest.raises(HalFault) as e:
        tick(j, clock)
    assert e.value.source == "leg_lift_1" and "9.1 V below 9.5 V" in str(e.value)


@pytest.mark.slow
def test_two_buses_each_get_their_own_sync_writes_and_reads(tmp_path):
    ax_servos = [s for s in servos_for_board(BOARD12) if s.model == "ax12a"]
    xl_servos = [s for s in servos_for_board(BOARD12) if s.model != "ax12a"]
    with DynamixelEmulator(ax_servos) as legs, DynamixelEmulator(xl_servos) as body:
        def split(text):
            text = text.replace("[sensors]", f'[buses.body]\ndevice = "{body.path}"\nlatency_ms = '
                                f'{EMULATOR_LATENCY_MS}\n\n[sensors]')
            return text.replace('model = "2xl430"\nbus = "dxl"', 'model = "2xl430"\nbus = "body"')
        b = emulator_board(tmp_path, legs.path, edit=split)
        assert [x.name for x in b.buses] == ["dxl", "body"]
        clock = ManualClock()
        j, _ = make_joints(b, clock)
        j.configure()
        j.activate()
        j.read()
        try:
            legs.drain()
            body.drain()                     # activation's own packets (torque on, the Bus Watchdog) logged
            n_legs, n_body = len(legs.log), len(body.log)
            for _ in range(3):
                tick(j, clock, [math.radians(10.0)] * 24)
            legs.drain()
            body.drain()
            assert [(p, k) for _, p, k, _ in legs.log[n_legs:]] == [(1, "read"), (1, "sync_write")] * 3
            assert [(p, k) for _, p, k, _ in body.log[n_body:]] == [(2, "sync_read"), (2, "sync_write"),
                                                                    (2, "sync_write"), (2, "sync_write")]
            assert legs.servo(13).goal_ticks == 546 and body.servo(21).goal_ticks == 2162
        finally:
            j.deactivate()
            j.close()


# ------------------------------------------------------------------ the Bus Watchdog of the 2.0 servos
def test_the_emulated_bus_watchdog_stops_a_servo_no_packet_reached():
    from polypod.emulators.dynamixel_emulator import xl430
    s = xl430(1)
    s.table[98] = 5                                   # 5 x 20 ms
    s.table[64] = 1
    s.heard()
    s.table[116:120] = (2048 + 2000).to_bytes(4, "little")      # a goal far away: it moves at 342 deg/s
    time.sleep(0.06)
    s.heard()                                         # a packet within the 100 ms: it keeps going
    time.sleep(0.3)
    moved = s.present_ticks                           # 100 ms after the last packet it stopped
    assert s.table[98] == 0xFF and s.goal_ticks == moved
    assert 2048 + 0.13 * 342 * 4096 / 360 < moved < 2048 + 0.25 * 342 * 4096 / 360   # 160 ms of motion, give or take
    assert s.write(116, (2048).to_bytes(4, "little")) == 4          # data range error until it is written 0
    assert s.write(98, bytes([0])) == 0 and s.write(116, (2048).to_bytes(4, "little")) == 0


def test_the_loop_arms_every_2_0_servos_bus_watchdog_and_disarms_it_at_the_stop(board, emu, configured):
    from polypod.hal.dynamixel import bus_watchdog_units
    emu.servo(21).table[98] = 0xFF                   # a watchdog a crashed run left fired
    j, _, clock = configured()
    assert emu.servo(21).table[98] == 0               # configure cleared it
    j.activate()
    emu.drain()
    # 20 periods, at least 1 s (longer than the half-second stall the loop stops on), at most 2.54 s
    assert (bus_watchdog_units(0.01), bus_watchdog_units(0.075), bus_watchdog_units(1.0)) == (50, 75, 127)
    assert {emu.servo(jt.id).table[98] for jt in board.joints if jt.model == "2xl430"} == {50}
    assert all(len(emu.servo(jt.id).table) == 50 for jt in board.joints if jt.model == "ax12a")   # the AX have none
    j.deactivate()
    emu.drain()
    assert {emu.servo(jt.id).table[98] for jt in board.joints if jt.model == "2xl430"} == {0}


@pytest.mark.slow
def test_a_frozen_computer_leaves_the_2_0_servos_stopped(board, emu, configured):
    """The host stops talking mid-walk (a crash, a frozen kernel): each XL430 axis stops by
    itself where it is when its Bus Watchdog runs out; the AX-12As, which have none, go on
    to their last goal and hold it."""
    j, _, clock = configured()
    j.activate()
    j.read()
    emu.drain()                                       # the arming sync write is in
    for s in emu.servos:
        if s.model == "2xl430":
            s.heard()                                 # (as a packet does: up to now under the 1 s one)
            s.table[98] = 5                           # 100 ms, shorter than polypod's 1 s, to see it stop mid-way
    tick(j, clock, [math.radians(50.0)] * 24)         # far goals: 569 ticks, 166 ms at 342 deg/s
    emu.drain()
    time.sleep(0.5)                                   # silence
    xl = [emu.servo(jt.id) for jt in board.joints if jt.model == "2xl430"]
    ax = [emu.servo(jt.id) for jt in board.joints if jt.model == "ax12a"]
    stopped = [(s.present_ticks, s.goal_ticks, s.table[98]) for s in xl]      # (reading brings it up to now)
    assert all(fired == 0xFF and present == goal for present, goal, fired in stopped), stopped
    # stopped on the way: 100 ms (and the time the last packets took) of 342 deg/s, not the 50 deg
    assert all(300 < present - 2048 < 540 for present, _, _ in stopped), stopped
    assert all(s.torque_on and s.goal_ticks == s.present_ticks for s in ax)   # at its last goal, holding it
