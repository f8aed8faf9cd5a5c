"""The virtual robot with a body and a ground (`polypod emulate --physics`): each servo
driven by its own position controller as its control table sets it, the toes from the
model's contacts, overload from a stalled joint, the motion capture and the placement."""
from __future__ import annotations

import math

import pytest

pytest.importorskip("mujoco")

from polypod import boards  # noqa: E402
from polypod.emulators.dynamixel_emulator import AX, XL  # noqa: E402
from polypod.emulators.physics_robot import OVERLOAD_S, PhysicsRobot  # noqa: E402

STEP_S = 0.002


@pytest.fixture
def robot(tmp_path):
    r = PhysicsRobot(boards.load_board("centipede12"), tmp_path, seed=3, horn_offsets_rad={"body_yaw_2": 0.1})
    yield r
    r.emulator.__exit__(None, None, None)


def walk(r, seconds: float) -> None:
    for _ in range(round(seconds / STEP_S)):
        r.step(STEP_S)


def servo(r, name):
    return r.emulator.servo(r.board.joint(name).id)


def le(value: int, size: int) -> bytes:
    return value.to_bytes(size, "little")


def test_an_x_servo_turns_its_joint_to_the_goal_it_is_given(robot):
    s = servo(robot, "body_yaw_3")             # a 2XL430 axis: 4096 ticks a turn, centre 2048
    assert s.write(XL.TORQUE_ENABLE, b"\x01") == 0
    assert s.write(XL.GOAL, le(2275, 4)) == 0  # 2048 + 20 deg x 4096 / 360 = 2275.6
    walk(robot, 1.0)
    q = robot.world.data.qpos[robot.world._joint_qadr[robot.board.joints.index(robot.board.joint("body_yaw_3"))]]
    assert math.degrees(q) == pytest.approx(227 / (4096 / 360), abs=1.0)     # 19.95 deg, in the model
    assert abs(s.present_ticks - 2275) <= 12                                 # and read back


def test_the_true_horn_offset_stands_between_ticks_and_the_joint(robot):
    s = servo(robot, "body_yaw_2")              # its horn 0.1 rad off: ticks 2048 are the joint at -0.1 rad
    k = [j.name for j in robot.board.joints].index("body_yaw_2")
    s.write(XL.TORQUE_ENABLE, b"\x01")
    s.write(XL.GOAL, le(2048, 4))
    walk(robot, 1.0)
    assert robot.world.data.qpos[robot.world._joint_qadr[k]] == pytest.approx(-0.1, abs=0.02)


def test_torque_off_is_limp_and_goals_do_nothing(robot):
    s = servo(robot, "body_yaw_3")
    before = s.present_ticks
    assert s.write(XL.GOAL, le(2400, 4)) == 0        # torque off: the goal is stored, not driven
    walk(robot, 0.5)
    assert abs(s.present_ticks - before) <= 12


def test_the_profile_velocity_paces_the_goal(robot):
    s = servo(robot, "body_yaw_3")
    s.write(XL.PROFILE_VEL, le(10, 4))               # 10 x 0.229 rpm = 13.74 deg/s
    s.write(XL.TORQUE_ENABLE, b"\x01")
    s.write(XL.GOAL, le(2275, 4))                    # 20 deg away
    walk(robot, 0.5)                                 # the target has gone 6.9 deg by now
    angle = (s.present_ticks - 2048) / (4096 / 360)
    assert 4.0 < angle < 9.0


def test_an_ax_servo_with_no_torque_left_does_not_move(robot):
    s = servo(robot, "leg_yaw_3")                    # an AX-12A: 1023 ticks over 300 deg, centre 512
    assert s.ax
    s.write(AX.TORQUE_ENABLE, b"\x01")
    s.write(AX.TORQUE_LIMIT, le(0, 2))
    before = s.present_ticks
    s.write(AX.GOAL, le(580, 2))                     # 20 deg away
    walk(robot, 0.5)
    assert abs(s.present_ticks - before) <= 4
    s.write(AX.TORQUE_LIMIT, le(1023, 2))
    walk(robot, 1.0)
    assert abs(s.present_ticks - 580) <= 4


def test_a_stalled_servo_reports_overload_and_its_shutdown_acts(robot):
    s = servo(robot, "leg_lift_3")                   # an AX-12A winding a leg up against its rubber band
    s.write(AX.TORQUE_ENABLE, b"\x01")
    s.write(AX.TORQUE_LIMIT, le(10, 2))              # 1 % of its stall torque: it cannot
    s.write(AX.GOAL, le(512 + 102, 2))               # 30 deg of drum
    walk(robot, OVERLOAD_S / 2)
    assert s.hardware_error == 0
    walk(robot, OVERLOAD_S)
    assert s.hardware_error & 0x20                   # overload (bit 5)
    assert s._get(AX.TORQUE_LIMIT, 2) == 0           # the factory alarm shutdown includes overload


def test_the_toes_read_the_ground_and_the_air(robot):
    walk(robot, 0.2)
    robot.refresh()
    standing = [chip.counts[e] for chip, e, *_ in robot._legs]
    assert all(c < 50 for c in standing), standing    # every toe carrying its share: below the threshold
    robot.held = True
    robot.refresh()
    assert all(chip.counts[e] > 200 for chip, e, *_ in robot._legs)


def test_a_walk_is_tracked_and_the_robot_put_back_at_the_start(robot):
    x0 = robot.pose()[0]
    for s in robot._servos:
        s.write(s.t.TORQUE_ENABLE, b"\x01")
    walk(robot, 0.3)
    for s in robot._servos:
        s.write(s.t.TORQUE_ENABLE, b"\x00")
    robot.step(STEP_S)                               # the walk ends: its track written, the robot placed
    lines = robot.tracking.read_text().splitlines()
    assert lines[0].startswith("# polypod emulate --physics") and lines[1] == "time_s,unix_time_s,x_m,y_m,z_m,yaw_deg"
    assert len(lines) - 2 >= 20                      # 0.3 s at 100 Hz
    assert robot.placements == 1
    assert robot.pose()[0] == pytest.approx(x0, abs=0.005)


def test_a_machine_that_cannot_step_the_world_in_real_time_is_refused(robot):
    import time
    world_step = robot.world._advance

    def slow(t_from, t_to):             # a machine 4x too slow: each step takes 4x the time it covers
        time.sleep(4 * (t_to - t_from))
        world_step(t_from, t_to)
    robot.world._advance = slow
    robot._stop.clear()
    import threading
    thread = threading.Thread(target=robot._run, daemon=True)
    thread.start()
    assert robot.failed.wait(10), robot.report()
    robot._stop.set()
    thread.join(2)
    assert "this machine cannot keep up" in robot.failure and "behind the wall clock" in robot.failure
    assert robot.real_time_factor() < 1.0


def test_a_placement_asked_for_puts_the_robot_on_that_seeds_terrain(tmp_path):
    r = PhysicsRobot(boards.load_board("centipede12"), tmp_path, seed=1, terrain="rugose:0.17")
    try:
        heights = lambda: r.world.terrain.heights_m(0.0, 0.3, 0.0, 0.3)[0].tolist()   # noqa: E731
        on_seed_1 = heights()
        r.place_request.write_text("seed 2\n")
        walk(r, 0.1)
        assert not r.place_request.exists() and r.terrain_seed == 2 and r.placements == 1
        assert heights() != on_seed_1
        r.place_request.write_text("seed 1\n")
        walk(r, 0.1)
        assert heights() == on_seed_1                  # the same seed, the same ground
        r.place_request.write_text("anything else\n")
        walk(r, 0.1)
        assert not r.place_request.exists() and r.placements == 2    # answered, not a placement
    finally:
        r.emulator.__exit__(None, None, None)
